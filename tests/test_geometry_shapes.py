"""Leaf outlines and meshes (canopyrt.geometry.shapes) against brute-force geometry.

References used here, all computed in this file independently of the module:

* areas by the shoelace formula and by summing triangle cross products; the target is the
  convention that every shape has the area of the disk of radius ``size``, ``pi size**2``;
* centroid by the polygon-centroid formula;
* simplicity by testing every pair of non-adjacent edges for intersection (O(m**2));
* star-shapedness: every triangle (centroid, p_i, p_i+1) has positive area;
* lobing from the convex hull (``scipy.spatial.ConvexHull``): each sinus between two lobes is a
  pocket between consecutive hull vertices;
* proportions from the species descriptions: Norway maple leaves are about as wide as long or
  wider, sweetgum leaves about as broad as long, northern red oak leaves about 1.5-2 times as
  long as wide (field guides; e.g. Q. rubra 12-22 cm long, 10-15 cm wide).
"""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from canopyrt.geometry.shapes import SHAPES, leaf_dimensions, leaf_mesh, leaf_outline, outline_area

SPECIES = ("maple", "sweetgum", "oak")
SIZES = (0.003, 0.05, 0.1, 0.37, 2.0)


def shoelace(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def centroid(p):
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    return np.array([np.sum((x + xn) * c), np.sum((y + yn) * c)]) / (3.0 * np.sum(c))


def triangle_areas(v, t):
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                  - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def segments_intersect(p):
    """Pairs (i, j) of non-adjacent edges of the closed polygon p that touch or cross."""
    a, b = p, np.roll(p, -1, axis=0)
    m = len(p)

    def orient(p0, p1, q):
        return np.sign((p1[..., 0] - p0[..., 0]) * (q[..., 1] - p0[..., 1])
                       - (p1[..., 1] - p0[..., 1]) * (q[..., 0] - p0[..., 0]))

    A, B = a[:, None, :], b[:, None, :]
    C, D = a[None, :, :], b[None, :, :]
    o1, o2 = orient(A, B, C), orient(A, B, D)
    o3, o4 = orient(C, D, A), orient(C, D, B)
    hit = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    i, j = np.indices((m, m))
    adjacent = (i == j) | ((i + 1) % m == j) | ((j + 1) % m == i)
    return np.argwhere(hit & ~adjacent)


def sinus_depths(p):
    """Depth of each pocket between consecutive convex-hull vertices, along the hull edge."""
    h = np.sort(ConvexHull(p).vertices)
    out = []
    for a, b in zip(h, np.roll(h, -1)):
        idx = np.arange(a, (b if b > a else b + len(p)) + 1) % len(p)
        if len(idx) < 3:
            continue
        q = p[idx]
        e = q[-1] - q[0]
        n = np.array([-e[1], e[0]]) / np.hypot(*e)
        out.append(np.max(np.abs((q - q[0]) @ n)))
    return np.array(out)


# --------------------------------------------------------------------------- outlines

@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("size", SIZES)
def test_outline_area_centroid_orientation(shape, size):
    p = leaf_outline(shape, size)
    assert p.dtype == np.float64 and p.ndim == 2 and p.shape[1] == 2
    area = shoelace(p)
    assert area > 0  # counter-clockwise
    assert area == pytest.approx(np.pi * size ** 2, rel=1e-12)
    assert outline_area(p) == pytest.approx(area, rel=1e-14)
    np.testing.assert_allclose(centroid(p), 0.0, atol=1e-12 * size)


@pytest.mark.parametrize("shape", SHAPES)
def test_outline_scales_with_size(shape):
    np.testing.assert_allclose(leaf_outline(shape, 0.07), 0.07 * leaf_outline(shape, 1.0),
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("shape", SHAPES)
def test_outline_is_simple_and_star_shaped_about_centroid(shape):
    p = leaf_outline(shape, 0.05)
    assert len(segments_intersect(p)) == 0
    assert len(np.unique(p, axis=0)) == len(p)
    c = centroid(p)
    d, dn = p - c, np.roll(p, -1, axis=0) - c
    fan = 0.5 * (d[:, 0] * dn[:, 1] - d[:, 1] * dn[:, 0])
    assert np.all(fan > 0)


def test_simplicity_check_detects_a_crossing():
    """The brute-force check above fails on a bow-tie (so it can fail)."""
    bowtie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    assert len(segments_intersect(bowtie)) > 0


@pytest.mark.parametrize("shape", SPECIES)
def test_species_outlines(shape):
    p = leaf_outline(shape, 0.05)
    assert 40 <= len(p) <= 120
    # midrib along +v: the outline is mirror-symmetric about the v axis, tip on the axis
    mirrored = p * np.array([-1.0, 1.0])
    dist = np.min(np.linalg.norm(mirrored[:, None, :] - p[None, :, :], axis=2), axis=1)
    assert dist.max() < 1e-12
    assert abs(p[np.argmax(p[:, 1]), 0]) < 1e-12
    # lobed, so not convex: the hull encloses the sinuses
    assert ConvexHull(p).volume > 1.2 * shoelace(p)


@pytest.mark.parametrize("shape, sinuses", [
    ("maple", 5),     # 5 lobes: 4 sinuses and the notch at the petiole
    ("sweetgum", 5),  # 5 lobes: 4 sinuses and the truncate base between the lower lobes
    ("oak", 10),      # 9 lobes (terminal + 4 pairs): 8 sinuses and 2 beside the wedge base
])
def test_lobe_count(shape, sinuses):
    """Deep pockets of the convex hull (over 1/3 of the deepest) count the lobes; the shallow
    ones are the notches between teeth."""
    depth = sinus_depths(leaf_outline(shape, 1.0))
    assert np.sum(depth > depth.max() / 3.0) == sinuses


@pytest.mark.parametrize("shape, lo, hi", [
    ("maple", 0.75, 1.05),
    ("sweetgum", 0.8, 1.2),
    ("oak", 1.5, 2.0),
    ("disk", 1.0, 1.0),
    ("square", 1.0, 1.0),
])
def test_proportions(shape, lo, hi):
    length, width = leaf_dimensions(shape, 0.04)
    p = leaf_outline(shape, 0.04)
    assert length == pytest.approx(np.ptp(p[:, 1]), rel=1e-14)
    assert width == pytest.approx(np.ptp(p[:, 0]), rel=1e-14)
    assert lo - 1e-12 <= length / width <= hi + 1e-12


@pytest.mark.parametrize("shape", ("disk", "square"))
def test_convex_shapes(shape):
    p = leaf_outline(shape, 0.1)
    assert ConvexHull(p).volume == pytest.approx(shoelace(p), rel=1e-12)


@pytest.mark.parametrize("sides", (3, 6, 16, 40))
def test_disk_is_a_regular_polygon(sides):
    p = leaf_outline("disk", 0.1, sides=sides)
    assert len(p) == sides
    edges = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    np.testing.assert_allclose(edges, edges[0], rtol=1e-12)
    radii = np.linalg.norm(p, axis=1)
    np.testing.assert_allclose(radii, radii[0], rtol=1e-12)
    # area of a regular n-gon of circumradius R: n R^2 sin(2 pi / n) / 2
    assert sides * radii[0] ** 2 * np.sin(2 * np.pi / sides) / 2 == pytest.approx(np.pi * 0.01,
                                                                               rel=1e-12)


def test_square():
    p = leaf_outline("square", 0.2)
    side = np.sqrt(np.pi) * 0.2
    np.testing.assert_allclose(np.sort(np.abs(p).ravel()), side / 2, rtol=1e-14)
    assert len(p) == 4


# --------------------------------------------------------------------------- meshes

@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("size", (0.01, 0.3))
def test_mesh_triangles_cover_the_leaf(shape, size):
    v, t = leaf_mesh(shape, size)
    assert v.dtype == np.float64 and v.shape[1] == 2
    assert t.dtype == np.int64 and t.shape[1] == 3
    assert t.min() >= 0 and t.max() < len(v)
    areas = triangle_areas(v, t)
    assert np.all(areas > 0)  # counter-clockwise: +w is the front normal
    assert areas.sum() == pytest.approx(np.pi * size ** 2, rel=1e-12)
    assert len(np.unique(t)) == len(v)  # every vertex used
    outline = leaf_outline(shape, size)
    if shape in SPECIES:  # fan from the centroid, which is vertex 0
        assert len(v) == len(outline) + 1 and len(t) == len(outline)
        np.testing.assert_array_equal(v[0], [0.0, 0.0])
        np.testing.assert_array_equal(v[1:], outline)
        assert np.all(t[:, 0] == 0)
    else:
        np.testing.assert_array_equal(v, outline)
        assert len(t) == len(outline) - 2


def test_mesh_edges_form_the_outline():
    """Each outline edge belongs to exactly one triangle; inner edges to two (a proper
    triangulation without overlaps, given the positive areas that sum to the polygon's)."""
    for shape in SHAPES:
        v, t = leaf_mesh(shape, 0.05)
        edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        uniq, count = np.unique(edges, axis=0, return_counts=True)
        assert set(count) <= {1, 2}
        boundary = {tuple(e) for e in uniq[count == 1]}
        off = 1 if shape in SPECIES else 0
        m = len(v) - off
        ring = {tuple(sorted((off + i, off + (i + 1) % m))) for i in range(m)}
        assert boundary == ring


def test_square_has_two_triangles():
    v, t = leaf_mesh("square", 0.1)
    assert t.shape == (2, 3) and v.shape == (4, 2)


# --------------------------------------------------------------------------- errors

def test_unknown_shape_names_valid_ones():
    with pytest.raises(ValueError) as e:
        leaf_outline("mapel", 0.05)
    msg = str(e.value)
    assert "'maple'" in msg and all(s in msg for s in SHAPES)
    with pytest.raises(ValueError, match="valid shapes"):
        leaf_mesh(None, 0.05)


@pytest.mark.parametrize("size", (0.0, -0.1, float("nan"), float("inf"), "big", None, True))
def test_bad_size(size):
    with pytest.raises(ValueError, match="size"):
        leaf_outline("oak", size)
    with pytest.raises(ValueError, match="size"):
        leaf_mesh("disk", size)


@pytest.mark.parametrize("sides", (2, 0, 3.5, "8"))
def test_bad_sides(sides):
    with pytest.raises(ValueError, match="sides"):
        leaf_outline("disk", 0.1, sides=sides)


def test_names_are_case_insensitive_and_sides_only_for_disks():
    np.testing.assert_array_equal(leaf_outline(" Oak", 0.1), leaf_outline("oak", 0.1))
    np.testing.assert_array_equal(leaf_outline("maple", 0.1, sides=5),
                                  leaf_outline("maple", 0.1))


def test_returned_arrays_are_independent_copies():
    p = leaf_outline("sweetgum", 1.0)
    p[:] = 0.0
    assert shoelace(leaf_outline("sweetgum", 1.0)) == pytest.approx(np.pi, rel=1e-12)
