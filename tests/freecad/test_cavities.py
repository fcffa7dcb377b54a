# SPDX-License-Identifier: LGPL-2.1-or-later
"""Hollow parts through FreeCAD (issue 11 item 2): Mesh and Part round trips keep the cavity."""

import unittest

import FreeCAD
import numpy as np
import Part
import trimesh

from stressrelief.core import cavities, intake
from stressrelief.freecad import convert

R_OUT, R_IN = 20.0, 17.0


def _hollow_surface():
    o, i = (trimesh.creation.icosphere(3, radius=r) for r in (R_OUT, R_IN))
    v = np.vstack([o.vertices, i.vertices])
    f = np.vstack([o.faces, i.faces[:, ::-1] + len(o.vertices)])
    return intake.validate(v, f), o.volume - i.volume


class TestCavities(unittest.TestCase):
    def setUp(self):
        self.doc = FreeCAD.newDocument("SRCavities")

    def tearDown(self):
        FreeCAD.closeDocument(self.doc.Name)

    def _assert_hollow(self, surf, net, rel):
        self.assertEqual(cavities.shells(surf.faces)[1], 2)
        self.assertAlmostEqual(surf.volume_mm3 / net, 1.0, delta=rel)
        holes = cavities.cavity_points(surf.vertices, surf.faces)
        self.assertEqual(len(holes), 1)
        self.assertLess(np.linalg.norm(holes[0]), R_IN)

    def test_mesh_round_trip_keeps_the_cavity(self):
        surf, net = _hollow_surface()
        feat = self.doc.addObject("Mesh::Feature", "Hollow")
        feat.Mesh = convert.arrays_to_mesh(surf.vertices, surf.faces)
        self.doc.recompute()
        self.assertAlmostEqual(feat.Mesh.Volume / net, 1.0, delta=1e-6)  # float32 points
        back = intake.validate(*convert.object_to_arrays(feat))
        self._assert_hollow(back, net, 1e-6)

    def test_part_solid_round_trip_keeps_the_cavity(self):
        surf, net = _hollow_surface()
        solid = convert.arrays_to_solid(surf.vertices, surf.faces)
        self.assertTrue(solid.isValid())
        self.assertEqual(len(solid.Solids), 1)
        self.assertEqual(len(solid.Shells), 2)
        self.assertAlmostEqual(solid.Volume / net, 1.0, delta=1e-6)
        feat = self.doc.addObject("Part::Feature", "HollowSolid")
        feat.Shape = solid
        self.doc.recompute()
        back = intake.validate(*convert.object_to_arrays(feat, 3.0))
        self._assert_hollow(back, net, 1e-3)  # re-tessellated flat facets: the same polyhedra

    def test_cad_hollow_solid_is_analysed_hollow(self):
        # a STEP-like solid with an inner void: the tessellation holds both walls
        exact = 4.0 / 3.0 * np.pi * (R_OUT ** 3 - R_IN ** 3)
        shape = Part.makeSphere(R_OUT).cut(Part.makeSphere(R_IN))
        self.assertEqual(len(shape.Solids[0].Shells), 2)
        surf = intake.validate(*convert.shape_to_arrays(shape, 3.0))
        self._assert_hollow(surf, exact, 0.02)  # chordal tessellation loses ~1 % of volume
