# SPDX-License-Identifier: LGPL-2.1-or-later
"""Medial axis (paper §4.1) against shapes whose medial axis is known analytically."""

import numpy as np
import pytest
import trimesh
from conftest import box
from scipy.sparse import csgraph

from stressrelief.core import medial
from stressrelief.core.errors import InputError


def _mesh(m):
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def box_axis():
    v, f = box((40.0, 20.0, 10.0))
    return v, f, medial.medial_axis(v, f)


@pytest.fixture(scope="module")
def cylinder_axis():
    v, f = _mesh(trimesh.creation.cylinder(radius=5.0, height=60.0, sections=64))
    return v, f, medial.medial_axis(v, f)


@pytest.fixture(scope="module")
def torus_axis():
    m = trimesh.creation.torus(
        major_radius=20.0, minor_radius=5.0, major_sections=96, minor_sections=32
    )
    v, f = _mesh(m)
    return v, f, medial.medial_axis(v, f)


def test_box_slab_radius_is_half_thickness(box_axis):
    _, _, ax = box_axis
    mid = (np.abs(ax.points[:, 0]) < 10.0) & (np.abs(ax.points[:, 1]) < 3.0)
    assert mid.sum() >= 20
    assert np.abs(ax.radius[mid] - 5.0).max() < 0.05 * 5.0
    # the slab of a 10 mm thick plate lies in its mid plane
    assert np.abs(ax.points[mid, 2]).max() < 0.25
    # 90° box edges give 90° separation angles: pruned by the default angle
    assert ax.radius.min() > 4.0
    # one connected piece, no junction in a plain slab
    assert csgraph.connected_components(ax.adjacency(), directed=False)[0] == 1
    assert not ax.junctions.any()


def test_box_thickness_at_faces(box_axis):
    _, _, ax = box_axis
    t = medial.thickness_at(ax, [[0.0, 0.0, 5.0], [5.0, -2.0, -5.0]])
    np.testing.assert_allclose(t, 10.0, rtol=0.05)


def test_cylinder_axis_radius_and_position(cylinder_axis):
    v, _, ax = cylinder_axis
    mid = np.abs(ax.points[:, 2]) < 20.0
    assert mid.sum() >= 10
    assert np.abs(ax.radius[mid] - 5.0).max() < 0.05 * 5.0
    assert np.linalg.norm(ax.points[mid, :2], axis=1).max() < 0.05 * 5.0
    # the axis spans the tube away from its ends
    assert ax.points[:, 2].min() < -20.0 and ax.points[:, 2].max() > 20.0
    # a curve: no cycle, no junction between the ends
    assert ax.cycle_rank() == 0
    assert not ax.junctions[mid].any()
    # thickness on the side wall is the diameter
    theta = np.linspace(0.0, 2.0 * np.pi, 17)
    wall = np.column_stack([4.999 * np.cos(theta), 4.999 * np.sin(theta), np.linspace(-20, 20, 17)])
    np.testing.assert_allclose(medial.thickness_at(ax, wall), 10.0, rtol=0.05)
    assert len(ax.surface_nearest) == len(v) and (ax.surface_nearest >= 0).all()


def test_torus_axis_is_one_loop_with_minor_radius(torus_axis):
    _, _, ax = torus_axis
    assert ax.n_points >= 40
    assert np.abs(ax.radius - 5.0).max() < 0.05 * 5.0
    ring = np.hypot(ax.points[:, 0], ax.points[:, 1])
    assert np.abs(ring - 20.0).max() < 0.5 and np.abs(ax.points[:, 2]).max() < 0.5
    n_comp, comp = csgraph.connected_components(ax.adjacency(), directed=False)
    main = np.argmax(np.bincount(comp))
    in_main = comp == main
    assert in_main.sum() > 0.9 * ax.n_points
    e_main = in_main[ax.edges[:, 0]].sum()
    assert e_main - in_main.sum() + 1 == 1  # first Betti number of the main component
    assert ax.cycle_rank() == 1
    assert not ax.junctions.any()
    # walking the graph from a point around the loop reaches every point of the ring
    order = csgraph.breadth_first_order(ax.adjacency(), np.flatnonzero(in_main)[0], False)[0]
    assert len(order) == in_main.sum()


def test_surface_vertices_are_touched_by_their_medial_ball(torus_axis):
    v, _, ax = torus_axis
    near = ax.surface_nearest
    assert (near >= 0).all()
    gap = np.linalg.norm(v - ax.points[near], axis=1) - ax.radius[near]
    assert np.abs(gap).max() < 0.05 * 5.0


def _bumpy_sphere(radius=20.0, bump=2.0, width=0.12):
    s = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    u = np.asarray(s.vertices)
    u /= np.linalg.norm(u, axis=1)[:, None]
    dirs = np.asarray(trimesh.creation.icosahedron().vertices)
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    ang = np.arccos(np.clip(u @ dirs.T, -1.0, 1.0))
    r = radius + bump * np.exp(-((ang / width) ** 2)).sum(axis=1)
    return u * r[:, None], np.asarray(s.faces)


def test_pruning_removes_bump_branches_keeps_centre():
    v, f = _bumpy_sphere()
    loose = medial.medial_axis(v, f, separation_angle_deg=40.0, n_samples=10000)
    pruned = medial.medial_axis(v, f, n_samples=10000)
    d_loose = np.linalg.norm(loose.points, axis=1)
    d_pruned = np.linalg.norm(pruned.points, axis=1)
    # with a small angle the 12 bumps grow branches far from the centre ...
    assert d_loose.max() > 0.5 * 20.0
    # ... the default angle removes them and keeps the centre with radius R
    assert pruned.n_points >= 1
    assert d_pruned.max() < 0.1 * 20.0
    assert np.abs(pruned.radius - 20.0).max() < 0.05 * 20.0


def test_exterior_axis_of_u_shape_fills_the_concavity():
    # U: base 30x10x10 and two prongs 10x30x10; the gap between the prongs is 10 mm wide
    parts = [
        trimesh.creation.box((30.0, 10.0, 10.0)),
        trimesh.creation.box((10.0, 30.0, 10.0)),
        trimesh.creation.box((10.0, 30.0, 10.0)),
    ]
    parts[0].apply_translation((15.0, 5.0, 5.0))
    parts[1].apply_translation((5.0, 15.0, 5.0))
    parts[2].apply_translation((25.0, 15.0, 5.0))
    v, f = _union(*parts)
    ax = medial.medial_axis(v, f, interior=False)
    assert not ax.interior
    gap = (ax.points[:, 0] > 10) & (ax.points[:, 0] < 20) & (ax.points[:, 1] > 10)
    assert gap.sum() >= 10
    mid = gap & (ax.points[:, 1] > 15) & (ax.points[:, 1] < 25)
    assert np.abs(ax.points[mid, 0] - 15.0).max() < 0.5
    assert np.abs(ax.radius[mid] - 5.0).max() < 0.05 * 5.0
    # the outer convex corners have no bounded exterior ball
    corner = np.all(v == [0.0, 0.0, 0.0], axis=1) | np.all(v == [30.0, 0.0, 10.0], axis=1)
    assert (ax.surface_nearest[corner] == -1).all()
    with pytest.raises(InputError):
        medial.attach_stress(ax, np.zeros((3, 3)), np.ones(3))


def test_attach_stress_takes_max_of_nearest_tets(box_axis):
    _, _, ax = box_axis
    rng = np.random.default_rng(0)
    cent = rng.uniform([-20, -10, -5], [20, 10, 5], size=(3000, 3))
    vm = rng.uniform(0.0, 50.0, size=3000)
    out = medial.attach_stress(ax, cent, vm, k=4)
    assert out.stress_mpa.shape == (ax.n_points,)
    assert ax.stress_mpa is None  # the input axis is not changed
    d = np.linalg.norm(ax.points[:, None, :] - cent[None, :, :], axis=2)
    nearest4 = np.argsort(d, axis=1)[:, :4]
    np.testing.assert_allclose(out.stress_mpa, vm[nearest4].max(axis=1))
    with pytest.raises(InputError):
        medial.attach_stress(ax, cent, vm[:10])


def test_bad_input_is_an_input_error():
    with pytest.raises(InputError):
        medial.medial_axis(np.zeros((3, 3)), np.zeros((1, 3), int))
    v, f = box((1.0, 1.0, 1.0))
    with pytest.raises(InputError):
        medial.medial_axis(v, f + 100)
    with pytest.raises(InputError):
        medial.medial_axis(v, f, separation_angle_deg=200.0)


def _union(*meshes):
    import manifold3d

    out = manifold3d.Manifold()
    for m in meshes:
        out = out + manifold3d.Manifold(
            manifold3d.Mesh(
                vert_properties=np.asarray(m.vertices, np.float32),
                tri_verts=np.asarray(m.faces, np.uint32),
            )
        )
    mesh = out.to_mesh()
    return np.asarray(mesh.vert_properties, np.float64)[:, :3], np.asarray(mesh.tri_verts)


def test_thin_neck_stays_connected_to_head_and_body():
    head = trimesh.creation.icosphere(subdivisions=4, radius=15.0)
    body = trimesh.creation.icosphere(subdivisions=4, radius=12.0)
    body.apply_translation((0.0, 0.0, 60.0))
    neck = trimesh.creation.cylinder(radius=3.0, height=40.0, sections=48)
    neck.apply_translation((0.0, 0.0, 30.0))
    v, f = _union(head, body, neck)
    ax = medial.medial_axis(v, f)
    # the small-angle cone where the neck meets a ball is not allowed to cut the axis
    assert csgraph.connected_components(ax.adjacency(), directed=False)[0] == 1
    assert ax.cycle_rank() == 0
    in_neck = (ax.points[:, 2] > 20.0) & (ax.points[:, 2] < 40.0)
    assert in_neck.sum() >= 5
    assert np.abs(ax.radius[in_neck] - 3.0).max() < 0.05 * 3.0
    i_head = np.argmin(np.linalg.norm(ax.points, axis=1))
    i_body = np.argmin(np.linalg.norm(ax.points - [0.0, 0.0, 60.0], axis=1))
    assert abs(ax.radius[i_head] - 15.0) < 0.05 * 15.0
    assert abs(ax.radius[i_body] - 12.0) < 0.05 * 12.0
    # walking the graph from the head centre to the body centre passes along the neck
    _, pred = csgraph.shortest_path(ax.adjacency(), indices=i_head, return_predecessors=True)
    path, node = [], i_body
    while node >= 0:
        path.append(node)
        node = pred[node]
    assert path[-1] == i_head
    z = ax.points[path, 2]
    assert z.max() > 55.0 and z.min() < 5.0
    assert np.abs(ax.radius[path][(z > 20.0) & (z < 40.0)] - 3.0).max() < 0.05 * 3.0
    # the thin component around the neck's middle: every point thinner than 2 x 3.3 mm that
    # connects to it; it spans the neck and stops where the ends widen into head and body
    start = np.flatnonzero(in_neck)[0]
    comp = medial.connected_within(ax, start, 2.0 * ax.radius < 6.6)
    assert comp[in_neck].all()
    assert ax.points[comp, 2].min() > 12.0 and ax.points[comp, 2].max() < 50.0
    assert not medial.connected_within(ax, i_head, 2.0 * ax.radius < 6.6).any()
