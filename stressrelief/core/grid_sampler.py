# SPDX-License-Identifier: LGPL-2.1-or-later
"""A field sampled on a regular grid, as the callable ``f(x, y, z)`` that manifold3d's
``Manifold.level_set`` evaluates once per lattice point (thickening solids, strut fillets)."""

import math

import numpy as np


def trilinear_sampler(values, origin, spacing, outside=None):
    """f(x, y, z) -> trilinear interpolation of ``values`` (nx, ny, nz) on the grid of corner
    ``origin`` (mm) and ``spacing`` (mm). Points off the grid give ``outside``, or, when it is
    None, the value extrapolated from the nearest cell. Pure Python arithmetic on a list (no NumPy
    scalars): manifold3d calls it point by point, and this is several times faster."""
    nx, ny, nz = np.shape(values)
    flat = np.asarray(values, dtype=np.float64).ravel().tolist()
    ox, oy, oz = (float(o) for o in origin)
    inv = 1.0 / float(spacing)
    syz, sz = ny * nz, nz

    def f(x, y, z):
        gx, gy, gz = (x - ox) * inv, (y - oy) * inv, (z - oz) * inv
        i, j, k = math.floor(gx), math.floor(gy), math.floor(gz)
        if i < 0 or j < 0 or k < 0 or i >= nx - 1 or j >= ny - 1 or k >= nz - 1:
            if outside is not None:
                return outside
            i, j, k = min(max(i, 0), nx - 2), min(max(j, 0), ny - 2), min(max(k, 0), nz - 2)
        tx, ty, tz = gx - i, gy - j, gz - k
        b = i * syz + j * sz + k
        c000, c001 = flat[b], flat[b + 1]
        c010, c011 = flat[b + sz], flat[b + sz + 1]
        c100, c101 = flat[b + syz], flat[b + syz + 1]
        c110, c111 = flat[b + syz + sz], flat[b + syz + sz + 1]
        c00 = c000 + (c001 - c000) * tz
        c01 = c010 + (c011 - c010) * tz
        c10 = c100 + (c101 - c100) * tz
        c11 = c110 + (c111 - c110) * tz
        c0 = c00 + (c01 - c00) * ty
        c1 = c10 + (c11 - c10) * ty
        return c0 + (c1 - c0) * tx

    return f
