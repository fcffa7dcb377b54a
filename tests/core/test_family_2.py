# SPDX-License-Identifier: LGPL-2.1-or-later
"""Issue 12, quarter 2 of the family: generated weak figures (``family_check.quarter(1)``,
every fourth member of ``weak_figures.FAMILY_SEEDS``) corrected by
``optimize.correct(methods=("thicken",))``, every result checked
(``family_check.check_family_correction``). The family is split into four modules so that
pytest-xdist (``--dist loadfile``) runs them on different workers."""

import family_check
import pytest


@pytest.mark.slow
@pytest.mark.parametrize("seed", family_check.quarter(1))
def test_generated_weak_figure_is_corrected_by_thickening(seed):
    family_check.correct_member(seed)
