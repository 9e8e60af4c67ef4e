"""The error every scene-file mistake raises, and the helpers that word it."""

from __future__ import annotations

import difflib


class SceneError(ValueError):
    """A mistake in a scene file or scene dict, naming where it is and what to change.

    ``str(err)`` reads ``"<source>: <key path>: <what is wrong>; <what to change>"``, e.g.
    ``"scene.toml: canopy[1].lai: must be >= 0, got -1.0"``. The key path is also in
    :attr:`path` (``"canopy[1].lai"``, ``""`` for the whole scene) and the message without
    location in :attr:`reason`.
    """

    def __init__(self, path: str, reason: str, source: str | None = None):
        self.path = path
        self.reason = reason
        self.source = source
        where = ": ".join(p for p in (source, path) if p)
        super().__init__(f"{where}: {reason}" if where else reason)

    def located(self, source: str) -> "SceneError":
        """The same error with the scene file name in front."""
        return SceneError(self.path, self.reason, source)


def closest(name: str, choices) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` to ``name``, or ``""``."""
    match = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f"; did you mean {match[0]!r}?" if match else ""


def one_of(choices) -> str:
    """``"'a', 'b' or 'c'"``."""
    c = [repr(x) for x in choices]
    return c[0] if len(c) == 1 else ", ".join(c[:-1]) + " or " + c[-1]
