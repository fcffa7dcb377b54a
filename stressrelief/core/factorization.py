# SPDX-License-Identifier: LGPL-2.1-or-later
"""One SPD factorization ``K -> Factor`` with ``Factor.solve(b)`` over three back-ends
(CHOLMOD, pyamg CG, SuperLU); see :mod:`solvers` for how they compare."""

import ctypes
import importlib
import sys
import time

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stressrelief.core.cholmod_binding import METIS_LOCK, CholmodC, cholmod_c, import_cholmod
from stressrelief.core.errors import InputError

BACKENDS = ("cholmod", "pyamg", "cg", "scipy")
#: dofs up to which the "cg" back-end uses SuperLU instead (direct, and as fast when this small).
#: Measured, one gravity case on a tet10 box, CPU s SuperLU / aggregation CG: 0.53 / 0.40 at
#: 8.0k dofs, 7.8 / 2.0 at 24.8k; the issue's 166k-dof cube ran past 20 CPU-min on SuperLU.
SUPERLU_MAX_DOFS = 5000
_WARNED = []

def _import_pyamg():
    try:
        return importlib.import_module("pyamg")
    except ImportError:
        return None


def available_backends():
    """Names of the back-ends importable here, fastest first."""
    found = []
    if import_cholmod() is not None:
        found.append("cholmod")
    if _import_pyamg() is not None:
        found.append("pyamg")
    found += ["cg", "scipy"]
    return found


def default_backend():
    """The fastest available back-end: CHOLMOD, else pyamg CG, else SciPy CG with our own
    smoothed aggregation (:mod:`aggregation_cg`); never SuperLU above ``SUPERLU_MAX_DOFS``.

    Without CHOLMOD this says so once per process, one line on stderr (FreeCAD's report view
    shows stderr), naming the fix. pyamg is imported only when CHOLMOD is missing (its import
    alone takes 0.3 s)."""
    if import_cholmod() is not None:
        return "cholmod"
    name = available_backends()[0]
    if not _WARNED:
        _WARNED.append(name)
        via = "pyamg" if name == "pyamg" else "SciPy"
        sys.stderr.write("stressrelief: scikit-sparse (CHOLMOD) is not importable, so the FEM "
                         f"uses the slower iterative solver ({via} CG); to fix, install "
                         "scikit-sparse into FreeCAD's package folder (make setup)\n")
    return name


def rigid_body_modes(coords):
    """(3n, 6) rigid-body displacement modes (3 translations, 3 rotations) of points ``coords``.

    ``coords`` (n, 3) mm; dofs are interleaved x, y, z per point. Used as pyamg's near-nullspace
    and by the tests (``K @ modes`` is zero for an unconstrained body).
    """
    c = np.asarray(coords, dtype=np.float64)
    c = c - c.mean(axis=0)
    n = len(c)
    modes = np.zeros((n, 3, 6))
    modes[:, 0, 0] = modes[:, 1, 1] = modes[:, 2, 2] = 1.0
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    modes[:, 0, 3], modes[:, 1, 3] = -y, x    # rotation about z
    modes[:, 1, 4], modes[:, 2, 4] = -z, y    # rotation about x
    modes[:, 0, 5], modes[:, 2, 5] = z, -x    # rotation about y
    scale = max(np.abs(c).max(), 1e-300)
    modes[:, :, 3:] /= scale                  # comparable column norms help the AMG set-up
    return modes.reshape(3 * n, 6)


class Factor:
    """A prepared solver for one SPD matrix. ``solve(b)`` takes (n,) or (n, k) arrays."""

    backend = ""

    def __init__(self, n):
        self.n = n
        self.time_s = 0.0  # wall time of the factorization / set-up

    def solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, matrix has {self.n}")
        if b.ndim == 1:
            return self._solve(b[:, None])[:, 0]
        return self._solve(b)

    __call__ = solve


def lower_permuted(K, order):
    """Lower triangle of ``K[order][:, order]`` as CSC (sorted), from a symmetric CSR ``K``.

    One pass over K's entries (no two fancy-index slices and no tril of the full copy)."""
    K = sp.csr_matrix(K)
    n_new = len(order)
    iperm = np.full(K.shape[0], -1, dtype=np.int32 if K.shape[0] < 2 ** 31 - 1 else np.int64)
    iperm[order] = np.arange(n_new)
    r = np.repeat(iperm, np.diff(K.indptr))
    c = iperm[K.indices]
    keep = (r >= c) & (c >= 0)
    A = sp.csc_matrix((K.data[keep], (r[keep], c[keep])), shape=(n_new, n_new))
    A.sum_duplicates()
    return A


class CholmodFactor(Factor):
    """Supernodal CHOLMOD Cholesky of an SPD ``K``.

    ``order`` (optional): the dofs of K to keep (the free ones), in a fill-reducing order
    computed by the caller (see
    :meth:`MultiCaseSolver._order`: METIS on the node graph, 9× fewer edges than the dof graph,
    about 3 s less analysis at 210k dofs than CHOLMOD's default AMD-then-METIS trial); the
    matrix ``K[order][:, order]`` is extracted and factored in that order, and :meth:`solve`
    takes right-hand sides over ``sorted(order)``. Without it K itself is factored in CHOLMOD's
    own order.
    ``trailing`` m > 0: the last m entries of ``order`` are kept last (they must be, for
    :meth:`trailing_inverse`); needs the ctypes binding, else it is ignored.
    ``lower``: the lower triangle of ``K[order][:, order]`` (CSC) when the caller has it
    (:meth:`NodeBlocks.lower_permuted`), saving its extraction from K.
    """

    backend = "cholmod"

    def __init__(self, K, cholmod, order=None, trailing=0, lower=None):
        self.order = None if order is None else np.asarray(order, dtype=np.int64)
        super().__init__(K.shape[0] if order is None else len(self.order))
        # solve() takes right-hand sides over sorted(order) (the free dofs in increasing order)
        self._unrank = None if order is None else np.argsort(self.order)
        self._rank = None if order is None else np.argsort(self._unrank)
        self.trailing = 0
        self._f = None
        self._c = None
        if self.order is None:
            # CHOLMOD reads only the lower triangle of a CSC matrix; the transpose of a symmetric
            # CSR matrix is that matrix in CSC, without a copy.
            A = K.T if sp.isspmatrix_csr(K) else sp.csc_matrix(K)
        elif lower is not None:
            A = lower
        else:
            A = lower_permuted(K, self.order)
        lib = cholmod_c() if self.order is not None else None
        if lib is not None:
            self._factor_c(lib, A, int(trailing))
            return
        try:
            with METIS_LOCK:  # the default ordering may try METIS, which is not thread-safe
                self._f = cholmod.cholesky(A, ordering_method="natural" if self.order
                                           is not None else "default")
        except cholmod.CholmodNotPositiveDefiniteError as err:
            raise self._not_pd() from err

    @staticmethod
    def _not_pd():
        return InputError("The stiffness matrix is not positive definite: the supports do not "
                          "hold the part, or the mesh has disconnected pieces. Fix more nodes "
                          "or repair the mesh.", defect="singular")

    # -- ctypes path
    def _factor_c(self, lib, A, trailing):
        n = A.shape[0]
        common = ctypes.create_string_buffer(CholmodC.COMMON_BYTES)
        addr = ctypes.addressof(common)
        lib.lib.cholmod_l_start(common)
        ci = ctypes.c_int
        ci.from_address(addr + CholmodC.OFF_PRINT).value = 0
        ci.from_address(addr + CholmodC.OFF_SUPERNODAL).value = 2       # CHOLMOD_SUPERNODAL
        ci.from_address(addr + CholmodC.OFF_QUICK_RETURN).value = 1
        ci.from_address(addr + CholmodC.OFF_NMETHODS).value = 1
        ci.from_address(addr + CholmodC.OFF_METHOD0_ORDERING).value = 0  # CHOLMOD_NATURAL
        # With a block to keep last, no postordering: CHOLMOD's postorder may move a few dofs of
        # Ω (roots of small subtrees) to the front. The order given is METIS' postordered one
        # with Ω moved last, which keeps the supernodes.
        ci.from_address(addr + CholmodC.OFF_POSTORDER).value = 0 if trailing else 1
        self._lib, self._common = lib, common
        indptr = np.ascontiguousarray(A.indptr, dtype=np.int64)
        indices = np.ascontiguousarray(A.indices, dtype=np.int64)
        data = np.ascontiguousarray(A.data, dtype=np.float64)
        S = CholmodC.Sparse(n, n, len(data), indptr.ctypes.data, indices.ctypes.data, None,
                             data.ctypes.data, None, -1, 2, 1, 0, 1, 1)  # lower, LONG, REAL
        L = lib.lib.cholmod_l_analyze(ctypes.byref(S), common)
        if not L:
            lib.lib.cholmod_l_finish(common)
            raise MemoryError("CHOLMOD analysis failed (out of memory?)")
        self._c = ctypes.c_void_p(L)
        self.flops = ctypes.c_double.from_address(addr + CholmodC.OFF_FL).value
        self.lnz = ctypes.c_double.from_address(addr + CholmodC.OFF_LNZ).value
        ok = lib.lib.cholmod_l_factorize(ctypes.byref(S), self._c, common)
        minor = ctypes.c_size_t.from_address(L + CholmodC.F_MINOR).value
        if not ok or minor < n:
            self.close()
            if not ok:
                raise MemoryError("CHOLMOD factorization failed (out of memory?)")
            raise self._not_pd()
        self.trailing = trailing

    def _ptr(self, off):
        return ctypes.c_void_p.from_address(self._c.value + off).value

    def _array(self, off, count, dtype):
        buf = (ctypes.c_char * (count * np.dtype(dtype).itemsize)).from_address(self._ptr(off))
        return np.frombuffer(buf, dtype=dtype, count=count)

    def trailing_inverse(self):
        """``(K⁻¹)_ΩΩ`` (m×m) for Ω = the last ``trailing`` entries of ``order``, or None.

        With Ω last, ``P K Pᵀ = L Lᵀ`` has the trailing block ``L_ΩΩ L_ΩΩᵀ`` = the Schur complement
        of Ω, whose inverse is the Ω×Ω block of K⁻¹. L_ΩΩ is read from the last supernodes."""
        if not self.trailing or self._c is None:
            return None
        ci = ctypes.c_int
        if not (ci.from_address(self._c.value + CholmodC.F_IS_SUPER).value
                and ci.from_address(self._c.value + CholmodC.F_IS_LL).value
                and ci.from_address(self._c.value + CholmodC.F_ITYPE).value == 2):
            return None  # not a supernodal LL' factor with 64-bit indices: dense solves instead
        n = self.n
        # CHOLMOD's postordering of the elimination tree may slip a few other dofs (leaves hanging
        # off the chain of Ω) in between: take the trailing block from the first Ω on, and keep
        # the Ω rows and columns of its inverse at the end.
        perm = self._array(CholmodC.F_PERM, n, np.int64)
        tail = np.flatnonzero(perm >= n - self.trailing)
        t0 = int(tail[0])
        m = n - t0
        if m > 2 * self.trailing + 64:  # not kept together: dense solves instead
            return None
        ns = ctypes.c_size_t.from_address(self._c.value + CholmodC.F_NSUPER).value
        sup = self._array(CholmodC.F_SUPER, ns + 1, np.int64)
        pi = self._array(CholmodC.F_PI, ns + 1, np.int64)
        px = self._array(CholmodC.F_PX, ns + 1, np.int64)
        s = self._array(CholmodC.F_S, int(pi[ns]), np.int64)
        xp = self._ptr(CholmodC.F_X)
        Lt = np.zeros((m, m), order="F")
        k_first = int(np.searchsorted(sup, t0, side="right")) - 1
        for k in range(k_first, ns):
            c0, c1 = int(sup[k]), int(sup[k + 1])
            rows = s[pi[k]:pi[k + 1]]
            nr = len(rows)
            buf = (ctypes.c_double * (nr * (c1 - c0))).from_address(xp + 8 * int(px[k]))
            blk = np.frombuffer(buf).reshape(c1 - c0, nr).T   # column-major nr × nc
            j0 = max(c0, t0)
            sel = rows >= t0
            Lt[np.ix_(rows[sel] - t0, np.arange(j0, c1) - t0)] = blk[sel][:, j0 - c0:]
        Lt = np.tril(Lt)
        G, info = scipy.linalg.lapack.dpotri(Lt, lower=1, overwrite_c=1)
        if info != 0:
            return None
        G = np.tril(G) + np.tril(G, -1).T
        # trailing column j of L is entry perm[t0 + j] of the permuted matrix; Ω is its last
        # ``trailing`` entries, in order
        w = perm[t0:] - (n - self.trailing)
        keep = np.flatnonzero(w >= 0)
        keep = keep[np.argsort(w[keep])]
        if len(keep) != m or not np.array_equal(keep, np.arange(m)):
            G = G[np.ix_(keep, keep)]
        return G

    def _solve(self, b):
        if self.order is not None:
            b = b[self._rank]
        if self._f is not None:
            x = np.asarray(self._f.solve_A(np.ascontiguousarray(b)))
        else:
            B = np.asfortranarray(b, dtype=np.float64)
            n, k = B.shape
            D = CholmodC.Dense(n, k, n * k, n, B.ctypes.data, None, 1, 0)
            X = self._lib.lib.cholmod_l_solve(0, self._c, ctypes.byref(D), self._common)
            if not X:
                raise MemoryError("CHOLMOD solve failed (out of memory?)")
            xp = ctypes.c_void_p.from_address(X + 32).value   # cholmod_dense.x
            x = np.frombuffer((ctypes.c_double * (n * k)).from_address(xp),
                              count=n * k).reshape(k, n).T.copy()
            self._lib.lib.cholmod_l_free_dense(ctypes.byref(ctypes.c_void_p(X)), self._common)
        if self.order is not None:
            return x[self._unrank]
        return x

    def close(self):
        """Free CHOLMOD's memory now (also done when the object is collected)."""
        if self._c is not None:
            self._lib.lib.cholmod_l_free_factor(ctypes.byref(self._c), self._common)
            self._lib.lib.cholmod_l_finish(self._common)
            self._c = None
        self._f = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


class PyamgFactor(Factor):
    backend = "pyamg"

    def __init__(self, K, pyamg, near_nullspace=None, tol=1e-12, maxiter=500):
        super().__init__(K.shape[0])
        K = sp.csr_matrix(K)
        B = None if near_nullspace is None else np.asarray(near_nullspace, dtype=np.float64)
        self._K = K
        # Nodal (3×3 block) aggregation, evolution strength and energy-minimizing prolongation:
        # with pyamg's defaults (symmetric strength, Jacobi prolongation) CG stalled or diverged
        # on P2 elasticity beyond ~10k dofs here; this set converged in ~25 iterations.
        A = sp.bsr_matrix(K, blocksize=(3, 3)) if K.shape[0] % 3 == 0 else K
        self._ml = pyamg.smoothed_aggregation_solver(
            A, B=B, symmetry="symmetric", strength="evolution", smooth="energy",
            max_coarse=500)
        self.tol = tol
        self.maxiter = maxiter
        self.iterations = []

    def _solve(self, b):
        out = np.zeros_like(b)
        for j in range(b.shape[1]):  # one CG run per right-hand side
            bj = b[:, j]
            nb = np.linalg.norm(bj)
            if nb == 0.0:
                continue
            res = []
            x = self._ml.solve(bj, tol=self.tol, accel="cg", maxiter=self.maxiter, residuals=res)
            rel = np.linalg.norm(self._K @ x - bj) / nb
            if rel > 1e3 * self.tol:
                raise InputError(f"pyamg CG did not converge ({len(res)} iterations, relative "
                                 f"residual {rel:.1e}); use the cholmod back-end.",
                                 defect="not_converged")
            self.iterations.append(len(res))
            out[:, j] = x
        return out


class AggregationCGFactor(Factor):
    """:class:`aggregation_cg.AggregationCG` (SciPy only) as a Factor; SuperLU when small."""

    backend = "cg"

    def __init__(self, K, near_nullspace=None):
        super().__init__(K.shape[0])
        from stressrelief.core.aggregation_cg import AggregationCG

        self._direct = None
        if K.shape[0] <= SUPERLU_MAX_DOFS or near_nullspace is None or K.shape[0] % 3:
            self._direct = ScipyFactor(K)
            self.iterations = []
            return
        self._cg = AggregationCG(K, near_nullspace)
        self.iterations = self._cg.iterations

    def _solve(self, b):
        return self._direct.solve(b) if self._direct is not None else self._cg.solve(b)


class ScipyFactor(Factor):
    backend = "scipy"

    def __init__(self, K):
        super().__init__(K.shape[0])
        try:
            self._lu = spla.splu(sp.csc_matrix(K), permc_spec="MMD_AT_PLUS_A")
        except RuntimeError as err:  # "Factor is exactly singular"
            raise InputError("The stiffness matrix is singular: the supports do not hold the "
                             "part. Fix more nodes.", defect="singular") from err

    def _solve(self, b):
        return self._lu.solve(b)


def factorize(K, backend=None, near_nullspace=None, order=None, trailing=0, lower=None):
    """Prepare to solve ``K x = b`` for a sparse SPD ``K`` (n, n); returns a :class:`Factor`.

    backend: ``"cholmod" | "pyamg" | "cg" | "scipy"`` or None for :func:`default_backend`.
    near_nullspace: (n, 6) rigid-body modes of the free dofs for pyamg and cg, else ignored.
    order, trailing: cholmod only, see :class:`CholmodFactor` (the matrix factored is then
    ``K[order][:, order]``; for the other back-ends ``K[sorted(order)]`` likewise).
    lower: cholmod with ``order`` only: that matrix's lower triangle (CSC), if already had.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    name = default_backend() if backend is None else str(backend).lower()
    if name not in BACKENDS:
        raise InputError(f"Unknown solver back-end '{backend}'; use one of {', '.join(BACKENDS)}.")
    if order is not None and name != "cholmod":
        keep = np.sort(np.asarray(order))
        K = sp.csr_matrix(K)[keep][:, keep]
    if name == "cholmod":
        mod = import_cholmod()
        if mod is None:
            raise InputError("The cholmod back-end needs scikit-sparse (sksparse), which is not "
                             f"installed; use one of {', '.join(available_backends())}.")
        f = CholmodFactor(K, mod, order=order, trailing=trailing, lower=lower)
    elif name == "pyamg":
        mod = _import_pyamg()
        if mod is None:
            raise InputError("The pyamg back-end needs pyamg, which is not installed; use one of "
                             f"{', '.join(available_backends())}.")
        f = PyamgFactor(K, mod, near_nullspace)
    elif name == "cg":
        f = AggregationCGFactor(K, near_nullspace)
    else:
        f = ScipyFactor(K)
    f.time_s = time.perf_counter() - t0
    f.cpu_s = time.process_time() - c0  # all threads' CPU (less load-dependent than wall)
    return f


_FLOP_RATE = []


def dense_flop_rate():
    """Measured dense matrix-product rate of this machine (flop/s), once per process (~0.1 s)."""
    if not _FLOP_RATE:
        a = np.random.default_rng(0).standard_normal((800, 800))
        a @ a  # warm up the BLAS threads
        t0 = time.perf_counter()
        for _ in range(3):
            a @ a
        _FLOP_RATE.append(3 * 2 * 800 ** 3 / max(time.perf_counter() - t0, 1e-6))
    return _FLOP_RATE[0]
