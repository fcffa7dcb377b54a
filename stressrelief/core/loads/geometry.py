# SPDX-License-Identifier: LGPL-2.1-or-later
"""Geometry shared by the load modules: unit vectors, mass properties, face geometry.

Units: mm, mm², mm³; gravity in m/s².
"""

import numpy as np

from stressrelief.core.triangle_mesh import face_geometry, mass_properties  # noqa: F401

G_MS2 = 9.81  # standard gravity, m/s^2


def _unit(v, axis=-1):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)

