# SPDX-License-Identifier: LGPL-2.1-or-later
"""fTetWild (pytetwild) runner: a tet mesh of any triangle soup, in a child process.

fTetWild (Hu et al. 2020) tetrahedralizes the inside (by generalized winding number) of the
input within an envelope, so holes, overlaps and self-intersections are resolved. It runs in a
child Python process so that progress and cancel work and a crash is an :class:`InputError`.
Also the boundary of a tet set and its clean-up to a manifold. Lengths in mm.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from .errors import InputError
from .intersections import orient3
from .mesh_topology import edge_table, nonmanifold_vertices
from .progress import report
from .surface import bbox_diagonal


def _ftetwild_module():
    """pytetwild's compiled extension, loaded directly (its package imports pyvista)."""
    from .. import _paths

    _paths.add_site_packages()
    spec = importlib.util.find_spec("pytetwild")
    if spec is None or not spec.submodule_search_locations:
        raise InputError("fTetWild (pytetwild) is not installed; run tools/setup.sh.",
                         defect="missing_dependency")
    folder = list(spec.submodule_search_locations)[0]
    so = [f for f in os.listdir(folder) if f.startswith("PyfTetWildWrapper") and f.endswith(".so")]
    if not so:
        raise InputError("pytetwild's PyfTetWildWrapper extension is missing; reinstall it with "
                         "tools/setup.sh.", defect="missing_dependency")
    ext_spec = importlib.util.spec_from_file_location("PyfTetWildWrapper",
                                                      os.path.join(folder, so[0]))
    module = importlib.util.module_from_spec(ext_spec)
    ext_spec.loader.exec_module(module)
    return module


def python_executable():
    """A Python interpreter that can run the core in a child process (same version as this one).

    Inside FreeCAD both ``sys.executable`` and ``sys._base_executable`` are ``freecadcmd`` or
    ``FreeCAD`` (measured on 0.20.2), which would start a second FreeCAD, so only names starting
    with "python" count; then ``python3.X`` / ``python3`` next to ``sys.base_prefix`` (FreeCAD's
    Python on Debian is /usr/bin/python3.11) and on PATH. The version must match: the child
    loads the same compiled extensions (numpy, pytetwild).
    """
    ver = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    cands = [sys.executable, getattr(sys, "_base_executable", None)]
    for name in (ver, f"python{sys.version_info[0]}"):
        cands += [os.path.join(sys.base_prefix, "bin", name), shutil.which(name)]
    for c in cands:
        if c and os.path.basename(c).startswith("python") and os.access(c, os.X_OK):
            if c == sys.executable or os.path.basename(c) == ver or \
                    _python_version(c) == sys.version_info[:2]:
                return c
    raise InputError(f"No {ver} interpreter found to run fTetWild in; install {ver}.",
                     defect="missing_dependency")


def _python_version(exe):
    try:
        out = subprocess.run([exe, "-c", "import sys; print(*sys.version_info[:2])"],
                             capture_output=True, text=True, timeout=30, check=True).stdout
        return tuple(int(x) for x in out.split())
    except (OSError, ValueError, subprocess.SubprocessError):
        return None


#: ``python -c`` program of the fTetWild child: ask the kernel to kill it with its parent (it
#: cannot watch the parent itself while fTetWild holds its GIL), then run :func:`_ftetwild_child`


_CHILD_CODE = """\
import ctypes, os, signal, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
except (OSError, AttributeError):
    pass
if os.getppid() != int(sys.argv[3]):
    sys.exit(3)
sys.path.insert(0, sys.argv[4])
from stressrelief.core import ftetwild
ftetwild._ftetwild_child(sys.argv[1], sys.argv[2])
"""


def _ftetwild_call(mod, v, f, params):
    """The one pytetwild call, in the child or in-process: the same arguments either way."""
    return mod.tetrahedralize_mesh(
        v, f, True, False, 0.05, float(params[0]), float(params[1]), float(params[2]), False,
        int(params[3]), int(params[4]), 6, True, False, False,
        np.empty((0, 3), dtype=np.float64), np.empty((0, 4), dtype=np.int32),
        np.empty(0, dtype=np.float64))


def _ftetwild_child(in_npz, out_npz):
    """Child process: read the input, run fTetWild, write nodes and tets (or the error)."""
    d = np.load(in_npz)
    try:
        nodes, tets = _ftetwild_call(_ftetwild_module(), d["vertices"], d["faces"],
                                     d["params"])
        out = {"nodes": np.asarray(nodes), "tets": np.asarray(tets)}
    except Exception as err:  # reported by the parent as one line
        out = {"error": np.array(f"{type(err).__name__}: {err}")}
    tmp = out_npz + ".part.npz"
    np.savez(tmp, **out)
    os.replace(tmp, out_npz)  # the parent never sees a half-written file


def _run_ftetwild_child(v, f, params, progress, stage, est, timeout_s=None):
    """Run fTetWild in a child Python process; report progress; kill it on cancel.

    pytetwild keeps the GIL for the whole call, so in a thread neither the progress callback nor
    a cancel (the callback raising :class:`errors.Cancelled`) could run until it returned. In
    a child process the parent stays free: it polls every 0.25 s, reports an estimated
    fraction, and kills the child if the callback raises (or on KeyboardInterrupt).
    """
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with tempfile.TemporaryDirectory(prefix="sr_ftetwild_") as wd:
        in_npz, out_npz = os.path.join(wd, "in.npz"), os.path.join(wd, "out.npz")
        np.savez(in_npz, vertices=v, faces=f, params=np.asarray(params, dtype=np.float64))
        with open(os.path.join(wd, "stderr.txt"), "w+b") as err_file:
            cmd = [python_executable(), "-c", _CHILD_CODE, in_npz, out_npz, str(os.getpid()),
                   root]
            t0 = time.perf_counter()
            # own session: a Ctrl-C in the terminal reaches only the parent, which kills it
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=err_file, start_new_session=True)
            try:
                report(progress, stage, 0.0)
                while True:
                    try:
                        rc = proc.wait(timeout=0.25)
                        break
                    except subprocess.TimeoutExpired:
                        pass
                    elapsed = time.perf_counter() - t0
                    if timeout_s is not None and elapsed > timeout_s:
                        raise InputError(f"fTetWild did not finish within {timeout_s:g} s; "
                                         "allow it longer with --repair-timeout, or repair the "
                                         "model in a mesh editor.", defect="repair_timeout")
                    report(progress, stage, 0.95 * (1.0 - np.exp(-elapsed / est)))
            finally:
                if proc.poll() is None:  # cancelled or interrupted: never leave it running
                    proc.kill()
                    proc.wait()
            err_file.seek(0)
            err_text = err_file.read().decode("utf-8", "replace").strip().splitlines()
        if rc != 0 or not os.path.exists(out_npz):
            why = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
            last = f": {err_text[-1]}" if err_text else ""
            raise InputError(f"fTetWild crashed on this mesh ({why}{last}); check the input "
                             "file.", defect="repair_failed")
        with np.load(out_npz) as out:
            if "error" in out:
                raise InputError(f"fTetWild failed on this mesh ({out['error']}); check the "
                                 "input file.", defect="repair_failed")
            return out["nodes"], out["tets"]


def ftetwild_tets(vertices, faces, edge_length_mm=None, epsilon_rel=2e-3, num_opt_iter=10,
                  stop_energy=20.0, progress=None, stage="fTetWild", expected_s=None,
                  num_threads=1, in_process=False, timeout_s=None):
    """Run fTetWild with bounded effort; return (nodes (N,3) mm, tets (M,4) positive orientation).

    Bounded effort: envelope ``epsilon_rel`` = 2e-3 of the bbox diagonal (fTetWild default 1e-3),
    at most ``num_opt_iter`` = 10 optimisation passes (default 80) and stop energy 20 (default
    10). fTetWild runs in a child process (:func:`_run_ftetwild_child`), so ``progress`` gets
    an estimated fraction meanwhile and can cancel it, and a crash of fTetWild (it segfaults on
    a single triangle) is an InputError instead of the end of FreeCAD. ``timeout_s`` (child
    only) kills it after that many seconds (InputError ``repair_timeout``). ``in_process``
    makes the same call here (no progress, no cancel; the tests compare). fTetWild itself is not
    bit-reproducible: repeated runs on one input differ by a few % in tet count.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    diag = bbox_diagonal(v)
    params = (float(edge_length_mm or 0.0), float(epsilon_rel), float(stop_energy),
              int(num_threads), int(num_opt_iter))
    est = expected_s or max(2.0, 2e-4 * len(f) + (0.0 if not edge_length_mm else
                                                   1e-5 * (diag / edge_length_mm) ** 3))
    if in_process:
        try:
            nodes, tets = _ftetwild_call(_ftetwild_module(), v, f, params)
        except Exception as err:  # one line for the user
            raise InputError(f"fTetWild failed on this mesh ({err}); check the input file.",
                             defect="repair_failed") from err
    else:
        _ftetwild_module()  # a missing install is reported here, not as a child crash
        nodes, tets = _run_ftetwild_child(v, f, params, progress, stage, est, timeout_s)
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        raise InputError("fTetWild produced no tetrahedra (the input encloses no volume); check "
                         "the model.", defect="repair_failed")
    p = nodes[tets]
    neg = orient3(p[:, 0], p[:, 1], p[:, 2], p[:, 3]) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    report(progress, stage, 1.0)
    return nodes, tets


def tet_boundary_faces(tets):
    """Outward boundary triangles (K,3) of positively oriented linear tets (faces used once)."""
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])  # outward for orient3 > 0
    tri = tets[:, local].reshape(-1, 3)
    _, inv, cnt = np.unique(np.sort(tri, axis=1), axis=0, return_inverse=True,
                            return_counts=True)
    return tri[cnt[inv.reshape(-1)] == 1]


def manifold_tet_set(tets, max_rounds=20):
    """Drop the few tets that make the boundary of a tet set non-manifold; returns the tets kept.

    fTetWild's inside/outside filtering can leave two tets meeting only along an edge or at a
    vertex (seen about every other run on a box with a hole). Those tets are peeled off until
    every boundary edge has two faces and every boundary vertex one fan; each round removes
    only tets touching an offending edge or vertex, so the change is local (one tet deep).
    """
    tets = np.asarray(tets, dtype=np.int64)
    for _ in range(max_rounds):
        bf = tet_boundary_faces(tets)
        if len(bf) == 0:
            break
        he, face_of, uniq, inverse, counts = edge_table(bf)
        bad_edges = uniq[counts != 2]
        bad_v = nonmanifold_vertices(bf, he, face_of, inverse, counts)
        if len(bad_edges) == 0 and len(bad_v) == 0:
            break
        mark = np.zeros(int(tets.max()) + 1, dtype=bool)
        mark[bad_v] = True
        drop = mark[tets].any(axis=1)
        if len(bad_edges):
            n = np.int64(len(mark))
            bad_key = bad_edges[:, 0] * n + bad_edges[:, 1]
            for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):  # the 6 tet edges
                lo = np.minimum(tets[:, a], tets[:, b])
                hi = np.maximum(tets[:, a], tets[:, b])
                drop |= np.isin(lo * n + hi, bad_key)
        if drop.all():
            break
        tets = tets[~drop]
    return tets
