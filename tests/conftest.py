# SPDX-License-Identifier: LGPL-2.1-or-later
"""pytest set-up: the repository and FreeCAD's pip folder on sys.path, shared model paths."""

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
