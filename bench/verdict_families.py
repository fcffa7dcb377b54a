# SPDX-License-Identifier: LGPL-2.1-or-later
"""Mesh-independence of the judged stress over families of shapes (issue 14, docs/verdicts.md).

Two stages, so the judgement can be re-run without re-solving:

* ``solve``: every member at its three mesh sizes is meshed and solved once (the default
  analysis options, peak judgement) and its tet mesh, load specs and solutions are pickled
  into ``--cache``;
* ``judge`` (the default when a member is cached): each cached member's cases are judged with
  both judgements (``analysis.evaluate_case``) and one line per (member, size) is printed: tets,
  verdict, raw peak, judged stress, and the judged/raw spread over the three sizes.

Members: round (48-gon) and square rods of 6 and 10 mm cantilevered from a wall with a sharp
root (``tests/core/test_convergence.py``; judged against beam theory M·c/I), the three-feet
slab of ``tests/core/test_supports.py`` (7 / 10 / 14 mm), the demo's weak figure and
generated weak figures (``weak_figures.weak_figure``, seeds 0-2) under
``weak_figures.FAMILY_ANALYSIS`` at 10 mm, x0.7 and x1.4 (``gen``) and at the meshing default
size (``tetmesh.default_mesh_size``), x0.7 and x1.4 (``gend``), and the shared plane and human at
250 mm in ABS at the default size, x0.7 and x1.4 (issue 14's two scanned members: their six
solves cost 190 CPU-s and 4.1 GB, so they are this bench's, not a test's; docs/verdicts.md).

    /usr/bin/python3 bench/verdict_families.py solve [--members rods,feet,demo,gen,gend,plane,human]
    /usr/bin/python3 bench/verdict_families.py judge [--members ...]
"""

import argparse
import os
import pickle
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for p in (ROOT, os.path.join(ROOT, "tests", "core"), os.path.join(ROOT, "tests")):
    if p not in sys.path:
        sys.path.insert(0, p)

from stressrelief import _paths  # noqa: E402

_paths.add_site_packages()

import numpy as np  # noqa: E402

from stressrelief.core import analysis, fem, judged_stress, tetmesh  # noqa: E402

MODELS = os.path.join(ROOT, "..", "shared", "models")


def _rod_members():
    from test_convergence import rod_in_wall  # noqa: F401

    out = []
    for shape, sides in (("round", 48), ("square", 4)):
        for d, h0 in ((6.0, 3.0), (10.0, 4.2)):
            for f in (0.7, 1.0, 1.4):
                out.append((f"rod_{shape}{d:g}", f, dict(d=d, sides=sides, h=h0 * f)))
    return out


def _analysis_members(names):
    out = []
    if "feet" in names:
        out += [("feet", f, dict(h=10.0 * f)) for f in (0.7, 1.0, 1.4)]
    if "demo" in names:
        out += [("demo", f, dict(h=10.0 * f)) for f in (0.7, 1.0, 1.4)]
    if "gen" in names:
        out += [(f"gen{s}", f, dict(seed=s, h=10.0 * f)) for s in (0, 1, 2)
                for f in (0.7, 1.0, 1.4)]
    if "gend" in names:  # the same figures at the meshing default size, x0.7, x1.4
        out += [(f"gend{s}", f, dict(seed=s, factor=f)) for s in (0, 1, 2)
                for f in (0.7, 1.0, 1.4)]
    for name in ("plane", "human"):
        if name in names:
            out += [(name, f, dict(factor=f)) for f in (0.7, 1.0, 1.4)]
    return out


def solve_member(name, params):
    """(tetmesh-like dict, [(spec, solution)], material, options) of one member."""
    if name.startswith("rod_"):
        from test_convergence import FORCE_N, ROD_LENGTH_MM, WALL_MM, rod_in_wall

        from stressrelief.core.loads.specs import boundary_face_geometry

        d, sides = params["d"], params["sides"]
        tm = tetmesh.tetrahedralize(rod_in_wall(d, sides), params["h"])
        nodes, b = tm.nodes, tm.boundary
        c, n = boundary_face_geometry(nodes, b)
        fixed = np.unique(b[c[:, 0] < -WALL_MM[0] + 1e-6])
        end = b[(c[:, 0] > ROD_LENGTH_MM - 1e-6) & (n[:, 0] > 0.99)]
        r = d / 2
        area = d * d if sides == 4 else sides / 2 * r * r * np.sin(2 * np.pi / sides)
        mat = fem.Material(E=2000.0, nu=0.35, density=1000.0, yield_strength=40.0)
        case = fem.LoadCase(fixed=fixed, face_tractions=(end, np.array([0, 0, -FORCE_N / area])))
        sol = fem.Model(nodes, tm.tets, mat).solve_many([case])[0]
        return dict(nodes=nodes, tets=tm.tets, boundary=b), [(fixed, sol)], mat, None
    from stressrelief.core import examples, weak_figures

    if name == "feet":
        from test_supports import three_feet_figure

        surf = three_feet_figure()
        opts = analysis.AnalysisOptions(material="PLA", orientations=1, grips=0,
                                        mesh_size_mm=params["h"])
    elif name == "demo":
        surf = examples.weak_figure(max_edge_mm=4.5)
        opts = analysis.AnalysisOptions(material="PLA", orientations=1, grips=2,
                                        mesh_size_mm=params["h"])
    elif name.startswith("gend"):
        surf = weak_figures.weak_figure(params["seed"]).surface
        kw = dict(weak_figures.FAMILY_ANALYSIS,
                  mesh_size_mm=tetmesh.default_mesh_size(surf) * params["factor"])
        opts = analysis.AnalysisOptions(material="PLA", **kw)
    elif name.startswith("gen"):
        surf = weak_figures.weak_figure(params["seed"]).surface
        kw = dict(weak_figures.FAMILY_ANALYSIS, mesh_size_mm=params["h"])
        opts = analysis.AnalysisOptions(material="PLA", **kw)
    else:  # as the Table 1 rows (docs/corrections.md): 250 mm, ABS
        from stressrelief import pipeline

        surf = pipeline.surface_of(os.path.join(MODELS, f"{name}.stl"))
        scale = 250.0 / float(np.ptp(surf.vertices, axis=0).max())
        h0 = tetmesh.default_mesh_size(analysis.scaled_surface(surf, scale))
        kw = dict(orientations=2, grips=3) if name == "plane" else {}
        opts = analysis.AnalysisOptions(material="ABS", scale=scale,
                                        mesh_size_mm=h0 * params["factor"], **kw)
    res = analysis.analyze(surf, opts)
    tm = res.tetmesh
    pairs = [(c.load, c.solution) for c in res.cases]
    return (dict(nodes=tm.nodes, tets=tm.tets, boundary=tm.boundary), pairs,
            analysis.resolve_material(opts.material), opts)


def judge_member(mesh, pairs, material, opts, judgement_fn=None):
    """[(case id, raw MPa, judged MPa, failed, raw layer, judged layer)], and the verdict."""
    geo = judged_stress.BoundaryGeometry(mesh["nodes"], mesh["boundary"])
    rows = []
    if opts is None:  # a rod: von Mises only
        fixed, sol = pairs[0]
        j = judged_stress.judge(geo, sol, fem.von_mises, clamped=fixed)
        rows.append(("rod", j.raw_mpa, j.judged_mpa, None, 0.0, 0.0, j))
        return rows
    for spec, sol in pairs:
        c = analysis.evaluate_case(spec, sol, material, float(opts.lambda_),
                                   opts.build_direction, geo)
        rows.append((c.id, c.raw_max_von_mises_mpa, c.max_von_mises_mpa, c.failed_criterion,
                     c.raw_layer_tension_mpa, c.max_layer_tension_mpa, c.judgement))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("stage", choices=("solve", "judge"))
    ap.add_argument("--members", default="rods,feet,demo,gen")
    ap.add_argument("--cache", default="/tmp/verdict_families")
    a = ap.parse_args(argv)
    names = a.members.split(",")
    members = (_rod_members() if "rods" in names else []) + _analysis_members(names)
    os.makedirs(a.cache, exist_ok=True)
    summary = {}
    for name, f, params in members:
        path = os.path.join(a.cache, f"{name}_{f:g}.pkl")
        if a.stage == "solve":
            if os.path.exists(path):
                continue
            t0 = time.process_time()
            out = solve_member(name, params)
            with open(path + ".part", "wb") as fh:
                pickle.dump(out, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(path + ".part", path)
            print(f"{name} x{f:g}: solved, {len(out[0]['tets'])} tets, "
                  f"{time.process_time() - t0:.0f} CPU-s", flush=True)
            continue
        if not os.path.exists(path):
            continue
        with open(path, "rb") as fh:
            mesh, pairs, mat, opts = pickle.load(fh)
        rows = judge_member(mesh, pairs, mat, opts)
        sc, sc_layer = analysis.critical_stresses(mat, opts.lambda_) if opts else (1.0, 1.0)
        # the verdict's number: the largest stress over its allowed (σ/σc, layer/σc_layer)
        use_raw = max(max(r[1] / sc, r[4] / sc_layer) for r in rows)
        use = max(max(r[2] / sc, r[5] / sc_layer) for r in rows)
        raw = max(r[1] for r in rows)
        judged = max(r[2] for r in rows)
        lay_raw = max(r[4] for r in rows)
        lay = max(r[5] for r in rows)
        failed = sorted({r[3] for r in rows if r[3]})
        top = max(rows, key=lambda r: r[2])
        extra = ""
        if name.startswith("rod_"):
            from test_convergence import beam_root_stress_mpa
            beam = beam_root_stress_mpa(params["d"], params["sides"])
            extra = f" beam {beam:.3f} judged/beam {judged / beam:.3f}"
        j = top[6]
        how = f"{j.method} t {j.thickness_mm:.2f} d/h {j.resolution:.2f}" if \
            j.method == "hot_spot" else j.method
        print(f"{name:14s} x{f:<4g} tets {len(mesh['tets']):7d} raw {raw:8.4f} judged "
              f"{judged:8.4f} layer raw {lay_raw:7.3f} judged {lay:7.3f} failed {failed} "
              f"use raw {use_raw:.3f} judged {use:.3f} [{top[0]}: {how}]{extra}", flush=True)
        summary.setdefault(name, []).append((raw, judged, use_raw, use, tuple(failed)))
    for name, rs in summary.items():
        raw = [r[0] for r in rs]
        judged = [r[1] for r in rs]
        verdicts = {bool(r[4]) for r in rs}
        ur = [r[2] for r in rs]
        uj = [r[3] for r in rs]
        print(f"SPREAD {name:14s} von Mises raw {max(raw) / min(raw):.3f} judged "
              f"{max(judged) / min(judged):.3f}; stress/allowed raw {max(ur) / min(ur):.3f} "
              f"judged {max(uj) / min(uj):.3f}; fails {sorted(verdicts)} (n={len(rs)})")


if __name__ == "__main__":
    main()
