"""Key paths into a scene dict: ``illumination.sun_zenith``, ``canopy[0].lad``, ``materials.maple``."""

from __future__ import annotations

import copy
import re

from ..config.errors import SceneError

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def parse_path(path: str) -> list:
    """``"canopy[0].lad"`` -> ``["canopy", 0, "lad"]``."""
    parts = []
    pos = 0
    for m in _PART.finditer(path):
        if m.start() != pos and path[pos:m.start()] != ".":
            raise ValueError(f"cannot read the key path {path!r}: write it like canopy[0].lad")
        parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not parts or pos != len(path):
        raise ValueError(f"cannot read the key path {path!r}: write it like canopy[0].lad")
    return parts


def flatten(table: dict, prefix: str = "") -> dict:
    """Leaf assignments of a variant table: nested tables are walked down, except tables with a
    ``kind`` (a material, a canopy entry, a sensor), which replace what they override whole."""
    out = {}
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and "kind" not in v and v:
            out.update(flatten(v, path))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, item in enumerate(v):   # arrays of tables change entry by entry
                if "kind" in item:
                    out[f"{path}[{i}]"] = item
                else:
                    out.update(flatten(item, f"{path}[{i}]"))
        else:
            out[path] = v
    return out


def assign(config: dict, path: str, value, where: str) -> dict:
    """A copy of ``config`` with ``value`` at key ``path``. The parent of the last key must exist
    (a list index must be in range); an unknown last key is left for the scene's validation to
    name. ``where``: what to blame in errors (e.g. ``variants.fitted``)."""
    parts = parse_path(path)
    out = copy.deepcopy(config)
    node = out
    for i, p in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        here = ".".join(str(x) for x in parts[:i + 1])
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                n = len(node) if isinstance(node, list) else 0
                raise SceneError(f"{where}.{path}", f"index [{p}] is out of range: the scene has {n} entries there")
            node = node[p]
        else:
            if not isinstance(node, dict):
                raise SceneError(f"{where}.{path}", f"{here!r} is not a table in the scene")
            if p not in node:
                if isinstance(nxt, int):
                    raise SceneError(f"{where}.{path}", f"the scene has no {p!r} list")
                node[p] = {}
            node = node[p]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError(f"{where}.{path}", f"index [{last}] is out of range")
        node[last] = copy.deepcopy(value)
    else:
        if not isinstance(node, dict):
            raise SceneError(f"{where}.{path}", "does not lead to a table in the scene")
        node[last] = copy.deepcopy(value)
    return out
