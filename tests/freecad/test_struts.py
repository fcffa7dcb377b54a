# SPDX-License-Identifier: LGPL-2.1-or-later
"""``stressrelief.add_strut(obj, p1, p2, diameter)`` in freecadcmd: a new Mesh feature in one undo
step, the input untouched, bad end points a one-line InputError."""

import unittest

import FreeCAD
import Part

import stressrelief
from stressrelief.core.errors import InputError


class TestAddStrutMacro(unittest.TestCase):
    def setUp(self):
        self.doc = FreeCAD.newDocument("SRStrut")
        self.doc.UndoMode = 1
        # a C: base, upright, arm (mm)
        shapes = [Part.makeBox(40, 12, 4), Part.makeBox(4, 12, 20),
                  Part.makeBox(40, 12, 4, FreeCAD.Vector(0, 0, 16))]
        self.c = self.doc.addObject("Part::Feature", "C")
        self.c.Shape = shapes[0].fuse(shapes[1:]).removeSplitter()
        self.doc.recompute()

    def tearDown(self):
        FreeCAD.closeDocument(self.doc.Name)

    def test_strut_adds_one_mesh_in_one_undo_step(self):
        volume, n_objects = self.c.Shape.Volume, len(self.doc.Objects)
        feat = stressrelief.add_strut(self.c, (36, 6, 4), (36, 6, 16), diameter=2.0)
        self.assertEqual(len(self.doc.Objects), n_objects + 1)
        self.assertTrue(feat.Mesh.isSolid() and not feat.Mesh.hasNonManifolds())
        self.assertAlmostEqual(feat.StrutDiameterMM, 2.0)
        added = feat.Mesh.Volume - volume
        self.assertGreater(added, 0.95 * 3.14159 * 12.0)  # the 12 mm tube at least
        self.assertLess(added, 2.0 * 3.14159 * 12.0)
        self.assertAlmostEqual(self.c.Shape.Volume, volume)
        self.doc.undo()
        self.assertEqual(len(self.doc.Objects), n_objects)

    def test_end_points_too_close_are_a_one_line_error(self):
        n_objects = len(self.doc.Objects)
        with self.assertRaises(InputError) as ctx:
            stressrelief.add_strut(self.c, (20, 6, 4), (20, 6, 5), diameter=2.0)
        self.assertNotIn("\n", str(ctx.exception))
        self.assertEqual(len(self.doc.Objects), n_objects)
