"""Canopy geometry: scene entries -> triangles with per-triangle material and group ids.

::

    from canopyrt import load_scene
    from canopyrt.geometry import build_geometry
    geo = build_geometry(load_scene("scenes/rami_hom03.toml"))
    geo.lai(), geo.g_function([0, 30, 60])        # check the canopy against what was asked

Modules: :mod:`.lad` (leaf angle distributions, G-function), :mod:`.shapes` (leaf outlines),
:mod:`.leaves` (placing leaves, random leaf layers), :mod:`.crowns` and :mod:`.trees`,
:mod:`.mesh` (importing meshes with trimesh), :mod:`.periodic` (cutting leaves at the plot
edges), :mod:`.scene_geometry` (the :class:`Geometry` container), :mod:`.build`.
"""

__all__ = ["build_geometry", "Geometry", "EntrySummary"]


def __getattr__(name):
    # lazy, so that ``import canopyrt.geometry.lad`` does not load trimesh or the builders
    if name == "build_geometry":
        from .build import build_geometry
        return build_geometry
    if name in ("Geometry", "EntrySummary"):
        from . import scene_geometry
        return getattr(scene_geometry, name)
    raise AttributeError(f"module 'canopyrt.geometry' has no attribute {name!r}")
