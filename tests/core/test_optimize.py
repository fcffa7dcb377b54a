# SPDX-License-Identifier: LGPL-2.1-or-later
"""The correction loop (paper §4): a weak figure, a scanned plane's wing and a scanned human's
limbs are corrected, a printable block is untouched."""

import dataclasses

import numpy as np
import pytest
from conftest import shared_model

from stressrelief.core import analysis, corrections, examples, fem, loads, optimize, surface

# coarse but enough: one rest orientation, four pinch grips; with these facets the fourth holds
# the head alone (both fingers at x < -25 mm) and its gravity case breaks the neck
OPTIONS = dict(orientations=1, grips=4, mesh_size_mm=10.0)
#: facets of the weak figure here (see examples.weak_figure): 49k tets instead of 129k
FIGURE_EDGE_MM = 4.5


def _hausdorff(v0, f, v1, f1):
    import trimesh

    a = trimesh.Trimesh(v0, f, process=False)
    b = trimesh.Trimesh(v1, f1, process=False)
    # vertices against the other surface, both ways, plus face centres (the long neck faces)
    c0, c1 = v0[f].mean(axis=1), v1[f1].mean(axis=1)
    d1 = np.abs(trimesh.proximity.signed_distance(b, np.vstack([v0, c0]))).max()
    d2 = np.abs(trimesh.proximity.signed_distance(a, np.vstack([v1, c1]))).max()
    return max(d1, d2)


def _assert_valid_output(v0, f, res, amount_mm=None):
    """Closed manifold (manifold3d), no self-intersections, valid, and within ``amount_mm``
    (default: the summed thickening amounts) of the input (Hausdorff)."""
    import manifold3d

    v1, f1 = res.surface.vertices, res.surface.faces
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v1.astype(np.float32),
                                            tri_verts=f1.astype(np.uint32)))
    assert m.status() == manifold3d.Error.NoError
    assert len(surface.self_intersections(v1, f1)) == 0
    surface.validate(v1, f1)
    amount = (sum(c["thickening_amount_mm"] for c in res.corrections) if amount_mm is None
              else amount_mm)
    assert _hausdorff(v0, f, v1, f1) <= amount + 1e-6


def _assert_passed_by_thickening(res):
    """Every load case of the corrected model is below both limits (von Mises and layer
    tension), and each applied correction is a thickening that lowered σ/σ_allowed."""
    assert res.passed, res.message
    after = res.after
    assert all(c.failed_criterion is None and c.max_von_mises_mpa <= after.critical_stress_mpa
               and c.max_layer_tension_mpa <= after.layer_critical_stress_mpa
               for c in after.cases)
    assert res.corrections and all(c["kind"] == "thicken" for c in res.corrections)
    assert all(c["overstress_after"] < c["overstress_before"] for c in res.corrections)


def test_printable_block_comes_back_unchanged():
    block = examples.solid_block()
    res = optimize.correct(block, analysis.AnalysisOptions(orientations=1, grips=1,
                                                           mesh_size_mm=15.0))
    assert res.passed and res.corrections == []
    assert res.surface is block and np.array_equal(res.surface.vertices, block.vertices)
    row = res.table_row()
    assert row["corrections"] == "" and row["polygons_before"] == row["polygons_after"]
    assert row["max_stress_change_pct"] == 0.0
    assert row["material_before_g"] == pytest.approx(block.volume_mm3 * 1240e-6, rel=0.05)


@pytest.mark.slow
def test_weak_figure_is_corrected_by_a_solid_thickening_of_its_neck():
    """The built-in weak figure, corrected by the constructed route (issue 12), which the
    default route ("auto") takes for a tube: the neck is rebuilt as a filleted offset solid
    joined by a boolean union, so its measured thickness reaches t_t and nothing away from the
    neck changes."""
    from scipy.spatial import cKDTree

    fig = examples.weak_figure(max_edge_mm=FIGURE_EDGE_MM)
    opts = analysis.AnalysisOptions(**OPTIONS)
    res = optimize.correct(fig, opts, max_iterations=4)
    assert not res.before.printable
    held_by_head = [c for c in res.before.cases if c.kind == "grip_gravity"
                    and c.load.source.p1[0] < -25 and c.load.source.p2[0] < -25]
    assert held_by_head and held_by_head[0].failed_criterion == "von_mises"
    _assert_passed_by_thickening(res)
    # the candidate is what it says: thickness measured on the new surface (shrinking ball at
    # the component's medial points) within 5 % of its target
    for c in res.corrections:
        assert c["route"] == "solid" and c["reached_min_mm"] >= 0.95 * c["t_t_mm"], c
    t_t = max(c["t_t_mm"] for c in res.corrections)
    v0, f = fig.vertices, fig.faces
    v1 = res.surface.vertices
    # only the neck changed: every input vertex farther than 2·t_t from the neck's box is in the
    # output at exactly its place, and every new vertex lies within 2·t_t of the neck
    lo, hi = examples.weak_figure_neck_region(margin_mm=2.0 * t_t)
    in_neck0 = np.all((v0 >= lo) & (v0 <= hi), axis=1)
    d_kept, _ = cKDTree(v1).query(v0[~in_neck0])
    assert np.all(d_kept == 0.0)
    d_new, _ = cKDTree(v0).query(v1)
    new = d_new > 0.0
    assert new.any() and np.all((v1[new] >= lo) & (v1[new] <= hi))
    # the neck is thicker: the solid's medial radius reached t_t/2 (measured above); its mean
    # distance from the axis (y = 0, z = zc) grew too
    lo_n, hi_n = examples.weak_figure_neck_region(margin_mm=0.0)
    zc = 0.5 * (lo_n[2] + hi_n[2])
    mid = lambda v: v[(v[:, 0] > lo_n[0] + 5) & (v[:, 0] < hi_n[0] - 5)  # noqa: E731
                      & (np.abs(v[:, 1]) < 3 * t_t) & (np.abs(v[:, 2] - zc) < 3 * t_t)]
    r0 = np.hypot(mid(v0)[:, 1], mid(v0)[:, 2] - zc)
    r1 = np.hypot(mid(v1)[:, 1], mid(v1)[:, 2] - zc)
    assert r1.mean() > 1.1 * r0.mean()
    # still a closed manifold without self-intersections, within t_t of the input (radial growth
    # (t_t - t_m)/2 plus a fillet of radius t_t/2 sitting at most 0.42 r_f off a right-angle corner)
    _assert_valid_output(v0, f, res, amount_mm=t_t)
    # Table 1 row, consistent with the analyses
    row = res.table_row()
    assert row["corrections"].endswith("t")
    assert row["max_stress_after_mpa"] < row["max_stress_before_mpa"]
    assert row["max_stress_change_pct"] == pytest.approx(
        100 * (row["max_stress_after_mpa"] / row["max_stress_before_mpa"] - 1))
    assert row["material_after_g"] > row["material_before_g"]
    js = res.to_json()
    assert js["passed"] is True and js["table"] == row


#: the plane scaled to 250 mm in ABS: its third pinch grip holds the left wing near the tip
#: (fingers 2.6 mm apart across the wing) and the plane's weight bends the wing next to the
#: finger: von Mises 10.9 MPa > σc 7.8 MPa, the same within 1 % on meshes of 41k-101k tets
PLANE_SIZE_MM = 250.0
PLANE_OPTIONS = dict(material="ABS", orientations=2, grips=3)


@pytest.mark.slow
def test_scanned_plane_wing_is_corrected_by_thickening():
    plane = shared_model("plane", PLANE_SIZE_MM)
    opts = analysis.AnalysisOptions(**PLANE_OPTIONS)
    res = optimize.correct(plane, opts, max_iterations=3)
    bad = [c for c in res.before.cases if c.failed_criterion is not None]
    assert bad and bad[0].kind == "grip_gravity" and bad[0].failed_criterion == "von_mises"
    assert bad[0].max_von_mises_mpa > 1.3 * res.before.critical_stress_mpa
    wing = np.asarray(bad[0].location_mm)
    assert abs(wing[1]) > 0.25 * PLANE_SIZE_MM  # out on a wing, not at the fuselage
    _assert_passed_by_thickening(res)
    v0, f = plane.vertices, plane.faces
    v1 = res.surface.vertices
    n0 = len(v0)
    assert len(v1) >= n0
    # only the wing round the failing spot moved; everything else (fuselage, other wing, tail)
    # is exactly where it was
    moved = np.linalg.norm(v1[:n0] - v0, axis=1)
    assert 0 < np.count_nonzero(moved) <= sum(c["vertices_moved"] for c in res.corrections)
    assert np.all(np.linalg.norm(v0[moved > 0] - wing, axis=1) < 0.2 * PLANE_SIZE_MM)
    assert np.all(moved[np.linalg.norm(v0 - wing, axis=1) >= 0.2 * PLANE_SIZE_MM] == 0.0)
    _assert_valid_output(v0, f, res)
    row = res.table_row()
    assert row["corrections"].endswith("t")
    assert row["material_after_g"] > row["material_before_g"]


@pytest.mark.parametrize("nu,factor", [(0.3, 0.666), (0.36, 0.638)])
def test_halfspace_factor_matches_the_uniform_disc_load_solution(nu, factor):
    # Johnson, Contact Mechanics §3.4: under a uniform pressure p on a disc of radius a the
    # largest shear stress, 0.33 p for ν = 0.3, is on the axis at z = 0.64 a (von Mises 2τ)
    assert optimize.halfspace_von_mises_factor(nu) == pytest.approx(factor, abs=1e-3)


def test_contact_limited_case_stops_the_loop_with_its_reason():
    """A pinch whose mean finger pressure breaks even a half-space: F over the loaded patch's
    area, independently summed here; the loop refuses before proposing and says why."""
    import dataclasses

    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    res = analysis.analyze(block, opts)
    press = [c for c in res.cases if c.kind == "grip_pressure"][0]
    tm = res.tetmesh
    tri = np.asarray(tm.boundary)[np.asarray(press.load.patch_faces[1])][:, :3]
    x = tm.nodes[tri]
    area = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1).sum()
    p = optimize.contact_pressure_mpa(res, press)
    assert p == pytest.approx(press.force_n / area, rel=1e-9) and p > 0
    assert optimize.contact_pressure_mpa(res, res.cases[0]) == 0.0  # a rest case has no finger
    k = optimize.halfspace_von_mises_factor(res.material.nu)
    # the same case with σc just below / above k·p, as if it failed on von Mises
    failing = dataclasses.replace(press, failed_criterion="von_mises")
    low = dataclasses.replace(res, cases=[failing], critical_stress_mpa=0.99 * k * p,
                              printable=False)
    high = dataclasses.replace(low, critical_stress_mpa=1.01 * k * p)
    assert [c.id for c, _ in optimize.contact_limited_cases(low)] == [press.id]
    assert optimize.contact_limited_cases(high) == []
    out = optimize.correct(block, opts, analyze=lambda s, o: low)
    assert not out.passed and out.corrections == [] and out.surface is block
    assert "no correction can help" in out.message and press.id in out.message


#: the scanned human at 250 mm in ABS with the default loads (3 rest orientations, 5 grips):
#: hung from a hand or a foot by a pinch a hand can make, the 2.25 N figure bends that limb next
#: to the finger: grip-gravity cases fail on layer tension (rigid clamps: two, 5.07 MPa > 4.29
#: MPa; soft fingers, the default: one, grip2 4.99 MPa, grip1 3.70 MPa below)
HUMAN_SIZE_MM = 250.0


@pytest.mark.slow
def test_scanned_human_limbs_are_corrected_by_thickening():
    human = shared_model("human", HUMAN_SIZE_MM)
    res = optimize.correct(human, analysis.AnalysisOptions(material="ABS"), max_iterations=5)
    bad = [c for c in res.before.cases if c.failed_criterion is not None]
    assert len(bad) >= 1 and all(c.kind == "grip_gravity" for c in bad)
    b = res.before
    over = max(max(c.max_von_mises_mpa / b.critical_stress_mpa,
                   c.max_layer_tension_mpa / b.layer_critical_stress_mpa) for c in bad)
    print("human 250 mm ABS: failing", [(c.id, c.failed_criterion, c.max_von_mises_mpa,
                                        c.max_layer_tension_mpa) for c in bad], "worst", over)
    # with grips a hand can make (80 N cap) the limbs fail on layer tension, 1.18 x its limit
    # (the uncapped grips bent a limb to 10.9 MPa von Mises, 1.4 x sigma_c)
    assert over > 1.0
    # every re-analysis placed its grip sites on the input's grid (optimize.correct), and the
    # corrected model passes all of its own load cases, grips re-derived on the new shape
    _assert_passed_by_thickening(res)
    # local: most of the figure did not move, and what moved is what the corrections moved
    v0, f = human.vertices, human.faces
    moved = np.linalg.norm(res.surface.vertices[:len(v0)] - v0, axis=1)
    assert 0 < np.count_nonzero(moved) <= sum(c["vertices_moved"] for c in res.corrections)
    assert np.count_nonzero(moved) < 0.2 * len(v0)
    _assert_valid_output(v0, f, res)
    row = res.table_row()
    assert row["corrections"].endswith("t")
    assert 1.0 < row["material_after_g"] / row["material_before_g"] < 1.05


# ------------------------------------------------------------------ the correction seam (#11)
# A correction kind is one module: a Candidate subclass with apply(), a Correction subclass with
# its letter, and register(). This one lives only here and goes through the real loop.

@dataclasses.dataclass
class _Offset(corrections.Candidate):
    """Every face of an axis-aligned box moved outward by ``offset_mm`` (exact for a box)."""

    offset_mm: float = 0.0

    def apply(self, surface):
        v = np.asarray(surface.vertices)
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        return corrections.base.surface_like(surface, v + self.offset_mm * np.sign(v - centre))


class _OffsetCorrection(corrections.Correction):
    kind = "test_offset"
    letter = "o"
    amounts_mm = (0.5, 1.0, 2.0)

    def propose(self, state):
        ext = np.ptp(np.asarray(state.surface.vertices), axis=0)
        return [_Offset(kind=self.kind, description=f"offset {d} mm",
                        added_volume_mm3=float(np.prod(ext + 2 * d) - np.prod(ext)),
                        sigma_before_mpa=state.worst_case.max_von_mises_mpa, offset_mm=d)
                for d in self.amounts_mm]

    def effectiveness(self, candidate, evaluation, state):
        # the whole evaluation is there: its mass is the offset box's
        ext = np.ptp(np.asarray(evaluation.analysis.surface.vertices), axis=0)
        assert evaluation.mass_g == pytest.approx(np.prod(ext) * 1240e-6, rel=1e-9)
        return float(evaluation.max_von_mises_mpa) / state.critical_stress_mpa

    def visual_impact(self, candidate, evaluation, state):
        return candidate.offset_mm / float(np.ptp(np.asarray(state.surface.vertices)).max())


class _LighterCorrection(_OffsetCorrection):
    """A kind that says it can lower a finger's pressure (as hollowing will) and proposes
    nothing."""

    kind = "test_lighter"
    letter = "l"

    def propose(self, state):
        return []

    def can_lower_contact_pressure(self, result, case):
        return True


@pytest.fixture
def test_kinds(monkeypatch):
    """The two test kinds registered for one test (the registry is restored after it)."""
    monkeypatch.setattr(corrections.base, "_REGISTRY", dict(corrections.base._REGISTRY))
    corrections.register(_OffsetCorrection.kind, _OffsetCorrection)
    corrections.register(_LighterCorrection.kind, _LighterCorrection)
    return corrections.available()


#: a 60 × 4 × 4 mm PLA-like bar (no weak layer direction) held by one pinch: its weight bends
#: it next to the finger
BAR_MM = (60.0, 4.0, 4.0)
BAR_MATERIAL = fem.Material(E=2350.0, nu=0.36, density=1240.0, yield_strength=49.5, name="bar")


@pytest.mark.slow
def test_a_kind_defined_in_a_test_file_runs_through_the_real_loop(test_kinds):
    assert "test_offset" in test_kinds
    bar = examples.solid_block(BAR_MM)
    # rigid clamps: the bar's worst case is then its weight bending it next to the finger; with
    # soft pads the pinch pressure case leads, which a heavier (offset) bar makes worse
    opts = analysis.AnalysisOptions(material=BAR_MATERIAL, orientations=1, grips=1,
                                    mesh_size_mm=2.0, finger_support="rigid")
    sigma0 = analysis.analyze(bar, opts).max_von_mises_mpa
    # σc at 60 % of the bar's worst stress: a thicker bar bends less (σ ∝ 1/t for its weight)
    opts = dataclasses.replace(opts, lambda_=0.6 * sigma0 / BAR_MATERIAL.yield_strength)
    res = optimize.correct(bar, opts, methods=("test_offset",), max_iterations=3,
                           max_added_volume_frac=20.0)
    assert not res.before.printable and res.passed, res.message
    assert all(c.failed_criterion is None for c in res.after.cases)
    assert res.corrections and all(c["kind"] == "test_offset" for c in res.corrections)
    assert all(c["overstress_after"] < c["overstress_before"] for c in res.corrections)
    # Table 1 letter from the kind; the output is the box grown by the applied offsets
    assert res.corrections_code() == f"{len(res.corrections)}o"
    grown = 2 * sum(float(c["description"].split()[1]) for c in res.corrections)
    np.testing.assert_allclose(np.ptp(res.surface.vertices, axis=0), np.add(BAR_MM, grown),
                               rtol=0, atol=1e-9)
    assert res.table_row()["material_after_g"] == pytest.approx(
        np.prod(np.add(BAR_MM, grown)) * 1240e-6, rel=1e-9)


def test_contact_stop_rule_asks_each_enabled_kind(test_kinds):
    """The stop rule of test_contact_limited_case_stops_the_loop_with_its_reason holds for a
    thickening, but not when an enabled kind says it can lower the finger's pressure."""
    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    res = analysis.analyze(block, opts)
    press = [c for c in res.cases if c.kind == "grip_pressure"][0]
    k = optimize.halfspace_von_mises_factor(res.material.nu)
    p = optimize.contact_pressure_mpa(res, press)
    low = dataclasses.replace(res, cases=[dataclasses.replace(press, failed_criterion="von_mises")],
                              critical_stress_mpa=0.99 * k * p, printable=False)
    thicken = corrections.get("thicken")
    assert thicken.can_lower_contact_pressure(low, press) is False
    assert [c.id for c, _ in optimize.contact_limited_cases(low, [thicken])] == [press.id]
    lighter = corrections.get("test_lighter")
    assert optimize.contact_limited_cases(low, [thicken, lighter]) == []
    out = optimize.correct(block, opts, methods=("thicken", "test_lighter"),
                           analyze=lambda s, o: low, max_iterations=1)
    assert "no correction can help" not in out.message
    out = optimize.correct(block, opts, methods=("thicken",), analyze=lambda s, o: low)
    assert "no correction can help" in out.message


def test_a_candidate_is_squeezed_with_its_own_grip_force():
    """evaluate_cases re-applies a grip to a candidate with the force of the candidate's own
    weight and centre of mass (eq. 2), not the force of the shape it corrects."""
    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    res = analysis.analyze(block, opts)
    press = [c for c in res.cases if c.kind == "grip_pressure"][0]
    grav = [c for c in res.cases if c.kind == "grip_gravity"][0]
    g = press.load.source
    # the block grown by 30 mm on the side away from both fingers' x
    far = 1.0 if 0.5 * (g.p1[0] + g.p2[0]) < 20.0 else -1.0
    v = block.vertices.copy()
    side = (v[:, 0] > 20.0) if far > 0 else (v[:, 0] < 20.0)
    v[side, 0] += far * 30.0
    longer = surface.Surface(v, block.faces)
    ev = optimize.evaluate_cases(longer, opts, [press, grav])
    assert [c.id for c in ev.cases] == [press.id, grav.id]
    w = 70.0 * 30.0 * 20.0 * 1240.0 * 1e-9 * 9.81   # N, the longer block
    com = 0.5 * (v.min(axis=0) + v.max(axis=0))
    f_t, t_z = loads.grip_tangential_loads(w, g.axis, g.p1, g.p2, com, (0.0, 0.0, -1.0))
    force = float(loads.kinoshita_grip_force(f_t, t_z, res.material.mu_i, res.material.mu_rot))
    assert ev.cases[0].force_n == pytest.approx(force, rel=1e-9)
    assert ev.cases[0].force_n > 1.2 * press.force_n
    np.testing.assert_allclose(ev.cases[0].applied_n, -force * g.axis, rtol=1e-9)
    assert ev.cases[1].force_n == pytest.approx(w, rel=1e-9)
    assert ev.mass_g == pytest.approx(70.0 * 30.0 * 20.0 * 1240e-6, rel=1e-9)


def test_the_chosen_candidates_re_analysis_reuses_its_evaluations_stiffness():
    """The loop scores a candidate on its tet mesh, then re-analyses the same mesh: the second
    solve reuses the assembled K (and its node order) of the first, with a fresh multi-case
    solver, and gets bit-identical stresses and reactions to a Model assembled anew."""
    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    analysis._MODELS.clear()  # another test may have solved this block already
    res = analysis.analyze(block, opts)
    assert res.timings_s["fem_assembly"] > 0.0
    again = analysis.analyze(block, opts)  # the same surface: the same tet mesh object
    assert again.tetmesh is res.tetmesh and again.timings_s["fem_assembly"] == 0.0
    analysis._MODELS.clear()
    fresh = analysis.analyze(block, opts)
    assert fresh.timings_s["fem_assembly"] > 0.0
    for a, b in zip(again.cases, fresh.cases):
        assert a.id == b.id and a.max_von_mises_mpa == b.max_von_mises_mpa
        np.testing.assert_array_equal(a.solution.von_mises_qp, b.solution.von_mises_qp)
        np.testing.assert_array_equal(a.reaction_n, b.reaction_n)
    # a different material is another K
    other = analysis.analyze(block, dataclasses.replace(opts, material="ABS"))
    assert other.timings_s["fem_assembly"] > 0.0


def test_a_lone_candidate_is_judged_by_its_full_analysis():
    """With one candidate there is nothing to rank: the loop analyses it in full at once and
    reads the judged cases from that analysis (optimize.evaluation_within) instead of solving
    them once more. A case matches when its load source comes back: the same rest face, or a
    grip whose fingers both lie within the tolerance; a grip moved farther does not."""
    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    res = analysis.analyze(block, opts)
    judged = [c for c in res.cases if c.kind in ("rest", "grip_gravity")]
    ev = optimize.evaluation_within(res, judged[::-1], 0.4)
    assert [c.id for c in ev.cases] == [c.id for c in judged[::-1]]
    for got, want in zip(ev.cases, judged[::-1]):
        assert got.solution is want.solution and got.max_von_mises_mpa == want.max_von_mises_mpa
    ratio = max(optimize.overstress_ratio(c, res.critical_stress_mpa,
                                          res.layer_critical_stress_mpa) for c in judged)
    assert ev.max_overstress == ratio and ev.mass_g == res.mass_g
    rows = [[c.id for c in res.cases].index(c.id) for c in judged[::-1]]
    np.testing.assert_array_equal(ev.surface_von_mises_mpa,
                                  res.surface_case_von_mises_mpa[rows].max(axis=0))
    grip = judged[1].load.source
    for shift, found in ((0.3, True), (0.5, False)):
        moved = dataclasses.replace(grip, p2=np.asarray(grip.p2) + [0.0, shift, 0.0])
        case = dataclasses.replace(judged[1], load=dataclasses.replace(judged[1].load,
                                                                       source=moved))
        assert (optimize.evaluation_within(res, [case], 0.4) is not None) is found


def test_an_evaluation_on_a_full_analysis_mesh_solves_on_its_pinned_factor():
    """Within the loop (analysis.keeping_factors) a grip case evaluated on the tet mesh of a
    full analysis is solved on that analysis' pinned base factor: no factorization of its own,
    and the stresses of a fresh Model to the balanced CG's tolerance. The full analysis itself
    is bit-identical to one outside the loop, and nothing stays kept after it."""
    block = examples.solid_block()
    opts = analysis.AnalysisOptions(orientations=1, grips=1, mesh_size_mm=15.0)
    analysis._MODELS.clear()
    res = analysis.analyze(block, opts)
    judged = [c for c in res.cases if c.kind != "rest"]
    analysis._MODELS.clear()
    ref = optimize.evaluate_cases(block, opts, judged)  # six pins of its own, factored
    assert not any(e.get("reused_factor") for e in ref.analysis.model.last_solver_plan)
    assert ref.analysis.model._factors_cache.kept_base is None
    analysis._MODELS.clear()
    with analysis.keeping_factors():
        full = analysis.analyze(block, opts)
        ev = optimize.evaluate_cases(block, opts, judged)
        solver = ev.analysis.model._factors_cache
        assert ev.tetmesh is full.tetmesh and solver.n_factorizations == 0
        assert [e["reused_factor"] for e in ev.analysis.model.last_solver_plan] == [True]
    assert solver.kept_base is None and solver.reusable_base is None
    for a, b in zip(full.cases, res.cases):
        np.testing.assert_array_equal(a.solution.von_mises_qp, b.solution.von_mises_qp)
    for a, b in zip(ev.cases, ref.cases):
        assert a.id == b.id
        scale = np.abs(b.solution.von_mises_qp).max()
        assert np.abs(a.solution.von_mises_qp - b.solution.von_mises_qp).max() < 1e-8 * scale
        assert a.max_von_mises_mpa == pytest.approx(b.max_von_mises_mpa, rel=1e-8)
