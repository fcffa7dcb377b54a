# SPDX-License-Identifier: LGPL-2.1-or-later
"""Quadratic-tet FEM against exact answers: quadrature, patch test, rigid modes, beam theory,
gravity, stress concentration at a hole, P2 convergence rate."""

import math

import numpy as np
import pytest

from stressrelief.core import fem, solvers, structured, tetmesh
from stressrelief.core.errors import InputError


def _monomial_integral(p):
    """∫ over the reference tet of ξ^a η^b ζ^c = a! b! c! / (a+b+c+3)!."""
    a, b, c = p
    return math.factorial(a) * math.factorial(b) * math.factorial(c) / math.factorial(a + b + c + 3)


@pytest.mark.parametrize("rule,degree", [("tet4", 2), ("tet14", 5)])
def test_tet_rules_are_exact_to_their_degree(rule, degree):
    L, w = fem.tet_rule(rule)
    xi = L[:, 1:]
    for a in range(degree + 1):
        for b in range(degree + 1 - a):
            for c in range(degree + 1 - a - b):
                got = np.sum(w * xi[:, 0] ** a * xi[:, 1] ** b * xi[:, 2] ** c)
                assert got == pytest.approx(_monomial_integral((a, b, c)), rel=1e-12, abs=1e-15)
    # and not exact one degree higher (so the test can tell the rules apart)
    got = np.sum(w * xi[:, 0] ** (degree + 1))
    assert abs(got - _monomial_integral((degree + 1, 0, 0))) > 1e-8


def test_triangle_rule_degree_4():
    L, w = fem.tri_rule()
    for a in range(5):
        for b in range(5 - a):
            exact = math.factorial(a) * math.factorial(b) / math.factorial(a + b + 2)
            assert np.sum(w * L[:, 1] ** a * L[:, 2] ** b) == pytest.approx(exact, rel=1e-12)


def test_shape_functions_are_nodal_and_sum_to_one():
    ref = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    xi = np.vstack([ref, 0.5 * (ref[fem.TET10_EDGES[:, 0]] + ref[fem.TET10_EDGES[:, 1]])])
    L = np.column_stack([1 - xi.sum(axis=1), xi])
    N, dN = fem.tet10_shape(L)
    np.testing.assert_allclose(N, np.eye(10), atol=1e-14)
    np.testing.assert_allclose(dN.sum(axis=1), 0.0, atol=1e-13)


def _perturbed_mesh(curved, seed=0):
    """Unstructured-looking mesh: a 3×3×3 box with interior nodes moved at random."""
    nodes, tets = structured.box_tet10((3.0, 2.0, 2.5), (3, 3, 3))
    rng = np.random.default_rng(seed)
    n4 = int(tets[:, :4].max()) + 1
    corner = nodes[:n4].copy()
    inner = np.all((corner > 1e-9) & (corner < np.array([3.0, 2.0, 2.5]) - 1e-9), axis=1)
    corner[inner] += rng.uniform(-0.25, 0.25, (inner.sum(), 3))
    nodes, tets = tetmesh.quadratic_from_linear(corner, tets[:, :4])
    if curved:  # move every edge node off its chord: isoparametric curved elements
        nodes[n4:] += rng.uniform(-0.05, 0.05, (len(nodes) - n4, 3))
    return nodes, tets


@pytest.mark.parametrize("curved", [False, True])
def test_patch_test_linear_field(curved):
    nodes, tets = _perturbed_mesh(curved)
    mat = fem.Material(E=2000.0, nu=0.3)
    model = fem.Model(nodes, tets, mat)
    assert model.curved.any() == curved
    rng = np.random.default_rng(1)
    Hgrad = rng.uniform(-1e-3, 1e-3, (3, 3))
    u = nodes @ Hgrad.T + rng.uniform(-1, 1, 3)
    sol = model.recover(u)
    eps = 0.5 * (Hgrad + Hgrad.T)
    lam, mu = mat.lame
    sig = lam * np.trace(eps) * np.eye(3) + 2 * mu * eps
    voigt = sig[[0, 1, 2, 0, 1, 2], [0, 1, 2, 1, 2, 0]]
    np.testing.assert_allclose(sol.stress_qp, np.broadcast_to(voigt, sol.stress_qp.shape),
                               rtol=0, atol=1e-10 * np.abs(voigt).max())
    np.testing.assert_allclose(sol.stress_nodal, np.broadcast_to(voigt, (len(nodes), 6)),
                               rtol=0, atol=1e-10 * np.abs(voigt).max())
    # K u must equal the consistent nodal forces of the traction σ·n: ∮ N_a σ n dΓ.  With the
    # vector area element n dΓ = x_ξ × x_η (quadratic) and N quadratic the degree-4 rule is exact.
    faces = tetmesh.boundary_tri6(tets)
    Lq, wq = fem.tri_rule()
    N, dN = fem.tri6_shape(Lq)
    X = nodes[faces]
    tang = np.einsum("kai,qaj->kqij", X, dN)
    ndA = np.cross(tang[..., 0], tang[..., 1]) * wq[None, :, None]     # (K,Q,3)
    f = np.zeros((len(nodes), 3))
    contrib = np.einsum("qa,kqj,ij->kai", N, ndA, sig)
    np.add.at(f, faces.ravel(), contrib.reshape(-1, 3))
    Ku = (model.K @ u.ravel()).reshape(-1, 3)
    assert np.abs(Ku - f).max() < 1e-10 * np.abs(f).max()


@pytest.mark.parametrize("curved", [False, True])
def test_stiffness_equals_naive_b_matrix_assembly(curved):
    """K equals Σ_e Σ_q w_q det J Bᵀ D B assembled one element at a time with the textbook
    6×30 strain-displacement matrix and a dense global matrix (an independent reference)."""
    nodes, tets = _perturbed_mesh(curved, seed=3)
    mat = fem.Material(E=2000.0, nu=0.3)
    model = fem.Model(nodes, tets, mat)
    D = mat.elasticity_matrix()
    L, w = fem.tet_rule("tet14")
    _, dN = fem.tet10_shape(L)
    Kref = np.zeros((3 * len(nodes), 3 * len(nodes)))
    for t in tets:
        X = nodes[t]
        dofs = (3 * t[:, None] + np.arange(3)).ravel()
        for q in range(len(w)):
            J = X.T @ dN[q]
            G = dN[q] @ np.linalg.inv(J)                 # (10, 3) ∂N_a/∂x_k
            B = np.zeros((6, 30))
            for a in range(10):
                gx, gy, gz = G[a]
                B[:, 3 * a:3 * a + 3] = [[gx, 0, 0], [0, gy, 0], [0, 0, gz],
                                         [gy, gx, 0], [0, gz, gy], [gz, 0, gx]]
            Kref[np.ix_(dofs, dofs)] += w[q] * np.linalg.det(J) * B.T @ D @ B
    K = model.K.toarray()
    assert np.abs(K - Kref).max() < 1e-11 * np.abs(Kref).max()
    assert np.array_equal(K, K.T)


def test_free_body_has_exactly_six_zero_eigenvalues():
    nodes, tets = _perturbed_mesh(curved=False)
    model = fem.Model(nodes, tets, fem.Material(E=1000.0, nu=0.3))
    ev = np.linalg.eigvalsh(model.K.toarray())
    rel = ev / ev.max()
    # measured: |6 smallest| ≲ 1e-15 · λmax, 7th ≈ 1e-3 · λmax
    assert np.all(np.abs(rel[:6]) < 1e-12)
    assert rel[6] > 1e-5
    modes = solvers.rigid_body_modes(nodes)
    assert np.abs(model.K @ modes).max() < 1e-9 * np.abs(model.K).max()


# ------------------------------------------------------------------------- cantilever beam

L_BEAM, H_BEAM = 100.0, 10.0
E_BEAM, NU_BEAM, RHO_BEAM = 2000.0, 0.3, 1200.0


@pytest.fixture(scope="module")
def beam():
    nodes, tets = structured.box_tet10((L_BEAM, H_BEAM, H_BEAM), (40, 4, 4))
    mat = fem.Material(E=E_BEAM, nu=NU_BEAM, density=RHO_BEAM, yield_strength=50.0)
    model = fem.Model(nodes, tets, mat)
    fixed = np.flatnonzero(nodes[:, 0] < 1e-9)
    faces = tetmesh.boundary_tri6(tets)
    end = faces[np.all(nodes[faces][:, :, 0] > L_BEAM - 1e-9, axis=1)]
    tip = np.flatnonzero(np.isclose(nodes[:, 0], L_BEAM) & np.isclose(nodes[:, 1], H_BEAM / 2)
                         & np.isclose(nodes[:, 2], H_BEAM / 2))
    return model, fixed, end, tip


def _timoshenko_constants():
    I_ = H_BEAM ** 4 / 12
    A = H_BEAM ** 2
    G = E_BEAM / (2 * (1 + NU_BEAM))
    k = 10 * (1 + NU_BEAM) / (12 + 11 * NU_BEAM)  # rectangle shear coefficient (Cowper)
    return I_, A, G, k


def test_cantilever_tip_load_matches_timoshenko(beam):
    model, fixed, end, tip = beam
    P = 5.0  # N, downward shear on the end face
    sol = model.solve(fixed, face_tractions=(end, (0.0, 0.0, -P / H_BEAM ** 2)))
    I_, A, G, k = _timoshenko_constants()
    exact = P * L_BEAM ** 3 / (3 * E_BEAM * I_) + P * L_BEAM / (k * G * A)
    got = -sol.displacement[tip, 2].item()
    # measured −1.1 % (a fully clamped face is stiffer than beam theory; ccx C3D10 −1.0 %)
    assert abs(got / exact - 1) < 0.02
    np.testing.assert_allclose(sol.applied_force, [0, 0, -P], atol=1e-12 * P)
    assert np.abs(sol.reaction + sol.applied_force).max() < 1e-9 * P
    # bending stress at the root ~ M c / I, away from the clamp singularity the max is near it
    assert sol.von_mises_max > 0.8 * P * L_BEAM * (H_BEAM / 2) / I_


def test_cantilever_self_weight_matches_timoshenko(beam):
    model, fixed, _, tip = beam
    g = 9.81
    sol = model.solve(fixed, gravity=(0.0, 0.0, -g))
    I_, A, G, k = _timoshenko_constants()
    q = RHO_BEAM * g * 1e-9 * A  # N/mm
    exact = q * L_BEAM ** 4 / (8 * E_BEAM * I_) + q * L_BEAM ** 2 / (2 * k * G * A)
    got = -sol.displacement[tip, 2].item()
    assert abs(got / exact - 1) < 0.02
    weight = RHO_BEAM * L_BEAM * A * 1e-9 * g  # N
    np.testing.assert_allclose(sol.applied_force, [0, 0, -weight], rtol=1e-12, atol=1e-15)
    assert np.abs(sol.reaction - [0, 0, weight]).max() < 1e-9 * weight


def test_gravity_body_force_equals_mass_times_g_on_curved_mesh():
    nodes, tets = _perturbed_mesh(curved=True)
    mat = fem.Material(E=1000.0, nu=0.3, density=7800.0)
    model = fem.Model(nodes, tets, mat)
    # the curved mesh's volume by the divergence theorem on its tri6 boundary (exact, degree 4)
    faces = tetmesh.boundary_tri6(tets)
    Lq, wq = fem.tri_rule()
    N, dN = fem.tri6_shape(Lq)
    X = nodes[faces]
    tang = np.einsum("kai,qaj->kqij", X, dN)
    xq = np.einsum("qa,kai->kqi", N, X)
    vol = np.sum(np.cross(tang[..., 0], tang[..., 1]) * xq * wq[None, :, None]) / 3.0
    assert model.volume_mm3 == pytest.approx(vol, rel=1e-12)
    g = np.array([1.0, -2.0, -9.81])
    fb = model.body_force(g)
    np.testing.assert_allclose(fb.sum(axis=0), mat.density * vol * 1e-9 * g, rtol=1e-12)
    fixed = np.flatnonzero(nodes[:, 2] < 1e-9)
    sol = model.solve(fixed, gravity=g)
    assert np.abs(sol.reaction + fb.sum(axis=0)).max() < 1e-9 * np.abs(fb.sum(axis=0)).max()
    assert model.mass_g == pytest.approx(7800.0 * vol * 1e-6)


def test_rigid_body_free_supports_are_input_errors(beam):
    model, fixed, end, _ = beam
    nodes = model.nodes
    with pytest.raises(InputError, match="free to move"):
        model.solve([], gravity=(0, 0, -9.81))
    with pytest.raises(InputError, match="free to move"):
        model.solve([0, 1], gravity=(0, 0, -9.81))
    line = np.flatnonzero(np.isclose(nodes[:, 1], 0) & np.isclose(nodes[:, 2], 0))
    assert len(line) > 10
    with pytest.raises(InputError, match="one line"):
        model.solve(line, gravity=(0, 0, -9.81))
    with pytest.raises(InputError, match="outside"):
        model.solve([len(nodes) + 5], gravity=(0, 0, -9.81))


def test_bad_input_is_reported():
    nodes, tets = structured.box_tet10((1, 1, 1), (1, 1, 1))
    mat = fem.Material(E=1.0, nu=0.3)
    with pytest.raises(InputError):
        fem.Model(nodes, tets[:, :4], mat)
    with pytest.raises(InputError, match="inverted"):
        fem.Model(nodes, tets[:, [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]], mat)
    with pytest.raises(InputError):
        fem.Material(E=-1.0, nu=0.3)
    with pytest.raises(InputError):
        fem.Material(E=1.0, nu=0.5)


def test_vtu_export(tmp_path, beam):
    model, fixed, end, _ = beam
    sol = model.solve(fixed, gravity=(0, 0, -9.81))
    p = tmp_path / "beam.vtu"
    sol.write_vtu(p)
    text = p.read_text()
    assert 'Name="displacement_mm"' in text and 'Name="von_mises_MPa"' in text
    assert f'NumberOfPoints="{len(model.nodes)}"' in text


# ------------------------------------------------------------------ P2 convergence rate

def _manufactured():
    """Smooth exact displacement on the cube [0, 10]³ mm with u = 0 on x = 0, its stress and
    body force b = −div σ (sympy), for E = 1000 MPa, ν = 0.3."""
    sympy = pytest.importorskip("sympy")
    x, y, z = sympy.symbols("x y z")
    L, A = 10.0, 0.01
    u = [A * sympy.sin(sympy.pi * x / (2 * L)) * (1 + y / L),
         A * (x / L) ** 2 * sympy.cos(sympy.pi * y / L),
         A * (x / L) * sympy.exp(z / L) * (1 + x * y / L ** 2)]
    E, nu = 1000.0, 0.3
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    X = (x, y, z)
    grad = [[sympy.diff(u[i], X[j]) for j in range(3)] for i in range(3)]
    div = sum(grad[i][i] for i in range(3))
    sig = [[lam * div * int(i == j) + mu * (grad[i][j] + grad[j][i]) for j in range(3)]
           for i in range(3)]
    b = [-sum(sympy.diff(sig[i][j], X[j]) for j in range(3)) for i in range(3)]

    def vec(exprs):
        f = sympy.lambdify(X, exprs, "numpy")
        return lambda p: np.stack(np.broadcast_arrays(*f(p[..., 0], p[..., 1], p[..., 2])), -1)

    return L, fem.Material(E=E, nu=nu), vec(u), vec(sum(sig, [])), vec(b), vec(sum(grad, []))


def _solve_manufactured(n, L, mat, u_ex, sig_ex, b_ex, grad_ex):
    nodes, tets = structured.box_tet10((L, L, L), (n, n, n))
    model = fem.Model(nodes, tets, mat)
    Lq, w = fem.tet_rule("tet14")
    N, dN = fem.tet10_shape(Lq)
    X = nodes[tets]
    G, det = fem.shape_gradients(X, dN)
    xq = np.einsum("qa,eai->eqi", N, X)
    wdet = w * det
    f = np.zeros((len(nodes), 3))
    np.add.at(f, tets.ravel(), np.einsum("qa,eqi,eq->eai", N, b_ex(xq), wdet).reshape(-1, 3))
    faces = tetmesh.boundary_tri6(tets)
    faces = faces[~np.all(nodes[faces][:, :, 0] < 1e-9, axis=1)]  # traction on all but x = 0
    Lt, wt = fem.tri_rule()
    Nt, dNt = fem.tri6_shape(Lt)
    Xf = nodes[faces]
    tang = np.einsum("kai,qaj->kqij", Xf, dNt)
    ndA = np.cross(tang[..., 0], tang[..., 1]) * wt[None, :, None]
    sq = sig_ex(np.einsum("qa,kai->kqi", Nt, Xf)).reshape(len(faces), len(wt), 3, 3)
    np.add.at(f, faces.ravel(), np.einsum("qa,kqij,kqj->kai", Nt, sq, ndA).reshape(-1, 3))
    sol = model.solve(np.flatnonzero(nodes[:, 0] < 1e-9), nodal_forces=f)
    uh = np.einsum("qa,eai->eqi", N, sol.displacement[tets])
    gh = np.einsum("eai,eqaj->eqij", sol.displacement[tets], G).reshape(len(tets), len(w), 9)
    err_l2 = np.sqrt(np.sum(wdet * np.sum((uh - u_ex(xq)) ** 2, axis=2)))
    err_h1 = np.sqrt(np.sum(wdet * np.sum((gh - grad_ex(xq)) ** 2, axis=2)))
    return err_l2, err_h1


def test_p2_convergence_rate():
    L, mat, u_ex, sig_ex, b_ex, grad_ex = _manufactured()
    errs = [_solve_manufactured(n, L, mat, u_ex, sig_ex, b_ex, grad_ex) for n in (2, 4, 8)]
    l2 = np.array([e[0] for e in errs])
    h1 = np.array([e[1] for e in errs])
    order_l2 = np.log2(l2[:-1] / l2[1:])
    order_h1 = np.log2(h1[:-1] / h1[1:])
    # measured: L2 orders 2.96, 3.14; H1-seminorm orders 1.88, 1.97 (P2 theory: 3 and 2)
    assert order_l2[-1] >= 2.7, order_l2
    assert order_h1[-1] >= 1.8, order_h1


# ------------------------------------------------------------- plate with a hole (Kirsch)

def test_plate_with_hole_stress_concentration():
    """Finite-width plate in tension: Kt within 5 % of Heywood's thin-plate formula.

    Kirsch's infinite-plate Kt = 3 becomes, for hole diameter d in width W (β = d/W = 0.2),
    Kt_net = 2 + (1 − β)³ = 2.512 on the net section (Heywood; Peterson's charts agree to ~1 %),
    i.e. Kt_gross = Kt_net / (1 − β) = 3.14. ν = 0 makes plane stress exact through the
    thickness (no 3-D thickness effect) and makes the clamped end free of lateral restraint.
    The hole's surface (a 64-gon) is meshed 16× finer than the plate width, and TetGen's
    quality bound grades the tets away from it.
    """
    mf = pytest.importorskip("manifold3d")
    tetgen = pytest.importorskip("tetgen")
    Lx, W, t, d = 120.0, 40.0, 2.0, 8.0
    plate = mf.Manifold.cube([Lx, W, t]) - mf.Manifold.cylinder(4 * t, d / 2, d / 2, 64).translate(
        [Lx / 2, W / 2, -t])
    mesh = plate.to_mesh()
    v = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    f = np.asarray(mesh.tri_verts).astype(np.int32)
    nodes4, tets4 = tetgen.TetGen(v, f).tetrahedralize(order=1, minratio=1.5, maxvolume=2.0,
                                                        quality=True)[:2]
    nodes, tets = tetmesh.quadratic_from_linear(nodes4, tets4)
    model = fem.Model(nodes, tets, fem.Material(E=1000.0, nu=0.0))
    faces = tetmesh.boundary_tri6(tets)
    end = faces[np.all(nodes[faces][:, :, 0] > Lx - 1e-6, axis=1)]
    s0 = 1.0  # MPa gross-section tension
    sol = model.solve(np.flatnonzero(nodes[:, 0] < 1e-6), face_tractions=(end, (s0, 0.0, 0.0)))
    assert np.abs(sol.reaction + [s0 * W * t, 0, 0]).max() < 1e-9 * s0 * W * t
    r = np.hypot(nodes[:, 0] - Lx / 2, nodes[:, 1] - W / 2)
    on_hole = np.abs(r - d / 2) < 1e-3
    kt_fe = sol.stress_nodal[on_hole, 0].max() / s0
    beta = d / W
    kt_gross = (2 + (1 - beta) ** 3) / (1 - beta)
    # measured: Kt_gross 3.175 vs 3.14 (+1.1 %); 3.170 with a 96-gon and half the tet volume
    assert abs(kt_fe / kt_gross - 1) < 0.05
    # the peak sits at the hole's sides (θ = ±90° from the load axis)
    k = np.flatnonzero(on_hole)[np.argmax(sol.stress_nodal[on_hole, 0])]
    assert abs(abs(nodes[k, 1] - W / 2) - d / 2) < 0.1
