# SPDX-License-Identifier: LGPL-2.1-or-later
"""The triangle surface of a solid (:class:`Surface`) and its basic measures.

A :class:`Surface` is what every stage of the pipeline passes on: closed, outward-oriented,
manifold, bounding one solid. It is made by :func:`intake.validate`. The other surface concepts
live in their own modules: intake/validation (:mod:`.intake`, :mod:`.mesh_topology`),
self-intersections (:mod:`.intersections`), fTetWild (:mod:`.ftetwild`, :mod:`.repair`),
proximity and thickness (:mod:`.proximity`), simplification (:mod:`.simplify`) and refinement
(:mod:`.refine`). Their public names stay reachable as ``surface.<name>`` (see ``_MOVED``).

Units: mm for lengths, mm² for areas, mm³ for volumes.
"""

import importlib
from dataclasses import dataclass

import numpy as np

from .triangle_mesh import (  # noqa: F401  (surface.<name> as before)
    face_areas,
    face_normals_raw,
    face_unit_normals,
    signed_volumes,
    vertex_normals,
)


@dataclass
class Surface:
    """Closed, outward-oriented, manifold triangle mesh.

    vertices: (N,3) float64 mm; faces: (M,3) int64, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray
    #: what the intake cleaned up silently (counts; see :func:`intake.validate`), or None
    cleanup: dict = None

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    @property
    def volume_mm3(self):
        """Enclosed volume in mm³ (divergence theorem, positive for outward faces)."""
        return float(signed_volumes(self.vertices, self.faces).sum())

    @property
    def area_mm2(self):
        """Surface area in mm²."""
        return float(face_areas(self.vertices, self.faces).sum())

    @property
    def bounds(self):
        """(2,3) array: min corner and max corner in mm."""
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def to_trimesh(self):
        """The same mesh as a ``trimesh.Trimesh`` (no processing, so indices stay)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def bbox_diagonal(vertices):
    """Length (mm) of the bounding-box diagonal of (N,3) points; 0 for none."""
    if len(vertices) == 0:
        return 0.0
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def canonical_faces(faces):
    """Faces rotated to start at their smallest vertex index (orientation kept), then sorted.

    ``merge_vertices`` already orders the vertices, but readers disagree on the rest: trimesh
    keeps an STL facet's corner order, FreeCAD's mesh kernel rotates each facet's corners, and
    TetGen's mesh (so every stress) and the grip sampling depend on that order - the weak
    figure's max von Mises differed by 3 % between the CLI and the same STL as a Mesh object.
    """
    f = np.asarray(faces, dtype=np.int64)
    if not len(f):
        return f
    first = np.argmin(f, axis=1)
    rows = np.arange(len(f))
    f = np.stack([f[rows, (first + k) % 3] for k in range(3)], axis=1)
    return f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))]


#: names that lived in this module, and where they are now: ``surface.validate`` still works
_MOVED = {
    "SUPPORTED_EXTENSIONS": ("intake", "SUPPORTED_EXTENSIONS"),
    "load_file": ("intake", "load_file"),
    "merge_vertices": ("intake", "merge_vertices"),
    "_compact": ("mesh_topology", "compact"),
    "_drop_degenerate": ("mesh_topology", "drop_degenerate"),
    "_edges": ("mesh_topology", "edge_table"),
    "_manifold_pairs": ("mesh_topology", "manifold_pairs"),
    "_orient_consistently": ("mesh_topology", "orient_consistently"),
    "_nonmanifold_vertices": ("mesh_topology", "nonmanifold_vertices"),
    "_bodies": ("mesh_topology", "bodies"),
    "validate": ("intake", "validate"),
    "_candidate_pairs": ("intersections", "candidate_pairs"),
    "_orient3": ("intersections", "orient3"),
    "_segments_cross_triangles": ("intersections", "_segments_cross_triangles"),
    "_coplanar_overlap": ("intersections", "_coplanar_overlap"),
    "self_intersections": ("intersections", "self_intersections"),
    "_intersect_pairs": ("intersections", "_intersect_pairs"),
    "_ftetwild_module": ("ftetwild", "_ftetwild_module"),
    "python_executable": ("ftetwild", "python_executable"),
    "_python_version": ("ftetwild", "_python_version"),
    "_CHILD_CODE": ("ftetwild", "_CHILD_CODE"),
    "_ftetwild_call": ("ftetwild", "_ftetwild_call"),
    "_ftetwild_child": ("ftetwild", "_ftetwild_child"),
    "_run_ftetwild_child": ("ftetwild", "_run_ftetwild_child"),
    "ftetwild_tets": ("ftetwild", "ftetwild_tets"),
    "tet_boundary_faces": ("ftetwild", "tet_boundary_faces"),
    "repair": ("repair", "repair"),
    "manifold_tet_set": ("ftetwild", "manifold_tet_set"),
    "split_long_edges": ("refine", "split_long_edges"),
    "_sample_surface": ("proximity", "sample_surface"),
    "_vertex_face_table": ("proximity", "_vertex_face_table"),
    "closest_points": ("proximity", "closest_points"),
    "smooth_normals_at": ("proximity", "smooth_normals_at"),
    "ball_thickness": ("proximity", "ball_thickness"),
    "_reference_samples": ("simplify", "_reference_samples"),
    "surface_deviation": ("simplify", "surface_deviation"),
    "KEEP_FACES": ("simplify", "KEEP_FACES"),
    "simplify_for_analysis": ("simplify", "simplify_for_analysis"),
    "_defect_vertices": ("intake", "defect_vertices"),
    "decimate": ("simplify", "decimate"),
    "_try_simplify": ("simplify", "_try_simplify"),
}


def __getattr__(name):
    try:
        module, new_name = _MOVED[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f".{module}", __package__), new_name)


def __dir__():
    return sorted(set(globals()) | set(_MOVED))
