# SPDX-License-Identifier: LGPL-2.1-or-later
"""Sparse SPD solvers for the FEM stiffness system ``K u = f`` (paper §3.2, eq. 3).

One interface, :func:`factorize` ``(K) -> Factor`` with ``Factor.solve(b)`` for ``b`` of shape
``(n,)`` or ``(n, k)``, over three back-ends, tried in this order when none is named:

``"cholmod"``
    Supernodal sparse Cholesky from SuiteSparse via scikit-sparse (``sksparse.cholmod``), plus a
    small ctypes binding to the same libcholmod for a caller-given ordering (METIS on the node
    graph: ~3 s less analysis at 210k dofs) and the trailing block of the factor (the Schur
    complement that :class:`MultiCaseSolver` shares between load cases). The default: on this
    machine a 210k-dof tet10 bracket factors in about 5-7 s and solves in 0.2 s.
``"pyamg"``
    Conjugate gradients preconditioned by pyamg's smoothed-aggregation multigrid, with the six
    rigid-body modes as near-nullspace (pass ``near_nullspace``). No fill-in, so the least memory,
    but about ten times slower than CHOLMOD here, and every right-hand side costs a full solve.
``"scipy"``
    SuperLU from SciPy. Always available, never the default: slow and memory hungry on 3-D
    meshes (minutes and GB at 200k dofs); it is the last resort.

A missing package makes :func:`default_backend` skip that back-end; naming an unavailable
back-end explicitly is an :class:`InputError`.

:class:`MultiCaseSolver` solves many load cases whose fixed (Dirichlet) dof sets differ, reusing
factorizations exactly by block elimination (a bordered / Schur-complement system); see there.
``STRESSRELIEF_NO_CHOLMOD_C=1`` turns the ctypes binding off (scikit-sparse alone).
"""

import concurrent.futures
import ctypes
import importlib
import os
import time

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stressrelief.core.errors import InputError

BACKENDS = ("cholmod", "pyamg", "scipy")


def _import_cholmod():
    """The ``sksparse.cholmod`` module, or None when scikit-sparse is missing or broken."""
    try:  # import_module honours sys.modules entries set to None (how the tests hide it)
        return importlib.import_module("sksparse.cholmod")
    except ImportError:
        return None


def _import_pyamg():
    try:
        return importlib.import_module("pyamg")
    except ImportError:
        return None


def available_backends():
    """Names of the back-ends importable here, fastest first."""
    found = []
    if _import_cholmod() is not None:
        found.append("cholmod")
    if _import_pyamg() is not None:
        found.append("pyamg")
    found.append("scipy")
    return found


def default_backend():
    """The fastest available back-end (measured: CHOLMOD, then pyamg CG, then SuperLU).
    pyamg is imported only when CHOLMOD is missing (its import alone takes 0.3 s)."""
    if _import_cholmod() is not None:
        return "cholmod"
    return available_backends()[0]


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


class _CholmodC:
    """Minimal ctypes binding to CHOLMOD 3.x (``libcholmod.so.3``, the library scikit-sparse
    links), used for what scikit-sparse 0.4.16 does not offer: a given ordering without its
    AMD / METIS trials, 64-bit indices throughout, and read access to the supernodal factor.

    Why the factor's internals: with the dofs whose support differs between load cases ordered
    *last*, the trailing m×m block of L is the Cholesky factor of the Schur complement of those
    dofs, so ``(K_ff⁻¹)_ΩΩ`` costs one dense m×m inversion instead of m back-substitutions
    (measured at 210k dofs: a dense solve costs 0.024 s per column, sparse right-hand sides are
    no cheaper since ``cholmod_spsolve`` solves them densely four columns at a time, and
    ``Factor.L()`` converts the whole factor, 116M entries, to a 3 GB simplicial copy).

    Struct offsets are those of CHOLMOD 3.0 (checked with ``offsetof`` against Debian 12's
    ``cholmod_core.h``); any other major version disables the binding (:func:`_cholmod_c`
    returns None and the solvers fall back to scikit-sparse and dense solves).
    """

    COMMON_BYTES = 2664 + 4096   # sizeof(cholmod_common) in 3.0.14 is 2664; spare room
    OFF_SUPERNODAL, OFF_QUICK_RETURN, OFF_PRINT, OFF_NMETHODS = 48, 136, 144, 168
    OFF_METHOD0_ORDERING, OFF_POSTORDER = 316, 1864
    OFF_FL = 1976                 # Common->fl: flop count of the last analysis
    # cholmod_factor
    F_MINOR, F_PERM, F_NSUPER, F_SUPER, F_PI, F_PX, F_S, F_X = 8, 16, 104, 144, 152, 160, 168, 64
    F_IS_LL, F_IS_SUPER, F_ITYPE = 180, 184, 192

    class Sparse(ctypes.Structure):
        _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t),
                    ("nzmax", ctypes.c_size_t), ("p", ctypes.c_void_p), ("i", ctypes.c_void_p),
                    ("nz", ctypes.c_void_p), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
                    ("stype", ctypes.c_int), ("itype", ctypes.c_int), ("xtype", ctypes.c_int),
                    ("dtype", ctypes.c_int), ("sorted", ctypes.c_int), ("packed", ctypes.c_int)]

    class Dense(ctypes.Structure):
        _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t),
                    ("nzmax", ctypes.c_size_t), ("d", ctypes.c_size_t), ("x", ctypes.c_void_p),
                    ("z", ctypes.c_void_p), ("xtype", ctypes.c_int), ("dtype", ctypes.c_int)]

    def __init__(self, path):
        lib = ctypes.CDLL(path)
        ver = (ctypes.c_int * 3)()
        lib.cholmod_l_version.argtypes = [ctypes.c_void_p]
        lib.cholmod_l_version(ver)
        if ver[0] != 3:
            raise OSError(f"CHOLMOD {ver[0]}.{ver[1]}: struct layout unknown")
        vp = ctypes.c_void_p
        for name, args, res in (("start", [vp], ctypes.c_int), ("finish", [vp], ctypes.c_int),
                                ("analyze", [vp, vp], vp), ("factorize", [vp, vp, vp],
                                                            ctypes.c_int),
                                ("solve", [ctypes.c_int, vp, vp, vp], vp),
                                ("free_factor", [vp, vp], ctypes.c_int),
                                ("free_dense", [vp, vp], ctypes.c_int)):
            fn = getattr(lib, "cholmod_l_" + name)
            fn.argtypes, fn.restype = args, res
        self.lib = lib
        self.version = tuple(ver)


_CHOLMOD_C = []


def _cholmod_c():
    """The :class:`_CholmodC` binding, or None (no scikit-sparse, no CHOLMOD 3, not Linux...).

    The library is the one scikit-sparse loaded (read from ``/proc/self/maps``), so both always
    agree; ``STRESSRELIEF_NO_CHOLMOD_C=1`` disables the binding (tests, comparisons)."""
    if os.environ.get("STRESSRELIEF_NO_CHOLMOD_C") == "1" or _import_cholmod() is None:
        return None
    if not _CHOLMOD_C:
        lib = None
        try:
            with open("/proc/self/maps", encoding="ascii", errors="replace") as f:
                paths = {ln.split()[-1] for ln in f if "libcholmod.so" in ln}
            for p in sorted(paths):
                try:
                    lib = _CholmodC(p)
                    break
                except OSError:
                    continue
        except OSError:
            pass
        _CHOLMOD_C.append(lib)
    return _CHOLMOD_C[0]


def _index_dtype(n_nodes):
    return np.int32 if 3 * n_nodes < 2 ** 31 - 1 else np.int64


def node_graph(row, col, n_nodes):
    """Symmetric node adjacency (CSR, unit values) of the upper node pairs (row <= col, sorted
    by (row, col)) of a :class:`NodeBlocks` pattern: known before the values are."""
    idx = _index_dtype(n_nodes)
    indptr = np.searchsorted(row, np.arange(n_nodes + 1)).astype(idx)
    G = sp.csr_matrix((np.ones(len(col)), np.asarray(col).astype(idx), indptr),
                      shape=(n_nodes, n_nodes))
    return (G + G.T).tocsr()


class NodeBlocks:
    """A symmetric matrix with 3 dofs per node, kept as its upper 3×3 node-pair blocks.

    row, col (P,) node ids with row <= col, sorted by (row, col); data (P, 3, 3); n_nodes.
    The FEM assembles into this form (one sort of node pairs instead of dof pairs); it gives
    the full CSR matrix, the node adjacency graph (for orderings) and, per fixed set, the
    permuted lower triangle CHOLMOD factors, each without sorting dof-level entries.
    """

    def __init__(self, row, col, data, n_nodes):
        self.row, self.col = np.asarray(row), np.asarray(col)
        self.data = np.asarray(data, dtype=np.float64).reshape(-1, 3, 3)
        # diagonal blocks exactly symmetric (their entries were summed in different orders)
        d = self.row == self.col
        self.data[d] = 0.5 * (self.data[d] + self.data[d].transpose(0, 2, 1))
        self.n_nodes = int(n_nodes)
        self._idx = _index_dtype(self.n_nodes)

    def _indptr(self, rows, n):
        return np.searchsorted(rows, np.arange(n + 1)).astype(self._idx)

    def to_csr(self):
        """The full symmetric matrix (3n × 3n) as CSR with sorted indices."""
        n = self.n_nodes
        shape = (3 * n, 3 * n)
        indptr, col = self._indptr(self.row, n), self.col.astype(self._idx)
        U = sp.bsr_matrix((self.data, col, indptr), shape=shape)
        strict = self.data * (self.row != self.col)[:, None, None]
        S = sp.bsr_matrix((strict, col, indptr), shape=shape)
        return (U + S.T).tocsr()

    @property
    def shape(self):
        return (3 * self.n_nodes, 3 * self.n_nodes)

    def matvec(self, x):
        """K x for x of shape (3n,) or (3n, k), straight from the blocks (no CSR needed)."""
        x = np.asarray(x, dtype=np.float64)
        X = x.reshape(self.n_nodes, 3, -1)
        k = X.shape[2]
        strict = self.row != self.col
        # upper blocks act on x at their column node, and (transposed) on x at their row node
        up = np.einsum("pij,pjk->pik", self.data, X[self.col]).reshape(-1, 3 * k)
        lo = np.einsum("pji,pjk->pik", self.data[strict],
                       X[self.row[strict]]).reshape(-1, 3 * k)
        y = np.empty((self.n_nodes, 3 * k))
        for j in range(3 * k):
            y[:, j] = (np.bincount(self.row, up[:, j], self.n_nodes)
                       + np.bincount(self.col[strict], lo[:, j], self.n_nodes))
        return y.reshape(x.shape)

    def rows(self, dofs):
        """K[dofs] as CSR (len(dofs), 3n) for distinct dof ids, from the blocks that touch
        their nodes (the stored pattern, structural zeros included, as in :meth:`to_csr`)."""
        dofs = np.asarray(dofs, dtype=np.int64)
        want = np.zeros(self.n_nodes, dtype=bool)
        want[dofs // 3] = True
        s1 = want[self.row]
        s2 = want[self.col] & (self.row != self.col)
        r = np.concatenate([self.row[s1], self.col[s2]])
        c = np.concatenate([self.col[s1], self.row[s2]])
        B = np.concatenate([self.data[s1], self.data[s2].transpose(0, 2, 1)])
        pos = np.full(3 * self.n_nodes, -1, dtype=np.int64)
        pos[dofs] = np.arange(len(dofs))
        R = np.repeat(pos[3 * r[:, None] + np.arange(3)][:, :, None], 3, axis=2)  # (p, i, j)
        C = np.broadcast_to(3 * c[:, None, None] + np.arange(3)[None, None, :], R.shape)
        keep = R >= 0
        return sp.csr_matrix((B[keep], (R[keep], C[keep])), shape=(len(dofs), 3 * self.n_nodes))

    def graph(self):
        """Node adjacency (n × n CSR, symmetric pattern, unit values, diagonal included)."""
        return node_graph(self.row, self.col, self.n_nodes)

    def lower_permuted(self, node_order):
        """Lower triangle (CSC, sorted) of the matrix restricted to the nodes ``node_order``
        in that order (dof 3k + i of the result = dof i of node node_order[k]).

        Block (p, q) lands at (r, c) = new ids of (p, q); the upper triangle of the permuted
        matrix in CSR is its lower triangle in CSC, so blocks go to (min, max), transposed
        when the order swaps them, and the sub-diagonal half of each diagonal block is dropped.
        """
        nf = len(node_order)
        new = np.full(self.n_nodes, -1, dtype=np.int64)
        new[node_order] = np.arange(nf)
        r, c = new[self.row], new[self.col]
        keep = (r >= 0) & (c >= 0)
        r, c, blk = r[keep], c[keep], self.data[keep]
        swap = r > c
        blk[swap] = blk[swap].transpose(0, 2, 1)
        lo, hi = np.where(swap, c, r), np.where(swap, r, c)
        o = np.argsort(lo * nf + hi, kind="stable")
        lo, hi, blk = lo[o], hi[o], blk[o]
        B = sp.bsr_matrix((blk, hi.astype(self._idx), self._indptr(lo, nf)),
                          shape=(3 * nf, 3 * nf)).tocsr()
        rows = np.repeat(np.arange(3 * nf, dtype=self._idx), np.diff(B.indptr))
        upper = B.indices >= rows
        indptr = np.concatenate([[0], np.cumsum(upper)])[B.indptr].astype(self._idx)
        A = sp.csc_matrix((B.data[upper], B.indices[upper], indptr), shape=B.shape)
        A.has_sorted_indices = True
        return A


def node_order(graph):
    """Fill-reducing order (n,) of a symmetric node graph (CSR; only the pattern is used):
    METIS through CHOLMOD's analysis, postordered.

    Through the ctypes binding when it is there: that call releases the GIL, so the FEM runs
    this in a background thread while it computes the element matrices (0.9 s at 70k nodes).
    The order of the whole graph restricted to a case's free nodes costs ~4 % more flops in the
    factorization than ordering each case's free nodes anew (174 vs 167 Gflop, 210k dofs), and
    is computed once for every load case.
    """
    n = graph.shape[0]
    A = sp.tril(graph, format="csc")
    A.sort_indices()
    lib = _cholmod_c()
    if lib is None:
        A = sp.csc_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
        A.setdiag(float(n))  # any SPD values: only the pattern matters to the ordering
        return np.asarray(_import_cholmod().analyze(A, ordering_method="metis").P())
    common = ctypes.create_string_buffer(_CholmodC.COMMON_BYTES)
    addr = ctypes.addressof(common)
    lib.lib.cholmod_l_start(common)
    try:
        ci = ctypes.c_int
        ci.from_address(addr + _CholmodC.OFF_PRINT).value = 0
        ci.from_address(addr + _CholmodC.OFF_SUPERNODAL).value = 0        # symbolic only
        ci.from_address(addr + _CholmodC.OFF_NMETHODS).value = 1
        ci.from_address(addr + _CholmodC.OFF_METHOD0_ORDERING).value = 3  # CHOLMOD_METIS
        indptr = np.ascontiguousarray(A.indptr, dtype=np.int64)
        indices = np.ascontiguousarray(A.indices, dtype=np.int64)
        S = _CholmodC.Sparse(n, n, len(indices), indptr.ctypes.data, indices.ctypes.data, None,
                             None, None, -1, 2, 0, 0, 1, 1)  # lower, LONG, PATTERN
        L = lib.lib.cholmod_l_analyze(ctypes.byref(S), common)
        if not L:
            raise MemoryError("CHOLMOD analysis failed (out of memory?)")
        perm_ptr = ctypes.c_void_p.from_address(L + _CholmodC.F_PERM).value
        buf = (ctypes.c_char * (8 * n)).from_address(perm_ptr)
        perm = np.frombuffer(buf, dtype=np.int64, count=n).copy()
        lib.lib.cholmod_l_free_factor(ctypes.byref(ctypes.c_void_p(L)), common)
    finally:
        lib.lib.cholmod_l_finish(common)
    return perm


def start_node_order(graph):
    """:func:`node_order` in a background thread; returns a Future (``.result()``)."""
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    future = pool.submit(node_order, graph)
    pool.shutdown(wait=False)
    return future


def _lower_permuted(K, order):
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
            A = _lower_permuted(K, self.order)
        lib = _cholmod_c() if self.order is not None else None
        if lib is not None:
            self._factor_c(lib, A, int(trailing))
            return
        try:
            self._f = cholmod.cholesky(A, ordering_method="natural" if self.order is not None
                                       else "default")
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
        common = ctypes.create_string_buffer(_CholmodC.COMMON_BYTES)
        addr = ctypes.addressof(common)
        lib.lib.cholmod_l_start(common)
        ci = ctypes.c_int
        ci.from_address(addr + _CholmodC.OFF_PRINT).value = 0
        ci.from_address(addr + _CholmodC.OFF_SUPERNODAL).value = 2       # CHOLMOD_SUPERNODAL
        ci.from_address(addr + _CholmodC.OFF_QUICK_RETURN).value = 1
        ci.from_address(addr + _CholmodC.OFF_NMETHODS).value = 1
        ci.from_address(addr + _CholmodC.OFF_METHOD0_ORDERING).value = 0  # CHOLMOD_NATURAL
        # With a block to keep last, no postordering: CHOLMOD's postorder may move a few dofs of
        # Ω (roots of small subtrees) to the front. The order given is METIS' postordered one
        # with Ω moved last, which keeps the supernodes.
        ci.from_address(addr + _CholmodC.OFF_POSTORDER).value = 0 if trailing else 1
        self._lib, self._common = lib, common
        indptr = np.ascontiguousarray(A.indptr, dtype=np.int64)
        indices = np.ascontiguousarray(A.indices, dtype=np.int64)
        data = np.ascontiguousarray(A.data, dtype=np.float64)
        S = _CholmodC.Sparse(n, n, len(data), indptr.ctypes.data, indices.ctypes.data, None,
                             data.ctypes.data, None, -1, 2, 1, 0, 1, 1)  # lower, LONG, REAL
        L = lib.lib.cholmod_l_analyze(ctypes.byref(S), common)
        if not L:
            lib.lib.cholmod_l_finish(common)
            raise MemoryError("CHOLMOD analysis failed (out of memory?)")
        self._c = ctypes.c_void_p(L)
        self.flops = ctypes.c_double.from_address(addr + _CholmodC.OFF_FL).value
        ok = lib.lib.cholmod_l_factorize(ctypes.byref(S), self._c, common)
        minor = ctypes.c_size_t.from_address(L + _CholmodC.F_MINOR).value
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
        if not (ci.from_address(self._c.value + _CholmodC.F_IS_SUPER).value
                and ci.from_address(self._c.value + _CholmodC.F_IS_LL).value
                and ci.from_address(self._c.value + _CholmodC.F_ITYPE).value == 2):
            return None  # not a supernodal LL' factor with 64-bit indices: dense solves instead
        n = self.n
        # CHOLMOD's postordering of the elimination tree may slip a few other dofs (leaves hanging
        # off the chain of Ω) in between: take the trailing block from the first Ω on, and keep
        # the Ω rows and columns of its inverse at the end.
        perm = self._array(_CholmodC.F_PERM, n, np.int64)
        tail = np.flatnonzero(perm >= n - self.trailing)
        t0 = int(tail[0])
        m = n - t0
        if m > 2 * self.trailing + 64:  # not kept together: dense solves instead
            return None
        ns = ctypes.c_size_t.from_address(self._c.value + _CholmodC.F_NSUPER).value
        sup = self._array(_CholmodC.F_SUPER, ns + 1, np.int64)
        pi = self._array(_CholmodC.F_PI, ns + 1, np.int64)
        px = self._array(_CholmodC.F_PX, ns + 1, np.int64)
        s = self._array(_CholmodC.F_S, int(pi[ns]), np.int64)
        xp = self._ptr(_CholmodC.F_X)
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
            D = _CholmodC.Dense(n, k, n * k, n, B.ctypes.data, None, 1, 0)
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

    backend: ``"cholmod" | "pyamg" | "scipy"`` or None for :func:`default_backend`.
    near_nullspace: (n, k) modes for pyamg (the rigid-body modes of the free dofs), else ignored.
    order, trailing: cholmod only, see :class:`CholmodFactor` (the matrix factored is then
    ``K[order][:, order]``; for the other back-ends ``K[sorted(order)]`` likewise).
    lower: cholmod with ``order`` only: that matrix's lower triangle (CSC), if already had.
    """
    t0 = time.perf_counter()
    name = default_backend() if backend is None else str(backend).lower()
    if name not in BACKENDS:
        raise InputError(f"Unknown solver back-end '{backend}'; use one of {', '.join(BACKENDS)}.")
    if order is not None and name != "cholmod":
        keep = np.sort(np.asarray(order))
        K = sp.csr_matrix(K)[keep][:, keep]
    if name == "cholmod":
        mod = _import_cholmod()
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
    else:
        f = ScipyFactor(K)
    f.time_s = time.perf_counter() - t0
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

    A case joins the shared set only while the extra work it adds costs less than the
    factorization it saves (flop model above with this machine's measured dense rate, or the
    measured column time); the others get the same treatment with the next base. ``choice``
    records what was done per distinct fixed set.
    """

    def __init__(self, K, backend=None, near_nullspace_fn=None, block=64, max_extra=6000,
                 node_order=None):
        # K: a sparse matrix, or NodeBlocks (then the CSR matrix is built only if a path needs
        # it: CHOLMOD with whole-node fixed sets works from the blocks alone)
        self.blocks = K if isinstance(K, NodeBlocks) else None
        self._K = None if self.blocks is not None else sp.csr_matrix(K)
        # fill-reducing order of all nodes (array or Future), restricted to each case's free
        # nodes; None: METIS on each case's free nodes
        self.node_order = node_order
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
        return self.backend == "cholmod" and _cholmod_c() is not None

    def _node_aligned(self, mask):
        if self.n % 3:
            return False
        m3 = mask.reshape(-1, 3)
        return bool(np.all(m3.all(axis=1) == m3.any(axis=1)))

    def _order(self, fixed, last=None):
        """Fill-reducing order of the free dofs of ``fixed``, with the dofs of ``last`` (mask)
        moved to the end (stable). METIS via CHOLMOD's analysis on the node graph (K[::3, ::3],
        3×3 blocks per node pair) when the masks are whole nodes, else on the dof graph."""
        cm = _import_cholmod()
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
            A = _lower_permuted(self._nodes_graph, free_n)
            A.setdiag(A.shape[0])  # any SPD values: only the pattern matters to the ordering
            p = free_n[cm.analyze(A, ordering_method="metis").P()]
            p = np.concatenate([p[~last[3 * p]], p[last[3 * p]]])
            return (3 * p[:, None] + np.arange(3)).ravel()
        free = np.flatnonzero(~fixed)
        A = _lower_permuted(self.K, free)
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
            if self.backend == "pyamg" and self.near_nullspace_fn is not None:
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

    def _factor_time_estimate(self, n_free):
        """Seconds of one more factorization: the hint, the last measured one, or the flop
        model (METIS on 3-D tet10 meshes: 2.3 n² flops at 46k dofs, 4.0 n² at 210k)."""
        if self.factor_time_hint:
            return self.factor_time_hint
        if self.factor_time is not None:
            return self.factor_time
        return 2.5 * float(n_free) ** 2 / self._sparse_rate()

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
            free, f = self._factor(base, omega)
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
