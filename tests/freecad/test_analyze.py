# SPDX-License-Identifier: LGPL-2.1-or-later
"""``stressrelief.analyze(obj)`` in freecadcmd: StressAnalysis group with parameters/results as
properties, coloured mesh, markers and a FEM result; one undo step; survives save and reopen."""

import os
import tempfile
import unittest

import FreeCAD
import numpy as np

import stressrelief


class TestAnalyzeMacro(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.doc = FreeCAD.newDocument("SRAnalyze")
        cls.doc.UndoMode = 1
        box = cls.doc.addObject("Part::Box", "Block")
        box.Length, box.Width, box.Height = 40.0, 30.0, 20.0
        cls.doc.recompute()
        cls.box = box
        cls.names_before = [o.Name for o in cls.doc.Objects]
        cls.shape_before = (box.Shape.Volume, box.Shape.hashCode(), box.Placement.isIdentity())
        cls.group = stressrelief.analyze(box, material="PLA", orientations=1, grips=1,
                                         mesh_size=8.0)

    @classmethod
    def tearDownClass(cls):
        FreeCAD.closeDocument(cls.doc.Name)

    def test_1_results_as_properties(self):
        g = self.group
        self.assertEqual(g.Proxy.Type, "StressRelief::StressAnalysis")
        self.assertTrue(g.Printable)  # a solid PLA block carries its weight and a pinch easily
        self.assertGreater(g.MaxVonMisesMPa, 0.0)
        self.assertLess(g.MaxVonMisesMPa, g.CriticalStressMPa)
        self.assertAlmostEqual(g.Lambda, 0.2)
        self.assertEqual(g.Material, "PLA")
        self.assertEqual(g.SourceObject, "Block")
        self.assertEqual(len(g.LoadCases), 3)  # one rest case, one grip = gravity + pressure
        self.assertAlmostEqual(g.VolumeMM3, 24000.0, delta=1e-6 * 24000.0)
        # PLA ~1240 kg/m^3: a 24 cm^3 block weighs about 30 g
        self.assertGreater(g.MassG, 20.0)
        self.assertLess(g.MassG, 40.0)
        self.assertEqual(g.getEditorMode("Printable"), ["ReadOnly"])

    def test_2_children(self):
        kids = {o.Name.replace("Block_StressAnalysis_", ""): o for o in self.group.Group}
        self.assertEqual(set(kids), {"VonMises", "Grips", "RestFaces", "FEM"})
        mesh = kids["VonMises"]
        self.assertEqual(len(mesh.VertexColors), mesh.Mesh.CountPoints)
        self.assertEqual(len(mesh.VonMisesMPa), mesh.Mesh.CountPoints)
        # the CAD box tessellates into 8 vertices: the tet boundary is shown instead
        self.assertGreater(mesh.Mesh.CountPoints, 8)
        self.assertAlmostEqual(max(mesh.VonMisesMPa), self.group.MaxVonMisesMPa,
                               delta=0.5 * self.group.MaxVonMisesMPa)
        self.assertEqual(len(kids["Grips"].Shape.Solids), 2)  # the two finger sites
        results = [o for o in kids["FEM"].Group if o.isDerivedFrom("Fem::FemResultObject")]
        self.assertEqual(len(results), 1)
        res = results[0]
        self.assertEqual(len(res.vonMises), res.Mesh.FemMesh.NodeCount)
        # nodal stresses of the worst case, of the order of its Gauss-point maximum: extrapolated
        # from the Gauss points to the corners (which can overshoot them: 0.113 against 0.105
        # MPa here) and averaged between elements
        self.assertLessEqual(max(res.vonMises), 1.5 * self.group.MaxVonMisesMPa)
        self.assertGreater(max(res.vonMises), 0.5 * self.group.MaxVonMisesMPa)
        self.assertTrue(res.Label.endswith(self.group.WorstCase), res.Label)
        # input unchanged
        box = self.box
        self.assertEqual((box.Shape.Volume, box.Shape.hashCode(), box.Placement.isIdentity()),
                         self.shape_before)

    def test_3_colors(self):
        from stressrelief.freecad.objects import COLOR_STOPS, stress_colors

        c = np.array(stress_colors([0.0, 5.0, 10.0, 20.0], 10.0))
        np.testing.assert_allclose(c[0], COLOR_STOPS[0])
        np.testing.assert_allclose(c[2], COLOR_STOPS[-1])
        np.testing.assert_allclose(c[3], COLOR_STOPS[-1])  # clipped above the critical stress
        np.testing.assert_allclose(c[1], COLOR_STOPS[2])

    def test_4_save_reopen(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "a.FCStd")
            self.doc.saveCopy(path)  # saveAs would make openDocument return this document
            d = FreeCAD.openDocument(path)
            try:
                g = d.getObject("Block_StressAnalysis")
                self.assertTrue(g.Printable)
                self.assertAlmostEqual(g.MaxVonMisesMPa, self.group.MaxVonMisesMPa)
                self.assertEqual(len(g.Group), 4)
            finally:
                FreeCAD.closeDocument(d.Name)

    def test_5_one_undo_step(self):
        self.doc.undo()
        self.assertEqual([o.Name for o in self.doc.Objects], self.names_before)
        self.doc.redo()
        self.assertIsNotNone(self.doc.getObject("Block_StressAnalysis"))
