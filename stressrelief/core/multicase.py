# SPDX-License-Identifier: LGPL-2.1-or-later
"""Many load cases on one stiffness matrix, each with its own fixed dofs (paper §3.2.1)."""

import time

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from stressrelief.core.cholmod_binding import cholmod_c, import_cholmod
from stressrelief.core.factorization import (
    default_backend,
    dense_flop_rate,
    factorize,
    lower_permuted,
)
from stressrelief.core.node_blocks import NodeBlocks


class MultiCaseSolver:
    """Solve ``K u = f`` for many load cases, each with its own set of fixed dofs (u = 0 there).

    Exact factor reuse by block elimination. One case's fixed set B (the smallest) is factored:
    K_ff with f = dofs free in B. A case c with fixed set F_c differs from it by S_c = B − F_c
    (dofs the base holds but c frees) and R_c = F_c − B (dofs c fixes but the base leaves free).
    Unknowns u_f, u_S and Lagrange multipliers λ for u_R = 0 satisfy the bordered system ::

        [ K_ff   C ] [u_f]   [b_f]        C = [K_fS | E_R]    (E_R: unit columns of R)
        [ C^T    D ] [ z ] = [b_z],       D = [[K_SS, 0], [0, 0]],  z = [u_S; λ],  b_z = [b_S; 0]

    so (D − Cᵀ K_ff⁻¹ C) z = b_z − Cᵀ K_ff⁻¹ b_f (a small dense system) and
    u_f = K_ff⁻¹ (b_f − C z). This is algebraically identical to eliminating F_c and factoring
    anew; only rounding differs. The columns of C for every case are columns of one matrix
    C_all over the union of all the cases' differing dofs, so Cᵀ K_ff⁻¹ C is computed once.

    How Cᵀ K_ff⁻¹ C is had (the whole cost of sharing):

    * CHOLMOD with the ctypes binding (the default): every row of C lies in Ω = R_all ∪ (free
      neighbours of S_all), so Cᵀ K_ff⁻¹ C = C_Ωᵀ (K_ff⁻¹)_ΩΩ C_Ω. Ordering Ω *last* (after METIS
      on the rest) makes (K_ff⁻¹)_ΩΩ the inverse of the trailing m×m block of the factor: the
      factorization itself computes the Schur complement with dense BLAS-3 kernels, for about
      m²·h + m³ extra flops (h ≈ 2 n^(2/3), the height of the elimination tree's top separators)
      plus a dense m×m inversion. Measured at 210k dofs: m = 3.3k costs ~5 s more CPU than a
      plain factorization, against ~6 s for each factorization it saves.
    * otherwise: |union| dense back-substitutions in blocks (0.02-0.05 s per column at 200k dofs,
      measured per run), which pays only for a few dozen differing dofs.

    Cost model (seconds, checked against measurements by ``bench/analysis.py``, which prints
    ``plan_log``: predicted and measured time of each factorization):

    * one factorization: F / r, F the flops CHOLMOD's symbolic analysis of the node graph gives
      before any numeric work (:meth:`predicted_flops`), r the flop rate measured on this
      solver's last factorization (before the first: a quarter of the dense product rate);
      once one plain factorization was measured, its time;
    * sharing m differing dofs with a base: (m²·h + m³/3) / r + (2/3) m³ / r_dense
      (:meth:`_trailing_cost`); without the ctypes binding m + 2 dense solve columns at the
      measured column time.

    A case joins the shared set only while the extra work it adds costs less than the
    factorization it saves; the others get the same treatment with the next base. ``choice``
    records what was done per distinct fixed set.

    Measured on the 30 mm cube (13 default cases, 166k dofs, loaded 2-core machine): the rest
    orientations fix whole faces and differ from every other case by 3.5k-5.0k dofs, the grip
    cases by 0.8k-2.9k; the planner shares only each grip's pressure case with its gravity case
    (Ω 0.8k-1.1k dofs, 0.5-1.0 s CPU each, against 21-30 s CPU per factorization) and factors
    the other 8 fixed sets: 208 s CPU in all. Separate factorizations of all 13 would cost
    more (on the 73k-dof cube: 96 s CPU against 68 s for the plan, one case 8.2 s). Hence the
    pinned FETI route (``FETI_MIN_FACTORIZATIONS``): ``bench/analysis.py`` on that cube (load
    about 10 on 2 cores) measured the whole default analysis at 7.0x one case and 1.48x one
    ccx solve, peak 2706 MB against ccx's 2945 MB; with the Schur plan (an earlier run) 14.2x,
    4.56x and 3513 MB against 2948 MB.
    """

    def __init__(self, K, backend=None, near_nullspace_fn=None, block=64, max_extra=6000,
                 node_order=None, route=None):
        # K: a sparse matrix, or NodeBlocks (then the CSR matrix is built only if a path needs
        # it: CHOLMOD with whole-node fixed sets works from the blocks alone)
        self.blocks = K if isinstance(K, NodeBlocks) else None
        self._K = None if self.blocks is not None else sp.csr_matrix(K)
        # fill-reducing order of all nodes (array or Future), restricted to each case's free
        # nodes; None: METIS on each case's free nodes
        self.node_order = node_order
        self.order_stats = getattr(node_order, "stats", {})  # filled by the ordering thread
        self.n = K.shape[0]
        self.backend = default_backend() if backend is None else backend
        self.near_nullspace_fn = near_nullspace_fn  # free-dof mask -> (n_free, 6) modes
        self.block = block
        self.max_extra = max_extra    # cap on shared extra dofs (dense m×m blocks, m² doubles)
        self.factor_time_hint = None  # seconds; tests set it huge to force sharing
        self.col_time = None          # measured seconds per right-hand-side column (batched)
        self.factor_time = None       # measured seconds of this solver's last plain factorization
        self.factor_rate = None       # measured flop/s of the last CHOLMOD factorization
        self.choice = []              # per distinct fixed set: "factor" or "shared(...)"
        self.plan_log = []            # per factorization: route, cases, predicted/measured s
        # None: choose (FETI_MIN_FACTORIZATIONS); "plan": the Schur planner above; "feti":
        # every case on one pinned factorization by CG on the support multipliers
        # (:mod:`pinned_feti`; needs near_nullspace_fn)
        self.route = route
        self.planned_factorizations = None
        self.n_factorizations = 0
        self.timings_s = {"factorize": 0.0, "solve": 0.0}
        self._nodes_graph = None

    @property
    def K(self):
        """The matrix as CSR (built from the blocks on first use)."""
        if self._K is None:
            self._K = self.blocks.to_csr()
        return self._K

    def _rows(self, dofs):
        """K[dofs] (CSR) for distinct dof ids, without building K when it is not built yet."""
        if self._K is None:
            return self.blocks.rows(dofs)
        return self._K[dofs]

    # -- ordering
    def _trailing_ok(self):
        """True when factorizations can keep a block last and expose its inverse."""
        return self.backend == "cholmod" and cholmod_c() is not None

    def _node_aligned(self, mask):
        if self.n % 3:
            return False
        m3 = mask.reshape(-1, 3)
        return bool(np.all(m3.all(axis=1) == m3.any(axis=1)))

    def _order(self, fixed, last=None):
        """Fill-reducing order of the free dofs of ``fixed``, with the dofs of ``last`` (mask)
        moved to the end (stable). METIS via CHOLMOD's analysis on the node graph (K[::3, ::3],
        3×3 blocks per node pair) when the masks are whole nodes, else on the dof graph."""
        cm = import_cholmod()
        last = np.zeros(self.n, dtype=bool) if last is None else last
        if self._node_aligned(fixed) and self._node_aligned(last) and self.node_order is not None:
            if not isinstance(self.node_order, np.ndarray):
                self.node_order = np.asarray(self.node_order.result())
            p = self.node_order[~fixed[3 * self.node_order]]
            p = np.concatenate([p[~last[3 * p]], p[last[3 * p]]])
            return (3 * p[:, None] + np.arange(3)).ravel()
        if self._node_aligned(fixed) and self._node_aligned(last):
            if self._nodes_graph is None and self.blocks is not None:
                self._nodes_graph = self.blocks.graph()
            elif self._nodes_graph is None:
                G = self.K[::3][:, ::3]
                self._nodes_graph = sp.csr_matrix((np.ones(G.nnz), G.indices, G.indptr),
                                                  shape=G.shape)
            free_n = np.flatnonzero(~fixed[::3])
            A = lower_permuted(self._nodes_graph, free_n)
            A.setdiag(A.shape[0])  # any SPD values: only the pattern matters to the ordering
            p = free_n[cm.analyze(A, ordering_method="metis").P()]
            p = np.concatenate([p[~last[3 * p]], p[last[3 * p]]])
            return (3 * p[:, None] + np.arange(3)).ravel()
        free = np.flatnonzero(~fixed)
        A = lower_permuted(self.K, free)
        p = free[cm.analyze(A, ordering_method="metis").P()]
        return np.concatenate([p[~last[p]], p[last[p]]])

    def _factor(self, fixed, last=None):
        free = np.flatnonzero(~fixed)
        if self.backend == "cholmod":
            t0 = time.perf_counter()
            order = self._order(fixed, last)
            m = 0 if last is None else int(np.count_nonzero(last))
            lower = None
            if self.blocks is not None and self._node_aligned(fixed):
                lower = self.blocks.lower_permuted(order[::3] // 3)
            f = factorize(self.K if lower is None else None, "cholmod", order=order,
                          trailing=m, lower=lower)
            f.time_s = time.perf_counter() - t0
        else:
            Kff = self.K[free][:, free]
            nns = None
            if self.backend in ("pyamg", "cg") and self.near_nullspace_fn is not None:
                nns = self.near_nullspace_fn(~fixed)
            f = factorize(Kff, self.backend, near_nullspace=nns)
        self.timings_s["factorize"] += f.time_s
        self.n_factorizations += 1
        return free, f

    def _measure_col_time(self, factor):
        k = min(32, self.block)
        b = np.random.default_rng(0).standard_normal((factor.n, k))
        t0 = time.perf_counter()
        factor.solve(b)
        self.col_time = (time.perf_counter() - t0) / k

    # -- planning
    def _omega(self, base, fx):
        """Rows of C for case mask ``fx`` against ``base``: R ∪ free neighbours of S (mask)."""
        om = fx & ~base
        S = np.flatnonzero(base & ~fx)
        if len(S):
            nb = np.zeros(self.n, dtype=bool)
            nb[self._rows(S).indices] = True
            om |= nb & ~base
        return om

    def _sparse_rate(self):
        """flop/s of CHOLMOD's factorization here: measured on this solver's last factorization,
        else a quarter of the dense product rate (measured 11 vs 35 Gflop/s at 210k dofs)."""
        if self.factor_rate is not None:
            return self.factor_rate
        return dense_flop_rate() / 4.0

    #: flops of the dof-level factor per flop of the node-graph factor (3×3 blocks: at most
    #: 27; measured 25.4 on the 73k-dof cube)
    DOF_PER_NODE_FLOPS = 25.4

    def predicted_flops(self, n_free):
        """Flops of one factorization before any numeric work: CHOLMOD's symbolic analysis of
        the node graph (done with the ordering, :func:`node_blocks.start_node_order`) times
        ``DOF_PER_NODE_FLOPS`` and (free / all dofs)², as nested dissection's n²; without it
        the model 2.5 n² (METIS on 3-D tet10 meshes: 2.3 n² flops at 46k dofs, 4.0 n² at
        210k)."""
        stats = self.order_stats
        if "node_flops" not in stats and hasattr(self.node_order, "result"):
            self.node_order.result()
        if stats.get("node_flops"):  # that of all nodes; fixed ones scale it as n² does
            return self.DOF_PER_NODE_FLOPS * stats["node_flops"] * (n_free / self.n) ** 2
        return 2.5 * float(n_free) ** 2

    def _factor_time_estimate(self, n_free):
        """Seconds of one more factorization: the hint, the last measured one, or the
        predicted flops (:meth:`predicted_flops`) at the sparse rate."""
        if self.factor_time_hint:
            return self.factor_time_hint
        if self.factor_time is not None:
            return self.factor_time
        return self.predicted_flops(n_free) / self._sparse_rate()

    def _trailing_cost(self, m, n_free):
        """Seconds that keeping m dofs last adds: the Schur rows (m²·h flops, h = 2 n^(2/3);
        measured +101 Gflop for m = 3279 at 210k dofs, model 87) and the dense m³/3 inside the
        factorization, then the inversion (2/3 m³ at the dense rate)."""
        h = 2.0 * float(n_free) ** (2.0 / 3.0)
        return ((m * m * h + m ** 3 / 3.0) / self._sparse_rate()
                + (2.0 / 3.0) * m ** 3 / dense_flop_rate())

    def _plan_trailing(self, base, pending):
        """Greedy: add cases (fewest differing dofs first) while each saves more than it adds."""
        n_free = self.n - int(np.count_nonzero(base))
        t_factor = self._factor_time_estimate(n_free)
        omega = np.zeros(self.n, dtype=bool)
        union = np.zeros(self.n, dtype=bool)
        chosen, later = [], []
        for fx, ix in sorted(pending, key=lambda g: int(np.count_nonzero(g[0] ^ base))):
            om = omega | self._omega(base, fx)
            m_old, m_new = int(np.count_nonzero(omega)), int(np.count_nonzero(om))
            extra = self._trailing_cost(m_new, n_free) - self._trailing_cost(m_old, n_free)
            if m_new <= self.max_extra and extra < t_factor:
                omega, chosen = om, chosen + [(fx, ix)]
                union |= fx ^ base
            else:
                later.append((fx, ix))
        return omega, union, chosen, later

    def solve(self, fixed_masks, rhs):
        """u (n, k) for bool fixed masks [(n,)] and right-hand sides [(n,)] (one per case).

        Dofs fixed in a case get u = 0; the rhs entries there are ignored.
        """
        fixed_masks = [np.asarray(m, dtype=bool) for m in fixed_masks]
        route = self.route
        free_everywhere = ~np.logical_or.reduce(fixed_masks)
        if (route is None and self.near_nullspace_fn is not None and self._trailing_ok()
                and np.count_nonzero(free_everywhere) >= 6):
            self.planned_factorizations = self._planned_factorizations(fixed_masks)
            if self.planned_factorizations >= self.FETI_MIN_FACTORIZATIONS:
                return self._solve_feti(fixed_masks, rhs, budget_factorizations=(
                    self.planned_factorizations - self.FETI_BUDGET_MARGIN))
        if route == "feti" and self.near_nullspace_fn is not None:
            return self._solve_feti(fixed_masks, rhs)
        out = np.zeros((self.n, len(fixed_masks)))
        groups = {}
        for i, m in enumerate(fixed_masks):
            groups.setdefault(m.tobytes(), []).append(i)
        pending = sorted(((fixed_masks[idx[0]], idx) for idx in groups.values()),
                         key=lambda g: int(g[0].sum()))
        rhs = np.column_stack([np.asarray(r, dtype=np.float64) for r in rhs])
        while pending:
            base, idx = pending.pop(0)  # the smallest fixed set left
            chosen, omega = [], None
            if pending and self._trailing_ok():
                omega, union, chosen, pending = self._plan_trailing(base, pending)
                if not chosen:
                    omega = None
            n_free = self.n - int(np.count_nonzero(base))
            predicted = self._factor_time_estimate(n_free)
            if omega is not None:
                predicted += self._trailing_cost(int(np.count_nonzero(omega)), n_free)
            free, f = self._factor(base, omega)
            self.plan_log.append({"route": "factor" if omega is None else
                                  f"factor + Schur of {int(np.count_nonzero(omega))} dofs",
                                  "cases": 1 + len(chosen), "predicted_s": predicted,
                                  "measured_s": f.time_s, "flops": getattr(f, "flops", 0.0),
                                  "predicted_flops": self.predicted_flops(n_free)})
            if getattr(f, "flops", 0) > 0:
                self.factor_rate = f.flops / max(f.time_s, 1e-9)
            if not chosen:
                self.factor_time = f.time_s
            t0 = time.perf_counter()
            if chosen:
                idx_all = [i for _, ix in chosen for i in ix]
                Y = f.solve(rhs[free][:, list(idx) + idx_all])  # base cases and K_ff⁻¹ b_f
                out[np.ix_(free, idx)] = Y[:, :len(idx)]
                self.choice.append("factor")
                self._solve_shared(base, free, f, union, chosen, rhs, out, Yf=Y[:, len(idx):],
                                   trailing=True)
            else:
                out[np.ix_(free, idx)] = f.solve(rhs[free][:, idx])
                self.choice.append("factor")
            if pending and not chosen and not self._trailing_ok():
                if self.col_time is None:
                    self._measure_col_time(f)
                t_factor = self.factor_time_hint or f.time_s
                union = np.zeros(self.n, dtype=bool)
                chosen, later = [], []
                for fx, ix in sorted(pending, key=lambda g: int(np.count_nonzero(g[0] ^ base))):
                    new = (fx ^ base) & ~union
                    n_new = int(np.count_nonzero(new))
                    if ((n_new + 2) * self.col_time < t_factor
                            and np.count_nonzero(union) + n_new <= self.max_extra):
                        union |= new
                        chosen.append((fx, ix))
                    else:
                        later.append((fx, ix))
                if chosen:
                    self._solve_shared(base, free, f, union, chosen, rhs, out)
                pending = later
            if hasattr(f, "close"):
                f.close()
            pending = sorted(pending, key=lambda g: int(g[0].sum()))
            self.timings_s["solve"] += time.perf_counter() - t0
        return out

    #: the pinned-FETI route replaces the plan from this many planned factorizations on:
    #: measured on the 73k-dof cube (13 cases), 22.4 s CPU for FETI (29-49 iterations)
    #: against 68 s for the plan's 8 factorizations and 8.2 s for one case, i.e. FETI costs
    #: about 2.7 single cases, more than a plan of 2 factorizations and less than one of 3
    FETI_MIN_FACTORIZATIONS = 4
    #: when chosen by the planner, FETI's CG may take (planned − margin) times the pinned
    #: factorization's measured time; cases not done by then get the Schur plan. On the demo
    #: figure (48.8k dofs, thin neck, 9 cases, 3 planned factorizations) unbounded FETI cost
    #: 9.3 single cases against 3.3 for the plan, so the choice must be bounded by a budget
    FETI_BUDGET_MARGIN = 2

    def _planned_factorizations(self, fixed_masks):
        """How many factorizations the Schur planner would make (its greedy rule on the
        predicted costs, no numeric work)."""
        seen = {m.tobytes(): m for m in fixed_masks}
        pending = sorted(((m, [i]) for i, m in enumerate(seen.values())),
                         key=lambda g: int(g[0].sum()))
        count = 0
        while pending:
            base, _ = pending.pop(0)
            count += 1
            if pending:
                _, _, _, pending = self._plan_trailing(base, pending)
            pending = sorted(pending, key=lambda g: int(g[0].sum()))
        return count

    def _solve_feti(self, fixed_masks, rhs, budget_factorizations=None):
        from stressrelief.core import pinned_feti

        t0 = time.perf_counter()
        n_free = self.n - int(np.count_nonzero(np.logical_and.reduce(fixed_masks))) - 6
        predicted = self._factor_time_estimate(n_free)
        modes = self.near_nullspace_fn(np.ones(self.n, dtype=bool))
        U, info = pinned_feti.solve(self.K, lambda A: factorize(A, self.backend), modes,
                                    fixed_masks, np.column_stack(rhs),
                                    budget_factorizations=budget_factorizations)
        f = info["factor"]
        self.n_factorizations += 1
        self.timings_s["factorize"] += f.time_s
        self.timings_s["solve"] += time.perf_counter() - t0 - f.time_s
        self.plan_log.append({"route": "pinned FETI", "cases": len(fixed_masks),
                              "predicted_s": predicted, "measured_s": f.time_s,
                              "flops": getattr(f, "flops", 0.0),
                              "predicted_flops": self.predicted_flops(n_free),
                              "iterations": info["iterations"],
                              "cg_s": time.perf_counter() - t0 - f.time_s})
        self.choice += [f"feti({it} iterations)" for it in info["iterations"]]
        bad = [i for i, ok in enumerate(info["converged"]) if not ok]
        if bad:  # exact factorizations for any case CG did not finish
            route, self.route = self.route, "plan"
            U[:, bad] = self.solve([fixed_masks[i] for i in bad], [rhs[i] for i in bad])
            self.route = route
        return U

    def _solve_shared(self, base, free, f, union, chosen, rhs, out, Yf=None, trailing=False):
        """Solve the ``chosen`` groups with the factor of ``base`` (see the class docstring).

        Yf: K_ff⁻¹ b_f of the chosen cases if already solved; trailing: take G = (K_ff⁻¹)_ΩΩ
        from the factor's trailing block (else, or if it cannot, dense back-substitutions).
        """
        G = f.trailing_inverse() if trailing else None
        S_all = np.flatnonzero(union & base)     # base dofs freed by some case
        R_all = np.flatnonzero(union & ~base)    # base-free dofs fixed by some case
        ns, nr = len(S_all), len(R_all)
        m = ns + nr
        pos = np.full(self.n, -1)
        pos[free] = np.arange(len(free))
        KS = self._rows(S_all)
        KfS = KS.T.tocsr()[free]  # = K[free][:, S_all] (K symmetric), no copy of K
        C = sp.hstack([KfS, sp.csc_matrix((np.ones(nr), (pos[R_all], np.arange(nr))),
                                                   shape=(len(free), nr))], format="csc")
        n_omega = None if G is None else len(G)
        if G is not None:
            # every nonzero row of C is in Ω: Cᵀ K_ff⁻¹ C = C_Ωᵀ G C_Ω (sparse × dense only);
            # G (m×m) is dropped as soon as it is used, for the peak memory
            C_om = C[pos[f.order[-n_omega:]]]
            if C_om.nnz != C.nnz:
                raise RuntimeError("internal: C has rows outside the trailing block")
            X = np.asarray(C_om.T @ G)
            del G
            CtY = np.asarray(C_om.T @ X.T)
            del X
        else:
            CtY = np.empty((m, m))
            for j0 in range(0, m, self.block):
                cols = slice(j0, min(m, j0 + self.block))
                CtY[:, cols] = C.T @ f.solve(C[:, cols].toarray())
        CtY += CtY.T  # symmetric in exact arithmetic
        CtY *= 0.5
        Kss = KS[:, S_all].toarray() if ns else np.zeros((0, 0))
        where = np.full(self.n, -1)
        where[S_all] = np.arange(ns)
        where[R_all] = ns + np.arange(nr)
        idx_all = [i for _, ix in chosen for i in ix]
        Bf = rhs[free][:, idx_all]
        Ctb = C.T @ (f.solve(Bf) if Yf is None else Yf)  # Cᵀ K_ff⁻¹ b_f, every case at once
        corr = np.zeros_like(Bf)
        zs = []
        col = 0
        for fx, ix in chosen:
            S = np.flatnonzero(base & ~fx)
            R = np.flatnonzero(fx & ~base)
            sel = np.concatenate([where[S], where[R]])
            k = len(ix)
            schur = -CtY[np.ix_(sel, sel)]
            schur[:len(S), :len(S)] += Kss[np.ix_(where[S], where[S])]
            bz = np.zeros((len(sel), k))
            bz[:len(S)] = rhs[S][:, ix]
            z = scipy.linalg.solve(schur, bz - Ctb[sel, col:col + k], assume_a="sym")
            corr[:, col:col + k] = C[:, sel] @ z
            zs.append((S, R, z))
            col += k
        Uf = f.solve(Bf - corr)
        via = "solves" if n_omega is None else f"Ω {n_omega}"
        col = 0
        for (_fx, ix), (S, R, z) in zip(chosen, zs):
            k = len(ix)
            u = np.zeros((self.n, k))
            u[free] = Uf[:, col:col + k]
            u[S] = z[:len(S)]
            u[R] = 0.0
            out[:, ix] = u
            self.choice.append(f"shared(base {self.n_factorizations}, {len(S)} freed + "
                               f"{len(R)} fixed dofs, {via})")
            col += k
