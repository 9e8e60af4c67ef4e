"""Sensors, one module per kind (:mod:`canopyrt.sensors.base` says what a kind owns):
:mod:`.ground_map`, :mod:`.plane_map`, :mod:`.quantum`, :mod:`.line` (fluxes through horizontal
surfaces, counted by the event kernel), :mod:`.brf` (peel-off toward views),
:mod:`.hemispherical` (gap fractions from its own rays) and :mod:`.lidar` (waveforms from its
own passes; :mod:`.waveform` reads them). Importing the package registers every kind in
:data:`SENSOR_KINDS`."""

from .base import SENSOR_KINDS, SceneRays, Sensor, register
from .brf import Brf
from .ground_map import GroundMap
from .hemispherical import LAI2200_RINGS, Hemispherical
from .lidar import Lidar
from .line import Line
from .plane_map import PlaneMap
from .quantum import Quantum

__all__ = ["SENSOR_KINDS", "SceneRays", "Sensor", "register", "Brf", "GroundMap", "Hemispherical", "LAI2200_RINGS",
           "Lidar", "Line", "PlaneMap", "Quantum"]
