# SPDX-License-Identifier: LGPL-2.1-or-later
"""Symmetric matrices with three dofs per node kept as 3×3 node-pair blocks, and the
fill-reducing node orderings computed from their pattern (METIS through CHOLMOD's analysis)."""

import concurrent.futures
import ctypes

import numpy as np
import scipy.sparse as sp

from stressrelief.core.cholmod_binding import METIS_LOCK, CholmodC, cholmod_c, import_cholmod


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
        """K x for x of shape (3n,) or (3n, k), straight from the blocks (no CSR needed): the
        upper block triangle U and the transposed strict upper one as 3×3 BSR matrices (U
        shares the blocks' memory; the transposed one is a copy of the off-diagonal blocks,
        kept for further products)."""
        x = np.asarray(x, dtype=np.float64)
        if getattr(self, "_bsr", None) is None:
            n = self.n_nodes
            shape = (3 * n, 3 * n)
            indptr, col = self._indptr(self.row, n), self.col.astype(self._idx)
            U = sp.bsr_matrix((self.data, col, indptr), shape=shape, copy=False)
            strict = self.data * (self.row != self.col)[:, None, None]
            self._bsr = (U, sp.bsr_matrix((strict, col, indptr), shape=shape).transpose())
        U, L = self._bsr
        return U @ x + L @ x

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


def node_order(graph, stats=None):
    """Fill-reducing order (n,) of a symmetric node graph (CSR; only the pattern is used):
    METIS through CHOLMOD's analysis, postordered.

    Through the ctypes binding when it is there: that call releases the GIL, so the FEM runs
    this in a background thread while it computes the element matrices (0.9 s at 70k nodes).
    The order of the whole graph restricted to a case's free nodes costs ~4 % more flops in the
    factorization than ordering each case's free nodes anew (174 vs 167 Gflop, 210k dofs), and
    is computed once for every load case. Holds ``cholmod_binding.METIS_LOCK`` (METIS is not
    thread-safe).
    """
    with METIS_LOCK:
        return _node_order(graph, stats)


def _node_order(graph, stats):
    n = graph.shape[0]
    A = sp.tril(graph, format="csc")
    A.sort_indices()
    lib = cholmod_c()
    if lib is None:
        A = sp.csc_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
        A.setdiag(float(n))  # any SPD values: only the pattern matters to the ordering
        return np.asarray(import_cholmod().analyze(A, ordering_method="metis").P())
    common = ctypes.create_string_buffer(CholmodC.COMMON_BYTES)
    addr = ctypes.addressof(common)
    lib.lib.cholmod_l_start(common)
    try:
        ci = ctypes.c_int
        ci.from_address(addr + CholmodC.OFF_PRINT).value = 0
        ci.from_address(addr + CholmodC.OFF_SUPERNODAL).value = 0        # symbolic only
        ci.from_address(addr + CholmodC.OFF_NMETHODS).value = 1
        ci.from_address(addr + CholmodC.OFF_METHOD0_ORDERING).value = 3  # CHOLMOD_METIS
        indptr = np.ascontiguousarray(A.indptr, dtype=np.int64)
        indices = np.ascontiguousarray(A.indices, dtype=np.int64)
        S = CholmodC.Sparse(n, n, len(indices), indptr.ctypes.data, indices.ctypes.data, None,
                             None, None, -1, 2, 0, 0, 1, 1)  # lower, LONG, PATTERN
        L = lib.lib.cholmod_l_analyze(ctypes.byref(S), common)
        if not L:
            raise MemoryError("CHOLMOD analysis failed (out of memory?)")
        perm_ptr = ctypes.c_void_p.from_address(L + CholmodC.F_PERM).value
        buf = (ctypes.c_char * (8 * n)).from_address(perm_ptr)
        perm = np.frombuffer(buf, dtype=np.int64, count=n).copy()
        if stats is not None:  # the node-level factor's flops and nonzeros, from the analysis
            stats["node_flops"] = ctypes.c_double.from_address(addr + CholmodC.OFF_FL).value
            stats["node_lnz"] = ctypes.c_double.from_address(addr + CholmodC.OFF_LNZ).value
        lib.lib.cholmod_l_free_factor(ctypes.byref(ctypes.c_void_p(L)), common)
    finally:
        lib.lib.cholmod_l_finish(common)
    return perm


def start_node_order(graph):
    """:func:`node_order` in a background thread; returns a Future (``.result()``) whose
    ``stats`` dict gets the symbolic analysis' flop count of the node-graph factor."""
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    stats = {}
    future = pool.submit(node_order, graph, stats)
    future.stats = stats  # filled when done: "node_flops", "node_lnz" (with the ctypes binding)
    pool.shutdown(wait=False)
    return future
