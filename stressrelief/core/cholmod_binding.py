# SPDX-License-Identifier: LGPL-2.1-or-later
"""Minimal ctypes binding to CHOLMOD 3.x, the library scikit-sparse links.

:func:`import_cholmod` gives scikit-sparse's ``sksparse.cholmod`` (or None); :func:`cholmod_c` the
ctypes binding (or None), used by :mod:`factorization` (a given ordering, the trailing block of
the factor) and :mod:`node_blocks` (METIS ordering with the GIL released).
``STRESSRELIEF_NO_CHOLMOD_C=1`` turns the binding off (scikit-sparse alone).
"""

import ctypes
import importlib
import os
import threading

#: held by every CHOLMOD analysis that may run METIS. METIS draws from one process-wide random
#: state (GKlib's, reseeded at the start of each ordering), so two orderings running at once,
#: the FEM's background node ordering (:func:`node_blocks.start_node_order`) and a case's dof
#: ordering in the main thread, perturb each other: the order, hence the factor's round-off,
#: hence every stress, then changed from one run of the same analysis to the next (1 run in 10
#: on a loaded machine; a judged stress can move by more than round-off, its reading nodes
#: being picked by comparisons). Reentrant: an ordering may be asked for inside another's.
METIS_LOCK = threading.RLock()


def import_cholmod():
    """The ``sksparse.cholmod`` module, or None when scikit-sparse is missing or broken."""
    try:  # import_module honours sys.modules entries set to None (how the tests hide it)
        return importlib.import_module("sksparse.cholmod")
    except ImportError:
        return None


class CholmodC:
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
    ``cholmod_core.h``); any other major version disables the binding (:func:`cholmod_c`
    returns None and the solvers fall back to scikit-sparse and dense solves).
    """

    COMMON_BYTES = 2664 + 4096   # sizeof(cholmod_common) in 3.0.14 is 2664; spare room
    OFF_SUPERNODAL, OFF_QUICK_RETURN, OFF_PRINT, OFF_NMETHODS = 48, 136, 144, 168
    OFF_METHOD0_ORDERING, OFF_POSTORDER = 316, 1864
    OFF_FL = 1976                 # Common->fl: flop count of the last analysis
    OFF_LNZ = 1984                # Common->lnz: nonzeros of L from the last analysis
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


def cholmod_c():
    """The :class:`CholmodC` binding, or None (no scikit-sparse, no CHOLMOD 3, not Linux...).

    The library is the one scikit-sparse loaded (read from ``/proc/self/maps``), so both always
    agree; ``STRESSRELIEF_NO_CHOLMOD_C=1`` disables the binding (tests, comparisons)."""
    if os.environ.get("STRESSRELIEF_NO_CHOLMOD_C") == "1" or import_cholmod() is None:
        return None
    if not _CHOLMOD_C:
        lib = None
        try:
            with open("/proc/self/maps", encoding="ascii", errors="replace") as f:
                paths = {ln.split()[-1] for ln in f if "libcholmod.so" in ln}
            for p in sorted(paths):
                try:
                    lib = CholmodC(p)
                    break
                except OSError:
                    continue
        except OSError:
            pass
        _CHOLMOD_C.append(lib)
    return _CHOLMOD_C[0]
