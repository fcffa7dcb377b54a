# SPDX-License-Identifier: LGPL-2.1-or-later
"""Struts (paper §4.3): the strut solid and its joints, candidates, evaluation."""

import numpy as np
import pytest

from stressrelief import _paths

_paths.add_site_packages()

import manifold3d as m3d  # noqa: E402

from stressrelief.core import examples, intersections, strut_geometry  # noqa: E402
from stressrelief.core.errors import InputError  # noqa: E402


def _box(size, corner):
    return m3d.Manifold.cube(tuple(map(float, size))).translate(tuple(map(float, corner)))


def c_shape(arm_mm=4.0, length_mm=40.0, width_mm=12.0, gap_mm=12.0, upright_mm=4.0):
    """A base slab, an arm of ``arm_mm`` thickness above it, joined at x = 0 by a thin upright."""
    base = _box((length_mm, width_mm, arm_mm), (0, 0, 0))
    upright = _box((upright_mm, width_mm, gap_mm + 2 * arm_mm), (0, 0, 0))
    arm = _box((length_mm, width_mm, arm_mm), (0, 0, arm_mm + gap_mm))
    return examples._surface(base + upright + arm)


def hollow_box(outer=30.0, wall=4.0):
    """A box with a closed cubic cavity (inner shell facing into it)."""
    solid = _box((outer,) * 3, (0, 0, 0)) - _box((outer - 2 * wall,) * 3, (wall,) * 3)
    return examples._surface(solid)


def _joint_mask(points, solid, factor=1.0):
    return np.min([np.linalg.norm(points - p, axis=1) for p in (solid.p1, solid.p2)],
                  axis=0) < factor * solid.joint_radius_mm


def _assert_valid_solid(v, f, n_shells=1):
    import trimesh

    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    solid = strut_geometry._manifold(v, f)
    assert solid.status() == m3d.Error.NoError
    assert len(solid.decompose()) == n_shells  # connected surface pieces
    assert len(intersections.self_intersections(v, f)) == 0


@pytest.fixture(scope="module")
def c_strut():
    s = c_shape()
    return s, strut_geometry.add_strut(s.vertices, s.faces, (36, 6, 4), (36, 6, 16), 2.0)


def test_strut_solid_is_one_watertight_manifold_without_self_intersections(c_strut):
    part, solid = c_strut
    _assert_valid_solid(solid.vertices, solid.faces)
    # the strut closes the C into a ring: one handle more
    assert strut_geometry._manifold(solid.vertices, solid.faces).genus() == 1
    assert strut_geometry._manifold(part.vertices, part.faces).genus() == 0


def test_vertices_outside_the_joints_do_not_move(c_strut):
    part, solid = c_strut
    moved = strut_geometry.moved_vertices(part.vertices, solid.vertices)
    outside = ~_joint_mask(part.vertices, solid)
    assert outside.sum() > 0.9 * len(part.vertices)
    assert not np.any(moved & outside)
    # and the new vertices are all in the tube or the joints
    new = strut_geometry.moved_vertices(solid.vertices, part.vertices)
    d_axis = _distance_to_segment(solid.vertices[new], solid.p1, solid.p2)
    assert np.all((d_axis <= 0.5 * solid.diameter_mm * 1.001) | _joint_mask(
        solid.vertices[new], solid))


def _distance_to_segment(x, a, b):
    ab = b - a
    s = np.clip((x - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(x - (a + s[:, None] * ab), axis=1)


def test_added_volume_is_the_tube_plus_small_fillets(c_strut):
    part, solid = c_strut
    r, length = 1.0, 12.0
    tube = np.pi * r * r * length
    # polygonal tube (≥ 12 sides: ≥ 95.5 % of the circle) plus the two fillets, each at most the
    # ring of a quarter-round of radius k = 2r round the tube: (1 − π/4)k² · 2π(r + k)
    k = strut_geometry.BLEND_RADII * r
    fillets = 2 * (1 - np.pi / 4) * k * k * 2 * np.pi * (r + k)
    assert 0.95 * tube < solid.strut_volume_mm3 < tube + fillets
    assert solid.strut_volume_mm3 > 1.05 * tube  # the fillets are there


def test_joint_has_no_sharp_reentrant_corner(c_strut):
    """A plain union leaves a 90° re-entrant edge round each end; the fillet's steepest fold
    between neighbouring triangles stays below 30° (round of radius ≈ 1.4 r meshed at 0.3 r)."""
    part, solid = c_strut
    fold, edges = strut_geometry.concave_dihedral_deg(solid.vertices, solid.faces)
    at_joint = _joint_mask(solid.vertices[edges].mean(axis=1), solid)
    assert fold[at_joint].max() < 30.0
    plain = m3d.Manifold.batch_boolean(
        [strut_geometry._manifold(part.vertices, part.faces),
         strut_geometry._capsule(solid.p1, solid.p2, 1.0, 16)], m3d.OpType.Add)
    pv, pf = strut_geometry._arrays(plain)
    pfold, pedges = strut_geometry.concave_dihedral_deg(pv, pf)
    assert pfold[_joint_mask(pv[pedges].mean(axis=1), solid)].max() > 80.0


@pytest.mark.parametrize("slant_deg", [0.0, 30.0, 50.0])
def test_slanted_strut_between_two_walls(slant_deg):
    """A strut at an angle to the walls it joins: still one valid solid, part vertices kept."""
    part = c_shape(gap_mm=10.0)
    dx = 10.0 * np.tan(np.radians(slant_deg))
    p1, p2 = np.array([20.0 - dx / 2, 6.0, 4.0]), np.array([20.0 + dx / 2, 6.0, 14.0])
    solid = strut_geometry.add_strut(part.vertices, part.faces, p1, p2, 1.6)
    _assert_valid_solid(solid.vertices, solid.faces)
    moved = strut_geometry.moved_vertices(part.vertices, solid.vertices)
    assert not np.any(moved & ~_joint_mask(part.vertices, solid))
    assert solid.strut_volume_mm3 > 0.95 * np.pi * 0.8 ** 2 * np.linalg.norm(p2 - p1)


def test_inner_strut_across_a_cavity():
    """The hollowing's inner struts: the same call joins two walls of a cavity."""
    part = hollow_box()
    p1, p2 = np.array([4.0, 15.0, 15.0]), np.array([26.0, 15.0, 15.0])
    solid = strut_geometry.add_strut(part.vertices, part.faces, p1, p2, 2.0)
    _assert_valid_solid(solid.vertices, solid.faces, n_shells=2)  # outer and cavity shell
    before = strut_geometry._manifold(part.vertices, part.faces)
    after = strut_geometry._manifold(solid.vertices, solid.faces)
    # two spheres (χ = 4) before; the strut turns the cavity's sphere into a torus (χ = 2)
    assert before.genus() == -1 and after.genus() == 0
    assert 0.95 * np.pi * 22.0 < solid.strut_volume_mm3 < 1.6 * np.pi * 22.0


def test_bad_struts_get_one_line_errors():
    part = c_shape()
    with pytest.raises(InputError, match="closer than its diameter"):
        strut_geometry.add_strut(part.vertices, part.faces, (20, 6, 4), (20, 6, 5), 2.0)
    with pytest.raises(InputError, match="from its normal"):
        strut_geometry.add_strut(part.vertices, part.faces, (10, 6, 4), (35, 6, 16), 1.0)
