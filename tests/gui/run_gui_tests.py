# SPDX-License-Identifier: LGPL-2.1-or-later
"""GUI tests: run as ``xvfb-run freecad tests/gui/run_gui_tests.py`` (tools/run_tests.sh gui).

FreeCAD runs this file as a macro; the tests start from a timer once the main window is up and
end the process with os._exit so the exit code reaches the shell. Prints "GUI: N passed, M failed".
Screenshots go to tests-out/gui/.
"""

import os
import sys
import traceback

import FreeCAD
import FreeCADGui
from PySide import QtCore

# a worktree tests its own code although the Mod link points at another checkout: the
# workbench's Initialize imports the commands only on first activation, after this
if os.environ.get("STRESSRELIEF_CHECKOUT"):
    sys.path.insert(0, os.environ["STRESSRELIEF_CHECKOUT"])
    for _name in [m for m in sys.modules if m == "stressrelief" or m.startswith("stressrelief.")]:
        del sys.modules[_name]

import stressrelief  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(stressrelief.__file__)))
OUT = os.path.join(ROOT, "tests-out", "gui")
TETRA = "StressRelief_Tetrahedralize"


def _activate():
    FreeCADGui.activateWorkbench("StressReliefWorkbench")
    FreeCADGui.updateGui()


def _status():
    return FreeCADGui.getMainWindow().statusBar().currentMessage()


def _screenshot(filename):
    """Isometric, fitted view saved to tests-out/gui/``filename``; it must not be empty."""
    view = FreeCADGui.ActiveDocument.ActiveView
    view.viewIsometric()
    view.fitAll()
    FreeCADGui.updateGui()
    path = os.path.join(OUT, filename)
    view.saveImage(path, 800, 600, "White")
    assert os.path.getsize(path) > 1000, path


def _new_doc(name):
    doc = FreeCAD.newDocument(name)
    FreeCADGui.updateGui()
    return doc


def test_workbench_activates():
    _activate()
    wb = FreeCADGui.activeWorkbench()
    assert wb.name() == "StressReliefWorkbench", wb.name()


def test_commands_registered_with_icons():
    _activate()
    from stressrelief.freecad import commands

    names = FreeCADGui.listCommands()
    for cls in commands.COMMANDS:
        assert cls.command_name() in names, cls.command_name()
        assert os.path.isfile(cls().GetResources()["Pixmap"]), cls.command_name()
    assert TETRA in names


def test_preferences_page_loads():
    from stressrelief.freecad import preferences

    form = FreeCADGui.PySideUic.loadUi(preferences.ui_path("preferences.ui"))
    for child in ("meshSize", "repair", "material", "lambda"):
        assert getattr(form, child, None) is not None, child
    assert preferences.lambda_() > 0 and preferences.material()


def test_tetrahedralize_without_selection_says_so():
    _activate()
    doc = _new_doc("SRGuiEmpty")
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.runCommand(TETRA)
    FreeCADGui.updateGui()
    assert not FreeCADGui.Control.activeDialog(), "a task panel opened without a selection"
    assert "select exactly one object" in _status(), _status()
    assert len(doc.Objects) == 0


def test_tetrahedralize_wrong_selection_says_so():
    _activate()
    doc = _new_doc("SRGuiWrong")
    plane = doc.addObject("Part::Plane", "Plane")
    doc.recompute()
    FreeCADGui.Selection.addSelection(plane)
    FreeCADGui.runCommand(TETRA)
    FreeCADGui.updateGui()
    assert not FreeCADGui.Control.activeDialog()
    assert "is not a Part solid" in _status(), _status()
    assert [o.Name for o in doc.Objects] == ["Plane"]


def test_tetrahedralize_box_in_gui_and_undo():
    _activate()
    from stressrelief.freecad import taskpanels

    doc = _new_doc("SRGuiBox")
    box = doc.addObject("Part::Box", "Box")
    box.Length, box.Width, box.Height = 20.0, 10.0, 5.0
    doc.recompute()
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(box)
    FreeCADGui.runCommand(TETRA)
    FreeCADGui.updateGui()
    panel = taskpanels.ACTIVE
    assert panel is not None and FreeCADGui.Control.activeDialog(), "no task panel"
    panel.form.meshSize.setValue(2.5)
    assert "mesh_size=2.5" in panel.call_text(), panel.call_text()
    assert panel.accept(), _status()
    FreeCADGui.updateGui()
    assert not FreeCADGui.Control.activeDialog()
    fems = [o for o in doc.Objects if o.isDerivedFrom("Fem::FemMeshObject")]
    assert len(fems) == 1, [o.Name for o in doc.Objects]
    fm = fems[0].FemMesh
    assert fm.VolumeCount > 0 and len(fm.getElementNodes(fm.Volumes[0])) == 10
    vol = float(fm.Volume.getValueAs("mm^3"))
    assert abs(vol - 1000.0) < 1e-6 * 1000.0, vol
    assert [o.Name for o in FreeCADGui.Selection.getSelection()] == ["Box"], "selection changed"
    assert abs(box.Shape.Volume - 1000.0) < 1e-9 and box.Placement.isIdentity()
    _screenshot("tetrahedralize_box.png")
    doc.undo()
    FreeCADGui.updateGui()
    assert not [o for o in doc.Objects if o.isDerivedFrom("Fem::FemMeshObject")], "undo failed"
    assert [o.Name for o in doc.Objects] == ["Box"]


def test_task_panel_cancel_adds_nothing():
    _activate()
    from stressrelief.freecad import taskpanels

    doc = _new_doc("SRGuiCancel")
    box = doc.addObject("Part::Box", "Box")
    doc.recompute()
    FreeCADGui.Selection.addSelection(box)
    FreeCADGui.runCommand(TETRA)
    FreeCADGui.updateGui()
    assert taskpanels.ACTIVE is not None
    taskpanels.ACTIVE.reject()
    FreeCADGui.updateGui()
    assert not FreeCADGui.Control.activeDialog()
    assert [o.Name for o in doc.Objects] == ["Box"]


def test_analyze_box_in_gui_and_undo():
    _activate()
    from stressrelief.freecad import taskpanels

    doc = _new_doc("SRGuiAnalyze")
    box = doc.addObject("Part::Box", "Block")
    box.Length, box.Width, box.Height = 40.0, 30.0, 20.0
    doc.recompute()
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(box)
    FreeCADGui.runCommand("StressRelief_Analyze")
    FreeCADGui.updateGui()
    panel = taskpanels.ACTIVE
    assert panel is not None and FreeCADGui.Control.activeDialog(), "no task panel"
    assert panel.form.material.currentText() == "PLA"
    panel.form.orientations.setValue(1)
    panel.form.grips.setValue(1)
    panel.form.meshSize.setValue(8.0)
    assert panel.accept(), _status()
    FreeCADGui.updateGui()
    grp = doc.getObject("Block_StressAnalysis")
    assert grp is not None, [o.Name for o in doc.Objects]
    assert grp.Printable and len(grp.LoadCases) == 3, grp.LoadCases
    mesh = doc.getObject("Block_StressAnalysis_VonMises")
    assert not doc.getObject("Block_StressAnalysis_FEM_Mesh").ViewObject.Visibility
    assert mesh.ViewObject.Coloring and len(mesh.VertexColors) == mesh.Mesh.CountPoints
    assert grp.ViewObject.Proxy.getIcon().endswith("StressRelief_Analyze.svg")
    assert [o.Name for o in FreeCADGui.Selection.getSelection()] == ["Block"]
    box.ViewObject.Visibility = False
    _screenshot("analyze_block.png")
    box.ViewObject.Visibility = True
    doc.undo()
    FreeCADGui.updateGui()
    assert [o.Name for o in doc.Objects] == ["Block"], [o.Name for o in doc.Objects]


def test_thicken_command_on_printable_mesh():
    _activate()
    import Mesh

    from stressrelief.freecad import taskpanels

    doc = _new_doc("SRGuiThicken")
    feat = doc.addObject("Mesh::Feature", "Block")
    feat.Mesh = Mesh.createBox(40.0, 30.0, 20.0)
    doc.recompute()
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(feat)
    FreeCADGui.runCommand("StressRelief_Thicken")
    FreeCADGui.updateGui()
    panel = taskpanels.ACTIVE
    assert isinstance(panel, taskpanels.ThickenPanel), panel
    assert not panel.methods.isEnabled()
    panel.form.orientations.setValue(1)
    panel.form.grips.setValue(1)
    panel.form.meshSize.setValue(8.0)
    text = panel.call_text()
    assert text.startswith("stressrelief.correct(") and "methods=('thicken',)" in text, text
    assert panel.accept(), _status()
    FreeCADGui.updateGui()
    out = doc.getObject("Block_corrected")
    assert out is not None and out.Passed and list(out.Corrections) == []
    assert doc.getObject("Block_corrected_StressAnalysis") is not None
    doc.undo()
    FreeCADGui.updateGui()
    assert [o.Name for o in doc.Objects] == ["Block"], [o.Name for o in doc.Objects]


def _same_model():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "stressrelief_guitests.same_model", os.path.join(ROOT, "tests", "freecad", "same_model.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MEDIAL = "StressRelief_MedialAxis"


def test_medial_axis_command_wrong_selection_says_so():
    _activate()
    doc = _new_doc("SRGuiMedialWrong")
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.runCommand(MEDIAL)
    FreeCADGui.updateGui()
    assert "select exactly one object (a Stress Analysis)" in _status(), _status()
    assert len(doc.Objects) == 0
    box = doc.addObject("Part::Box", "Box")
    doc.recompute()
    FreeCADGui.Selection.addSelection(box)
    FreeCADGui.runCommand(MEDIAL)
    FreeCADGui.updateGui()
    assert "'Box' (Part::Box) is not a Stress Analysis" in _status(), _status()
    assert [o.Name for o in doc.Objects] == ["Box"]
    assert not FreeCADGui.Control.activeDialog()


def test_medial_axis_command_on_an_analysis_and_undo():
    _activate()
    import tempfile

    import Mesh

    sm = _same_model()
    doc = _new_doc("SRGuiMedial")
    with tempfile.TemporaryDirectory() as tmp:
        Mesh.insert(sm.write_model(tmp), doc.Name)
    fig = doc.Objects[0]
    grp = stressrelief.analyze(fig, **sm.OPTIONS)
    names = [o.Name for o in doc.Objects]
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(grp)
    FreeCADGui.runCommand(MEDIAL)
    FreeCADGui.updateGui()
    ax = doc.getObject(f"{grp.Name}_MedialAxis")
    assert ax is not None, ([o.Name for o in doc.Objects], _status())
    assert ax in grp.Group and ax.TypeId == "Points::Feature"
    assert ax.PointCount == ax.Points.CountPoints == len(ax.Color) > 10
    assert 0.0 <= min(ax.StressMPa) and ax.MaxStressMPa <= grp.MaxVonMisesMPa * (1 + 1e-12)
    # the middle of the 4 mm neck (x from -17 to -8 mm, on its axis y = 0, z = 34 mm)
    p = [(q.x, q.y, q.z) for q in ax.Points.Points]
    mid = [r for (x, y, z), r in zip(p, ax.RadiusMM)
           if -17.0 < x < -8.0 and abs(y) < 2.0 and abs(z - 34.0) < 2.0]
    # most within 15 % (the 12-gon's inradius is 1.93 mm); a few near a decimated ring are less
    near = [abs(r - 2.0) < 0.15 * 2.0 for r in mid]
    assert len(mid) >= 5 and sum(near) >= 0.8 * len(mid), mid
    assert ax.ViewObject.DisplayMode == "Color", ax.ViewObject.DisplayMode
    assert [o.Name for o in FreeCADGui.Selection.getSelection()] == [grp.Name]
    for obj in grp.Group + [fig]:  # show the axis alone
        if obj is not ax and obj.ViewObject is not None:
            obj.ViewObject.Visibility = False
    _screenshot("medial_axis.png")
    doc.undo()
    FreeCADGui.updateGui()
    assert [o.Name for o in doc.Objects] == names, [o.Name for o in doc.Objects]


def test_same_numbers_gui_and_cli():
    """Issue 4: StressRelief_Analyze on the imported STL gives the CLI's numbers."""
    _activate()
    import tempfile

    import Mesh

    from stressrelief.freecad import taskpanels

    sm = _same_model()
    doc = _new_doc("SRGuiSameNumbers")
    with tempfile.TemporaryDirectory() as tmp:
        model = sm.write_model(tmp)
        rc, cli, err = sm.run_cli(model, os.path.join(tmp, "cli.json"))
        Mesh.insert(model, doc.Name)  # File > Import
    assert rc in (0, 1) and cli is not None, (rc, err)
    fig = doc.Objects[0]
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(fig)
    FreeCADGui.runCommand("StressRelief_Analyze")
    FreeCADGui.updateGui()
    panel = taskpanels.ACTIVE
    assert panel is not None and FreeCADGui.Control.activeDialog(), "no task panel"
    panel.form.material.setCurrentText("PLA")
    panel.form.lambda_.setValue(0.2)
    panel.form.orientations.setValue(sm.OPTIONS["orientations"])
    panel.form.grips.setValue(sm.OPTIONS["grips"])
    panel.form.meshSize.setValue(sm.OPTIONS["mesh_size"])
    panel.form.repair.setChecked(False)
    assert panel.accept(), _status()
    FreeCADGui.updateGui()
    grps = [o for o in doc.Objects if o.Name.endswith("_StressAnalysis")]
    assert len(grps) == 1, [o.Name for o in doc.Objects]
    diff = sm.differences(sm.group_numbers(grps[0]), sm.cli_numbers(cli))
    assert not diff, diff
    assert rc == (0 if grps[0].Printable else 1)


TESTS = [v for k, v in sorted(globals().items()) if k.startswith("test_") and callable(v)]


def main():
    os.makedirs(OUT, exist_ok=True)
    print(f"GUI: testing {stressrelief.__file__}", flush=True)
    passed = failed = 0
    for t in TESTS:
        try:
            t()
            passed += 1
            print(f"GUI ok   {t.__name__}", flush=True)
        except Exception:  # report every failure, keep going
            failed += 1
            print(f"GUI FAIL {t.__name__}\n{traceback.format_exc()}", flush=True)
        if FreeCADGui.Control.activeDialog():
            FreeCADGui.Control.closeDialog()
        for doc in list(FreeCAD.listDocuments()):
            FreeCAD.closeDocument(doc)
    print(f"GUI: {passed} passed, {failed} failed", flush=True)
    os._exit(1 if failed else 0)


QtCore.QTimer.singleShot(500, main)
