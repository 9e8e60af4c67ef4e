"""The periodic plot's extended box: how far a ray travels past the plot walls before it stops
and continues from the opposite side.

The Embree scene holds the plot's triangles once and sees them nine times, the plot and its
eight neighbours, as instances (:class:`canopyrt.trace.embree.EmbreeScene` with ``periodic``).
A ray that starts inside the plot therefore sees exactly the geometry of the periodic canopy up
to one plot size beyond every wall; it travels to the edge of the extended box
``[-h, Lx + h] x [-h, Ly + h]`` and only there stops and continues from the opposite side (one
plot size back, so a single wrap always brings a point into the plot). A hit on a neighbour is a
hit on the original triangle (Embree reports the instanced primitive). The wider the box, the
fewer segments end at a wall: ``benchmarks/trace_throughput.py`` prints wall stops and queries
per path.
"""

from __future__ import annotations


def halo_width(plot: tuple[float, float]) -> float:
    """Width (m) of the band around the plot that rays cross without stopping: the shorter plot
    side, as far as the eight neighbouring instances reach."""
    return float(min(plot))
