"""Typed, located access to one table of a scene file.

A :class:`Node` wraps a table (a ``dict``) and its key path (``canopy[1]``). Every getter checks
the value's type and range and raises :class:`~canopyrt.config.errors.SceneError` naming the key
path and what to change; :meth:`Node.allow` refuses unknown keys with the closest valid one.
"""

from __future__ import annotations

import math
import os

from .errors import SceneError, closest, one_of

REQUIRED = object()
"""Marker default: the key must be given."""


def _typename(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    return type(value).__name__


class Node:
    """One table of the scene at key path ``path``; ``base_dir`` resolves relative file paths."""

    def __init__(self, data, path: str, base_dir: str):
        if not isinstance(data, dict):
            raise SceneError(path, f"must be a table, got {_typename(data)}")
        self.data = data
        self.path = path
        self.base_dir = base_dir

    # -- structure ----------------------------------------------------------------------------
    def key(self, key) -> str:
        """Key path of ``key`` in this table."""
        return f"{self.path}.{key}" if self.path else str(key)

    def error(self, key, reason: str) -> SceneError:
        """A :class:`SceneError` at ``key`` (``None``: at this table)."""
        return SceneError(self.path if key is None else self.key(key), reason)

    def has(self, key) -> bool:
        return key in self.data

    def allow(self, *keys, context: str = "") -> None:
        """Refuse keys not in ``keys``, naming the closest valid key."""
        for k in self.data:
            if k not in keys:
                where = f" for {context}" if context else ""
                raise self.error(k, f"unknown key {k!r}{where}{closest(k, keys)} "
                                    f"(valid keys: {', '.join(sorted(keys))})")

    def _lookup(self, key, default, hint: str = ""):
        """``(True, value)`` of ``key``, or ``(False, default)`` when it is absent; an absent
        key whose default is :data:`REQUIRED` raises the "missing" error."""
        if key in self.data:
            return True, self.data[key]
        if default is REQUIRED:
            self.require(key, hint)
        return False, default

    def require(self, key, what: str = "") -> None:
        if key not in self.data:
            hint = f" ({what})" if what else ""
            raise self.error(key, f"missing: give {key}{hint}")

    def table(self, key, default=REQUIRED) -> "Node | None":
        """The sub-table ``key`` as a Node (``default`` if absent; ``{}`` gives an empty Node)."""
        if key not in self.data:
            if default is REQUIRED:
                raise self.error(key, f"missing: add a [{self.key(key)}] table")
            if default is None:
                return None
            return Node(default, self.key(key), self.base_dir)
        return Node(self.data[key], self.key(key), self.base_dir)

    def tables(self, key) -> list["Node"]:
        """An array of tables (``[[key]]``); absent gives ``[]``."""
        if key not in self.data:
            return []
        value = self.data[key]
        if isinstance(value, dict):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise self.error(key, f"must be an array of tables ([[{key}]]), got {_typename(value)}")
        return [Node(v, f"{self.key(key)}[{i}]", self.base_dir) for i, v in enumerate(value)]

    def raw(self, key, default=REQUIRED):
        """The value of ``key`` unchecked (``default`` when absent)."""
        return self._lookup(key, default)[1]

    # -- scalars ------------------------------------------------------------------------------
    def float(self, key, default=REQUIRED, *, lo=None, hi=None, lo_open=False, hi_open=False,
              unit: str = "", hint: str = ""):
        """A finite number in the given bounds (``lo_open``: strictly greater than ``lo``)."""
        present, v = self._lookup(key, default, hint)
        if not present:
            return v
        return self._check_number(self.key(key), v, lo, hi, lo_open, hi_open, unit, hint)

    def _check_number(self, path, v, lo, hi, lo_open, hi_open, unit, hint):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SceneError(path, f"must be a number{' in ' + unit if unit else ''}, got "
                                   f"{_typename(v)} {v!r}")
        v = float(v)
        u = f" {unit}" if unit else ""
        h = f"; {hint}" if hint else ""
        if not math.isfinite(v):
            raise SceneError(path, f"must be a finite number, got {v}{h}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise SceneError(path, f"must be {'>' if lo_open else '>='} {lo:g}{u}, got {v:g}{h}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise SceneError(path, f"must be {'<' if hi_open else '<='} {hi:g}{u}, got {v:g}{h}")
        return v

    def int(self, key, default=REQUIRED, *, lo=None, hi=None, hint: str = ""):
        """An integer (a float with an integral value, such as ``1e6``, is accepted)."""
        present, v = self._lookup(key, default, hint)
        if not present:
            return v
        path = self.key(key)
        if isinstance(v, float) and math.isfinite(v) and v == int(v):
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise SceneError(path, f"must be an integer, got {_typename(v)} {v!r}")
        h = f"; {hint}" if hint else ""
        if lo is not None and v < lo:
            raise SceneError(path, f"must be >= {lo}, got {v}{h}")
        if hi is not None and v > hi:
            raise SceneError(path, f"must be <= {hi}, got {v}{h}")
        return v

    def str(self, key, default=REQUIRED, *, choices=None, hint: str = ""):
        """A string; with ``choices``, one of them (closest suggested)."""
        present, v = self._lookup(key, default, hint or (f"one of {one_of(choices)}" if choices else ""))
        if not present:
            return v
        if not isinstance(v, str):
            raise self.error(key, f"must be a string, got {_typename(v)} {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"unknown value {v!r}{closest(v, choices)} (valid: {one_of(choices)})")
        return v

    def bool(self, key, default=REQUIRED):
        present, v = self._lookup(key, default)
        if not present:
            return v
        if not isinstance(v, bool):
            raise self.error(key, f"must be true or false, got {_typename(v)} {v!r}")
        return v

    def floats(self, key, default=REQUIRED, *, length=None, lo=None, hi=None, lo_open=False,
               unit: str = "", hint: str = ""):
        """A list of numbers (``length``: exactly that many)."""
        present, v = self._lookup(key, default, hint)
        if not present:
            return v
        path = self.key(key)
        if not isinstance(v, (list, tuple)):
            want = f"a list of {length} numbers" if length else "a list of numbers"
            raise SceneError(path, f"must be {want}, got {_typename(v)} {v!r}")
        if length is not None and len(v) != length:
            raise SceneError(path, f"must have {length} numbers, got {len(v)}"
                                   + (f"; {hint}" if hint else ""))
        return [self._check_number(f"{path}[{i}]", x, lo, None if hi is None else hi, lo_open, False,
                                   unit, hint) for i, x in enumerate(v)]

    def path_value(self, key, default=REQUIRED, *, what: str = "file") -> str | None:
        """A file path (relative to the scene file's directory) that must exist; absolute path."""
        present, v = self._lookup(key, default, f"path of the {what}")
        if not present:
            return v
        if not isinstance(v, str) or not v:
            raise self.error(key, f"must be a file path (a string), got {_typename(v)} {v!r}")
        return self.resolve_file(self.key(key), v, what)

    def resolve_file(self, path: str, value: str, what: str = "file") -> str:
        full = os.path.abspath(os.path.join(self.base_dir, os.path.expanduser(value)))
        if not os.path.exists(full):
            raise SceneError(path, f"no such {what} {value!r} (looked for {full}); paths are "
                                   "relative to the scene file's directory")
        if not os.path.isfile(full):
            raise SceneError(path, f"{value!r} is not a file ({full})")
        if not os.access(full, os.R_OK):
            raise SceneError(path, f"cannot read {what} {full}: check its permissions")
        return full
