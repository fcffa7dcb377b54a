# SPDX-License-Identifier: LGPL-2.1-or-later
"""Geometry shared by the load modules: unit vectors, mass properties, face geometry.

Units: mm, mm², mm³; gravity in m/s².
"""

import numpy as np

G_MS2 = 9.81  # standard gravity, m/s^2


def _unit(v, axis=-1):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def mass_properties(vertices, faces):
    """Volume (mm³) and centre of mass (mm) of a closed, outward mesh of uniform density.

    Sum of signed tetrahedra (origin, triangle); exact for a closed surface.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    origin = tri.reshape(-1, 3).mean(axis=0)  # shift: less cancellation far from 0
    a, b, c = tri[:, 0] - origin, tri[:, 1] - origin, tri[:, 2] - origin
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = vol6.sum() / 6.0
    centre = (vol6[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol6.sum()) + origin
    return float(volume), centre


def face_geometry(vertices, faces):
    """Centroids (F,3) mm, unit outward normals (F,3), areas (F,) mm² of a triangle mesh."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cr, axis=1)
    return tri.mean(axis=1), cr / np.where(area2 > 0, area2, 1.0)[:, None], 0.5 * area2
