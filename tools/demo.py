# SPDX-License-Identifier: LGPL-2.1-or-later
"""``make demo``: run Stress Relief on a built-in example, in freecadcmd (cwd = repository root).

    freecadcmd tools/demo.py

The example is made in code: a heavy ball on a thin neck standing on a base plate, the kind of
figure the paper's dragon-held-by-its-head case is about (paper §1, Fig. 1). Each stage writes
its files into demo-out/ and adds its section to demo-out/summary.json (STAGES): the tet mesh
(issue 2), the printability analysis and its report (issue 4), the thickened model and the
correction report (issue 5: the example is printable as built and comes back unchanged; the
built-in weak figure is the one that gets thickened); demo-out/example.FCStd holds every
object.

freecadcmd quirks (shared/notes/freecad-0.20.md §0): ``__name__`` is not "__main__", and a
script that raises is run a second time with exit code 0 - so everything is wrapped and the
process ends with ``os._exit(code)``.
"""

import json
import os
import sys
import time
import traceback

OUT_DIR = os.path.abspath("demo-out")
#: built-in figure, mm
BASE_MM = (40.0, 40.0, 6.0)
NECK_RADIUS_MM, NECK_LENGTH_MM = 3.0, 30.0
HEAD_RADIUS_MM = 12.0
MESH_SIZE_MM = 3.0
ORIENTATIONS, GRIPS = 3, 3


def _repo_on_path():
    here = os.path.abspath("tools/demo.py")
    root = os.path.dirname(os.path.dirname(here)) if os.path.isfile(here) else os.getcwd()
    if root not in sys.path:
        sys.path.insert(0, root)


def build_example(doc):
    """Base plate + thin neck + heavy head, fused into one Part solid in ``doc``."""
    import FreeCAD
    import Part

    bx, by, bz = BASE_MM
    base = Part.makeBox(bx, by, bz)
    neck = Part.makeCylinder(NECK_RADIUS_MM, NECK_LENGTH_MM + 1.0,
                             FreeCAD.Vector(bx / 2, by / 2, bz - 0.5))
    head_z = bz + NECK_LENGTH_MM + HEAD_RADIUS_MM - 1.0
    head = Part.makeSphere(HEAD_RADIUS_MM, FreeCAD.Vector(bx / 2, by / 2, head_z))
    solid = base.fuse([neck, head]).removeSplitter()
    obj = doc.addObject("Part::Feature", "Figure")
    obj.Shape = solid
    doc.recompute()
    return obj


def stage_tetra(ctx):
    """Issue 2: 10-node tet mesh of the figure -> example.vtu/.inp and a FemMeshObject."""
    import stressrelief
    from stressrelief.core import tetmesh
    from stressrelief.core.progress import StderrProgress

    obj = ctx["object"]
    tm = stressrelief.tetmesh_of(obj, mesh_size=MESH_SIZE_MM, progress=StderrProgress())
    for ext in (".vtu", ".inp"):
        tetmesh.write(os.path.join(OUT_DIR, "example" + ext), tm)
    fem = stressrelief.add_tetmesh(tm, ctx["doc"], source=obj, mesh_size=MESH_SIZE_MM)
    ctx["tetmesh"] = tm
    summary = tm.summary()
    summary.update(files=["example.vtu", "example.inp"], femmesh_object=fem.Name,
                   femmesh_volumes=fem.FemMesh.VolumeCount,
                   solid_volume_mm3=float(obj.Shape.Volume),
                   snapped_midpoints=getattr(tm, "snapped_midpoints", 0))
    return summary


def _options():
    import stressrelief

    return stressrelief.analysis_options(material="PLA", lambda_=0.2, orientations=ORIENTATIONS,
                                         grips=GRIPS, mesh_size=MESH_SIZE_MM)


def _try_report(write, what):
    """Reports are extras: a failure there is recorded, the numbers still count."""
    try:
        return os.path.relpath(write(), OUT_DIR), None
    except Exception as exc:  # any rendering problem; the stage result is still valid
        traceback.print_exc()
        print(f"demo: warning: {what} report failed: {exc}", file=sys.stderr, flush=True)
        return None, f"{type(exc).__name__}: {exc}"


def stage_analyze(ctx):
    """Issue 4: rest + pinch-grip load cases, verdict, report and StressAnalysis objects."""
    import stressrelief
    from stressrelief.core import analysis, report
    from stressrelief.core.progress import StderrProgress

    obj = ctx["object"]
    surf = stressrelief.surface_of(obj, mesh_size=MESH_SIZE_MM)
    result = analysis.analyze(surf, _options(), progress=StderrProgress())
    ctx["surface"], ctx["analysis"] = surf, result
    stressrelief.add_analysis(result, ctx["doc"], source=obj)
    summary = result.to_json()
    summary["report"], summary["report_error"] = _try_report(
        lambda: report.write_report(os.path.join(OUT_DIR, "report"), result), "analysis")
    return summary


def stage_correct(ctx):
    """Issue 5: thicken until every case passes -> example_corrected.stl, correction report."""
    import stressrelief
    from stressrelief.core import analysis, optimize
    from stressrelief.core.progress import StderrProgress

    surf, before = ctx["surface"], ctx["analysis"]

    def analyze_cached(s, options):  # the input was analysed by the previous stage
        return before if s is surf else analysis.analyze(s, options)

    result = optimize.correct(surf, _options(), methods=("thicken",), max_iterations=5,
                              progress=StderrProgress(), analyze=analyze_cached)
    path = os.path.join(OUT_DIR, "example_corrected.stl")
    stressrelief.write_corrected(path, result)
    stressrelief.add_correction(result, ctx["doc"], source=ctx["object"])
    summary = {"passed": bool(result.passed), "message": result.message,
               "table": result.table_row(), "corrections": result.corrections,
               "files": [os.path.basename(path)]}
    summary["report"], summary["report_error"] = _try_report(
        lambda: stressrelief.write_correction_report(os.path.join(OUT_DIR, "correction"),
                                                     result), "correction")
    return summary


def stage_correct_weak(ctx):
    """Issue 5 on a figure that does break: the built-in weak figure (a heavy body on a 3 mm
    neck, held by its small head) is thickened until every case passes ->
    weak_figure.stl, weak_figure_corrected.stl and its correction report."""
    import trimesh

    import stressrelief
    from stressrelief.core import examples, optimize
    from stressrelief.core.progress import StderrProgress
    from stressrelief.freecad import convert

    surf = examples.weak_figure(max_edge_mm=4.5)  # as tests/core/test_optimize.py
    trimesh.Trimesh(surf.vertices, surf.faces, process=False).export(
        os.path.join(OUT_DIR, "weak_figure.stl"))
    obj = ctx["doc"].addObject("Mesh::Feature", "WeakFigure")
    obj.Mesh = convert.arrays_to_mesh(surf.vertices, surf.faces)
    options = stressrelief.analysis_options(material="PLA", lambda_=0.2, orientations=1,
                                            grips=2, mesh_size=10.0)
    result = optimize.correct(surf, options, methods=("thicken",), max_iterations=4,
                              progress=StderrProgress())
    path = os.path.join(OUT_DIR, "weak_figure_corrected.stl")
    stressrelief.write_corrected(path, result)
    stressrelief.add_correction(result, ctx["doc"], source=obj)
    summary = {"passed": bool(result.passed), "message": result.message,
               "table": result.table_row(), "corrections": result.corrections,
               "files": ["weak_figure.stl", os.path.basename(path)]}
    summary["report"], summary["report_error"] = _try_report(
        lambda: stressrelief.write_correction_report(
            os.path.join(OUT_DIR, "correction_weak_figure"), result), "correction")
    return summary


STAGES = [("tetra", stage_tetra), ("analysis", stage_analyze), ("correction", stage_correct),
          ("correction_weak_figure", stage_correct_weak)]


def main():
    _repo_on_path()
    import FreeCAD

    os.makedirs(OUT_DIR, exist_ok=True)
    doc = FreeCAD.newDocument("StressReliefDemo")
    obj = build_example(doc)
    ctx = {"doc": doc, "object": obj}
    summary = {"example": {"description": "ball on a thin neck on a base plate (mm)",
                           "base_mm": list(BASE_MM), "neck_radius_mm": NECK_RADIUS_MM,
                           "neck_length_mm": NECK_LENGTH_MM, "head_radius_mm": HEAD_RADIUS_MM,
                           "mesh_size_mm": MESH_SIZE_MM}}
    for name, stage in STAGES:
        t0 = time.perf_counter()
        summary[name] = stage(ctx)
        summary[name]["stage_time_s"] = round(time.perf_counter() - t0, 3)
        with open(os.path.join(OUT_DIR, "summary.json"), "w") as fh:
            json.dump(summary, fh, indent=2)
        print(f"demo: stage {name} done in {summary[name]['stage_time_s']} s", flush=True)
    doc.saveAs(os.path.join(OUT_DIR, "example.FCStd"))
    FreeCAD.closeDocument(doc.Name)
    print(f"demo: wrote {OUT_DIR}/summary.json", flush=True)
    return 0


def _run():
    try:
        code = main()
    except Exception as exc:  # one readable line; the trace for whoever debugs the demo
        from stressrelief.core.errors import StressReliefError

        if not isinstance(exc, StressReliefError):
            traceback.print_exc()
        print(f"demo: error: {exc}", file=sys.stderr, flush=True)
        code = 2 if isinstance(exc, StressReliefError) else 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


_run()
