# SPDX-License-Identifier: LGPL-2.1-or-later
"""pytest set-up: the repository and FreeCAD's pip folder on sys.path; the shared test shapes.

Every test takes its shapes from here (``from conftest import box, combine, shared_model``):
generated boxes and the public models beside the checkout.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from stressrelief import _paths  # noqa: E402

_paths.add_site_packages()

MODELS_DIR = os.path.normpath(os.path.join(ROOT, "..", "shared", "models"))


def shared_model(name, size_mm=100.0):
    """Surface of ``../shared/models/<name>.stl`` scaled so its longest side is ``size_mm``.

    The models are public meshes kept beside the checkout, never copied into it; a test that
    needs one is skipped, naming the missing path, where they are not provided.
    """
    import numpy as np
    import pytest

    from stressrelief.core import surface

    path = os.path.join(MODELS_DIR, f"{name}.stl")
    if not os.path.exists(path):
        pytest.skip(f"shared model not available: {path}")
    v, f = surface.load_file(path)
    return surface.validate(v * (size_mm / np.ptp(v, axis=0).max()), f)


def box(size=(10.0, 10.0, 10.0), shift=(0.0, 0.0, 0.0), corner=None):
    """(vertices (8,3) mm, faces (12,3)) of a closed, outward box with sides ``size`` (mm),
    centred at ``shift``, or with its lowest corner at ``corner`` when that is given.

    The vertex order is trimesh's: vertex 7 is the (+x, +y, +z) corner.
    """
    import numpy as np
    import trimesh

    size = np.asarray(size, dtype=np.float64)
    centre = np.asarray(shift, dtype=np.float64) if corner is None else (
        np.asarray(corner, dtype=np.float64) + 0.5 * size)
    m = trimesh.creation.box(size)
    return np.asarray(m.vertices, dtype=np.float64) + centre, np.asarray(m.faces, dtype=np.int64)


def combine(*meshes):
    """One (vertices, faces) soup of several (vertices, faces) meshes, indices shifted."""
    import numpy as np

    vs, fs, n = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)
