"""What a sensor kind is, and the registry of kinds.

Invariant: everything about a sensor kind lives in its own module under
:mod:`canopyrt.sensors`: the frozen dataclass a ``[[sensors]]`` entry becomes, its parser, the
named tally blocks it asks for, the horizontal shapes it shows the event kernel
(:mod:`canopyrt.tally.crossings`) and the result variables it makes of its blocks. The engine,
the plan and the results loop over ``scene.sensors`` and call the methods below; none of them
tests a kind by name. Adding a kind is adding one module that calls :func:`register`.

A kind is a class with a ``kind`` name and ``parse(node, name, plot)`` (a classmethod that reads
the entry's keys with the :class:`~canopyrt.config.reader.Node` helpers and raises its errors).
The methods a kind overrides:

* ``check_bands(node, wavelengths)``: refuse, at scene load, bands the kind needs and the scene
  lacks;
* ``tally(layout)``: add its blocks to the sun/sky pass's :class:`~canopyrt.tally.layout.TallyLayout`
  (named ``<sensor name>/<part>``);
* ``crossings(layout)``: its :mod:`~canopyrt.tally.crossings` records, pointing into those blocks;
* ``variables(res)`` and ``ppfd_variables(res, q)``: its result variables, through the
  :class:`~canopyrt.results.dataset.Assembly` ``res`` (``q``: incident photon flux per band);
* ``top``: the highest point it measures at (m; the scene's top plane lies above it), or None;
* ``peel_views(layout, sun_azimuth)``: the views the peel-off sends shadow rays toward, and
  where in the row each view's parts start;
* ``measure(ds, rays, judge)``: for a kind that casts its own rays after the passes (through a
  :class:`SceneRays`), its variables into ``ds``, casting until ``judge`` (a
  :class:`~canopyrt.trace.targets.Judge` of its ``outputs()``, or None) holds;
* ``describe()``: one phrase for the plan's list of tallies; ``effect()``: a line for its
  effects; ``summary()``: its line in ``canopyrt plan``.

``sun_photons``: whether the kind reads the sun and sky photons (a scene with such a sensor needs
``simulation.photons > 0``); ``par_statistics``: whether its PPFD cells get the spatial PAR
statistics (coefficient of variation, sunfleck shares, quantiles); ``own_passes``: whether it
is traced in passes of its own, from its own source (a lidar's laser pulses,
:mod:`canopyrt.trace.lidar`); ``grid``: ``(cell, nx, ny)`` of a kind on a grid of cells (its
result dimensions are shared with the other sensors on the same grid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

SENSOR_KINDS: dict = {}
"""Sensor kind -> its class."""

SCENE_WORDS = frozenset({"canopy", "ground", "absorption", "incident", "transmitted", "truncated"})
"""The first words of the scene-wide result variables (``canopy_absorption``, ``ground_irradiance``,
``absorption_profile``, ``incident_ppfd``, ``transmitted_par``, ``truncated``, ...)."""


def variable_name(sensor: str, quantity: str) -> str:
    """The result variable of ``quantity`` of the sensor named ``sensor``: ``<sensor>_<quantity>``,
    and ``<sensor>_<quantity>_map`` for every quantity of a sensor named like the first word of a
    scene-wide variable (:data:`SCENE_WORDS`; a ground map called ``ground`` gives
    ``ground_irradiance_map``, ``ground_irradiance_diffuse_map``, ``ground_par_cv_map``, ...), so
    a sensor never shadows a scene-wide variable and all its variables follow one pattern.
    Standard errors append ``_stderr`` to the variable's name; dimensions and coordinates keep
    ``<sensor>_...``."""
    name = f"{sensor}_{quantity}"
    return f"{name}_map" if sensor in SCENE_WORDS else name


def register(cls):
    """Add the sensor class ``cls`` (with ``kind`` and ``parse``) to :data:`SENSOR_KINDS`."""
    kind = getattr(cls, "kind", None)
    if not isinstance(kind, str) or not kind:
        raise TypeError(f"{cls.__name__} has no kind name")
    if not callable(getattr(cls, "parse", None)):
        raise TypeError(f"sensor kind {kind!r} ({cls.__name__}) has no parse(node, name, plot)")
    if kind in SENSOR_KINDS and SENSOR_KINDS[kind] is not cls:
        raise ValueError(f"sensor kind {kind!r} is already registered by {SENSOR_KINDS[kind].__name__}")
    SENSOR_KINDS[kind] = cls
    return cls


class Sensor:
    """Defaults of the methods in the module docstring: no tallies, no crossings, no variables."""

    kind: ClassVar[str] = ""
    sun_photons: ClassVar[bool] = True
    par_statistics: ClassVar[bool] = False
    own_passes: ClassVar[bool] = False

    @property
    def grid(self) -> tuple | None:
        """``(cell, nx, ny)`` of a sensor on a grid of square cells over the plot, or None."""
        return None

    @property
    def top(self) -> float | None:
        return None

    def var(self, quantity: str) -> str:
        """This sensor's result variable of ``quantity`` (:func:`variable_name`)."""
        return variable_name(self.name, quantity)

    def check_bands(self, node, wavelengths) -> None:
        """Raise ``node.error`` when the sensor needs bands the scene lacks (``wavelengths``, nm)."""
        return None

    def tally(self, layout) -> None:
        return None

    def crossings(self, layout) -> list:
        return []

    def variables(self, res) -> None:
        return None

    def measure(self, ds, rays, judge=None) -> None:
        return None

    def outputs(self) -> list[str]:
        """For a kind that measures (``measure``): its result variables with a standard error,
        which targets may name."""
        return []

    @property
    def ray_grain(self) -> int:
        """For a kind that measures: the rays it adds at a time when a target stops it."""
        return 1

    def ppfd_variables(self, res, q) -> None:
        return None

    def peel_views(self, layout, sun_azimuth: float):
        """``(directions (V, 3), row offsets (V,))`` of the views the peel-off sends shadow rays
        toward, or None."""
        return None

    def describe(self) -> str | None:
        return None

    def effect(self) -> str | None:
        """A line for the plan's effects, for a kind that adds its own passes."""
        return None

    def summary(self) -> str:
        return f"{self.name} [{self.kind}]"


@dataclass(frozen=True)
class SceneRays:
    """What a sensor that casts its own rays (``measure(ds, rays)``, after the photon passes)
    sees of the scene: the Embree scene (periodic instances; rays travel ``halo`` m past the walls), the plot
    size, the top plane ``z_top`` (m), the ray offset ``eps`` (m) and the run's seed."""

    embree: object
    plot: tuple
    halo: float
    z_top: float
    eps: float
    seed: int
