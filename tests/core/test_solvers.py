# SPDX-License-Identifier: LGPL-2.1-or-later
"""Solver back-ends agree; factor reuse across load cases is exact; missing packages fall back."""

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from stressrelief.core import fem, solvers, structured, tetmesh
from stressrelief.core.errors import InputError


@pytest.fixture(scope="module")
def block():
    nodes, tets = structured.box_tet10((30.0, 10.0, 8.0), (9, 3, 3))
    model = fem.Model(nodes, tets, fem.Material(E=3000.0, nu=0.35, density=1200.0))
    faces = tetmesh.boundary_tri6(tets)
    return model, faces


def _cases(model, faces):
    """Load cases with different but overlapping fixed sets (like grips and rest)."""
    x = model.nodes
    bottom = np.flatnonzero(x[:, 2] < 1e-9)
    left = np.flatnonzero(x[:, 0] < 1e-9)
    pad_a = np.flatnonzero((x[:, 0] < 1e-9) & (x[:, 2] > 4.0))
    pad_b = np.flatnonzero((x[:, 0] > 30 - 1e-9) & (x[:, 2] > 4.0))
    top = faces[np.all(model.nodes[faces][:, :, 2] > 8 - 1e-9, axis=1)]
    g = (0.0, 0.0, -9.81)
    rng = np.random.default_rng(0)
    nf = rng.normal(size=(len(x), 3)) * 0.01
    return [fem.LoadCase(bottom, g, name="rest"),
            fem.LoadCase(np.union1d(pad_a, pad_b), g, name="grip gravity"),
            fem.LoadCase(pad_a, g, face_tractions=(top, (0.0, 0.01, -0.02)), name="grip press"),
            fem.LoadCase(pad_b, g, nodal_forces=nf, name="grip press b"),
            fem.LoadCase(left, g, name="left"),
            fem.LoadCase(bottom, (9.81, 0.0, 0.0), name="rest sideways")]


def test_backends_agree(block, monkeypatch):
    model, faces = block
    monkeypatch.setattr(solvers.factorization, "SUPERLU_MAX_DOFS", 0)  # cg iterates here too
    fixed = np.flatnonzero(model.nodes[:, 0] < 1e-9)
    free = np.repeat(~np.isin(np.arange(len(model.nodes)), fixed), 3)
    K = model.K[free][:, free]
    b = model.body_force((0, 0, -9.81)).ravel()[free]
    nns = solvers.rigid_body_modes(model.nodes)[free]
    assert set(solvers.available_backends()) == {"cholmod", "pyamg", "cg", "scipy"}
    xs = {name: solvers.factorize(K, name, near_nullspace=nns).solve(b)
          for name in solvers.BACKENDS}
    ref = xs["scipy"]
    for name, x in xs.items():
        assert np.abs(x - ref).max() < 1e-8 * np.abs(ref).max(), name
    # (n, k) right-hand sides
    B = np.column_stack([b, 2 * b])
    X = solvers.factorize(K, "cholmod").solve(B)
    np.testing.assert_allclose(X[:, 1], 2 * xs["cholmod"], rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("trailing", [True, False], ids=["trailing-block", "dense-solves"])
def test_solve_many_reuse_equals_direct_solves(block, trailing, monkeypatch):
    model, faces = block
    cases = _cases(model, faces)
    if not trailing:  # without the ctypes binding: Schur complement by back-substitutions
        monkeypatch.setenv("STRESSRELIEF_NO_CHOLMOD_C", "1")
    assert (solvers.cholmod_c() is not None) == trailing
    # block elimination reuse on: force the reuse path by pretending factoring is very costly.
    # With the binding: the Model's path (node blocks, one node order of the whole mesh);
    # without: a CSR K and METIS per fixed set.
    if trailing:
        order = solvers.node_order(model.blocks.graph())
        assert np.array_equal(np.sort(order), np.arange(len(model.nodes)))
        solver = solvers.MultiCaseSolver(model.blocks, "cholmod", node_order=order)
    else:
        solver = solvers.MultiCaseSolver(model.K, "cholmod")
    solver.factor_cost_hint = 1e9
    model._factors_cache = solver
    sols = model.solve_many(cases)
    # one factorization serves all five distinct fixed sets
    assert solver.n_factorizations == 1, model.last_solver_choice
    assert sum(c.startswith("shared") for c in model.last_solver_choice) == 4
    via = "Ω" if trailing else "solves"
    assert all(via in c for c in model.last_solver_choice[1:]), model.last_solver_choice
    for case, sol in zip(cases, sols):
        direct = fem.Model(model.nodes, model.tets, model.material, backend="scipy").solve(
            case.fixed, case.gravity, case.nodal_forces, case.face_tractions)
        ref = direct.displacement
        assert np.abs(sol.displacement - ref).max() < 1e-8 * np.abs(ref).max(), case.name
        assert np.abs(sol.reaction - direct.reaction).max() < 1e-8 * np.abs(direct.reaction).max()
        # equilibrium: supports balance the applied load
        assert np.abs(sol.reaction + sol.applied_force).max() < 1e-9 * np.abs(
            sol.applied_force).max()
        assert np.all(sol.displacement[case.fixed] == 0.0)


def test_solve_many_default_choice_is_consistent(block):
    model, faces = block
    cases = _cases(model, faces)
    fresh = fem.Model(model.nodes, model.tets, model.material)
    sols = fresh.solve_many(cases)
    # identical fixed sets (rest / rest sideways) share one factorization
    assert len(fresh.last_solver_choice) == len(cases) - 1
    ref = fresh.solve(cases[2].fixed, cases[2].gravity, face_tractions=cases[2].face_tractions)
    np.testing.assert_allclose(sols[2].displacement, ref.displacement, rtol=0,
                               atol=1e-9 * np.abs(ref.displacement).max())


def test_ordered_factor_and_trailing_inverse(block):
    """A given order (free dofs only, a block kept last) solves like the plain factorization,
    and the trailing block gives exactly the Ω×Ω block of K_ff⁻¹."""
    model, _ = block
    K = model.K
    n = K.shape[0]
    fixed = np.repeat(model.nodes[:, 0] < 1e-9, 3)
    free = np.flatnonzero(~fixed)
    rng = np.random.default_rng(3)
    omega = np.sort(rng.choice(free, 40, replace=False))
    rest = rng.permutation(np.setdiff1d(free, omega))   # any order is valid, just slower
    order = np.concatenate([rest, omega])
    Kff = K[free][:, free].toarray()
    b = rng.standard_normal((len(free), 3))
    ref = np.linalg.solve(Kff, b)
    f = solvers.factorize(K, "cholmod", order=order, trailing=len(omega))
    x = f.solve(b)
    assert np.abs(x - ref).max() < 1e-9 * np.abs(ref).max()
    G = f.trailing_inverse()
    assert G is not None and G.shape == (40, 40)
    pos = np.searchsorted(free, omega)
    Gref = np.linalg.inv(Kff)[np.ix_(pos, pos)]
    assert np.abs(G - Gref).max() < 1e-9 * np.abs(Gref).max()
    f.close()
    # the other back-ends take the same order argument (as the sorted subset)
    xs = solvers.factorize(K, "scipy", order=order).solve(b)
    assert np.abs(xs - ref).max() < 1e-9 * np.abs(ref).max()
    # not positive definite through the ctypes path: a clear error, no crash
    with pytest.raises(InputError, match="not positive definite"):
        solvers.factorize(K, "cholmod", order=np.arange(n))


def test_trailing_plan_follows_cost_model(block):
    """A case shares the base's factorization iff the Schur block it adds costs less than the
    factorization it saves; Ω holds the newly fixed dofs and the free neighbours of freed ones."""
    model, faces = block
    cases = _cases(model, faces)
    masks = [np.repeat(np.isin(np.arange(len(model.nodes)), c.fixed), 3) for c in cases]
    base, other = masks[2], masks[3]
    solver = solvers.MultiCaseSolver(model.K, "cholmod")
    om = solver._omega(base, other)
    assert np.all(om[other & ~base]) and not np.any(om & base)
    freed = np.flatnonzero(base & ~other)
    nb = np.zeros(model.n_dofs, dtype=bool)
    nb[model.K[freed].indices] = True
    assert np.array_equal(om, (other & ~base) | (nb & ~base))
    n_free = model.n_dofs - int(base.sum())
    cost = solver._trailing_cost(int(om.sum()), n_free)
    assert cost > 0
    for hint, shared in ((10 * cost, True), (0.1 * cost, False)):
        solver.factor_cost_hint = hint
        omega, _, chosen, later = solver._plan_trailing(base, [(other, [3])])
        assert bool(chosen) == shared and bool(later) != shared
        assert np.array_equal(omega, om if shared else np.zeros_like(om))


def test_missing_cholmod_falls_back(monkeypatch, block):
    model, faces = block
    cases = _pad_cases(model, faces)[2:4]                # two soft-finger cases, CHOLMOD first
    ref = fem.Model(model.nodes, model.tets, model.material, backend="cholmod").solve_many(cases)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)  # import now raises ImportError
    assert solvers.available_backends() == ["pyamg", "cg", "scipy"]
    assert solvers.default_backend() == "pyamg"
    with pytest.raises(InputError, match="scikit-sparse"):
        solvers.factorize(model.K[:30, :30] + 0, "cholmod")
    monkeypatch.setitem(sys.modules, "pyamg", None)
    assert solvers.default_backend() == "cg"
    m2 = fem.Model(model.nodes, model.tets, model.material)
    assert m2.backend == "cg"
    fixed = np.flatnonzero(model.nodes[:, 0] < 1e-9)
    sol = m2.solve(fixed, gravity=(0, 0, -9.81))
    assert np.abs(sol.reaction + sol.applied_force).max() < 1e-9 * np.abs(sol.applied_force).max()
    # soft fingers without CHOLMOD: balanced CG on the iterative pinned solve, as with CHOLMOD
    m3 = fem.Model(model.nodes, model.tets, model.material)
    assert m3.backend == "cg"
    for s, r in zip(m3.solve_many(cases), ref):
        assert np.abs(s.von_mises_qp - r.von_mises_qp).max() < 1e-6 * r.von_mises_qp.max()
    assert m3.last_solver_plan[0]["route"] == "pinned factor + springs by balanced CG"


def test_unknown_backend_and_singular_matrix():
    with pytest.raises(InputError, match="Unknown solver"):
        solvers.factorize(np.eye(2), "mumps")
    import scipy.sparse as sp
    K = sp.csr_matrix(np.array([[1.0, 1.0], [1.0, 1.0]]))
    for name in ("cholmod", "scipy"):
        with pytest.raises(InputError):
            solvers.factorize(K, name).solve(np.ones(2))


def test_node_blocks_give_the_same_matrices_as_dof_level_extraction(block):
    """The block path (assembly -> NodeBlocks) gives K, its node graph and every permuted lower
    triangle exactly as the dof-level extraction from K does."""
    model, _ = block
    nb = model.blocks
    assert abs(nb.to_csr() - model.K).max() == 0.0
    G, H = model.K[::3][:, ::3], nb.graph()     # same stored pattern (values may be 0 in K)
    assert np.array_equal(G.indptr, H.indptr) and np.array_equal(G.indices, H.indices)
    rng = np.random.default_rng(5)
    nodes = rng.permutation(len(model.nodes))[: 2 * len(model.nodes) // 3]
    dofs = (3 * nodes[:, None] + np.arange(3)).ravel()
    A = nb.lower_permuted(nodes)
    B = solvers.lower_permuted(model.K, dofs)
    assert A.shape == B.shape and A.has_sorted_indices
    assert np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices)
    assert np.array_equal(A.data, B.data)
    x = rng.standard_normal((model.n_dofs, 2))
    np.testing.assert_allclose(nb.matvec(x), model.K @ x, rtol=0,
                               atol=1e-12 * abs(model.K).max() * np.abs(x).max())
    np.testing.assert_allclose(nb.matvec(x[:, 0]), model.K @ x[:, 0], rtol=0,
                               atol=1e-12 * abs(model.K).max() * np.abs(x).max())
    some = rng.choice(model.n_dofs, 40, replace=False)
    R, Kr = nb.rows(some), model.K[some]
    assert np.array_equal(R.indptr, Kr.indptr) and np.array_equal(R.indices, Kr.indices)
    assert np.array_equal(R.data, Kr.data)


def test_node_order_is_a_fill_reducing_permutation(block, monkeypatch):
    """METIS through the binding and through scikit-sparse: permutations of all nodes, both
    far below the natural order's fill (measured by CHOLMOD's flop count of the analysis)."""
    model, _ = block
    G = model.blocks.graph()
    a = solvers.node_order(G)
    monkeypatch.setenv("STRESSRELIEF_NO_CHOLMOD_C", "1")
    b = solvers.node_order(G)
    n = len(model.nodes)
    for p in (a, b):
        assert np.array_equal(np.sort(p), np.arange(n))
    cm = solvers.import_cholmod()

    def fill(p):  # nnz of L for K's pattern in order p (diagonally dominant values: SPD)
        A = model.blocks.lower_permuted(p)
        A = sp.csc_matrix((np.full(A.nnz, -1.0), A.indices, A.indptr), shape=A.shape)
        A.setdiag(float(A.shape[0]))
        return cm.cholesky(A, ordering_method="natural").L().nnz

    natural = fill(np.arange(n))
    assert fill(a) < 0.7 * natural and fill(b) < 0.7 * natural


_PLAIN_CHILD = """
import sys
sys.path = [p for p in sys.path if 'AdditionalPythonPackages' not in p]
sys.path.insert(0, sys.argv[1])
import numpy as np
from stressrelief.core import factorization, fem, structured
nodes, tets = structured.box_tet10((60.0, 15.0, 15.0), (24, 6, 6))
model = fem.Model(nodes, tets, fem.Material(E=3500.0, nu=0.36, density=1240.0))
sol = model.solve(np.flatnonzero(nodes[:, 0] < 1e-9), gravity=(0.0, 0.0, -9.81))
np.save(sys.argv[2], sol.displacement)
print(model.backend, model.n_dofs, factorization.SUPERLU_MAX_DOFS)
"""


def test_plain_python_without_scikit_sparse_warns_and_iterates(tmp_path):
    """A child python3 without FreeCAD's package folder (no scikit-sparse, no pyamg): one line
    on stderr naming the fix, SciPy aggregation CG (not SuperLU: the mesh is above its size
    limit) and the CHOLMOD displacement to 1e-6 relative (CG runs to 1e-10 residual)."""
    import os
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = tmp_path / "u.npy"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([sys.executable, "-c", _PLAIN_CHILD, root, str(out)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    backend, n_dofs, limit = run.stdout.split()
    assert backend == "cg" and int(n_dofs) > int(limit)
    lines = [ln for ln in run.stderr.splitlines() if "scikit-sparse" in ln]
    assert len(lines) == 1 and "CHOLMOD" in lines[0] and "install" in lines[0], run.stderr
    nodes, tets = structured.box_tet10((60.0, 15.0, 15.0), (24, 6, 6))
    model = fem.Model(nodes, tets, fem.Material(E=3500.0, nu=0.36, density=1240.0),
                      backend="cholmod")
    ref = model.solve(np.flatnonzero(nodes[:, 0] < 1e-9), gravity=(0.0, 0.0, -9.81))
    u = np.load(out)
    assert np.linalg.norm(u - ref.displacement) < 1e-6 * np.linalg.norm(ref.displacement)


@pytest.mark.parametrize("size", [(6, 3, 3), (10, 4, 4)])
def test_symbolic_analysis_predicts_the_factorization_flops(size):
    """The planner's flops, known before numeric work (node-graph analysis x 25.4), within 25 %
    of what CHOLMOD's analysis of the dof-level matrix it factors reports, on two boxes and a
    fixed face (the factor is of the free dofs only)."""
    if solvers.cholmod_c() is None:
        pytest.skip("needs the CHOLMOD ctypes binding")
    nodes, tets = structured.box_tet10(tuple(3.0 * s for s in size), size)
    model = fem.Model(nodes, tets, fem.Material(E=3000.0, nu=0.35, density=1200.0))
    model.solve(np.flatnonzero(nodes[:, 2] < 1e-9), gravity=(0.0, 0.0, -9.81))
    plan = model.last_solver_plan[0]
    assert plan["flops"] > 0
    assert 0.75 < plan["predicted_flops"] / plan["flops"] < 1.25, plan


@pytest.mark.parametrize("divisions", [(9, 3, 3), (12, 4, 4)])
def test_pinned_feti_matches_separate_dirichlet_solves(divisions):
    """One pinned factorization + projected CG on the support multipliers gives every case's
    exact Dirichlet displacement to 1e-8 relative (CG to a 1e-10 residual; the issue asks
    1e-6), for cases whose fixed sets differ by whole faces, on two meshes of the block; with
    the lumped preconditioner directly, and through fem.Model with the one-layer band
    preconditioner, which takes fewer iterations for every case."""
    from stressrelief.core import pinned_feti

    nodes, tets = structured.box_tet10((30.0, 10.0, 8.0), divisions)
    model = fem.Model(nodes, tets, fem.Material(E=3000.0, nu=0.35, density=1200.0))
    cases = _cases(model, tetmesh.boundary_tri6(tets))
    exact = model.solve_many(cases)
    masks, rhs = [], []
    for c in cases:
        node_fixed = ~model.active
        node_fixed[model.fixed_nodes(c.fixed)] = True
        masks.append(np.repeat(node_fixed, 3))
        rhs.append(model.load_vector(c).ravel())
    U, info = pinned_feti.solve(model.K, lambda d: solvers.factorize(model.K[d][:, d], "cholmod"),
                                solvers.rigid_body_modes(nodes), masks, np.column_stack(rhs))
    assert all(info["converged"]) and max(info["iterations"]) < 200, info["iterations"]
    via_model = fem.Model(nodes, tets, model.material)
    via_model.solver_route = "feti"
    feti = via_model.solve_many(cases)
    assert via_model.last_solver_plan[0]["route"] == "pinned FETI"
    band_its = via_model.last_solver_plan[0]["iterations"]
    assert all(b < lumped for b, lumped in zip(band_its, info["iterations"]) if lumped), (
        band_its, info["iterations"])
    for k, sol in enumerate(exact):
        u = sol.displacement.ravel()
        assert np.linalg.norm(U[:, k] - u) < 1e-8 * np.linalg.norm(u), cases[k].name
        assert np.linalg.norm(feti[k].displacement - sol.displacement) < 1e-8 * np.linalg.norm(u)
        assert abs(feti[k].von_mises_max - sol.von_mises_max) < 1e-6 * sol.von_mises_max


def _six_face_cases(divisions=(12, 4, 4)):
    nodes, tets = structured.box_tet10((30.0, 10.0, 8.0), divisions)
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    faces = [np.flatnonzero(np.abs(nodes[:, a] - v[a]) < 1e-9) for a in range(3) for v in (lo, hi)]
    cases = [fem.LoadCase(f, (0.0, 0.0, -9.81), name=str(i)) for i, f in enumerate(faces)]
    return nodes, tets, fem.Material(E=3000.0, nu=0.35, density=1200.0), cases


def _dear_factorizations(monkeypatch):
    """Cost model where factorizations (1e13 flops) and Schur blocks (1e14) are dear."""
    monkeypatch.setattr(solvers.MultiCaseSolver, "factor_cost", lambda self, n_free: 1e13)
    monkeypatch.setattr(solvers.MultiCaseSolver, "_trailing_cost", lambda self, m, n: 1e14)


def test_planner_feti_out_of_budget_falls_back_to_the_exact_plan(monkeypatch):
    """With no CG budget every case falls back to the Schur plan, and the answers are that
    plan's."""
    nodes, tets, mat, cases = _six_face_cases()
    monkeypatch.setattr(solvers.MultiCaseSolver, "_feti_budget", lambda self, plan, fixed: 0.0)
    _dear_factorizations(monkeypatch)
    auto = fem.Model(nodes, tets, mat)
    got = auto.solve_many(cases)
    assert auto.last_solver_plan[0]["route"] == "pinned FETI"
    assert max(auto.last_solver_plan[0]["iterations"]) == 0
    assert len(auto.last_solver_plan) > 1  # the fallback's factorizations
    plan = fem.Model(nodes, tets, mat)
    plan.solver_route = "plan"
    for a, b in zip(got, plan.solve_many(cases)):
        assert np.linalg.norm(a.displacement - b.displacement) < 1e-10 * np.linalg.norm(
            b.displacement)


def test_planner_chooses_feti_from_predicted_costs(monkeypatch):
    """Six cases that each fix a different whole face: 6 planned factorizations. On this
    6k-dof slab the model's substitutions are dear against factorizations (FETI's expected
    cost above the plan's), so it takes the plan (measured: plan 0.46 s, FETI 0.38 s CPU, a
    near tie); where factorizations and Schur blocks are dear it takes FETI, which agrees
    with the exact Schur plan to 1e-8."""
    nodes, tets, mat, cases = _six_face_cases()
    auto = fem.Model(nodes, tets, mat)
    auto.solve_many(cases)
    solver = auto._solver()
    assert solver.planned_factorizations == 6
    costs = solver.route_costs
    assert costs["feti_expected"] > costs["plan"], costs
    assert auto.last_solver_plan[0]["route"] == "factor"
    _dear_factorizations(monkeypatch)
    dear = fem.Model(nodes, tets, mat)
    got = dear.solve_many(cases)
    assert dear.last_solver_plan[0]["route"] == "pinned FETI", dear.last_solver_plan
    assert len(dear.last_solver_plan) == 1  # every case converged within the budget
    plan = fem.Model(nodes, tets, mat)
    plan.solver_route = "plan"
    ref = plan.solve_many(cases)
    assert plan.last_solver_plan[0]["route"] != "pinned FETI"
    for a, b in zip(got, ref):
        assert np.linalg.norm(a.displacement - b.displacement) < 1e-8 * np.linalg.norm(
            b.displacement)


def test_planner_is_deterministic_whatever_the_clock_says(monkeypatch):
    """The route, the CG iterations and every number depend on predicted costs only: with a
    clock that jumps by random seeded amounts (as on a loaded machine) the FETI route gives
    bit-identical displacements, plan and choices to a run with the real clock."""
    nodes, tets, mat, cases = _six_face_cases()
    cases.append(fem.LoadCase(cases[4].fixed, (9.81, 0.0, 0.0), name="sideways"))
    _dear_factorizations(monkeypatch)

    def run():
        model = fem.Model(nodes, tets, mat)
        sols = model.solve_many(cases)
        routes = [(p["route"], p.get("iterations")) for p in model.last_solver_plan]
        return np.stack([s.displacement for s in sols]), routes, model.last_solver_choice

    ref = run()
    assert ref[1][0][0] == "pinned FETI"
    import time as time_module
    rng = np.random.default_rng(0)
    clock = [0.0]

    def jumpy():
        clock[0] += float(rng.exponential(50.0))
        return clock[0]

    monkeypatch.setattr(time_module, "perf_counter", jumpy)
    got = run()
    assert np.array_equal(got[0], ref[0])
    assert got[1] == ref[1] and got[2] == ref[2]


def _pad_cases(model, faces, soft_scale=1.0):
    """Two rest cases on six pins (self-equilibrated loads) and four soft-finger cases: pads
    of springs on patches of the block's ends and top, gravity and a pushed patch."""
    from stressrelief.core import supports

    x = model.nodes
    g = np.array([0.0, 0.0, -9.81e3])                    # a heavy block: forces of ~10 N

    def patch(axis, side):
        sel = np.abs(x[faces[:, :3], axis] - side).max(axis=1) < 1e-9
        near = np.linalg.norm(x[faces[:, :3]].mean(axis=1)[:, [a for a in range(3)
                                                               if a != axis]]
                              - np.array([[5.0, 4.0] if axis == 0 else [15.0, 5.0]]), axis=1)
        return faces[sel & (near < 4.0)]

    pads = [patch(0, 0.0), patch(0, 30.0)]
    top = patch(2, 8.0)
    both = supports.pads_springs(x, pads, (1.0, 0.0, 0.0))
    one = supports.pads_springs(x, pads[:1], (1.0, 0.0, 0.0))
    both = (both[0], soft_scale * both[1])
    one = (one[0], soft_scale * one[1])
    pins = supports.pinned_dofs(x, np.flatnonzero(x[:, 2] > 8 - 1e-9))
    mass = model.body_force(tuple(g)).sum(axis=0)
    nf = np.zeros((len(x), 3))
    nf[np.unique(faces[np.abs(x[faces[:, :3], 2]).max(axis=1) < 1e-9])] = 1.0
    nf *= -mass / nf.sum(axis=0).clip(1e-300)            # the weight carried by the bottom
    nf[:, :2] = 0.0
    push = (pads[1], (-0.05, 0.0, 0.0))
    none = np.zeros(0, dtype=np.int64)
    return [fem.LoadCase(none, tuple(g), nodal_forces=nf, fixed_dofs=pins, name="rest"),
            fem.LoadCase(none, (0.0, 0.0, 0.0), face_tractions=(top, (0.0, 0.01, 0.0)),
                         fixed_dofs=pins,
                         name="rest, zero load"),
            fem.LoadCase(np.unique(np.concatenate([p.ravel() for p in pads])), tuple(g),
                         springs=both, name="grip gravity"),
            fem.LoadCase(np.unique(pads[0].ravel()), (0.0, 0.0, 0.0), face_tractions=push,
                         springs=one, name="grip pressure"),
            fem.LoadCase(np.unique(pads[0].ravel()), (0.0, 9.81e3, 0.0), face_tractions=push,
                         springs=one, name="grip pressure sideways"),
            fem.LoadCase(np.unique(np.concatenate([p.ravel() for p in pads])), (3e3, 0.0, -9e3),
                         face_tractions=(top, (0.0, 0.0, -0.01)), springs=both,
                         name="grip gravity, top pushed")]


@pytest.mark.parametrize("soft_scale", [1.0, 1000.0])
def test_soft_fingers_by_balanced_cg_equal_the_exact_block_elimination(block, soft_scale):
    """Spring (soft-finger) cases on the rest cases' pinned factorization by balanced CG
    (:mod:`balanced_springs`) give the exact block elimination's displacements and stresses to
    1e-7 relative (both differ from a direct sparse solve of K + S by up to 6e-9 and 9e-9 in
    the pushed-pad cases, whose motion is 1000 mm of rigid motion), with one factorization for
    all six cases, a few iterations each (pads at the stated stiffness, and 1000x stiffer,
    nearly clamps), and each case's reactions balance its load to 1e-8 of the weight."""
    from stressrelief.core import multicase

    model0, faces = block
    cases = _pad_cases(model0, faces, soft_scale)
    model = fem.Model(model0.nodes, model0.tets, model0.material)
    sols = model.solve_many(cases)
    plan = model.last_solver_plan
    assert len(plan) == 1 and plan[0]["route"] == "pinned factor + springs by balanced CG"
    its = plan[0]["iterations"]
    assert len(its) == 4 and max(its) <= (8 if soft_scale == 1.0 else 60), its
    ref_model = fem.Model(model0.nodes, model0.tets, model0.material)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(multicase.MultiCaseSolver, "_solve_with_springs",
                   multicase.MultiCaseSolver._solve_with_springs_exact)
        ref = ref_model.solve_many(cases)
    assert "Ω" in " ".join(ref_model.last_solver_choice)   # the reference took the Schur route
    weight = np.linalg.norm(model.body_force((0.0, 0.0, -9.81e3)).sum(axis=0))
    for c, s, r in zip(cases, sols, ref):
        u, ur = s.displacement, r.displacement
        # a pad case's displacement is mostly rigid motion (mm on 2 N/mm pads) that both
        # routes carry to rounding; the stresses are the elastic part's
        assert np.linalg.norm(u - ur) <= 1e-7 * np.linalg.norm(ur), c.name
        assert np.abs(s.von_mises_qp - r.von_mises_qp).max() <= 1e-7 * r.von_mises_qp.max()
        assert np.linalg.norm(s.reaction + s.applied_force) <= 1e-8 * weight, c.name


def test_balanced_cg_refines_on_the_true_residual_when_the_recurrence_drifts(block):
    """The balanced CG's recurrence takes K K⁺ r = r; when that fails (here a pinned solve
    perturbed by 1e-8 relative noise, as rounding does on a large part swinging on soft pads),
    the recurrence converges while the true residual stays at 2e-6-4e-5: iterative refinement on
    the true residual brings every case below 1e-8 (refine=0: not converged), and the answer
    matches a direct solve of K + S to 1e-6."""
    from stressrelief.core import balanced_springs
    from stressrelief.core.factorization import factorize

    model, faces = block
    cases = _pad_cases(model, faces)
    pins = cases[0].fixed_dofs
    spring_cases = [c for c in cases if c.springs is not None]
    n = model.n_dofs
    free = np.ones(n, dtype=bool)
    free[pins] = False
    K = model.K
    f = factorize(K[free][:, free], "cholmod")
    noise = np.random.default_rng(3)

    def kplus(B):
        Y = np.zeros_like(B)
        Y[free] = f.solve(B[free])
        return Y * (1.0 + 1e-8 * noise.standard_normal(Y.shape))

    modes = solvers.rigid_body_modes(model.nodes)
    rhs = np.column_stack([model.load_vector(c).ravel() for c in spring_cases])
    springs = [c.springs for c in spring_cases]
    _, plain = balanced_springs.solve(lambda X: K @ X, kplus, modes, springs, rhs, refine=0)
    assert not all(plain["converged"]), plain["residual"]
    print("residuals without refinement", plain["residual"])
    U, info = balanced_springs.solve(lambda X: K @ X, kplus, modes, springs, rhs)
    assert all(info["converged"]) and max(info["residual"]) <= 1e-8, info
    print("with refinement", info)
    for j, c in enumerate(spring_cases):  # a direct solve of K + S per case
        dofs, Ks = c.springs
        E = sp.csr_matrix((np.ones(len(dofs)), (dofs, np.arange(len(dofs)))),
                          shape=(n, len(dofs)))
        ref = factorize((K + E @ sp.csr_matrix(Ks) @ E.T).tocsc(), "cholmod").solve(rhs[:, j])
        assert np.linalg.norm(U[:, j] - ref) <= 1e-6 * np.linalg.norm(ref), c.name



def test_node_orderings_running_at_once_are_the_orderings_alone():
    """METIS is not thread-safe (one process-wide random state): the FEM's background node
    ordering (``node_blocks.start_node_order``) and a case's dof ordering in the main thread
    (``MultiCaseSolver._order`` of a fixed set that is not whole nodes, as the floor's six
    pins), running at the same time, gave other orders, so the same analysis repeated gave
    another round-off in every stress (1 run in 10 on a loaded machine). Without
    ``cholmod_binding.METIS_LOCK`` this fails at the first overlapping pair (measured twice);
    with it, each order is the one computed alone."""
    from stressrelief.core import node_blocks

    nodes, tets = structured.box_tet10((30.0, 10.0, 8.0), (24, 8, 6))
    model = fem.Model(nodes, tets, fem.Material(E=3000.0, nu=0.35, density=1200.0))
    G = model.blocks.graph()
    pins = np.zeros(3 * len(nodes), dtype=bool)
    pins[[0, 1, 2, 4, 5, 3 * len(nodes) - 1]] = True  # six dofs, not whole nodes
    solver = model._solver()
    alone = node_blocks.node_order(G)
    dof_alone = solver._order(pins)
    for _ in range(10):
        future = node_blocks.start_node_order(G)
        dof = solver._order(pins)
        assert np.array_equal(future.result(), alone)
        assert np.array_equal(dof, dof_alone)
