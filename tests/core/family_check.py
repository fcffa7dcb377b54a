# SPDX-License-Identifier: LGPL-2.1-or-later
"""Issue 12's family of generated weak figures corrected by thickening: the members and the
checks every corrected member must pass (used by ``test_family_*.py``, one module per quarter
of the family so that pytest-xdist's ``--dist loadfile`` spreads them over its workers).

A member is a figure of ``weak_figures.weak_figure(seed)`` whose analysis under
``weak_figures.FAMILY_ANALYSIS`` has a failing load case at its limb
(``weak_figures.failing_limb_cases``). ``weak_figures.FAMILY_SEEDS`` are the first twelve
members of seeds 0, 1, 2, ... (``bench/correct.py`` without ``--family`` finds them again,
printing the seeds it leaves out and why); every test analyses its seed and asserts membership
before it corrects, so a listed seed that stops failing through its limb fails the test instead
of passing unexamined.
"""

import time

import numpy as np

from stressrelief.core import weak_figures

FAMILY_SEEDS = weak_figures.FAMILY_SEEDS
#: the loop's iterations per member (as the correction tests)
MAX_ITERATIONS = 4
#: members whose limb only the solid route thickens to t_t: seed 16's elliptic (1.42) limb is
#: no tube for ``tube_map.component_spine`` (its medial ridge spreads 0.67 of the radius off
#: the centre curve), so the auto route displaces it, and ``displace_safely`` stops at 1.46 of
#: t_t 1.98 mm. Until ``ThickenCorrection``'s default rebuilds such a candidate as a solid
#: (``repair=True``; it then passes: limb 2.75 mm), that candidate is applied and the member
#: fails its limb check: expected to fail (strictly) while the default does not repair
NEEDS_REPAIR = (16,)


def quarter(k):
    """pytest params of the k-th quarter of :data:`FAMILY_SEEDS` (every fourth member)."""
    import pytest

    from stressrelief.core.corrections import thicken

    repairs = bool(thicken.ThickenCorrection().repair)
    mark = pytest.mark.xfail(strict=True, raises=AssertionError,
                             reason="the default thickening does not rebuild a displacement "
                             "short of t_t (repair=True)")
    return [pytest.param(s, marks=mark) if s in NEEDS_REPAIR and not repairs else s
            for s in FAMILY_SEEDS[k::4]]


def check_candidates(res):
    """Issue 12, "no correction raises the stress": over every candidate of the run, none that
    was applied raised the overstress (σ/σ_allowed) of the cases it was judged on, and every
    candidate was measured (``reached_over_target``: the thinnest of its components over that
    component's t_t) and either reaches 0.95·t_t or was dropped with its reason, unevaluated.
    Returns (evaluated, dropped) counts."""
    applied = res.corrections
    for c in applied:
        assert c["overstress_after"] < c["overstress_before"], c["description"]
    evaluated = dropped = 0
    for it in res.iterations:
        for c in it["candidates"]:
            assert c["kind"] == "thicken"
            # measured on its own new surface, whatever its route (solid or displacement)
            assert "reached_over_target" in c and "reached_min_mm" in c, c["description"]
            skipped = str(c.get("skipped", ""))
            if skipped.startswith("dropped: "):
                assert c["reached_over_target"] < 0.95 and len(skipped) > len("dropped: ")
                assert c.get("overstress_after") is None  # never evaluated
                dropped += 1
                continue
            assert c["reached_over_target"] >= 0.95, (c["description"], c["reached_min_mm"])
            if "overstress_after" in c:
                evaluated += 1
    return evaluated, dropped


def check_family_correction(fig, res):
    """Issue 12's checks on one corrected figure; returns the Table 1 row with the measured
    limb thickness, the largest move and the candidate counts."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from stressrelief.core import intersections
    from stressrelief.core.corrections import offset_solid

    # passes its own full re-analysis
    assert res.passed, f"{fig.describe()}: {res.message}"
    assert all(c.failed_criterion is None for c in res.after.cases)
    v0 = fig.surface.vertices
    v, f = res.surface.vertices, res.surface.faces
    # one watertight, self-intersection-free solid
    e = np.sort(np.column_stack([f.ravel(), np.roll(f, -1, axis=1).ravel()]), axis=1)
    assert np.all(np.unique(e, axis=0, return_counts=True)[1] == 2)
    assert len(intersections.self_intersections(v, f)) == 0
    a = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(v),) * 2)
    assert connected_components(a, directed=False)[0] == 1
    applied = res.corrections
    assert applied and all(c["kind"] == "thicken" for c in applied)
    evaluated, dropped = check_candidates(res)
    # the limb measured on the output (largest ball centred on its axis, away from the head's
    # and body's junctions) is at least 0.95 of the smallest t_t applied to it
    t_t = min(c["t_t_mm"] for c in applied)
    axis = fig.limb_axis_mm
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(axis, axis=0), axis=1))]
    inner = axis[(arc > 0.1 * arc[-1]) & (arc < 0.9 * arc[-1])]
    limb_t = offset_solid.reached_thickness_mm(v, f, inner)
    assert limb_t.min() >= 0.95 * t_t, (fig.describe(), float(limb_t.min()), t_t)
    # no vertex moved farther than 2·t_t from the limb: every output vertex that is not an input
    # vertex lies within 2·t_max of the limb's surface (its axis plus its half-width), and every
    # input vertex farther than that is kept exactly
    t_max = max(c["t_t_mm"] for c in applied)
    reach = 2.0 * t_max + 0.5 * fig.limb_thickness_mm * fig.limb_aspect
    limb = cKDTree(axis)
    new = cKDTree(v0).query(v)[0] > 0
    moved_far = limb.query(v[new])[0]
    assert np.all(moved_far <= reach), (fig.describe(), float(moved_far.max()), reach)
    far = limb.query(v0)[0] > reach
    assert np.all(cKDTree(v).query(v0[far])[0] == 0.0)
    row = res.table_row()
    row.update(limb_min_thickness_mm=float(limb_t.min()), t_t_mm=t_t,
               farthest_new_vertex_mm=float(moved_far.max()) if len(moved_far) else 0.0,
               candidates_evaluated=evaluated, candidates_dropped=dropped)
    return row


def correct_member(seed):
    """Analyse generated figure ``seed``, assert it is a member (it fails through its limb),
    correct it with ``methods=("thicken",)``, run every check and print its Table 1 row.
    Returns the row (with the correction's wall and CPU seconds)."""
    from stressrelief.core import analysis, optimize

    opts = analysis.AnalysisOptions(**weak_figures.FAMILY_ANALYSIS)
    fig = weak_figures.weak_figure(seed)
    before = analysis.analyze(fig.surface, opts)
    limb_cases = weak_figures.failing_limb_cases(fig, before)
    assert limb_cases, (f"{fig.describe()}: σmax {before.max_von_mises_mpa:.2f} MPa, no load "
                        "case fails at its limb: not a family member")
    t0, c0 = time.perf_counter(), time.process_time()
    res = optimize.correct(fig.surface, opts, max_iterations=MAX_ITERATIONS,
                           analyze=lambda s, o: before if s is fig.surface
                           else analysis.analyze(s, o))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    row = check_family_correction(fig, res)
    joint = [c["joint_min_concave_radius_mm"] for c in res.corrections
             if c.get("joint_min_concave_radius_mm") is not None]
    row.update(wall_s=wall, cpu_s=cpu)
    print(f"seed {seed:2d} {row['corrections']:>4} σmax {row['max_stress_before_mpa']:.1f}→"
          f"{row['max_stress_after_mpa']:.1f} MPa material {row['material_before_g']:.2f}→"
          f"{row['material_after_g']:.2f} g limb {row['limb_min_thickness_mm']:.2f} mm (t_t "
          f"{row['t_t_mm']:.2f}) joint {min(joint) if joint else float('nan'):.2f} mm, "
          f"candidates {row['candidates_evaluated']} evaluated {row['candidates_dropped']} "
          f"dropped, {wall:.0f} s wall {cpu:.0f} s CPU  {fig.describe()}", flush=True)
    return row
