# SPDX-License-Identifier: LGPL-2.1-or-later
"""Conjugate gradients with a two-level smoothed-aggregation preconditioner, in SciPy alone.

The iterative back-end when neither CHOLMOD (scikit-sparse) nor pyamg can be imported, e.g. in
a plain ``python3`` without FreeCAD's package folder: SuperLU's fill-in on 3-D tet10 meshes
costs minutes and GB at 100k+ dofs, this costs O(nnz(K)) memory.

Preconditioner (one symmetric V-cycle, Vaněk-Mandel-Brezina smoothed aggregation):

* aggregates: nodes grouped around the roots of an independent set of the node graph (random
  priorities, seeded), each node joining its highest-priority neighbouring root; nodes left
  over join the aggregate of a neighbour (a few vectorized rounds, no loop over nodes); the
  aggregates are aggregated again until the coarse level has at most ``max_coarse`` dofs
  (SuperLU's fill on a larger coarse matrix grew faster than the rest: 1.3 s at 3.9k coarse
  dofs, minutes at 6k);
* tentative prolongator: the six rigid-body modes (the near-nullspace of elasticity) restricted
  to each aggregate, rotations re-centred on the aggregate; then one damped-Jacobi smoothing
  step, ``P = (I − 4/(3ρ) D⁻¹K) P_tent`` (ρ: spectral radius of D⁻¹K, power iterations);
* coarse matrix ``Pᵀ K P`` factored by SuperLU (6 dofs per aggregate, ~20× fewer than K);
* smoother: Chebyshev polynomial of degree 3 in D⁻¹K on [ρ/30, 1.1ρ] before and after.

Right-hand sides are solved together (one CG per column, the matrix products batched) to a
relative residual ``tol``.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stressrelief.core.errors import InputError


def _row_max(G, values):
    """Per row of the pattern G (CSR), the max of ``values`` over its columns (-inf if none)."""
    v = values[G.indices]
    out = np.full(G.shape[0], -np.inf)
    rows = np.repeat(np.arange(G.shape[0]), np.diff(G.indptr))
    np.maximum.at(out, rows, v)
    return out


def _without_diagonal(G):
    G = sp.coo_matrix(G)
    off = G.row != G.col
    return sp.csr_matrix((G.data[off], (G.row[off], G.col[off])), shape=G.shape)


def aggregates(G, seed=0):
    """(n,) aggregate id per node of a symmetric node graph G (CSR pattern, no self loops)."""
    n = G.shape[0]
    prio = np.random.default_rng(seed).random(n)
    root = prio > _row_max(G, prio)            # local maxima: an independent set
    agg = np.full(n, -1)
    agg[root] = np.arange(int(root.sum()))
    for _ in range(20):
        # each unassigned node joins the neighbouring aggregate whose root has the top priority
        key = np.where(agg >= 0, prio, -np.inf)
        best = _row_max(G, key)
        todo = (agg < 0) & np.isfinite(best)
        if not todo.any():
            break
        rows = np.repeat(np.arange(n), np.diff(G.indptr))
        hit = todo[rows] & (key[G.indices] == best[rows])
        pick = np.full(n, -1)
        pick[rows[hit]] = G.indices[hit]
        sel = todo & (pick >= 0)
        agg[sel] = agg[pick[sel]]
        prio[sel] = prio[pick[sel]]  # joined nodes carry their root's priority outward
    lone = agg < 0                                # isolated nodes: aggregates of their own
    agg[lone] = agg.max() + 1 + np.arange(int(lone.sum()))
    return agg


def _chebyshev(K, dinv, b, x, rho, degree=3):
    """``degree`` Chebyshev steps for K x = b, preconditioned by D⁻¹, on [rho/30, 1.1 rho]."""
    lo, hi = rho / 30.0, 1.1 * rho
    theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
    sigma = theta / delta
    r = b - K @ x
    rho_k = 1.0 / sigma
    d = dinv * r / theta
    for _ in range(degree):
        x = x + d
        r = r - K @ d
        rho_new = 1.0 / (2.0 * sigma - rho_k)
        d = rho_new * rho_k * d + 2.0 * rho_new / delta * (dinv * r)
        rho_k = rho_new
    return x


class AggregationCG:
    """Prepared preconditioned CG for an SPD K (n, n) with 3 dofs per node; ``solve(B)``.

    near_nullspace: (n, 6) rigid-body modes of K's dofs (:func:`factorization.rigid_body_modes`
    restricted to them). tol: relative residual; maxiter: InputError beyond it.
    """

    def __init__(self, K, near_nullspace, tol=1e-10, maxiter=2000, seed=0, max_coarse=3000):
        K = sp.csr_matrix(K)
        n = K.shape[0]
        if n % 3 or near_nullspace is None:
            raise ValueError("AggregationCG needs 3 dofs per node and the rigid-body modes")
        self.K, self.tol, self.maxiter = K, tol, maxiter
        nn = n // 3
        Kb = sp.bsr_matrix(K, blocksize=(3, 3))
        G = sp.csr_matrix((np.ones(len(Kb.indices)), Kb.indices, Kb.indptr), shape=(nn, nn))
        G = _without_diagonal(G)
        agg = aggregates(G, seed)
        na = int(agg.max()) + 1
        while 6 * na > max_coarse:  # aggregate the aggregates: a coarse level SuperLU handles
            Ta = sp.csr_matrix((np.ones(nn), (np.arange(nn), agg)), shape=(nn, na))
            agg = aggregates(_without_diagonal((Ta.T @ G @ Ta).tocsr()), seed)[agg]
            if int(agg.max()) + 1 == na:
                break
            na = int(agg.max()) + 1
        B = np.array(near_nullspace, dtype=np.float64).reshape(nn, 3, 6)
        # rotations about each aggregate's centre: subtract the aggregate mean per component
        count = np.bincount(agg, minlength=na).astype(np.float64)
        for c in range(3):
            for k in range(3, 6):
                mean = np.bincount(agg, B[:, c, k], na) / count
                B[:, c, k] -= mean[agg]
        rows = np.repeat(np.arange(n), 6)
        cols = (6 * np.repeat(agg, 3)[:, None] + np.arange(6)).ravel()
        T = sp.csr_matrix((B.reshape(n * 6), (rows, cols)), shape=(n, 6 * na))
        self.dinv = 1.0 / K.diagonal()
        self.rho = self._spectral_radius(seed)
        P = (T - (4.0 / (3.0 * self.rho)) * sp.diags(self.dinv) @ (K @ T)).tocsr()
        Ac = (P.T @ K @ P).tocsc()
        # the coarse rigid modes of tiny aggregates can be dependent: a relative shift keeps
        # the coarse factor regular (it only preconditions)
        Ac = Ac + sp.diags(1e-12 * np.abs(Ac.diagonal()).max() * np.ones(Ac.shape[0]))
        self.P, self.coarse = P, spla.splu(Ac.tocsc())
        self.n, self.n_coarse = n, Ac.shape[0]
        self.iterations = []

    def _spectral_radius(self, seed, steps=15):
        x = np.random.default_rng(seed + 1).standard_normal(self.K.shape[0])
        lam = 1.0
        for _ in range(steps):
            y = self.dinv * (self.K @ x)
            lam = float(np.linalg.norm(y) / np.linalg.norm(x))
            x = y / np.linalg.norm(y)
        return lam

    def precondition(self, R):
        """One symmetric V-cycle applied to the columns of R (n, k)."""
        dinv = self.dinv[:, None]
        X = _chebyshev(self.K, dinv, R, np.zeros_like(R), self.rho)
        X = X + self.P @ self.coarse.solve(np.asarray(self.P.T @ (R - self.K @ X)))
        return _chebyshev(self.K, dinv, R, X, self.rho)

    def solve(self, B):
        """X (n, k) with K X = B, every column to relative residual ``tol``."""
        B = np.asarray(B, dtype=np.float64)
        one = B.ndim == 1
        B = B.reshape(self.n, -1)
        X = np.zeros_like(B)
        nb = np.linalg.norm(B, axis=0)
        R = B.copy()
        act = np.flatnonzero(nb > 0)
        Z = np.zeros_like(B)
        Z[:, act] = self.precondition(R[:, act])
        Pd = Z.copy()
        rz = np.einsum("ij,ij->j", R, Z)
        its = np.zeros(B.shape[1], dtype=int)
        for _ in range(self.maxiter):
            if not len(act):
                break
            Q = self.K @ Pd[:, act]
            alpha = rz[act] / np.einsum("ij,ij->j", Pd[:, act], Q)
            X[:, act] += alpha * Pd[:, act]
            R[:, act] -= alpha * Q
            its[act] += 1
            res = np.linalg.norm(R[:, act], axis=0) / nb[act]
            act = act[res > self.tol]
            if not len(act):
                break
            Z = self.precondition(R[:, act])
            rz_new = np.einsum("ij,ij->j", R[:, act], Z)
            Pd[:, act] = Z + (rz_new / rz[act]) * Pd[:, act]
            rz[act] = rz_new
        if len(act):
            raise InputError(f"CG did not converge in {self.maxiter} iterations; install "
                             "scikit-sparse for the direct solver.", defect="not_converged")
        self.iterations.extend(its.tolist())
        return X[:, 0] if one else X
