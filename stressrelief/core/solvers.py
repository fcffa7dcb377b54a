# SPDX-License-Identifier: LGPL-2.1-or-later
"""Sparse SPD solvers for the FEM stiffness system ``K u = f`` (paper §3.2, eq. 3).

One interface, :func:`factorize` ``(K) -> Factor`` with ``Factor.solve(b)`` for ``b`` of shape
``(n,)`` or ``(n, k)``, over four back-ends, tried in this order when none is named:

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
``"cg"``
    SciPy alone: CG with our own two-level smoothed aggregation (:mod:`aggregation_cg`); SuperLU
    up to ``factorization.SUPERLU_MAX_DOFS``. The default when neither package is importable.
``"scipy"``
    SuperLU from SciPy. Never the default: slow and memory hungry on 3-D meshes (minutes and GB
    at 200k dofs).

A missing package makes :func:`default_backend` skip that back-end, and a missing CHOLMOD is said
once on stderr; naming an unavailable back-end explicitly is an :class:`InputError`.

:class:`MultiCaseSolver` solves many load cases whose fixed (Dirichlet) dof sets differ, reusing
factorizations exactly by block elimination (a bordered / Schur-complement system), or, when that
would still need three or more factorizations, all cases on one pinned factorization by CG on the
support multipliers (:mod:`pinned_feti`); see there.
``STRESSRELIEF_NO_CHOLMOD_C=1`` turns the ctypes binding off (scikit-sparse alone).
"""

from stressrelief.core import factorization  # noqa: F401
from stressrelief.core.cholmod_binding import cholmod_c, import_cholmod  # noqa: F401
from stressrelief.core.factorization import (  # noqa: F401
    BACKENDS,
    CholmodFactor,
    Factor,
    PyamgFactor,
    ScipyFactor,
    available_backends,
    default_backend,
    dense_flop_rate,
    factorize,
    lower_permuted,
    rigid_body_modes,
)
from stressrelief.core.multicase import MultiCaseSolver  # noqa: F401
from stressrelief.core.node_blocks import (  # noqa: F401
    NodeBlocks,
    node_graph,
    node_order,
    start_node_order,
)
