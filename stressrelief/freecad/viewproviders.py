# SPDX-License-Identifier: LGPL-2.1-or-later
"""View providers of Stress Relief's Python objects (GUI only)."""

import os

ICON_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), "icons")


class BaseViewProvider:
    """Icon and persistence (``__getstate__`` returns JSON-safe None on FreeCAD 0.20.2)."""

    ICON = "StressRelief_Workbench.svg"

    def __init__(self, vobj):
        vobj.Proxy = self

    def attach(self, vobj):
        self.Object = vobj.Object

    def getIcon(self):
        return os.path.join(ICON_DIR, self.ICON)

    def dumps(self):
        return None

    def loads(self, state):
        return None

    __getstate__ = dumps
    __setstate__ = loads


class ViewProviderStressAnalysis(BaseViewProvider):
    """Double-click opens the load-case browser; the legend goes when the analysis is hidden or
    deleted."""

    ICON = "StressRelief_Analyze.svg"

    def claimChildren(self):
        return list(getattr(self.Object, "Group", []))

    def doubleClicked(self, vobj):
        import FreeCADGui

        FreeCADGui.ActiveDocument.setEdit(vobj.Object.Name)
        return True

    def setEdit(self, vobj, mode=0):
        import FreeCADGui

        from stressrelief.freecad import taskpanels

        if mode != 0:
            return None
        FreeCADGui.Control.showDialog(taskpanels.LoadCasesPanel(vobj.Object))
        return True

    def unsetEdit(self, vobj, mode=0):
        import FreeCADGui

        if FreeCADGui.Control.activeDialog():
            FreeCADGui.Control.closeDialog()
        return True

    def onChanged(self, vobj, prop):
        if prop == "Visibility" and not vobj.Visibility:
            from stressrelief.freecad import legend

            legend.hide(vobj.Object)

    def onDelete(self, vobj, subelements):
        from stressrelief.freecad import legend

        legend.hide(vobj.Object)
        return True
