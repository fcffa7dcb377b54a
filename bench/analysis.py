# SPDX-License-Identifier: LGPL-2.1-or-later
"""Benchmark of the whole default analysis against one load case and one CalculiX solve.

Per shape, in one child process each (so the peak memory is that shape's), same run:

* the seconds (wall; CPU of all threads for the ratios' second column, which a loaded machine
  distorts less) of every stage of ``analysis.analyze`` with the default options (rest
  orientations, grips, TetGen, FEM of every case, results) and the peak resident memory;
* one load case (the first rest orientation, its supported nodes fixed: for a floor contact the
  nodes of its contact faces) on the same mesh with our FEM: assembly, solve,
  stress recovery;
* CalculiX (``ccx``, 2 threads) on the same mesh and case: whole process wall time and peak RSS;
* the solver planner's predicted against measured seconds of each factorization
  (``fem.Model.last_solver_plan``, see :class:`multicase.MultiCaseSolver`).

Printed ratios: whole analysis / one case, whole analysis / ccx. Shapes: the 30 mm cube, the
L-bracket of ``bench/fem_vs_ccx.py``, bunny, dragon and human from ``../shared/models`` scaled
to 100 mm, and the demo's two examples (the ball-on-neck figure of ``tools/demo.py`` built with
manifold3d, and ``examples.weak_figure`` with the demo's options).

    /usr/bin/python3 bench/analysis.py [--shapes cube,bracket,...] [--no-ccx] [--ccx-threads N]
                                       [--finger-support default|soft|rigid|both]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from stressrelief import _paths  # noqa: E402

_paths.add_site_packages()

import numpy as np  # noqa: E402

MODELS = os.path.join(ROOT, "..", "shared", "models")
SHAPES = ("cube", "bracket", "bunny", "dragon", "human", "figure", "weak_figure")
#: (orientations, grips, mesh size mm) where a shape's benchmark uses the demo's options
DEMO_OPTIONS = {"figure": (3, 3, 3.0), "weak_figure": (1, 2, 10.0)}


def _figure():
    """The demo's figure (tools/demo.py): 40×40×6 mm base, r 3 mm neck 30 mm, r 12 mm head."""
    import manifold3d as m3

    from stressrelief.core.surface import Surface

    bx, by, bz = 40.0, 40.0, 6.0
    base = m3.Manifold.cube((bx, by, bz))
    neck = m3.Manifold.cylinder(31.0, 3.0, 3.0, 48).translate((bx / 2, by / 2, bz - 0.5))
    head = m3.Manifold.sphere(12.0, 64).translate((bx / 2, by / 2, bz + 30.0 + 12.0 - 1.0))
    mesh = (base + neck + head).to_mesh()
    return Surface(np.asarray(mesh.vert_properties[:, :3], dtype=np.float64),
                   np.asarray(mesh.tri_verts, dtype=np.int64))


def shape_surface(name):
    """(Surface in mm, note) of a benchmark shape."""
    from stressrelief.core import examples, intake
    from stressrelief.core.surface import Surface

    if name == "cube":
        return examples.solid_block((30.0, 30.0, 30.0)), "30 mm cube"
    if name == "bracket":
        sys.path.insert(0, os.path.join(ROOT, "bench"))
        from fem_vs_ccx import bracket_surface

        return Surface(*bracket_surface()), "L-bracket 100x60x68 mm"
    if name == "figure":
        return _figure(), "demo figure"
    if name == "weak_figure":
        return examples.weak_figure(max_edge_mm=4.5), "demo weak figure"
    v, f = intake.load_file(os.path.join(MODELS, name + ".stl"))
    v = np.asarray(v, dtype=np.float64)
    v = (v - v.min(axis=0)) * (100.0 / float(np.ptp(v, axis=0).max()))
    surf = intake.validate(v, f)
    return surf, f"{name} at 100 mm"


def _peak_rss_mb():
    """This process' peak resident memory so far (MB, VmHWM)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def worker(name, with_ccx, finger_support=None, ccx_threads=2):
    """One shape: analysis, one case, ccx; returns a dict (printed as JSON by the child).
    ``finger_support``: "soft" or "rigid" (None: the default of ``AnalysisOptions``)."""
    from stressrelief.core import analysis, calculix, fem

    surf, note = shape_surface(name)
    kw = {} if finger_support is None else {"finger_support": finger_support}
    options = analysis.AnalysisOptions(**kw)
    if name in DEMO_OPTIONS:
        o, g, h = DEMO_OPTIONS[name]
        options = analysis.AnalysisOptions(orientations=o, grips=g, mesh_size_mm=h, **kw)
    captured = {}
    solve_specs = analysis.solve_specs

    def capture(*args, **kwargs):  # keep the model for its planner log
        model, sols = solve_specs(*args, **kwargs)
        captured["model"] = model
        return model, sols

    analysis.solve_specs = capture
    peak_by_stage = {}  # stage -> the process' peak RSS (MB) when that stage first reported

    def progress(stage, fraction):
        peak_by_stage.setdefault(f"{stage} {fraction:.0%}", _peak_rss_mb())

    t0, c0 = time.perf_counter(), time.process_time()
    result = analysis.analyze(surf, options, progress=progress)
    whole, whole_cpu = time.perf_counter() - t0, time.process_time() - c0
    analysis.solve_specs = solve_specs
    peak_analysis_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    tm, material = result.tetmesh, result.material
    spec = result.cases[0].load
    # one case: the first rest orientation with its supported nodes fixed (for a floor
    # contact, the nodes of its contact faces), a Dirichlet problem CalculiX solves as it is
    fixed = spec.supported_nodes
    t0, c0 = time.perf_counter(), time.process_time()
    model = fem.Model(tm.nodes, tm.tets, material)
    one = model.solve(fixed, gravity=tuple(spec.gravity))
    one_s, one_cpu = time.perf_counter() - t0, time.process_time() - c0
    worst = {}
    for c in result.cases:
        worst[c.kind] = max(worst.get(c.kind, 0.0), float(c.max_von_mises_mpa))
    out = {"shape": name, "note": note, "dofs": int(result.n_dofs), "cases": len(result.cases),
           "finger_support": options.finger_support, "printable": bool(result.printable),
           "max_von_mises_by_kind": worst,
           "stages_s": {k: float(v) for k, v in result.timings_s.items()},
           "whole_s": whole, "one_case_s": one_s, "whole_cpu_s": whole_cpu,
           "one_case_cpu_s": one_cpu, "one_case_stages_s": {
               "assembly": model.timings_s["assembly"], **one.timings_s},
           "peak_analysis_mb": peak_analysis_mb, "peak_by_stage_mb": peak_by_stage,
           "plan": captured["model"].last_solver_plan,
           "choice": captured["model"].last_solver_choice,
           "route_costs": getattr(captured["model"]._factors_cache, "route_costs", {})}
    if with_ccx:
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        with tempfile.TemporaryDirectory() as work:
            sol = calculix.solve(work, tm.nodes, tm.tets, material, fixed,
                                 gravity=tuple(spec.gravity), timeout_s=7200.0,
                                 threads=ccx_threads)
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        ref = one.displacement
        out.update(ccx_cpu_s=(ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime),
                   ccx_s=sol.run.wall_s, ccx_peak_mb=sol.run.peak_rss_mb,
                   ccx_rel_diff_u=float(np.linalg.norm(sol.displacement - ref)
                                        / np.linalg.norm(ref)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", default=",".join(SHAPES))
    ap.add_argument("--no-ccx", action="store_true")
    ap.add_argument("--finger-support", default="default", choices=("default", "soft", "rigid",
                                                                     "both"),
                    help="fingers of the grip cases; both: soft (with ccx), then rigid")
    ap.add_argument("--ccx-threads", type=int, default=2,
                    help="ccx threads (1 where the run holds one CPU slot of a shared machine)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        fs = None if args.finger_support == "default" else args.finger_support
        print("RESULT " + json.dumps(worker(args.worker, not args.no_ccx, fs,
                                                   args.ccx_threads)), flush=True)
        return 0
    load = os.getloadavg()[0]
    print(f"bench/analysis.py: load average {load:.1f} on {os.cpu_count()} cores at start "
          "(ratios are within one run, per shape)", flush=True)
    runs = ("soft", "rigid") if args.finger_support == "both" else (args.finger_support,)
    for name in args.shapes.split(","):
        ccx = None
        for k, fs in enumerate(runs):
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", name,
                   "--finger-support", fs, "--ccx-threads", str(args.ccx_threads)]
            if args.no_ccx or k:
                cmd.append("--no-ccx")
            p = subprocess.run(cmd, capture_output=True, text=True, check=False)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            if p.returncode or not line:
                print(f"{name}: failed: {p.stderr.strip().splitlines()[-1:]}", flush=True)
                continue
            r = json.loads(line[0][7:])
            if ccx is not None and "ccx_s" not in r:
                r.update(ccx)
            ccx = ccx or {key: r[key] for key in ("ccx_s", "ccx_cpu_s", "ccx_peak_mb")
                          if key in r} or None
            print_result(r)
    return 0


def print_result(r):
    st = r["stages_s"]
    stages = ", ".join(f"{k} {v:.1f}" for k, v in st.items() if k != "total")
    print(f"\n{r['shape']} ({r['note']}): {r['dofs']} dofs, {r['cases']} cases, "
          f"{r.get('finger_support', 'rigid')} fingers, printable {r.get('printable')}; max von "
          "Mises MPa by kind: " + ", ".join(f"{k} {v:.3g}" for k, v in
                                            r.get("max_von_mises_by_kind", {}).items()),
          flush=True)
    print(f"  analysis stages s: {stages}")
    if r.get("peak_by_stage_mb"):
        marks = [(k, v) for k, v in r["peak_by_stage_mb"].items()
                 if k.endswith(" 0%") or k.endswith(" 100%")]
        print("  peak memory MB when each stage started/ended: "
              + ", ".join(f"{k} {v:.0f}" for k, v in marks))
    print(f"  whole analysis {r['whole_s']:.1f} s, peak {r['peak_analysis_mb']:.0f} MB | one case "
          f"{r['one_case_s']:.1f} s ({', '.join(f'{k} {v:.1f}' for k, v in r['one_case_stages_s'].items())})"  # noqa: E501
          f" | analysis / one case = {r['whole_s'] / r['one_case_s']:.2f}x wall, "
          f"{r['whole_cpu_s'] / r['one_case_cpu_s']:.2f}x CPU")
    if "ccx_s" in r:
        diff = r.get("ccx_rel_diff_u")
        print(f"  ccx one case {r['ccx_s']:.1f} s, peak {r['ccx_peak_mb']:.0f} MB | analysis / ccx "
              f"= {r['whole_s'] / r['ccx_s']:.2f}x wall, "
              f"{r['whole_cpu_s'] / max(r['ccx_cpu_s'], 1e-9):.2f}x CPU | peak analysis / ccx = "
              f"{r['peak_analysis_mb'] / r['ccx_peak_mb']:.2f}"
              + (f" | |u_ours - u_ccx| / |u| = {diff:.1e}" if diff is not None else ""))
    for p in r["plan"]:
        extra = ""
        if "iterations" in p:
            extra = (f"; then CG {p['cg_s']:.1f} s, {p.get('cg_cpu_s', 0):.1f} s CPU (predicted "
                     f"{p['cg_predicted_s']:.1f} s), "
                     f"{min(p['iterations'])}-{max(p['iterations'])} iterations"
                     + (f" (expected {p['expected_iterations']})"
                        if p.get("expected_iterations") else ""))
        print(f"  planner: {p['route']} for {p['cases']} case(s): factorization predicted "
              f"{p.get('predicted_s', float('nan')):.1f} s, measured {p['measured_s']:.1f} s, "
              f"{p.get('measured_cpu_s', 0):.1f} s CPU (predicted "
              f"{p.get('predicted_flops', float('nan')) / 1e9:.0f}, actual "
              f"{p.get('flops', float('nan')) / 1e9:.0f} Gflop; nnz(L) "
              f"predicted {p.get('predicted_lnz', 0) / 1e6:.1f}M, actual "
              f"{p.get('lnz', 0) / 1e6:.1f}M){extra}")
    if r.get("route_costs"):
        c = r["route_costs"]
        print(f"  route costs (Gflop-equivalent): Schur plan {c['plan'] / 1e9:.0f}, FETI "
              f"expected {c['feti_expected'] / 1e9:.0f}")
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
