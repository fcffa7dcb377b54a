# SPDX-License-Identifier: LGPL-2.1-or-later
"""Built-in test and demo solids, made in code (manifold3d booleans), in mm, +Z up.

Every function returns a closed, outward, manifold :class:`surface.Surface`:

* :func:`solid_block` — a plain box: printable in any plastic.
* :func:`weak_figure` — a heavy body cantilevered from a thin neck with a small head, like the
  paper's dragon held by its head (paper Fig. 1): held by the head, the neck breaks.
* :func:`dumbbell` — two balls joined by a bar, for the pinch-grip search (paper §3.1).
* :func:`wall_rod` — a square rod sticking out of a wall along +X (fixed end face at x = 0).
* :func:`tilted_wedge` — a prism on a narrow base whose centre of mass overhangs it.
"""

import numpy as np

from stressrelief import _paths

_paths.add_site_packages()

import manifold3d as m3d  # noqa: E402

from stressrelief.core.refine import split_long_edges  # noqa: E402
from stressrelief.core.surface import Surface  # noqa: E402

#: longest triangle edge of the built-in solids (mm): like a scanned or exported mesh, and unlike
#: manifold3d's full-length strips, every part has vertices that a correction can move
MAX_EDGE_MM = 3.0


def _surface(manifold, max_edge_mm=MAX_EDGE_MM):
    mesh = manifold.to_mesh64() if hasattr(manifold, "to_mesh64") else manifold.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    if max_edge_mm:
        vertices, faces = split_long_edges(vertices, faces, max_edge_mm)
    return Surface(vertices, faces)


def _box(size, corner=(0.0, 0.0, 0.0)):
    return m3d.Manifold.cube(tuple(float(s) for s in size)).translate(
        tuple(float(c) for c in corner))


def solid_block(size_mm=(40.0, 30.0, 20.0)):
    """Box with one corner at the origin, sides ``size_mm``."""
    return _surface(_box(size_mm), max_edge_mm=None)


def weak_figure(body_mm=(50.0, 40.0, 40.0), neck_length_mm=25.0, neck_diameter_mm=3.0,
                head_mm=16.0, segments=24, max_edge_mm=MAX_EDGE_MM):
    """Body box, a horizontal round neck along −X from the body's top edge, a cubic head.

    Body: x in [0, bx], y centred, z in [0, bz]. Neck axis at height bz − 6 mm, from the head
    (x < −neck_length) to the body (x = 0). Held by the head, the body's weight bends the neck.
    ``neck_region`` below gives the neck's box for tests. ``max_edge_mm``: longest facet edge
    (the correction tests use 4.5 mm: with 3 mm facets a thickened figure meshes to 217k tets at
    a 10 mm mesh size, minutes per candidate evaluation; with 4.5 mm, 23k).
    """
    bx, by, bz = body_mm
    body = _box(body_mm, (0.0, -by / 2, 0.0))
    zc = bz - 6.0
    neck = m3d.Manifold.cylinder(neck_length_mm + 2.0, neck_diameter_mm / 2,
                                 neck_diameter_mm / 2, segments)
    # cylinder is along +Z from z = 0: turn it to +X, overlap 1 mm into head and body
    neck = neck.rotate((0.0, 90.0, 0.0)).translate((-neck_length_mm - 1.0, 0.0, zc))
    head = _box((head_mm,) * 3, (-neck_length_mm - head_mm, -head_mm / 2, zc - head_mm / 2))
    return _surface(body + neck + head, max_edge_mm)


def weak_figure_neck_region(body_mm=(50.0, 40.0, 40.0), neck_length_mm=25.0,
                            neck_diameter_mm=3.0, margin_mm=2.0):
    """(lo, hi) corners (mm) of the box around the neck of :func:`weak_figure`, its two junctions
    included up to ``margin_mm``."""
    zc = body_mm[2] - 6.0
    r = neck_diameter_mm / 2 + margin_mm
    return (np.array([-neck_length_mm - margin_mm, -r, zc - r]),
            np.array([margin_mm, r, zc + r]))


def dumbbell(ball_radius_mm=15.0, bar_radius_mm=5.0, bar_length_mm=40.0, segments=48):
    """Two balls centred at x = ±(bar_length/2 + ball_radius) on the X axis, joined by a bar."""
    cx = bar_length_mm / 2 + ball_radius_mm
    ball = m3d.Manifold.sphere(ball_radius_mm, segments)
    bar = m3d.Manifold.cylinder(2 * cx, bar_radius_mm, bar_radius_mm, segments)
    bar = bar.rotate((0.0, 90.0, 0.0)).translate((-cx, 0.0, 0.0))
    return _surface(ball.translate((-cx, 0.0, 0.0)) + ball.translate((cx, 0.0, 0.0)) + bar)


def wall_rod(length_mm=100.0, thickness_mm=10.0):
    """Square rod x in [0, L], y and z in [0, t]; the wall is the end face x = 0."""
    return _surface(_box((length_mm, thickness_mm, thickness_mm)), max_edge_mm=None)


def tilted_wedge(depth_mm=20.0):
    """Prism over the triangle (0,0), (10,0), (60,30) in XZ, extruded along Y.

    Its base (z = 0, 10 mm wide) lies under neither the centre of mass (x ≈ 23.3 mm): standing on
    that face it topples, so that hull face is unstable.
    """
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [60.0, 30.0]])
    pts = [(x, y, z) for (x, z) in tri for y in (0.0, depth_mm)]
    return _surface(m3d.Manifold.hull_points(pts), max_edge_mm=None)


ALL = {"block": solid_block, "weak_figure": weak_figure, "dumbbell": dumbbell,
       "wall_rod": wall_rod, "tilted_wedge": tilted_wedge}
