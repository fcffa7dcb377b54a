# SPDX-License-Identifier: LGPL-2.1-or-later
"""Geometry of a triangle mesh: face normals and areas, vertex normals, enclosed volume and
centre of mass.

Vertices (N,3) float mm, faces (M,3) vertex ids, counter-clockwise seen from outside. The one
place for what every module needs of a triangle mesh's geometry (its topology, edge tables and
bodies, is :mod:`.mesh_topology`); all vectorized. A unit normal of a zero-area face, or of a
vertex whose faces cancel, is the zero vector.
"""

import numpy as np


def _corners(vertices, faces):
    """(M,3,3) corner coordinates in mm."""
    return np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]


def face_normals_raw(vertices, faces):
    """Unnormalised face normals (M,3): (b − a) × (c − a), length 2 × area (mm²)."""
    t = _corners(vertices, faces)
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def face_areas(vertices, faces):
    """Face areas (M,) in mm²."""
    return 0.5 * np.linalg.norm(face_normals_raw(vertices, faces), axis=1)


def _unit_rows(a):
    length = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(length > 0, length, 1.0)


def face_unit_normals(vertices, faces):
    """Unit outward face normals (M,3)."""
    return _unit_rows(face_normals_raw(vertices, faces))


def face_geometry(vertices, faces):
    """Centroids (M,3) mm, unit outward normals (M,3), areas (M,) mm² of a triangle mesh."""
    cross = face_normals_raw(vertices, faces)
    area2 = np.linalg.norm(cross, axis=1)
    normals = cross / np.where(area2 > 0, area2, 1.0)[:, None]
    return _corners(vertices, faces).mean(axis=1), normals, 0.5 * area2


def vertex_normals(vertices, faces, unit=True):
    """Area-weighted vertex normals (N,3): the sum of the adjacent faces' raw normals, scaled to
    unit length when ``unit`` (else length 2 × the adjacent faces' area, mm²)."""
    f = np.asarray(faces, dtype=np.int64)
    n = face_normals_raw(vertices, f)
    vn = np.zeros((len(vertices), 3))
    for k in range(3):  # the three corners of every face, vectorised
        np.add.at(vn, f[:, k], n)
    return _unit_rows(vn) if unit else vn


def _volumes6(tri):
    """6 × the signed volume of the tet (c, face) per face, c the mean corner (it cuts round-off
    far from the origin); the corners relative to c; and c."""
    c = tri.reshape(-1, 3).mean(axis=0) if len(tri) else np.zeros(3)
    a, b, d = tri[:, 0] - c, tri[:, 1] - c, tri[:, 2] - c
    return np.einsum("ij,ij->i", a, np.cross(b, d)), (a, b, d), c


def signed_volumes(vertices, faces):
    """Signed volume (mm³) per face of the tet (mean corner, face); the sum is the enclosed
    volume of a closed mesh, positive for outward faces (divergence theorem)."""
    return _volumes6(_corners(vertices, faces))[0] / 6.0


def enclosed_volume_mm3(vertices, faces):
    """Enclosed volume (mm³) of a closed, outward-oriented triangle mesh."""
    return float(signed_volumes(vertices, faces).sum())


def mass_properties(vertices, faces):
    """Volume (mm³) and centre of mass (mm) of a closed, outward mesh of uniform density.

    Sum of signed tetrahedra (mean corner, triangle); exact for a closed surface.
    """
    vol6, (a, b, c), origin = _volumes6(_corners(vertices, faces))
    volume = vol6.sum() / 6.0
    centre = (vol6[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol6.sum()) + origin
    return float(volume), centre
