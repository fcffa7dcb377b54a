# SPDX-License-Identifier: LGPL-2.1-or-later
"""Many load cases on one stiffness matrix, each with its own fixed dofs (paper §3.2.1)."""

import time

import numpy as np
import scipy.sparse as sp

from stressrelief.core.cholmod_binding import METIS_LOCK, cholmod_c, import_cholmod
from stressrelief.core.factorization import (
    default_backend,
    dense_flop_rate,
    factorize,
    lower_permuted,
)
from stressrelief.core.feti_route import FetiRoute
from stressrelief.core.node_blocks import NodeBlocks
from stressrelief.core.schur_sharing import SchurPlan
from stressrelief.core.spring_cases import SpringCases


class MultiCaseSolver(SpringCases, FetiRoute, SchurPlan):
    """Solve ``K u = f`` for many load cases, each with its own set of fixed dofs (u = 0 there)
    or held by springs (soft fingers), on as few factorizations as the predicted costs allow.

    Routes (one module each, mixed in here):

    * cases held by springs beside the floor's pinned rest cases (the default analysis): ONE
      factorization of the body pinned at six dofs, balanced CG for the spring cases
      (:mod:`spring_cases`, :mod:`balanced_springs`);
    * rigidly supported cases: the Schur-complement plan (:mod:`schur_sharing`: cases that
      differ from a factored base by a few dofs share it exactly) or the pinned FETI route
      (:mod:`feti_route`: every case on one pinned factorization by CG on the support
      multipliers), whichever costs less.

    Cost model. The route is decided from predicted costs only, never from the clock, so the
    same input always takes the same route and gives the same numbers. Unit: one flop of
    CHOLMOD's supernodal factorization; ``bench/analysis.py`` prints every prediction against
    the measured seconds (``plan_log``; seconds = cost / the flop rate measured on the run's
    first factorization, for the report only):

    * one factorization of n_f free dofs: F(n_f), the flops CHOLMOD's symbolic analysis of the
      node graph gives before any numeric work (:meth:`predicted_flops`);
    * sharing m differing dofs with a base: :meth:`schur_sharing.SchurPlan._trailing_cost`;
    * a forward and back substitution of k columns: 4·nnz(L)·(k + ``SOLVE_CALL_COLUMNS``)
      flops at ``SOLVE_WEIGHT`` (memory-bound; nnz(L) from the same symbolic analysis,
      :meth:`predicted_lnz`);
    * the pinned FETI route: :mod:`feti_route`.

    ``choice`` records what was done per distinct fixed set, ``plan_log`` per factorization.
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
        self.factor_cost_hint = None  # cost of a factorization (flops); tests force sharing
        self.col_time = None          # measured seconds per rhs column (no-binding path only)
        self.factor_time = None       # measured seconds of the last plain factorization (same)
        self.factor_rate = None       # flop/s of the first CHOLMOD factorization (reports only)
        self.choice = []              # per distinct fixed set: "factor" or "shared(...)"
        self.plan_log = []            # per factorization: route, cases, predicted/measured s
        # None: choose (the cost model above); "plan": the Schur planner above; "feti":
        # every case on one pinned factorization by CG on the support multipliers
        # (:mod:`pinned_feti`; needs near_nullspace_fn)
        self.route = route
        self.planned_factorizations = None
        self.route_costs = {}         # predicted cost of each route when the planner chose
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
            with METIS_LOCK:  # METIS is not thread-safe (the node ordering may run)
                p = free_n[cm.analyze(A, ordering_method="metis").P()]
            p = np.concatenate([p[~last[3 * p]], p[last[3 * p]]])
            return (3 * p[:, None] + np.arange(3)).ravel()
        free = np.flatnonzero(~fixed)
        A = lower_permuted(self.K, free)
        with METIS_LOCK:
            p = free[cm.analyze(A, ordering_method="metis").P()]
        return np.concatenate([p[~last[p]], p[last[p]]])

    def _factor(self, fixed, last=None):
        free = np.flatnonzero(~fixed)
        if self.backend == "cholmod":
            t0, c0 = time.perf_counter(), time.process_time()
            order = self._order(fixed, last)
            m = 0 if last is None else int(np.count_nonzero(last))
            lower = None
            if self.blocks is not None and self._node_aligned(fixed):
                lower = self.blocks.lower_permuted(order[::3] // 3)
            f = factorize(self.K if lower is None else None, "cholmod", order=order,
                          trailing=m, lower=lower)
            f.time_s = time.perf_counter() - t0
            f.cpu_s = time.process_time() - c0
        else:
            Kff = self.K[free][:, free]
            nns = None
            if self.backend in ("pyamg", "cg") and self.near_nullspace_fn is not None:
                nns = self.near_nullspace_fn(~fixed)
            f = factorize(Kff, self.backend, near_nullspace=nns)
        self.timings_s["factorize"] += f.time_s
        self.n_factorizations += 1
        return free, f

    def _rate(self):
        """flop/s to turn predicted costs into predicted seconds, for the reports only: that of
        this solver's first CHOLMOD factorization, else a quarter of the dense product rate."""
        if self.factor_rate is not None:
            return self.factor_rate
        return dense_flop_rate() / 4.0

    #: flops of the dof-level factor per flop of the node-graph factor (3×3 blocks: at most
    #: 27; measured 25.4 on the 73k-dof cube)
    DOF_PER_NODE_FLOPS = 25.4
    #: cost of a substitution flop in factorization flops, and the columns' worth of reading
    #: the factor once per call: measured (2 threads) on box meshes of 26k and 71k dofs, a
    #: 1-column solve cost 6.7-10.5 and a 13-column one 1.7-4.0 factorization flops per
    #: substitution flop (the model: 10 and 3.1)
    SOLVE_WEIGHT = 2.5
    SOLVE_CALL_COLUMNS = 3

    def predicted_flops(self, n_free):
        """Flops of one factorization before any numeric work: CHOLMOD's symbolic analysis of
        the node graph (done with the ordering, :func:`node_blocks.start_node_order`) times
        ``DOF_PER_NODE_FLOPS`` and (free / all dofs)², as nested dissection's n²; without it
        the model 2.5 n² (METIS on 3-D tet10 meshes: 2.3 n² flops at 46k dofs, 4.0 n² at
        210k)."""
        stats = self._stats()
        if stats.get("node_flops"):  # that of all nodes; fixed ones scale it as n² does
            return self.DOF_PER_NODE_FLOPS * stats["node_flops"] * (n_free / self.n) ** 2
        return 2.5 * float(n_free) ** 2

    def predicted_lnz(self, n_free):
        """Nonzeros of the factor: the node-graph analysis' times 9 (3×3 blocks) and
        (free / all dofs)^(4/3) (nested dissection in 3-D); without it 19 n^(4/3) (measured
        17.8-19.4 on box meshes of 26k-71k dofs)."""
        stats = self._stats()
        if stats.get("node_lnz"):
            return 9.0 * stats["node_lnz"] * (n_free / self.n) ** (4.0 / 3.0)
        return 19.0 * float(n_free) ** (4.0 / 3.0)

    def _stats(self):
        if "node_flops" not in self.order_stats and hasattr(self.node_order, "result"):
            self.node_order.result()
        return self.order_stats

    def factor_cost(self, n_free):
        """Predicted cost of one factorization (the hint if set, else its flops)."""
        if self.factor_cost_hint:
            return float(self.factor_cost_hint)
        return self.predicted_flops(n_free)

    def solve_cost(self, n_free, k):
        """Predicted cost of one batched substitution of k columns."""
        return (4.0 * self.predicted_lnz(n_free) * self.SOLVE_WEIGHT
                * (k + self.SOLVE_CALL_COLUMNS))

    def solve(self, fixed_masks, rhs, springs=None):
        """u (n, k) for bool fixed masks [(n,)] and right-hand sides [(n,)] (one per case).

        Dofs fixed in a case get u = 0; the rhs entries there are ignored. ``springs``:
        optional, per case None or (dofs (m,), Ks (m, m) N/mm): that case's mask is exactly
        ``dofs``, held by springs to the ground (K + E Ks Eᵀ) instead of u = 0 (soft fingers);
        see :meth:`_solve_with_springs`.
        """
        fixed_masks = [np.asarray(m, dtype=bool) for m in fixed_masks]
        if springs is not None and any(sp_ is not None for sp_ in springs):
            return self._solve_with_springs(fixed_masks, rhs, springs)
        route = self.route
        free_everywhere = ~np.logical_or.reduce(fixed_masks)
        if (route is None and self.near_nullspace_fn is not None and self._trailing_ok()
                and np.count_nonzero(free_everywhere) >= 6):
            self.planned_factorizations, plan_cost = self._plan_cost(fixed_masks)
            fixed_cost, iteration_cost = self._feti_costs(fixed_masks)
            expected = fixed_cost + self.FETI_EXPECTED_ITERATIONS * iteration_cost(
                len(fixed_masks))
            self.route_costs = {"plan": plan_cost, "feti_expected": expected}
            if expected <= plan_cost:
                return self._solve_feti(fixed_masks, rhs,
                                        budget=self._feti_budget(plan_cost, fixed_cost))
        if route == "feti" and self.near_nullspace_fn is not None:
            return self._solve_feti(fixed_masks, rhs)
        return self._solve_plan(fixed_masks, rhs)

    def _note_rate(self, f):
        if self.factor_rate is None and getattr(f, "flops", 0) > 0:
            self.factor_rate = f.flops / max(f.time_s, 1e-9)

    def _log_factor(self, route, cases, f, n_free, **extra):
        """One ``plan_log`` entry: a factorization's predicted and measured cost, and extras."""
        self.plan_log.append({"route": route, "cases": cases,
                              "predicted_cost": self.factor_cost(n_free),
                              "predicted_s": self.factor_cost(n_free) / self._rate(),
                              "measured_s": f.time_s, "measured_cpu_s": getattr(f, "cpu_s", 0.0),
                              "flops": getattr(f, "flops", 0.0),
                              "predicted_flops": self.predicted_flops(n_free),
                              "lnz": getattr(f, "lnz", 0.0),
                              "predicted_lnz": self.predicted_lnz(n_free), **extra})
