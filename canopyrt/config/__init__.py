"""Scene files: the TOML format, its validation, and the typed :class:`Scene` it gives.

::

    from canopyrt import load_scene
    scene = load_scene("scenes/quickstart.toml")      # or load_scene({...}) with the same tables

Every mistake raises :class:`SceneError` naming the key path (``canopy[1].lai``) and what to
change. The format's tables: ``[plot]``, ``[spectral]``, ``[materials.<name>]``, ``[[canopy]]``,
``[ground]``, ``[illumination]``, ``[[sensors]]``, ``[simulation]``; see ``scenes/`` and the README.
"""

from .canopy import CROWNS, LAD_NAMES, SHAPES, LadSpec, LeafSpec, MaterialRef, MeshCanopy, RandomLeaves, Trees
from .errors import SceneError
from .materials import FittedMaterial, LambertianMaterial
from .scene import Illumination, Plot, Scene, Simulation, load_scene
from ..sensors.ground_map import GroundMap
from ..sensors.plane_map import PlaneMap
from .spectral import Spectral

__all__ = ["load_scene", "Scene", "SceneError", "Plot", "Spectral", "Illumination", "Simulation",
           "LambertianMaterial", "FittedMaterial", "RandomLeaves", "Trees", "MeshCanopy", "LadSpec",
           "LeafSpec", "MaterialRef", "GroundMap", "PlaneMap", "LAD_NAMES", "SHAPES", "CROWNS"]
