# SPDX-License-Identifier: LGPL-2.1-or-later
"""Task panels (the Tasks tab of the combo view). Accept runs the action, Cancel closes.

The action itself is recorded as Python (``FreeCADGui.doCommand``) so it appears in the macro
recorder and the Python console, and it opens its own undo transaction.
"""

import FreeCAD
import FreeCADGui

from stressrelief.freecad import preferences

#: the panel on screen, so GUI tests and macros can drive it
ACTIVE = None


def report_error(message):
    """One line in the report view and the status bar: how every user error is shown."""
    FreeCAD.Console.PrintWarning(f"Stress Relief: {message}\n")
    mw = FreeCADGui.getMainWindow()
    if mw is not None:
        mw.statusBar().showMessage(f"Stress Relief: {message}", 15000)


def run_recorded(module, call):
    """Run ``call`` (Python text) through ``FreeCADGui.doCommand`` so the macro recorder sees it.

    User errors (InputError, Cancelled) end up as one line in the report view and status bar;
    returns True on success.
    """
    from stressrelief.core.errors import StressReliefError

    FreeCADGui.addModule(module)
    try:
        FreeCADGui.doCommand(call)
    except StressReliefError as exc:
        report_error(str(exc))
        return False
    except Exception as exc:  # a bug: still one line for the user, the trace to the report view
        import traceback

        FreeCAD.Console.PrintLog(traceback.format_exc())
        report_error(f"internal error: {type(exc).__name__}: {exc}")
        return False
    return True


class TetrahedralizePanel:
    """Mesh size, repair, body for ``stressrelief.tetrahedralize`` on one object."""

    def __init__(self, obj):
        global ACTIVE
        self.obj = obj
        self.form = FreeCADGui.PySideUic.loadUi(preferences.ui_path("tetrahedralize.ui"))
        self.form.source.setText(f"Object: {obj.Label} ({obj.TypeId})")
        self.form.meshSize.setValue(preferences.mesh_size_mm() or 0.0)
        self.form.repair.setChecked(preferences.repair())
        self.result = None
        ACTIVE = self

    def call_text(self):
        """The Python line that is run and recorded."""
        size = float(self.form.meshSize.value())
        body = int(self.form.body.value())
        return (f"stressrelief.tetrahedralize(App.getDocument({self.obj.Document.Name!r})"
                f".getObject({self.obj.Name!r}), mesh_size={size if size > 0 else None!r}, "
                f"repair={bool(self.form.repair.isChecked())}, body={body if body else None!r})")

    def accept(self):
        global ACTIVE
        ok = run_recorded("stressrelief", self.call_text())
        if not ok:
            return False  # keep the panel open so the user can change the options
        FreeCADGui.Control.closeDialog()
        ACTIVE = None
        return True

    def reject(self):
        global ACTIVE
        FreeCADGui.Control.closeDialog()
        ACTIVE = None
        return True

    def getStandardButtons(self):
        from PySide import QtGui

        return int(QtGui.QDialogButtonBox.Ok | QtGui.QDialogButtonBox.Cancel)


class AnalyzePanel:
    """Material, lambda, load case counts, mesh size for ``stressrelief.analyze`` on one object."""

    def __init__(self, obj):
        global ACTIVE
        self.obj = obj
        self.form = FreeCADGui.PySideUic.loadUi(preferences.ui_path("analyze.ui"))
        self.form.source.setText(f"Object: {obj.Label} ({obj.TypeId})")
        try:
            from stressrelief.core import materials

            known = list(materials.names())
        except Exception as exc:  # a broken user material file must not block the panel
            FreeCAD.Console.PrintWarning(f"Stress Relief: materials: {exc}\n")
            known = []
        wanted = preferences.material()
        self.form.material.addItems(known if wanted in known else [wanted] + known)
        self.form.material.setCurrentText(wanted)
        self.form.lambda_.setValue(preferences.lambda_())
        self.form.meshSize.setValue(preferences.mesh_size_mm() or 0.0)
        self.form.repair.setChecked(preferences.repair())
        ACTIVE = self

    def call_text(self):
        size = float(self.form.meshSize.value())
        return (f"stressrelief.analyze(App.getDocument({self.obj.Document.Name!r})"
                f".getObject({self.obj.Name!r}), material={self.form.material.currentText()!r}, "
                f"lambda_={float(self.form.lambda_.value())!r}, "
                f"orientations={int(self.form.orientations.value())}, "
                f"grips={int(self.form.grips.value())}, "
                f"mesh_size={size if size > 0 else None!r}, "
                f"repair={bool(self.form.repair.isChecked())})")

    accept = TetrahedralizePanel.accept
    reject = TetrahedralizePanel.reject
    getStandardButtons = TetrahedralizePanel.getStandardButtons


class CorrectPanel(AnalyzePanel):
    """The analysis options plus correction methods and iterations for ``stressrelief.correct``.
    """

    METHODS = "thicken"     # default text of the methods field
    FIXED_METHODS = False   # Thicken: the method is the command's, not the user's

    def __init__(self, obj):
        from PySide import QtGui

        super().__init__(obj)
        self.methods = QtGui.QLineEdit(self.METHODS)
        self.methods.setToolTip("comma-separated: thicken (strut, hollow: not available yet)")
        self.methods.setEnabled(not self.FIXED_METHODS)
        self.iterations = QtGui.QSpinBox()
        self.iterations.setRange(1, 50)
        self.iterations.setValue(5)
        self.form.layout().addRow("Correction methods", self.methods)
        self.form.layout().addRow("Max. iterations", self.iterations)

    def call_text(self):
        methods = tuple(m.strip() for m in self.methods.text().split(",") if m.strip())
        analyze_call = super().call_text()
        args = analyze_call[len("stressrelief.analyze("):-1]
        return (f"stressrelief.correct({args}, methods={methods!r}, "
                f"max_iterations={int(self.iterations.value())})")


class ThickenPanel(CorrectPanel):
    FIXED_METHODS = True
