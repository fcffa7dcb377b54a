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
        self.assertEqual(set(kids), {"VonMises", "Grips", "RestFaces", "LoadCases", "FEM"})
        mesh = kids["VonMises"]
        self.assertEqual(len(mesh.VertexColors), mesh.Mesh.CountPoints)
        self.assertEqual(len(mesh.VonMisesMPa), mesh.Mesh.CountPoints)
        # the CAD box tessellates into 8 vertices: the tet boundary is shown instead
        self.assertGreater(mesh.Mesh.CountPoints, 8)
        self.assertAlmostEqual(max(mesh.VonMisesMPa), self.group.MaxVonMisesMPa,
                               delta=0.5 * self.group.MaxVonMisesMPa)
        self.assertEqual(len(kids["Grips"].Shape.Solids), 2)  # the two finger sites
        results = [o for o in kids["FEM"].Group if o.isDerivedFrom("Fem::FemResultObject")]
        # one FEM result per load case, each that case's field
        self.assertEqual([r.Label.rsplit("_FEM_", 1)[1] for r in results], list(self.group.CaseIds))
        for res, case_max in zip(results, self.group.CaseMaxVonMisesMPa):
            self.assertEqual(len(res.vonMises), res.Mesh.FemMesh.NodeCount)
            # nodal stresses, of the order of the case's Gauss-point maximum: extrapolated
            # from the Gauss points to the corners (which can overshoot them) and averaged
            self.assertLessEqual(max(res.vonMises), 1.5 * case_max)
            self.assertGreater(max(res.vonMises), 0.5 * case_max)
        self.assertEqual(len({max(r.vonMises) for r in results}), len(results))
        # input unchanged
        box = self.box
        self.assertEqual((box.Shape.Volume, box.Shape.hashCode(), box.Placement.isIdentity()),
                         self.shape_before)

    def test_3_colors(self):
        """The report's colour map (core.render.colormap, Turbo), 0..vmax, clipped above."""
        from stressrelief.core import render
        from stressrelief.freecad.objects import stress_colors

        c = np.array(stress_colors([0.0, 5.0, 10.0, 20.0], 10.0))
        ref = render.colormap(np.array([0.0, 0.5, 1.0])) / 255.0
        np.testing.assert_allclose(c[:3], ref)
        np.testing.assert_allclose(c[3], ref[2])  # clipped above the scale's max
        self.assertGreater(c[2][0], 0.4)   # red end ...
        self.assertGreater(c[0][2], c[0][0])  # ... blue start

    def test_3b_show_case(self):
        """Each case's own field on the result mesh, 0..its max; -1 restores the envelope."""
        from stressrelief.freecad import objects

        g = self.group
        mesh = objects.stress_mesh_of(g)
        envelope = list(mesh.VertexColors)
        fields = []
        for k in range(len(g.CaseIds)):
            f = stressrelief.show_case(g, k)
            self.assertEqual(g.ShownCase, k)
            self.assertEqual(len(f), mesh.Mesh.CountPoints)
            np.testing.assert_allclose(
                np.array(mesh.VertexColors)[:, :3],
                np.array(objects.stress_colors(f, max(f.max(), g.CaseMaxVonMisesMPa[k]))),
                atol=1e-6)  # colours are stored as 8-bit-ish floats
            fields.append(f)
        vm = np.asarray(mesh.VonMisesMPa)
        np.testing.assert_allclose(np.max(fields, axis=0), vm, rtol=1e-12)
        self.assertGreater(np.abs(fields[0] - fields[1]).max(), 0.1 * vm.max())
        stressrelief.show_case(g, -1)
        self.assertEqual(list(mesh.VertexColors), envelope)
        with self.assertRaises(stressrelief.core.errors.InputError):
            stressrelief.show_case(g, len(g.CaseIds))
        markers = objects.case_markers_of(g)
        self.assertEqual(len(markers), len(g.CaseIds))

    def test_4_save_reopen(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "a.FCStd")
            self.doc.saveCopy(path)  # saveAs would make openDocument return this document
            d = FreeCAD.openDocument(path)
            try:
                g = d.getObject("Block_StressAnalysis")
                self.assertTrue(g.Printable)
                self.assertAlmostEqual(g.MaxVonMisesMPa, self.group.MaxVonMisesMPa)
                self.assertEqual(len(g.Group), 5)
                self.assertEqual(len(g.CaseIds), 3)
            finally:
                FreeCAD.closeDocument(d.Name)

    def test_5_one_undo_step(self):
        self.doc.undo()
        self.assertEqual([o.Name for o in self.doc.Objects], self.names_before)
        self.doc.redo()
        self.assertIsNotNone(self.doc.getObject("Block_StressAnalysis"))
