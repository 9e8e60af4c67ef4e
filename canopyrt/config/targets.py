"""What a scene asks of its run's accuracy: relative standard errors per output.

Invariant: a :class:`Targets` is plain data (output name -> relative standard error in (0, 1),
``"*"`` for every output), validated where the scene is read; what the names mean is settled
against the result's outputs (:meth:`Targets.wanted`), and how a run stops at them is
:mod:`canopyrt.trace.targets`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import SceneError, closest

ALL = "*"
"""The key of a target for every output."""


@dataclass(frozen=True)
class Targets:
    """Relative standard errors per output name (``"*"``: every output)."""

    errors: tuple               # ((name, relative error), ...), sorted

    @classmethod
    def of(cls, mapping) -> "Targets | None":
        return cls(tuple(sorted((str(k), float(v)) for k, v in mapping.items()))) if mapping else None

    def as_dict(self) -> dict:
        return dict(self.errors)

    def wanted(self, names: list[str]) -> dict:
        """``{output: target}`` for the outputs ``names`` of a result: each named one, and with
        ``"*"`` every other one too. A named output that is not among ``names`` is a
        :class:`~canopyrt.config.SceneError` at ``simulation.target.<name>``."""
        given = self.as_dict()
        for name in given:
            if name != ALL and name not in names:
                raise SceneError(f"simulation.target.{name}",
                                 f"the run has no output {name!r}{closest(name, names)}; outputs that take "
                                 f"targets: {', '.join(names)}")
        out = {n: given[ALL] for n in names} if ALL in given else {}
        out.update({n: t for n, t in given.items() if n != ALL})
        return out
