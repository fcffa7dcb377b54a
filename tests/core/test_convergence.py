# SPDX-License-Identifier: LGPL-2.1-or-later
"""Judged stresses converge with the mesh (issue 14 item 3, ``core.judged_stress``).

A round rod cantilevered from a wall block with a sharp (unfilleted) root: its raw Gauss-point
peak grows as the mesh is refined (the re-entrant corner is singular), the judged (hot-spot)
stress stays within 10 % across three mesh sizes and within 10 % of beam theory M·c/I at the
root section, for two rod thicknesses. The demo's weak figure keeps its verdict and its judged
stress at three mesh sizes.
"""

import conftest  # noqa: F401  (sys.path)
import numpy as np
import pytest

from stressrelief.core import fem, judged_stress, tetmesh
from stressrelief.core.loads.specs import boundary_face_geometry
from stressrelief.core.surface import Surface

WALL_MM = (12.0, 40.0, 40.0)
ROD_LENGTH_MM = 40.0
FORCE_N = 10.0


def rod_in_wall(diameter_mm, segments=48):
    """Wall block x in [-12, 0], a rod along +X from x = -1 to 40 (sharp root at x = 0): round
    (a regular ``segments``-gon) or, with ``segments`` = 4, square with side ``diameter_mm``."""
    import manifold3d as m3d

    wall = m3d.Manifold.cube(list(WALL_MM), True).translate([-WALL_MM[0] / 2, 0.0, 0.0])
    if segments == 4:
        rod = m3d.Manifold.cube([ROD_LENGTH_MM + 1.0, diameter_mm, diameter_mm], True)
        rod = rod.translate([(ROD_LENGTH_MM + 1.0) / 2 - 1.0, 0.0, 0.0])
    else:
        rod = m3d.Manifold.cylinder(ROD_LENGTH_MM + 1.0, diameter_mm / 2, diameter_mm / 2,
                                    segments)
        rod = rod.rotate([0.0, 90.0, 0.0]).translate([-1.0, 0.0, 0.0])
    m = (wall + rod).to_mesh()
    return Surface(np.asarray(m.vert_properties[:, :3], dtype=np.float64),
                   np.asarray(m.tri_verts, dtype=np.int64))


def polygon_inertia_mm4(diameter_mm, segments):
    """Second moment of area of the regular n-gon inscribed in the circle (about a diameter
    through two vertices or two edge midpoints: the n-gon's I is isotropic)."""
    r = diameter_mm / 2
    a = 2 * np.pi / segments
    return segments * r ** 4 * np.sin(a) * (2 + np.cos(a)) / 24


def judge_rod(diameter_mm, mesh_size_mm, segments=48):
    """(raw peak, judged) MPa of the rod under a tip shear FORCE_N, wall back face clamped."""
    tm = tetmesh.tetrahedralize(rod_in_wall(diameter_mm, segments), mesh_size_mm)
    nodes, b = tm.nodes, tm.boundary
    c, n = boundary_face_geometry(nodes, b)
    fixed = np.unique(b[c[:, 0] < -WALL_MM[0] + 1e-6])
    end = b[(c[:, 0] > ROD_LENGTH_MM - 1e-6) & (n[:, 0] > 0.99)]
    r = diameter_mm / 2
    area = diameter_mm ** 2 if segments == 4 else segments / 2 * r * r * np.sin(2 * np.pi
                                                                               / segments)
    mat = fem.Material(E=2000.0, nu=0.35, density=1000.0, yield_strength=40.0)
    sol = fem.Model(nodes, tm.tets, mat).solve_many(
        [fem.LoadCase(fixed=fixed, face_tractions=(end, np.array([0.0, 0.0, -FORCE_N / area])))])[0]
    j = judged_stress.judge(judged_stress.BoundaryGeometry(nodes, b), sol, fem.von_mises,
                            clamped=fixed)
    return j


def beam_root_stress_mpa(diameter_mm, segments=48):
    """M·c/I at the root section: M = F·L, c the outermost fibre (a vertex of the n-gon; the
    top face of the square, I = a⁴/12)."""
    inertia = diameter_mm ** 4 / 12 if segments == 4 else polygon_inertia_mm4(diameter_mm,
                                                                              segments)
    return FORCE_N * ROD_LENGTH_MM * (diameter_mm / 2) / inertia


#: (diameter or side mm, sides, base mesh size mm, size factors): round (48-gon) and square rods
#: of two thicknesses; the 6 mm round rod at one coarse size only (the costliest mesh). The
#: round rods stop at x1.2: at x1.4 the TetGen cascade (cdc6577) returns ~840 tets for the
#: 10 mm rod, one element through it, where no hot spot can be read (the judgement then falls
#: back to the recovered peak, 0.50 x M·c/I, as the raw field is: 0.56 x)
RODS = ((10.0, 48, 4.2, (0.7, 1.0, 1.2)), (6.0, 48, 3.0, (1.2,)),
        (10.0, 4, 4.2, (0.7, 1.0, 1.4)), (6.0, 4, 3.0, (0.7, 1.0, 1.4)))


@pytest.mark.slow
def test_rod_root_judged_stress_is_beam_theory_and_mesh_independent():
    """Round and square rods of 10 and 6 mm: judged within 10 % of M·c/I at every size and within
    10 % of each other over the sizes, while the raw peak grows with refinement. The square rod's
    hot spot lies where its convex edges meet the wall, where the ball thickness collapses: its
    reading distance comes from the section's thickness (``section_thickness``)."""
    rows = []
    for d_mm, sides, h0, factors in RODS:
        beam = beam_root_stress_mpa(d_mm, sides)
        for f in factors:
            j = judge_rod(d_mm, h0 * f, sides)
            rows.append((d_mm, sides, f, j.raw_mpa, j.judged_mpa, beam, j))
            print(f"rod d={d_mm} mm {sides} sides h={h0 * f:.2f} mm: raw {j.raw_mpa:.3f} judged "
                  f"{j.judged_mpa:.3f} beam {beam:.3f} MPa ({j.method}, t {j.thickness_mm} mm)")
    for d_mm, sides, f, _raw, judged, beam, j in rows:
        assert j.method == "hot_spot"
        assert abs(judged / beam - 1.0) < 0.10, (d_mm, sides, f, judged, beam)
        assert abs(j.thickness_mm / d_mm - 1.0) < 0.10, (d_mm, sides, f, j.thickness_mm)
        assert j.raisers and j.raisers[0].kind == "corner"
        assert abs(j.raisers[0].location_mm[0]) < 1e-6  # the root, x = 0
    for d_mm, sides, _, _ in RODS:
        same = [r for r in rows if r[:2] == (d_mm, sides)]
        judged = [r[4] for r in same]
        assert max(judged) / min(judged) < 1.10, (d_mm, sides, judged)
        if len(same) == 3:  # the raw peak grows with refinement: the root is singular
            raw = [r[3] for r in same]
            assert raw[0] > raw[1] > raw[2], (d_mm, sides, raw)
            assert raw[0] > 1.2 * judged[0]


@pytest.mark.slow
def test_weak_figure_verdict_and_judged_stress_at_three_mesh_sizes():
    from stressrelief.core import analysis, examples

    surf = examples.weak_figure(max_edge_mm=4.5)  # the demo's figure and options
    out = []
    for h in (10.0, 7.0, 14.0):
        r = analysis.analyze(surf, analysis.AnalysisOptions(
            material="PLA", orientations=1, grips=2, mesh_size_mm=h, stress_judgement="hot_spot",
            finger_support="rigid"))  # as measured (the clamp rims are then singular too)
        raw = max(c.raw_max_von_mises_mpa for c in r.cases)
        js = r.to_json()
        assert js["stress_judgement"] == "hot_spot"
        for c in js["load_cases"]:
            assert c["judgement"]["raw_mpa"] == pytest.approx(c["raw_max_von_mises_mpa"])
            assert c["judgement"]["judged_mpa"] == pytest.approx(c["max_von_mises_mpa"])
        print(f"weak figure h={h}: printable {r.printable}, raw {raw:.3f}, judged "
              f"{r.max_von_mises_mpa:.3f} MPa")
        out.append((r.printable, r.max_von_mises_mpa, raw))
    assert len({p for p, _, _ in out}) == 1
    judged = [j for _, j, _ in out]
    assert max(judged) / min(judged) < 1.10
    # beam theory at the neck's head end: the body (50x40x40 mm, PLA) hangs 25 + 25 mm away
    w_n = 50 * 40 * 40 * 1e-9 * 1240.0 * 9.81
    sigma = 32 * w_n * 50.0 / (np.pi * 3.0 ** 3)
    assert all(abs(j / sigma - 1.0) < 0.15 for j in judged), (judged, sigma)


def test_section_thickness_does_not_collapse_on_a_square_bars_edges():
    """The ball thickness of a 6 mm square bar is 6 − 2|y| across a face and tends to nothing at
    its edges (the estimate reads ~3.6 mm there); the section thickness is the bar's 6 mm
    everywhere on its sides, and the 12 mm block on its end does not leak into it (the ray
    across caps it)."""
    import manifold3d as m3d

    bar = m3d.Manifold.cube([40.0, 6.0, 6.0], True).translate([20.0, 0.0, 0.0])
    block = m3d.Manifold.cube([12.0, 30.0, 30.0], True).translate([-6.0, 0.0, 0.0])
    m = (bar + block).to_mesh()
    surf = Surface(np.asarray(m.vert_properties[:, :3], dtype=np.float64),
                   np.asarray(m.tri_verts, dtype=np.int64))
    tm = tetmesh.tetrahedralize(surf, 2.0)
    g = judged_stress.BoundaryGeometry(tm.nodes, tm.boundary)
    pos = g.nodes[g.ids]
    side = (pos[:, 0] > 8.0) & (pos[:, 0] < 32.0)             # the bar, off both ends
    edge = side & (np.abs(np.abs(pos[:, 1]) - 3.0) < 1e-6) & (np.abs(np.abs(pos[:, 2]) - 3.0)
                                                                < 1e-6)
    assert edge.sum() >= 8
    assert np.median(g.thickness_mm[edge]) < 0.8 * 6.0         # the ball shrinks there
    sec = np.array([g.section_thickness(i) for i in np.nonzero(side)[0][::7]])
    np.testing.assert_allclose(sec, 6.0, rtol=0.10)
    assert all(g.section_thickness(i) == pytest.approx(6.0, rel=0.10)
               for i in np.nonzero(edge)[0][:8])
    face = (pos[:, 0] < -11.9) & (np.abs(pos[:, 1]) < 10) & (np.abs(pos[:, 2]) < 10)
    assert g.section_thickness(np.nonzero(face)[0][0]) == pytest.approx(12.0, rel=0.10)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_sharp_edge_is_read_on_its_thinner_member_even_without_its_nodes(seed):
    """A stem meeting a ball (tests/core/test_hollow.py's family, h 6 mm) has surface nodes
    only at its ends and middle: no stem node lies one to three elements off the junction, so
    the member thickness from nearby nodes was the ball's (23.05 mm on seed 1) and the hot spot
    read the ball. Each sharp edge's two faces bound its two members: the thinner, the wall
    across the stem's face, is the stem's diameter at every edge of the junction and of the
    root, within 10 % (its 24-gon's flat-to-flat 2r·cos(7.5°) to 2r)."""
    from test_hollow import _ball_family, ball_on_stem

    shape = _ball_family(seed)
    surf, centre, base_top = ball_on_stem(**shape)
    tm = tetmesh.tetrahedralize(surf, 6.0)
    g = judged_stress.BoundaryGeometry(tm.nodes, tm.boundary)
    mid = g.nodes[g.edge_nodes].mean(axis=1)
    at_ball = np.linalg.norm(mid - centre, axis=1) < shape["ball_r"] + 1.0
    at_root = np.abs(mid[:, 2] - base_top) < 1e-6
    assert at_ball.sum() >= 12 and at_root.sum() >= 12
    d = 2.0 * shape["stem_r"]
    t = np.array([g.edge_member_thickness(k) for k in np.flatnonzero(at_ball | at_root)])
    assert np.all(t > 0.9 * d * np.cos(np.pi / 24)) and np.all(t < 1.1 * d), (t.min(), t.max(), d)
    # and the judgement of the standing part reads no hot spot there on the ball
    from stressrelief.core import analysis

    opts = analysis.AnalysisOptions(material="SLA resin", orientations=1, grips=0,
                                    mesh_size_mm=6.0, stress_judgement="hot_spot")
    (case,) = analysis.analyze(surf, opts).cases
    near = [r for r in case.stress_raisers
            if np.linalg.norm(r.location_mm - centre) < shape["ball_r"] + 1.0]
    assert all(r.thickness_mm < 1.1 * d for r in near), [r.thickness_mm for r in near]
