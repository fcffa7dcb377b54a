# SPDX-License-Identifier: LGPL-2.1-or-later
"""Printability analysis end to end (paper §3): verdicts, force balance, beam physics, bad input.

Coarse meshes keep this file under a minute on two shared cores.
"""

import json

import numpy as np
import pytest

from stressrelief.core import analysis, examples, fem, loads, materials
from stressrelief.core.errors import InputError
from stressrelief.core.structured import box_tet10

G = 9.81  # m/s²


def _check_balance(result):
    """Reactions equal the applied load (weight or grip force) to 1e-6 relative, every case."""
    for c in result.cases:
        applied = c.solution.applied_force
        np.testing.assert_allclose(applied, c.applied_n, rtol=1e-9, atol=1e-12)
        assert np.linalg.norm(c.reaction_n + applied) <= 1e-6 * np.linalg.norm(applied), c.id
        assert np.linalg.norm(applied) == pytest.approx(c.force_n, rel=1e-9)


def test_solid_block_is_printable_in_pla():
    pla = materials.get("PLA")
    block = examples.solid_block((40.0, 30.0, 20.0))
    opts = analysis.AnalysisOptions(material="PLA", orientations=2, grips=1, mesh_size_mm=10.0)
    res = analysis.analyze(block, opts)
    assert [c.kind for c in res.cases] == ["rest", "rest", "grip_gravity", "grip_pressure"]
    weight = pla.density * 24000.0 * 1e-9 * G  # N: 24 cm³ of PLA
    for c in res.cases[:3]:
        assert c.force_n == pytest.approx(weight, rel=1e-12)
    assert res.cases[3].force_n == pytest.approx(res.grips[0].grip_force_n)
    _check_balance(res)
    assert res.printable
    assert res.critical_stress_mpa == pytest.approx(0.2 * pla.yield_strength)
    assert 0 < res.max_von_mises_mpa < 0.1 * res.critical_stress_mpa
    assert all(c.failed_criterion is None for c in res.cases)
    assert res.mass_g == pytest.approx(pla.density * 24000.0 * 1e-6)
    # the rest case stands on the modelled base: the floor carries it over the whole 40 x 30 mm
    # face (supports.py), whose nodes all lie on z = 0
    fixed = res.cases[0].load.supported_nodes
    np.testing.assert_allclose(res.tetmesh.nodes[fixed, 2], 0.0, atol=1e-9)
    assert res.cases[0].contact_area_mm2 == pytest.approx(1200.0, rel=1e-9)
    # stress mapped onto the input vertices
    assert res.surface_von_mises_mpa.shape == (len(block.vertices),)
    assert res.surface_case_von_mises_mpa.shape == (4, len(block.vertices))
    js = json.loads(json.dumps(res.to_json()))
    assert js["finger_support"] == "soft"
    assert set(js) == {"model", "material", "critical_stress_mpa", "mesh", "load_cases",
                       "finger_support",
                       "max_von_mises_mpa", "printable", "timings_s", "warnings",
                       "max_pinch_n", "dropped_grips", "cleanup", "raw_max_von_mises_mpa",
                       "stress_judgement"}
    # judged by the Gauss-point peak (the default): the raw peak is the judged stress
    assert js["stress_judgement"] == "peak"
    for c in js["load_cases"]:
        assert c["raw_max_von_mises_mpa"] == c["max_von_mises_mpa"]
    assert set(js["model"]) == {"triangles", "volume_mm3", "mass_g"}
    assert set(js["mesh"]) == {"nodes", "tets", "dofs"}
    assert set(js["load_cases"][0]) == {"id", "kind", "max_von_mises_mpa", "location_mm",
                                        "safety_factor", "fixed_nodes", "force_n",
                                        "layer_stress_mpa", "layer_normal_mpa",
                                        "layer_shear_mpa", "failed_criterion",
                                        "contact_area_mm2", "raw_max_von_mises_mpa",
                                        "raw_layer_stress_mpa"}
    assert js["model"]["volume_mm3"] == pytest.approx(24000.0)
    assert js["mesh"]["dofs"] == 3 * js["mesh"]["nodes"]
    assert js["printable"] is True and js["warnings"] == []


@pytest.mark.slow  # ~44 s of CPU
def test_weak_figure_breaks_at_the_neck_when_held_by_the_head():
    pla = materials.get("PLA")
    fig = examples.weak_figure()
    opts = analysis.AnalysisOptions(material=pla, orientations=1, grips=2, mesh_size_mm=10.0)
    res = analysis.analyze(fig, opts)
    _check_balance(res)
    assert not res.printable
    sigma_c = 0.2 * pla.yield_strength
    rest = res.cases[0]
    assert rest.kind == "rest" and rest.max_von_mises_mpa < sigma_c  # it can stand
    failed = [c for c in res.cases if c.failed_criterion is not None]
    assert failed and all(c.kind.startswith("grip") for c in failed)
    worst = max(failed, key=lambda c: c.max_von_mises_mpa)
    assert worst.failed_criterion == "von_mises"
    assert worst.max_von_mises_mpa > sigma_c
    lo, hi = examples.weak_figure_neck_region()
    assert np.all((worst.location_mm >= lo) & (worst.location_mm <= hi)), worst.location_mm
    # the grip that breaks it holds the head (x < −25 mm) with gravity on
    grip = worst.load.source
    assert worst.kind == "grip_gravity" and grip.p1[0] < -25 and grip.p2[0] < -25
    # beam check of the neck's magnitude: the body (50x40x40 mm, 80 cm³, ~0.97 N) hangs off a
    # 3 mm neck; M ≈ W·(25 + 25 mm) ≈ 49 N·mm, σ = 32 M / (π d³) ≈ 18 MPa
    body_w = pla.density * 80e3 * 1e-9 * G
    sigma_beam = 32 * body_w * 50.0 / (np.pi * 3.0 ** 3)
    assert 0.7 * sigma_beam < worst.max_von_mises_mpa < 2.0 * sigma_beam
    # the verdict lands on the input surface too: hottest vertices at the neck
    hot = res.surface.vertices[np.argmax(res.surface_von_mises_mpa)]
    assert np.all((hot >= lo - 1.0) & (hot <= hi + 1.0)), hot
    # Kinoshita force of the head grip from its geometry, by hand (eq. 2)
    vol, com = loads.mass_properties(fig.vertices, fig.faces)
    w = pla.density * vol * 1e-9 * G
    lg = grip.axis
    f_t = w * np.linalg.norm(np.cross(lg, [0, 0, -1.0]))
    t_z = w * sum(lg @ np.cross(p - com, [0, 0, -1.0]) for p in (grip.p1, grip.p2))
    mu_i, mu_rot = pla.mu_i, getattr(pla, "mu_rot_mm", getattr(pla, "mu_rot", None))
    cross = min(f_t, 3.4) * min(abs(t_z), 50.0)
    expect = f_t / mu_i + abs(t_z) / mu_rot - 0.011 / mu_i * cross
    assert grip.grip_force_n == pytest.approx(max(expect, 0.5), rel=1e-9)


# ---------------------------------------------------------------- wall-mounted rod, gravity

ROD_MAT = fem.Material(E=3500.0, nu=0.36, density=1240.0, yield_strength=50.0, name="PLA-like")


def _rod(length, thick, div):
    """Square rod x in [0, L] fixed at the wall x = 0, self-weight along −Z."""
    nodes, tets = box_tet10((length, thick, thick), div)
    fixed = np.flatnonzero(nodes[:, 0] < 1e-9)
    w = ROD_MAT.density * length * thick ** 2 * 1e-9 * G
    spec = loads.LoadSpec(id="wall", kind="rest", fixed=fixed, gravity=np.array([0, 0, -G]),
                          face_tractions=None, force_n=w, applied_n=np.array([0, 0, -w]))
    _, (sol,) = analysis.solve_specs(nodes, tets, ROD_MAT, [spec])
    res = analysis.evaluate_case(spec, sol, ROD_MAT, 0.2, (0, 0, 1))
    assert np.linalg.norm(res.reaction_n + spec.applied_n) <= 1e-6 * w
    return nodes, sol, res


def test_rod_doubling_length_quadruples_stress():
    _, _, r1 = _rod(100.0, 10.0, (20, 2, 2))  # 5 mm elements in both
    _, _, r2 = _rod(200.0, 10.0, (40, 2, 2))
    ratio = r2.max_von_mises_mpa / r1.max_von_mises_mpa
    assert ratio == pytest.approx(4.0, rel=0.15)
    # self-weight stresses at print size are tens of kPa
    assert 0.01 < r1.max_von_mises_mpa < 0.1


def test_rod_doubling_thickness_and_mesh_size_halves_stress():
    _, _, r1 = _rod(100.0, 10.0, (20, 2, 2))
    _, _, r2 = _rod(100.0, 20.0, (10, 2, 2))  # 10 mm elements
    assert r2.max_von_mises_mpa / r1.max_von_mises_mpa == pytest.approx(0.5, rel=0.15)


def test_rod_mid_section_matches_self_weight_beam_theory():
    length, thick = 100.0, 10.0
    nodes, sol, _ = _rod(length, thick, (20, 2, 2))
    x = length / 2  # distance from the free end
    sigma = 3 * ROD_MAT.density * G * 1e-9 * x ** 2 / thick  # MPa: M/S = (ρgt²x²/2)/(t³/6)
    assert sigma == pytest.approx(0.0091233, rel=1e-4)  # 9.1 kPa
    mid = np.abs(nodes[:, 0] - x) < 1e-9
    top = sol.stress_nodal[mid & (nodes[:, 2] > thick - 1e-9), 0].mean()
    bottom = sol.stress_nodal[mid & (nodes[:, 2] < 1e-9), 0].mean()
    assert top == pytest.approx(sigma, rel=0.10)  # tension on top of a hanging cantilever
    assert bottom == pytest.approx(-sigma, rel=0.10)


# ---------------------------------------------------------------- layer criterion

def test_layer_tension_is_the_normal_stress_along_the_build_direction():
    s = np.zeros((1, 1, 6))
    s[0, 0] = [1.0, 2.0, 3.0, 0.5, 0.25, -0.125]  # xx yy zz xy yz zx, MPa
    assert analysis.layer_tension_qp(s, (0, 0, 1))[0, 0] == pytest.approx(3.0)
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    assert analysis.layer_tension_qp(s, n)[0, 0] == pytest.approx(0.5 * (1 + 2) + 0.5)
    s[0, 0, 2] = -3.0  # compression across the layers does not count
    assert analysis.layer_tension_qp(s, (0, 0, 1))[0, 0] == 0.0


# ---------------------------------------------------------------- bad input

def test_unknown_material_lists_the_known_ones():
    with pytest.raises(InputError) as err:
        analysis.analyze(examples.solid_block(), analysis.AnalysisOptions(material="Unobtanium"))
    msg = str(err.value)
    assert "Unobtanium" in msg and "PLA" in msg and "\n" not in msg


@pytest.mark.parametrize("lam", [0.0, -0.2, 1.5, float("nan")])
def test_lambda_outside_zero_one_is_refused(lam):
    with pytest.raises(InputError, match="lambda"):
        analysis.analyze(examples.solid_block(), analysis.AnalysisOptions(lambda_=lam))


def test_implausible_size_warns_and_names_scale():
    block = examples.solid_block((40.0, 30.0, 20.0))
    res = analysis.analyze(block, analysis.AnalysisOptions(scale=0.05, grips=0, orientations=1,
                                                           mesh_size_mm=0.5))
    assert res.warnings == ["model is 2 mm across; if its units are not mm use --scale"]
    assert res.to_json()["warnings"] == res.warnings
    assert [c.kind for c in res.cases] == ["rest"]
    big = examples.solid_block((3000.0, 10.0, 10.0))
    assert "--scale" in analysis.size_warnings(big)[0]
    assert analysis.size_warnings(block) == []


def test_analyze_and_the_loops_re_evaluation_are_one_pipeline():
    """analysis.solve_load_cases is the only pipeline: analyze and optimize.evaluate_cases (the
    correction loop's re-evaluation of a candidate) give the same cases for the same surface and
    load sources, and a subset of the cases, in another order, is the same cases again. The
    re-evaluation reuses the analysis' tet mesh (same surface) and the planner decides from
    predicted costs, so the same cases are bit-equal; a subset to 1e-9 (other cases, so
    possibly another route: pinned FETI is exact to its CG tolerance 1e-10)."""
    from stressrelief.core import optimize

    block = examples.solid_block((40.0, 20.0, 10.0))
    opts = analysis.AnalysisOptions(orientations=2, grips=2, mesh_size_mm=6.0)
    res = analysis.analyze(block, opts)
    assert len(res.cases) == 6
    ev = optimize.evaluate_cases(block, opts, res.cases)
    assert ev.tetmesh is res.tetmesh
    for a, b in zip(res.cases, ev.cases):
        assert (a.id, a.kind, a.fixed_nodes) == (b.id, b.kind, b.fixed_nodes)
        assert a.force_n == b.force_n
        assert b.max_von_mises_mpa == a.max_von_mises_mpa
    np.testing.assert_array_equal(ev.surface_von_mises_mpa, res.surface_von_mises_mpa)
    moved = examples.solid_block((40.0, 20.0, 10.5))  # another surface: meshed anew
    assert analysis._tetmesh_of(moved, opts) is not res.tetmesh
    assert ev.mass_g == res.mass_g
    few = [res.cases[3], res.cases[0]]
    sub = optimize.evaluate_cases(block, opts, few)
    assert [c.id for c in sub.cases] == [few[0].id, few[1].id]
    # components that vanish by symmetry differ by the CG tolerance of the reaction
    for a, b in zip(few, sub.cases):
        assert b.max_von_mises_mpa == pytest.approx(a.max_von_mises_mpa, rel=1e-9)
        scale = float(np.abs(a.reaction_n).max())
        np.testing.assert_allclose(b.reaction_n, a.reaction_n, rtol=1e-9, atol=1e-9 * scale)


@pytest.mark.parametrize("fingers", ["soft", "rigid"])
def test_the_same_analysis_twice_gives_the_same_stresses(fingers):
    """A repeat is exact: the same analysis run again (its tet mesh and K from the pipeline's
    caches) and once more from nothing (caches emptied: a new mesh, K, node ordering and
    factorization) gives bit-identical raw and judged stresses, von Mises and layer, per case.
    An L (sharp re-entrant edge) under the hot-spot judgement, so its readings are taken too.
    (Concurrent METIS orderings once changed the round-off of a repeat:
    test_solvers.test_node_orderings_running_at_once_are_the_orderings_alone.)"""
    m3d = examples.m3d
    part = examples._surface(m3d.Manifold.cube((40.0, 20.0, 6.0))
                             + m3d.Manifold.cube((6.0, 20.0, 30.0)), max_edge_mm=None)
    opts = analysis.AnalysisOptions(orientations=2, grips=3, mesh_size_mm=4.0,
                                    stress_judgement="hot_spot", finger_support=fingers)

    def stresses():
        res = analysis.analyze(part, opts)
        assert any(c.judgement.method == "hot_spot" for c in res.cases)
        return [(c.id, c.raw_max_von_mises_mpa, c.max_von_mises_mpa, c.raw_layer_tension_mpa,
                 c.max_layer_tension_mpa) for c in res.cases]

    first = stresses()
    assert len(first) == 8
    assert stresses() == first
    analysis._TETMESHES.clear()
    analysis._MODELS.clear()
    assert stresses() == first
