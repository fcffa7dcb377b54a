# SPDX-License-Identifier: LGPL-2.1-or-later
"""Triangle-mesh geometry against closed forms: a box far from the origin and a sphere."""

import numpy as np
import pytest
import trimesh

from stressrelief.core import triangle_mesh as tm

SIZE_MM = np.array([10.0, 20.0, 30.0])
FAR_MM = np.array([1.0e4, -3.0e3, 7.0e2])  # far from 0: the mean-corner shift must hold


@pytest.fixture(scope="module")
def far_box():
    b = trimesh.creation.box(SIZE_MM)
    return np.asarray(b.vertices) + FAR_MM, np.asarray(b.faces, dtype=np.int64)


def test_box_volume_centre_and_area(far_box):
    v, f = far_box
    assert tm.enclosed_volume_mm3(v, f) == pytest.approx(6000.0, rel=1e-12)
    vol, centre = tm.mass_properties(v, f)
    assert vol == pytest.approx(6000.0, rel=1e-12)
    np.testing.assert_allclose(centre, FAR_MM, atol=1e-9)
    assert tm.face_areas(v, f).sum() == pytest.approx(2 * (200 + 600 + 300), rel=1e-12)
    # reversed faces: the signed volume changes sign
    assert tm.enclosed_volume_mm3(v, f[:, ::-1]) == pytest.approx(-6000.0, rel=1e-12)


def test_box_face_normals_are_the_outward_axes(far_box):
    v, f = far_box
    centroids, normals, areas = tm.face_geometry(v, f)
    np.testing.assert_array_equal(tm.face_unit_normals(v, f), normals)
    np.testing.assert_array_equal(tm.face_areas(v, f), areas)
    np.testing.assert_allclose(np.abs(normals).max(axis=1), 1.0, atol=1e-12)
    outward = np.einsum("ij,ij->i", normals, centroids - FAR_MM)
    assert np.all(outward > 0)
    np.testing.assert_allclose(np.linalg.norm(tm.face_normals_raw(v, f), axis=1), 2 * areas)
    # a zero-area face has the zero normal, not NaN
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    assert np.array_equal(tm.face_unit_normals(flat, [[0, 1, 2]]), np.zeros((1, 3)))


def test_sphere_vertex_normals_are_radial():
    s = trimesh.creation.icosphere(4, radius=20.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    n = tm.vertex_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.einsum("ij,ij->i", n, v / 20.0).min() > 0.9999
    raw = tm.vertex_normals(v, f, unit=False)  # |n| = 2 × the adjacent faces' area
    assert np.linalg.norm(raw, axis=1).sum() == pytest.approx(
        6 * tm.face_areas(v, f).sum(), rel=2e-3)
    # 4π r³/3 within the faceting error of the inscribed polyhedron
    assert tm.enclosed_volume_mm3(v, f) == pytest.approx(4 / 3 * np.pi * 20.0**3, rel=5e-3)
