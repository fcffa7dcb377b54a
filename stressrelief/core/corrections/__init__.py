# SPDX-License-Identifier: LGPL-2.1-or-later
"""Printability corrections (paper §4) as plug-ins; see ``base`` for the interface.

Importing this package registers the built-in kinds (``thicken``; strut and hollow register
themselves from their own modules when present).
"""

import importlib

from stressrelief.core.corrections import thicken  # noqa: F401,E402  (registers "thicken")
from stressrelief.core.corrections.base import (  # noqa: F401
    Candidate,
    Correction,
    CorrectionState,
    available,
    gamma_cost,
    get,
    letter,
    register,
)

for _name in ("struts", "hollow"):  # optional kinds added by later issues
    try:
        importlib.import_module(f"stressrelief.core.corrections.{_name}")
    except ModuleNotFoundError as _err:
        if _err.name != f"stressrelief.core.corrections.{_name}":
            raise
