# SPDX-License-Identifier: LGPL-2.1-or-later
"""Tetrahedralization: exact volume, positive Jacobians, shared midpoints, writers, sampling."""

import re

import numpy as np
import pytest
import trimesh
from conftest import box, shared_model

from stressrelief.core import surface, tetmesh
from stressrelief.core.errors import InputError


@pytest.fixture(scope="module")
def sphere_mesh():
    ico = trimesh.creation.icosphere(3, radius=20.0)
    surf = surface.validate(ico.vertices, ico.faces)
    return surf, tetmesh.tetrahedralize(surf, mesh_size_mm=5.0)


@pytest.fixture(scope="module")
def box_mesh():
    surf = surface.validate(*box((30.0, 20.0, 10.0)))
    return surf, tetmesh.tetrahedralize(surf, mesh_size_mm=4.0)


def test_volume_equals_surface_volume(sphere_mesh, box_mesh):
    for _surf, tm in (sphere_mesh, box_mesh):
        # the meshed (analysis) surface, simplified or not, is matched to round-off
        assert tm.volume_mm3() == pytest.approx(tm.surface.volume_mm3, rel=1e-6)
    assert box_mesh[1].volume_mm3() == pytest.approx(6000.0, rel=1e-9)
    surf = sphere_mesh[0]
    exact = tetmesh.tetrahedralize(surf, mesh_size_mm=5.0, simplify=False)
    assert exact.surface is surf
    assert exact.volume_mm3() == pytest.approx(surf.volume_mm3, rel=1e-6)


def test_contract_shapes(box_mesh):
    _, tm = box_mesh
    assert tm.tets.shape[1] == 10 and tm.tets.dtype == np.int64
    assert tm.boundary.shape[1] == 6 and tm.nodes.shape[1] == 3
    assert tm.tets[:, :4].max() < tm.n_corners <= tm.tets[:, 4:].min()
    s = tm.summary()
    for key in ("nodes", "tets", "order", "volume_mm3", "min_dihedral_deg", "max_radius_edge",
                "backend", "timings_s"):
        assert key in s
    assert s["order"] == 2 and s["backend"] == "tetgen" and s["tets"] == len(tm.tets)
    assert 0 < s["min_dihedral_deg"] < 70.6 and s["max_radius_edge"] >= np.sqrt(6) / 4


def test_jacobians_positive_at_all_quadrature_points(sphere_mesh):
    _, tm = sphere_mesh
    pts = np.vstack([tetmesh.GAUSS4, tetmesh.CORNERS, tetmesh.DEG3_POINTS])
    det = tetmesh.jacobian_determinants(tm.nodes, tm.tets, pts)
    assert det.min() > 0
    # straight-sided tets: det J = 6 × corner volume everywhere
    x = tm.nodes[tm.tets[:, :4]]
    vol6 = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    np.testing.assert_allclose(det, np.repeat(vol6[:, None], len(pts), axis=1), rtol=1e-9)


def test_inverted_element_is_rejected():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    n10, t10 = tetmesh.quadratic_from_linear(nodes, np.array([[0, 1, 2, 3]]))
    n10[t10[0, 9]] = [2.0, 2.0, -3.0]  # drag the 23 midpoint far out: folds the element
    with pytest.raises(InputError) as err:
        tetmesh.check_jacobians(n10, t10)
    assert err.value.defect == "inverted_tets"


def test_midpoints_shared_and_exact(sphere_mesh):
    _, tm = sphere_mesh
    edges = np.sort(tm.tets[:, tetmesh.TET10_EDGES].reshape(-1, 2), axis=1)
    mids = tm.tets[:, 4:].reshape(-1)
    uniq_edges = np.unique(edges, axis=0)
    # one midpoint node per unique edge, and every tet on an edge uses the same node
    assert len(np.unique(mids)) == len(uniq_edges) == len(tm.nodes) - tm.n_corners
    pair = np.unique(np.column_stack([edges, mids]), axis=0)
    assert len(pair) == len(uniq_edges)
    expected = 0.5 * (tm.nodes[edges[:, 0]] + tm.nodes[edges[:, 1]])
    np.testing.assert_allclose(tm.nodes[mids], expected, atol=1e-12)


def test_boundary_is_the_surface(box_mesh):
    surf, tm = box_mesh
    tri = tm.nodes[tm.boundary[:, :3]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.sum() == pytest.approx(surf.area_mm2, rel=1e-9)
    # outward: divergence theorem over the boundary gives +volume
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert vol == pytest.approx(6000.0, rel=1e-9)


def test_mesh_size_controls_count():
    surf = surface.validate(*box((20.0, 20.0, 20.0)))
    coarse = tetmesh.tetrahedralize(surf, mesh_size_mm=8.0)
    fine = tetmesh.tetrahedralize(surf, mesh_size_mm=4.0)
    assert len(fine.tets) > 4 * len(coarse.tets)
    with pytest.raises(InputError):
        tetmesh.tetrahedralize(surf, mesh_size_mm=-1.0)
    with pytest.raises(InputError):
        tetmesh.tetrahedralize(surf, mesh_size_mm=5.0, backend="gmsh")


def test_snap_moves_boundary_midpoints_onto_sphere():
    ico = trimesh.creation.icosphere(2, radius=20.0)
    surf = surface.validate(ico.vertices, ico.faces)

    def snap(p):
        return p * (20.0 / np.linalg.norm(p, axis=1, keepdims=True))

    flat = tetmesh.tetrahedralize(surf, mesh_size_mm=8.0)
    curved = tetmesh.tetrahedralize(surf, mesh_size_mm=8.0, snap=snap)
    mids = np.unique(curved.boundary[:, 3:])
    on_sphere = np.isclose(np.linalg.norm(curved.nodes[mids], axis=1), 20.0, rtol=1e-12)
    straight = np.all(np.isclose(curved.nodes[mids], flat.nodes[mids]), axis=1)
    assert np.all(on_sphere | straight) and on_sphere.mean() > 0.6  # reverted only if inverting
    assert tetmesh.jacobian_determinants(curved.nodes, curved.tets, tetmesh.GAUSS4).min() > 0
    exact = 4 / 3 * np.pi * 20.0**3
    assert abs(curved.volume_mm3() - exact) < 0.5 * abs(flat.volume_mm3() - exact)


def test_default_mesh_size_budget():
    ico = trimesh.creation.icosphere(3, radius=30.0)
    surf = surface.validate(ico.vertices, ico.faces)
    h = tetmesh.default_mesh_size(surf)
    tm = tetmesh.tetrahedralize(surf)
    lo, hi = tetmesh.DOFS_BUDGET
    assert (lo, hi) == (100_000, 300_000)
    assert lo <= tm.summary()["dofs"] <= hi
    # a smooth sphere has fewer tets per volume bound than the median model: one correction
    assert tm.timings_s["sizing_rounds"] == 2 and tm.mesh_size_mm < h


@pytest.mark.parametrize("tets_per_maxvol", [60.0, 0.8])
def test_sizing_rounds_correct_a_wrong_first_guess(monkeypatch, tets_per_maxvol):
    # a first guess 20x too few dofs (60) or 3.5x too many (0.8) is measured and corrected
    ico = trimesh.creation.icosphere(3, radius=30.0)
    surf = surface.validate(ico.vertices, ico.faces)
    monkeypatch.setattr(tetmesh, "TETS_PER_MAXVOL", tets_per_maxvol)
    h0 = tetmesh.default_mesh_size(surf)
    tm = tetmesh.tetrahedralize(surf)
    lo, hi = tetmesh.DOFS_BUDGET
    assert lo <= tm.summary()["dofs"] <= hi
    # 4 rounds when the guess is too coarse: the sphere's 1,280 faces are kept (surface.
    # KEEP_FACES), so at coarse sizes the count follows the surface more than the size
    assert 2 <= tm.timings_s["sizing_rounds"] <= 4
    assert (tm.mesh_size_mm < h0) == (tets_per_maxvol > 5.3)
    # a given size is used as it is, in one round
    fixed = tetmesh.tetrahedralize(surf, mesh_size_mm=h0)
    assert fixed.mesh_size_mm == h0 and "sizing_rounds" not in fixed.timings_s


def test_next_mesh_size_follows_the_measured_exponent():
    target = tetmesh.DEFAULT_TARGET_DOFS
    # first step assumes dofs ∝ h^-3: exact for a volume-driven count
    h1 = tetmesh.next_mesh_size([2.0], [8 * target])
    assert h1 == pytest.approx(4.0)
    # afterwards the exponent is measured: dofs = C h^-2 is hit in one secant step
    c = target * 3.0**2
    sizes = [1.0, 2.0]
    h = tetmesh.next_mesh_size(sizes, [c / s**2 for s in sizes])
    assert h == pytest.approx(3.0)
    # a count that does not fall with h (noise) is clamped to p = 1.5, not a wild jump
    assert tetmesh.next_mesh_size([1.0, 2.0], [4 * target, 4 * target]) == pytest.approx(
        2.0 * 4 ** (1 / 1.5))


def test_quadratic_dofs_counts_the_tet10_nodes(sphere_mesh):
    _, tm = sphere_mesh
    assert tetmesh.quadratic_dofs(tm.tets[:, :4]) == 3 * len(tm.nodes)


def test_boundary_dofs_count_the_tet10_boundary_nodes(sphere_mesh, box_mesh):
    # the sizing's floor for a variant that adds points on the surface: no mesh with this
    # boundary has fewer quadratic dofs than its boundary's corners and edge midpoints
    for _, tm in (sphere_mesh, box_mesh):
        assert tetmesh.boundary_dofs(tm.tets[:, :4]) == 3 * len(np.unique(tm.boundary))
        assert tetmesh.boundary_dofs(tm.tets[:, :4]) < tetmesh.quadratic_dofs(tm.tets[:, :4])


def _needle_sphere():
    """Icosphere with one edge split 1e-4 of its length from an end: two needle triangles."""
    ico = trimesh.creation.icosphere(2, radius=20.0)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    a, b = f[0, 0], f[0, 1]
    other = [k for k in range(1, len(f)) if {a, b} <= set(f[k])][0]
    p = len(v)
    v = np.vstack([v, v[a] + 1e-4 * (v[b] - v[a])])
    new = []
    for k in (0, other):
        tri = list(f[k])
        i = tri.index(a)
        tri = tri[i:] + tri[:i]  # starts at a
        if tri[1] == b:
            new += [[a, p, tri[2]], [p, b, tri[2]]]
        else:
            new += [[a, tri[1], p], [tri[1], b, p]]
    f = np.vstack([np.delete(f, [0, other], axis=0), new])
    return surface.validate(v, f)


def test_cascade_picks_the_switches_by_input():
    block = surface.validate(*box((30.0, 20.0, 10.0)))
    assert tetmesh.coplanar_edge_fraction(block) == pytest.approx(1 / 3)  # the face diagonals
    sphere = surface.validate(*_ico_arrays())
    assert tetmesh.coplanar_edge_fraction(sphere) < 0.05
    needles = _needle_sphere()
    assert tetmesh.smallest_triangle_angle(needles) < 0.01
    assert tetmesh.smallest_triangle_angle(sphere) > 30.0
    sw = {name: tetmesh.tetrahedralize(s, mesh_size_mm=5.0, simplify=False).switches
          for name, s in (("box", block), ("sphere", sphere), ("needles", needles))}
    assert "M" not in sw["box"] and "Y" not in sw["box"]  # CAD-like: facets merged
    assert "M" in sw["sphere"] and "Y" not in sw["sphere"]  # curved: every triangle kept
    assert "Y" in sw["needles"]  # needles: no boundary Steiner points, tried first
    tm = tetmesh.tetrahedralize(needles, mesh_size_mm=5.0, simplify=False)
    assert tm.volume_mm3() == pytest.approx(needles.volume_mm3, rel=1e-9)


def _weak_figure():
    from stressrelief.core import examples

    return examples.weak_figure(max_edge_mm=4.5)  # the demo's: CAD fans with 0.03° slivers


def test_cascade_order_follows_the_surface_measures():
    """merged first where flat faces are fans (box, weak figure), then MY; on curved input M
    first, MY first on needles, merged last; only MY when the surface must be kept."""
    block = surface.validate(*box((30.0, 20.0, 10.0)))
    sphere = surface.validate(*_ico_arrays())
    assert tetmesh.cascade_order(block) == ["merged", "MY", "M"]
    assert tetmesh.cascade_order(sphere) == ["M", "MY", "merged"]
    assert tetmesh.cascade_order(_needle_sphere()) == ["MY", "M", "merged"]
    assert tetmesh.cascade_order(_weak_figure()) == ["merged", "MY", "M"]
    assert tetmesh.cascade_order(sphere, preserve_surface=True) == ["MY"]
    with tetmesh.tetgen_isolated(surface_first=True):
        assert tetmesh.cascade_order(_weak_figure()) == ["MY", "merged", "M"]
        assert tetmesh.cascade_order(block) == ["merged", "MY", "M"]


def test_a_runaway_variant_stops_at_its_steiner_budget(monkeypatch):
    """M on the weak figure's sliver fans refines without end (> 400k points and > 60 s
    measured without a budget); with the budget it stops there, is abandoned, and the next
    variant meshes the figure. The budget is work (points), so this holds at any load."""
    fig = _weak_figure()
    monkeypatch.setattr(tetmesh, "cascade_order", lambda surf, keep=False: ["M", "MY"])
    tm = tetmesh.tetrahedralize(fig, mesh_size_mm=10.0, simplify=False)
    budget = tetmesh.steiner_budget(fig, 10.0)
    first, second = tm.tetgen_tries
    assert first["variant"] == "M" and first["outcome"] == "over_budget"
    assert first["probe"]  # found by the probe without mesh improvement: not run in full
    # the probe's count is checked; it may pass the budget by a few points
    assert budget <= first["steiner"] <= 1.05 * budget
    assert second["variant"] == "MY" and second["outcome"] == "ok"
    assert second["steiner"] < 0.1 * budget and "Y" in tm.switches
    assert tm.volume_mm3() == pytest.approx(fig.volume_mm3, rel=1e-9)


def test_a_try_in_a_child_stops_at_its_time_budget(monkeypatch):
    """In a child process (the correction loop's candidates) a try also has a time budget: the
    child is killed (here M without a Steiner budget, which runs > 60 s), and in the cascade
    the next variant is tried."""
    from stressrelief.core import tetgen_process

    fig = _weak_figure()
    sw = tetmesh.tetgen_switches(10.0, merge_coplanar=False)
    with pytest.raises(tetgen_process.TetGenOverBudget, match="time budget of 1 s") as err:
        tetmesh._tetgen_tets(fig.vertices, fig.faces, sw, in_child=True, timeout_s=1.0)
    assert 1.0 <= err.value.seconds < 10.0
    # the cascade's side: a try killed on time is abandoned like one over its Steiner budget
    real = tetmesh._tetgen_tets

    def slow_m(v, f, switches, holes=(), in_child=None, timeout_s=None):
        if "M" in switches and "Y" not in switches:
            raise tetgen_process.TetGenOverBudget("over", seconds=timeout_s)
        return real(v, f, switches, holes, in_child, timeout_s)
    monkeypatch.setattr(tetmesh, "_tetgen_tets", slow_m)
    monkeypatch.setattr(tetmesh, "cascade_order", lambda surf, keep=False: ["M", "MY"])
    tm = tetmesh.tetrahedralize(fig, mesh_size_mm=10.0, simplify=False)
    assert [(t["variant"], t["outcome"]) for t in tm.tetgen_tries] == [("M", "over_budget"),
                                                                       ("MY", "ok")]


def test_weak_figure_meshes_merged_in_one_try():
    fig = _weak_figure()
    tm = tetmesh.tetrahedralize(fig, mesh_size_mm=10.0, simplify=False)
    assert [t["outcome"] for t in tm.tetgen_tries] == ["ok"]
    assert tm.tetgen_tries[0]["variant"] == "merged" and "M" not in tm.switches
    assert tm.tetgen_tries[0]["steiner"] < tetmesh.steiner_budget(fig, 10.0)
    assert tm.quality()["min_dihedral_deg"] > 1.0  # merged: no surface slivers in the tets
    assert tm.volume_mm3() == pytest.approx(fig.volume_mm3, rel=1e-6)


def _ico_arrays():
    ico = trimesh.creation.icosphere(2, radius=20.0)
    return ico.vertices, ico.faces


def _model(name):
    return shared_model(name)


def test_bunny_default_mesh_in_budget_and_y_first():
    # the bunny's analysis surface has needle triangles; TetGen spent 32 s in two failing
    # tries before Y, now Y is the first try
    tm = tetmesh.tetrahedralize(_model("bunny"))
    lo, hi = tetmesh.DOFS_BUDGET
    assert lo <= tm.summary()["dofs"] <= hi
    assert "Y" in tm.switches and tm.timings_s["tetgen"] < 5.0
    assert tm.volume_mm3() == pytest.approx(tm.surface.volume_mm3, rel=1e-6)


def test_plane_thin_wings_land_in_budget():
    # the plane (17,456 faces) is meshed as it is (surface.KEEP_FACES): in the budget in one or
    # two rounds, without the slivers its decimated surface gave (min dihedral 0.1°; the
    # decimated wings also made TetGen's count ignore the size and needed Y and 3+ rounds)
    plane = _model("plane")
    tm = tetmesh.tetrahedralize(plane)
    lo, hi = tetmesh.DOFS_BUDGET
    summary = tm.summary()
    assert lo <= summary["dofs"] <= hi
    assert tm.timings_s["sizing_rounds"] <= 2 and len(tm.surface.faces) == len(plane.faces)
    assert summary["min_dihedral_deg"] > 1.0
    assert tm.volume_mm3() == pytest.approx(tm.surface.volume_mm3, rel=1e-6)


def test_sample_nodal_reproduces_quadratic_field(sphere_mesh):
    _, tm = sphere_mesh
    f = lambda p: 1.0 + 0.1 * p[:, 0] + 0.01 * p[:, 1] * p[:, 2]  # noqa: E731
    pts = tm.nodes[tm.boundary[:, :3]].mean(axis=1)  # face centres, on the mesh surface
    got = tetmesh.sample_nodal(tm, f(tm.nodes), pts)
    np.testing.assert_allclose(got, f(pts), rtol=1e-9, atol=1e-9)
    two = tetmesh.sample_nodal(tm, np.column_stack([f(tm.nodes), 2 * f(tm.nodes)]), pts)
    np.testing.assert_allclose(two[:, 1], 2 * f(pts), rtol=1e-9)


def test_write_msh_and_vtu(tmp_path, box_mesh):
    _, tm = box_mesh
    vm = np.linalg.norm(tm.nodes, axis=1)
    p = tetmesh.write(tmp_path / "m.msh", tm, point_data={"von_mises_MPa": vm})
    text = open(p).read()
    blocks = dict(re.findall(r"\$(Nodes|Elements)\n(\d+)\n", text))
    assert int(blocks["Nodes"]) == len(tm.nodes) and int(blocks["Elements"]) == len(tm.tets)
    el = text.split("$Elements\n")[1].split("$EndElements")[0].strip().split("\n")[1:]
    rows = np.array([list(map(int, r.split())) for r in el])
    assert np.all(rows[:, 1] == 11) and rows.shape[1] == 5 + 10
    conn = rows[:, 5:] - 1
    # Gmsh order: corners, then 01, 12, 20, 03, 23, 13
    np.testing.assert_array_equal(conn[:, 8], tm.tets[:, 9])
    np.testing.assert_array_equal(conn[:, 9], tm.tets[:, 8])
    node_lines = text.split("$Nodes\n")[1].split("$EndNodes")[0].strip().split("\n")[1:]
    xyz = np.array([list(map(float, r.split()[1:])) for r in node_lines])
    np.testing.assert_allclose(xyz, tm.nodes, rtol=1e-11, atol=1e-11)
    assert "$NodeData" in text and '"von_mises_MPa"' in text

    v = tetmesh.write(tmp_path / "m.vtu", tm, point_data={"von_mises_MPa": vm})
    head = open(v).read()
    m = re.search(r'NumberOfPoints="(\d+)" NumberOfCells="(\d+)"', head)
    assert (int(m.group(1)), int(m.group(2))) == (len(tm.nodes), len(tm.tets))
    i = tetmesh.write(tmp_path / "m.inp", tm)
    assert "C3D10" in open(i).read()
    with pytest.raises(InputError):
        tetmesh.write(tmp_path / "m.obj", tm)


def test_ftetwild_backend_box():
    surf = surface.validate(*box((20.0, 20.0, 20.0)))
    tm = tetmesh.tetrahedralize(surf, mesh_size_mm=6.0, backend="ftetwild")
    assert tm.backend == "ftetwild"
    assert tm.volume_mm3() == pytest.approx(8000.0, rel=2e-2)  # envelope, not exact
    assert tetmesh.jacobian_determinants(tm.nodes, tm.tets, tetmesh.GAUSS4).min() > 0


def test_tetgen_in_a_child_process_is_the_same_and_a_crash_is_one_error(monkeypatch):
    """The correction loop meshes its candidates with TetGen in a child (tetgen_isolated): the
    same tets as in-process; a child killed by SIGSEGV is an InputError, this process lives."""
    from stressrelief.core import tetgen_process

    surf = surface.validate(*box((20.0, 10.0, 8.0)))
    here = tetmesh._tetgen_tets(surf.vertices, surf.faces, "pq1.5/12a5Q", in_child=False)
    with tetmesh.tetgen_isolated():
        assert tetmesh.TETGEN_IN_CHILD
        child = tetmesh._tetgen_tets(surf.vertices, surf.faces, "pq1.5/12a5Q")
    assert not tetmesh.TETGEN_IN_CHILD
    np.testing.assert_array_equal(here[1], child[1])
    np.testing.assert_array_equal(here[0], child[0])
    monkeypatch.setattr(tetgen_process, "_CHILD_CODE",
                        "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n")
    with pytest.raises(InputError, match="TetGen crashed on this surface \\(killed by signal 11"):
        tetmesh._tetgen_tets(surf.vertices, surf.faces, "pq1.5/12a5Q", in_child=True)


def test_a_mesh_with_a_flat_tet_is_a_failed_try(monkeypatch):
    """A tet flat to round-off, which the Jacobian check refuses, makes its try a failed one;
    the cascade takes the next variant (in a child) instead of failing. Whether TetGen makes
    such a tet depends on the machine's round-off (family seed 15's merged try made one, 6 V / L³
    = 2.7e-15, on one CPU and none on another), so the flat tet is put into merged's output:
    a tet on three corners of a real one and their centroid."""
    from stressrelief.core import weak_figures

    fig = weak_figures.weak_figure(15).surface
    real = tetmesh._tetgen_tets

    def merged_with_a_flat_tet(v, f, switches, holes=(), in_child=None, timeout_s=None):
        nodes, tets4 = real(v, f, switches, holes, in_child, timeout_s)
        if "M" in switches or "Y" in switches:  # only the merged variant
            return nodes, tets4
        a, b, c = tets4[0, :3]
        nodes = np.vstack([nodes, nodes[[a, b, c]].mean(axis=0)])
        return nodes, np.vstack([tets4, [a, b, c, len(nodes) - 1]])

    monkeypatch.setattr(tetmesh, "_tetgen_tets", merged_with_a_flat_tet)
    tm = tetmesh.tetrahedralize(fig, mesh_size_mm=10.0)
    assert tetmesh.cascade_order(tm.surface)[0] == "merged"
    assert [(t["variant"], t["outcome"]) for t in tm.tetgen_tries] == [("merged", "flat_tets"),
                                                                       ("MY", "ok")]
    assert tm.volume_mm3() == pytest.approx(tm.surface.volume_mm3, rel=1e-6)
    assert tetmesh.check_jacobians(tm.nodes, tm.tets) > 0
