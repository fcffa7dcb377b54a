# SPDX-License-Identifier: LGPL-2.1-or-later
"""Benchmark: the thickening correction on generated weak figures (issue 12).

Run:  /usr/bin/python3 bench/correct.py [--figures 12] [--routes auto,displace] [--json FILE]

The first ``--figures`` seeds of ``stressrelief.core.weak_figures`` whose figure fails through
its thin limb under the correction tests' loads (one rest orientation, four pinch grips, 10 mm
tets; ``weak_figures.FAMILY_ANALYSIS``, ``weak_figures.failing_limb_cases``) are corrected by
``optimize.correct`` with ``methods=("thicken",)``, once per thickening route (``auto``, the
default: ``solid`` for tubes, the thickened component built by ``corrections.offset_solid`` and
joined by union; ``displace``: the surface moved by the tube map and
``deform.displace_safely``), in the same run. The input's analysis is shared by the routes
and not timed.

Per figure and route it prints: wall and CPU seconds of the correction (proposals, candidate
evaluations, re-analyses; CPU of this process and of the TetGen child processes it waited
for), applied corrections, passed, material added (g, PLA), σmax before/after, and
for the applied thickenings the smallest t_t, the smallest thickness measured on the candidate
and the smallest concave radius along the joint against the fillet radius; then per route the
family line: the median and the worst time (wall, CPU) and material added, and the first
route's time over displace's per figure (the peer is the displacement route, measured in the
same run on the same figure). ``--seeds`` picks the seeds to try instead of 0, 1, 2, ...;
``--family`` takes ``weak_figures.FAMILY_SEEDS`` (the family test's twelve members; each is
still analysed and must fail through its limb). Progress goes to stderr, the table to stdout.

``--table1 weak,plane,human`` (issue 13): the paper's Table 1 corrections of the README
instead - the demo's weak figure (its options: PLA, 1 rest orientation, 2 grips, 10 mm tets,
4 iterations), the plane at 250 mm in ABS (2 orientations, 3 grips, 3 iterations) and the human
at 250 mm in ABS (defaults, 5 iterations), from ../shared/models - each corrected twice in the
same run: by the loop as it is, and by its peer, the loop before issue 13 item 4 (every
candidate evaluated on its failing cases before the winner's full analysis, and a fresh K for
every analysis: ``lone_by_full_analysis=False``, ``analysis._MODELS_KEPT = 0``). Per shape and
loop it prints wall and CPU seconds per stage (``CorrectionResult.timings_s``: analyse the
input, propose = medial axis + candidate construction, evaluate, re-analyse; inside them
meshing, grips, FEM), the Table 1 row, and new/peer ratios of wall and CPU time. Use
OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 on a shared machine and read the CPU ratio.
"""

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from stressrelief.core import analysis, optimize, weak_figures  # noqa: E402

#: the README's Table 1 corrections: (options, max_iterations), the model's path and scale
TABLE1 = {
    "weak": (dict(material="PLA", orientations=1, grips=2, mesh_size_mm=10.0), 4, None, None),
    "plane": (dict(material="ABS", orientations=2, grips=3), 3, "plane.stl", 17.02205304034689),
    "human": (dict(material="ABS"), 5, "human.stl", 136.0619001091271),
}
#: stage rows printed per loop: (label, timings_s keys summed)
STAGES = [
    ("analyse input", ["analyse_input_wall_s"], ["analyse_input_cpu_s"]),
    ("  meshing", ["analyse_input.tetrahedralize"], None),
    ("  grips", ["analyse_input.grips"], None),
    ("  FEM", ["analyse_input.fem"], None),
    ("propose (medial, construction)", ["propose_wall_s", "apply_wall_s"],
     ["propose_cpu_s", "apply_cpu_s"]),
    ("evaluate candidates", ["evaluate_wall_s"], ["evaluate_cpu_s"]),
    ("  meshing", ["evaluate.tetrahedralize"], None),
    ("  FEM", ["evaluate.fem"], None),
    ("re-analyse (full)", ["reanalyse_wall_s"], ["reanalyse_cpu_s"]),
    ("  meshing", ["reanalyse.tetrahedralize"], None),
    ("  grips", ["reanalyse.grips"], None),
    ("  FEM", ["reanalyse.fem"], None),
]


def _cpu_s():
    """CPU seconds of this process and of its waited-for children (the TetGen runs the loop
    puts in a child process)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def table1_surface(name):
    from stressrelief.core import examples
    from stressrelief.pipeline import load_model, prepare_surface

    if name == "weak":
        return examples.weak_figure(max_edge_mm=4.5)  # as tools/demo.py
    path = os.path.join(ROOT, "..", "shared", "models", TABLE1[name][2])
    return prepare_surface(*load_model(path))


def run_table1(names, json_path=None):
    """Each Table 1 correction by the loop and by its peer, in the same run (module doc)."""
    rows = []
    for name in names:  # the three shapes
        opts_kw, iterations, _, scale = TABLE1[name]
        surf = table1_surface(name)
        opts = analysis.AnalysisOptions(**opts_kw, scale=scale or 1.0)
        out = {}
        for loop in ("new", "peer"):
            analysis._TETMESHES.clear()  # neither loop meets the other's meshes
            analysis._MODELS.clear()
            kept = analysis._MODELS_KEPT
            analysis._MODELS_KEPT = kept if loop == "new" else 0
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                res = optimize.correct(surf, opts, max_iterations=iterations,
                                       lone_by_full_analysis=loop == "new")
            finally:
                analysis._MODELS_KEPT = kept
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            out[loop] = {"wall_s": wall, "cpu_s": cpu, "timings_s": res.timings_s,
                         "table": res.table_row(), "message": res.message,
                         "candidates": [len(it["candidates"]) for it in res.iterations]}
            print(f"{name} {loop}: {wall:.1f} s wall, {cpu:.1f} s CPU, "
                  f"{res.table_row()['corrections']} passed={res.passed}", file=sys.stderr,
                  flush=True)
        rows.append({"shape": name, **out})
        print(f"\n{name}: stage seconds, wall (CPU)      new          peer")
        for label, keys, cpu_keys in STAGES:
            cells = []
            for loop in ("new", "peer"):
                t = out[loop]["timings_s"]
                w = sum(t.get(k, 0.0) for k in keys)
                c = f" ({sum(t.get(k, 0.0) for k in cpu_keys):.1f})" if cpu_keys else ""
                cells.append(f"{w:.1f}{c}")
            print(f"  {label:32s} {cells[0]:>12s} {cells[1]:>12s}")
        n, p = out["new"], out["peer"]
        print(f"  {'whole correction':32s} {n['wall_s']:.1f} ({n['cpu_s']:.1f})"
              f"   {p['wall_s']:.1f} ({p['cpu_s']:.1f})   new/peer wall "
              f"{n['wall_s'] / p['wall_s']:.2f}, CPU {n['cpu_s'] / p['cpu_s']:.2f}")
        for loop in ("new", "peer"):
            r = out[loop]["table"]
            print(f"  {loop}: {r['corrections']}, {r['max_stress_before_mpa']:.4f} -> "
                  f"{r['max_stress_after_mpa']:.4f} MPa, {r['material_before_g']:.2f} -> "
                  f"{r['material_after_g']:.2f} g, polygons {r['polygons_after']}, "
                  f"candidates per iteration {out[loop]['candidates']}, passed {r['passed']}")
        same = n["table"] == p["table"]
        print(f"  Table 1 rows {'identical' if same else 'DIFFER'}", flush=True)
    try:
        load = os.getloadavg()
        print(f"load average at the end: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    except OSError:
        pass
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(rows, fh, indent=1, default=float)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--figures", type=int, default=12)
    ap.add_argument("--routes", default="auto,displace")
    ap.add_argument("--max-seed", type=int, default=40)
    ap.add_argument("--seeds", default=None, help="comma-separated seeds to try, in order")
    ap.add_argument("--family", action="store_true",
                    help="the family test's seeds (weak_figures.FAMILY_SEEDS)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--table1", default=None, metavar="weak,plane,human",
                    help="the README's Table 1 corrections, by the loop and its peer")
    args = ap.parse_args(argv)
    if args.table1:
        return run_table1([n.strip() for n in args.table1.split(",") if n.strip()], args.json)
    routes = [r.strip() for r in args.routes.split(",") if r.strip()]
    opts = analysis.AnalysisOptions(**weak_figures.FAMILY_ANALYSIS)
    rows = []
    seeds = ([int(x) for x in args.seeds.split(",") if x.strip()] if args.seeds
             else weak_figures.FAMILY_SEEDS if args.family else range(args.max_seed))
    for seed in seeds:  # until --figures figures failing through their limb
        if len({r["seed"] for r in rows}) >= args.figures:
            break
        fig = weak_figures.weak_figure(seed)
        before = analysis.analyze(fig.surface, opts)
        if not weak_figures.failing_limb_cases(fig, before):
            if args.family:
                raise SystemExit(f"seed {seed} of FAMILY_SEEDS no longer fails through its limb "
                                 f"(σmax {before.max_von_mises_mpa:.2f} MPa)")
            print(f"seed {seed}: does not fail through its limb, skipped", file=sys.stderr)
            continue
        for route in routes:  # the same figure, each route
            t0, c0 = time.perf_counter(), _cpu_s()
            res = optimize.correct(
                fig.surface, opts, max_iterations=4,
                method_params={"thicken": {"route": route}},
                analyze=lambda s, o, b=before, s0=fig.surface:
                b if s is s0 else analysis.analyze(s, o))
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
            row = res.table_row()
            applied = res.corrections

            def smallest(key, cs=applied):
                vals = [c[key] for c in cs if c.get(key) is not None]
                return float(min(vals)) if vals else None
            rows.append({"seed": seed, "figure": fig.describe(), "route": route, "wall_s": wall,
                         "cpu_s": cpu, "passed": bool(res.passed),
                         "corrections": row["corrections"],
                         "added_g": row["material_after_g"] - row["material_before_g"],
                         "sigma_before_mpa": row["max_stress_before_mpa"],
                         "sigma_after_mpa": row["max_stress_after_mpa"],
                         "t_t_mm": smallest("t_t_mm"),
                         "reached_min_mm": smallest("reached_min_mm"),
                         "joint_min_concave_radius_mm": smallest("joint_min_concave_radius_mm"),
                         "fillet_mm": smallest("fillet_mm"),
                         "message": res.message})
            r = rows[-1]

            def mm(x):
                return "-" if x is None else f"{x:.2f}"
            print(f"seed {seed:2d} {route:8s} {wall:7.1f} s wall {cpu:6.1f} s CPU "
                  f"{r['corrections']:>4} passed={r['passed']!s:5} +{r['added_g']:.2f} g "
                  f"σ {r['sigma_before_mpa']:.1f}→{r['sigma_after_mpa']:.1f} MPa  t_t "
                  f"{mm(r['t_t_mm'])} measured {mm(r['reached_min_mm'])} mm, joint "
                  f"{mm(r['joint_min_concave_radius_mm'])} mm (fillet {mm(r['fillet_mm'])})",
                  flush=True)
    print()
    for route in routes:  # summary per route
        rr = [r for r in rows if r["route"] == route]
        if not rr:
            continue
        t = np.array([r["wall_s"] for r in rr])
        c = np.array([r["cpu_s"] for r in rr])
        g = np.array([r["added_g"] for r in rr])
        print(f"{route:8s} figures {len(rr)} passed {sum(r['passed'] for r in rr)}  time median "
              f"{np.median(t):.1f} s wall ({np.median(c):.1f} s CPU) worst {t.max():.1f} s "
              f"({c.max():.1f} s CPU)  material added median {np.median(g):.2f} g worst "
              f"{g.max():.2f} g")
    first = routes[0]
    if first != "displace" and "displace" in routes:
        by = {(r["seed"], r["route"]): r["wall_s"] for r in rows}
        ratio = [by[(s, first)] / by[(s, "displace")] for s in {r["seed"] for r in rows}
                 if (s, first) in by and (s, "displace") in by]
        if ratio:
            print(f"time {first}/displace per figure: median {np.median(ratio):.2f}, "
                  f"worst {max(ratio):.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
