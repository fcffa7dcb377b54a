# SPDX-License-Identifier: LGPL-2.1-or-later
"""Cases held by springs (soft fingers) beside the floor's pinned rest cases, on one shared
factorization: by balanced CG (:mod:`balanced_springs`) on the factor of the body pinned at six
dofs, or by the exact block elimination (:mod:`schur_sharing`) with the springs' flexibility in
its D block. A mixin of :class:`multicase.MultiCaseSolver`.
"""

import time

import numpy as np


class SpringCases:
    """Soft-finger routes of :class:`multicase.MultiCaseSolver`."""

    @staticmethod
    def _always_held(fixed_masks, springs):
        """(rigid, always): per case the dofs it holds rigidly (its mask without its spring
        dofs), and the dofs every case holds rigidly (e.g. nodes no element uses; a spring
        case's spring dofs are not rigid, or a lone spring case would look clamped on its own
        pads)."""
        rigid = [m.copy() for m in fixed_masks]
        for m, s in zip(rigid, springs):  # loop over load cases
            if s is not None:
                m[np.asarray(s[0])] = False
        return rigid, np.logical_and.reduce(rigid)

    #: keep the pinned base's factor after the solve (``kept_base``: (mask, free dofs, factor))
    #: for another solve on the same K: the correction loop evaluates a lone candidate's judged
    #: cases on the mesh (and K) of its full analysis (``analysis._model_of``)
    keep_base = False
    kept_base = None
    #: a kept base offered to this solver (``kept_base`` of a solver of the same K); spring
    #: cases that do not hold its pins use it instead of six pins of their own (the same
    #: solution to the CG tolerance, :data:`SPRING_TOL`: the pins only fix K's rigid modes)
    reusable_base = None

    def release_kept_base(self):
        """Free the kept or offered factor (its memory: the size of a factorization)."""
        for kept in (self.kept_base, self.reusable_base):
            if kept is not None and hasattr(kept[2], "close"):
                kept[2].close()
        self.kept_base = self.reusable_base = None

    @staticmethod
    def _six_pins(mask, always, modes):
        """Does ``mask`` hold, besides ``always``, exactly six dofs that remove every rigid
        motion (``modes``: the near-nullspace with ``always`` zeroed)?"""
        held = mask & ~always
        return bool(np.count_nonzero(held) == 6 and np.linalg.matrix_rank(modes[held]) == 6)

    @classmethod
    def _base_serves(cls, mask, always, modes, spring_dofs):
        """Can the pinned base ``mask`` carry these spring cases: it holds every dof they all
        hold, six more that remove every rigid motion, and none of their spring dofs."""
        return bool(np.array_equal(mask & always, always) and cls._six_pins(mask, always, modes)
                    and not (mask & ~always & spring_dofs).any())

    #: CG iterations after which a spring case is solved by the exact block elimination
    SPRING_MAX_ITERATIONS = 200
    #: relative residual the balanced CG of the spring cases reaches
    SPRING_TOL = 1e-10

    def _solve_with_springs(self, fixed_masks, rhs, springs):
        """Cases held by springs on their patch dofs (soft fingers), on ONE factorization.

        The base is the body pinned at six statically determinate dofs: the rest cases' pins
        (their fixed set, if it holds exactly six dofs besides those held in every case and
        they remove every rigid motion), else six pins chosen here. The base's own cases are
        solved by substitution; the spring cases by balanced CG on the same factor
        (:mod:`balanced_springs`: one batched substitution per
        iteration, whatever the number of patch dofs; a case whose true residual stays above 1e-8
        gets a few rounds of iterative refinement first); any case that CG does not finish in
        ``SPRING_MAX_ITERATIONS`` goes to the exact block elimination
        (:meth:`_solve_with_springs_exact`), and so does everything without rigid modes. Any
        backend serves (an iterative one gives K⁺ to its own 1e-10 tolerance). Other cases go
        through :meth:`solve`.
        """
        from stressrelief.core import balanced_springs, pinned_feti

        k = len(fixed_masks)
        if self.near_nullspace_fn is None:
            return self._solve_with_springs_exact(fixed_masks, rhs, springs)
        rhs = np.column_stack([np.asarray(r, dtype=np.float64) for r in rhs])
        sp_idx = [i for i in range(k) if springs[i] is not None]
        other = [i for i in range(k) if springs[i] is None]
        rigid, always = self._always_held(fixed_masks, springs)
        modes = self.near_nullspace_fn(np.ones(self.n, dtype=bool)).copy()
        modes[always] = 0.0
        # a spring case must hold nothing rigidly besides the dofs every case holds
        exact = [i for i in sp_idx if rigid[i][~always].any()]
        sp_idx = [i for i in sp_idx if i not in exact]
        if not sp_idx:
            return self._solve_with_springs_exact(fixed_masks, list(rhs.T), springs)
        base = None
        for m in sorted({fixed_masks[i].tobytes(): fixed_masks[i] for i in other}.values(),
                        key=lambda m: int(m.sum())):
            if self._six_pins(m, always, modes):
                base = m
                break
        spring_dofs = np.logical_or.reduce([fixed_masks[i] for i in sp_idx]) & ~always
        kept = self.reusable_base
        if base is None and kept is not None and self._base_serves(kept[0], always, modes,
                                                                   spring_dofs):
            base = kept[0]  # a base of this K already factored: no factorization
        if base is None:
            allowed = ~always & ~spring_dofs
            if np.count_nonzero(allowed) < 6:
                allowed = ~always
            base = always.copy()
            base[pinned_feti.pins(modes, allowed)] = True
        base_idx = [i for i in other if np.array_equal(fixed_masks[i], base)]
        out = np.zeros((self.n, k))
        t0 = time.perf_counter()
        reused = kept is not None and np.array_equal(kept[0], base)
        if reused:
            free, f = kept[1], kept[2]
        else:
            self.release_kept_base()  # before the new factorization: one factor in memory
            free, f = self._factor(base)
        self.reusable_base = None
        self._note_rate(f)
        if base_idx:
            out[np.ix_(free, base_idx)] = f.solve(rhs[free][:, base_idx])
        self.choice += ["factor"] * len(base_idx)

        def kplus(B):
            Y = np.zeros_like(B)
            Y[free] = f.solve(B[free])
            return Y

        def matvec_k(X):
            Y = self.blocks.matvec(X) if self.blocks is not None else self.K @ X
            Y[always] = 0.0
            return Y

        t1, c1 = time.perf_counter(), time.process_time()
        B = rhs[:, sp_idx].copy()
        B[always] = 0.0
        U, info = balanced_springs.solve(matvec_k, kplus, modes,
                                         [springs[i] for i in sp_idx], B, tol=self.SPRING_TOL,
                                         maxiter=self.SPRING_MAX_ITERATIONS)
        cg_s = time.perf_counter() - t1
        n_free = len(free)
        its = info["iterations"]
        # the model: one batched substitution of the cases still iterating per iteration
        # (the products with K, sparse and far cheaper, are left out)
        cg_cost = sum(self.solve_cost(n_free, sum(1 for i in its if i > j))
                      for j in range(max(its, default=0)))
        self._log_factor("pinned factor + springs by balanced CG",
                         len(base_idx) + len(sp_idx), f, n_free, iterations=its,
                         expected_iterations=None, cg_predicted_cost=cg_cost,
                         cg_predicted_s=cg_cost / self._rate(), cg_s=cg_s,
                         cg_cpu_s=time.process_time() - c1, residual=info["residual"],
                         reused_factor=reused)
        if self.keep_base:
            self.kept_base = (base, free, f)
        elif hasattr(f, "close"):
            f.close()
        self.timings_s["solve"] += time.perf_counter() - t0 - (0.0 if reused else f.time_s)
        bad = []
        for j, i in enumerate(sp_idx):
            if info["converged"][j]:
                out[:, i] = U[:, j]
                self.choice.append(f"springs by balanced CG ({its[j]} iterations)")
            else:
                bad.append(i)
        rest = [i for i in other if i not in base_idx] + bad + exact
        if rest:
            out[:, rest] = self._solve_with_springs_exact(
                [fixed_masks[i] for i in rest], [rhs[:, i] for i in rest],
                [springs[i] for i in rest]) if any(springs[i] is not None for i in rest) \
                else self.solve([fixed_masks[i] for i in rest], [rhs[:, i] for i in rest])
        return out

    def _solve_with_springs_exact(self, fixed_masks, rhs, springs):
        """Cases held by springs on their patch dofs R, on one shared factorization.

        The spring terms touch only R, so a spring case is the block elimination of the class
        docstring with R's multipliers λ = Ks u_R (the springs' force) instead of u_R = 0: its
        D block gets −Ks⁻¹ (u_R = Ks⁻¹ λ), and the rigid clamp is the limit Ks → ∞. The base is
        the smallest fixed set of the other cases if it holds no spring dof and every rigid
        motion (the rest cases' six pins), else six pins away from the springs; every spring
        case shares it (Ω = its patch dofs and the pins' neighbours, ordered last). The other
        cases go through :meth:`solve`.
        """
        from stressrelief.core import pinned_feti

        k = len(fixed_masks)
        rhs = np.column_stack([np.asarray(r, dtype=np.float64) for r in rhs])
        out = np.zeros((self.n, k))
        sp_idx = [i for i in range(k) if springs[i] is not None]
        other = [i for i in range(k) if springs[i] is None]
        _, always = self._always_held(fixed_masks, springs)
        spring_dofs = np.logical_or.reduce([fixed_masks[i] for i in sp_idx]) & ~always
        modes = self.near_nullspace_fn(np.ones(self.n, dtype=bool))
        base = None
        for m in sorted({fixed_masks[i].tobytes(): fixed_masks[i] for i in other}.values(),
                        key=lambda m: int(m.sum())):
            if not (m & spring_dofs).any() and np.linalg.matrix_rank(modes[m & ~always]) == 6:
                base = m
                break
        if base is None:
            base = always.copy()
            base[pinned_feti.pins(modes, ~spring_dofs & ~always)] = True
        base_idx = [i for i in other if np.array_equal(fixed_masks[i], base)]
        chosen = [(fixed_masks[i], [i]) for i in sp_idx]
        omega = np.zeros(self.n, dtype=bool)
        union = np.zeros(self.n, dtype=bool)
        for fx, _ in chosen:
            omega |= self._omega(base, fx)
            union |= fx ^ base
        trailing = self._trailing_ok()
        t0 = time.perf_counter()
        free, f = self._factor(base, omega if trailing else None)
        self.plan_log.append({"route": f"factor + springs on {int(np.count_nonzero(omega))} "
                              "dofs", "cases": len(base_idx) + len(sp_idx),
                              "measured_s": f.time_s, "flops": getattr(f, "flops", 0.0)})
        Y = f.solve(rhs[free][:, base_idx + sp_idx])
        out[np.ix_(free, base_idx)] = Y[:, :len(base_idx)]
        self.choice += ["factor"] * len(base_idx)
        self._solve_shared(base, free, f, union, chosen, rhs, out, Yf=Y[:, len(base_idx):],
                           trailing=trailing, springs={i: springs[i] for i in sp_idx})
        if hasattr(f, "close"):
            f.close()
        self.timings_s["solve"] += time.perf_counter() - t0 - f.time_s
        left = [i for i in other if i not in base_idx]
        if left:
            out[:, left] = self.solve([fixed_masks[i] for i in left],
                                      [rhs[:, i] for i in left])
        return out
