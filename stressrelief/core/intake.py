# SPDX-License-Identifier: LGPL-2.1-or-later
"""Surface intake: read a triangle mesh file and check that it bounds one solid.

The analysis of paper §3 (FEM on a tetrahedral mesh of the object's interior, §3.1) needs a
closed, outward-oriented, 2-manifold surface without self-intersections that bounds a single
body. :func:`validate` merges vertices, re-orients the faces consistently and outward, and
rejects every other defect with an :class:`InputError` naming the defect and the fix
(``--repair``). :func:`defect_vertices` locates the same defects without raising.

Units: mm for lengths, mm² for areas, mm³ for volumes.
"""

import os

import numpy as np

from .errors import InputError
from .intersections import self_intersections
from .mesh_topology import (
    bodies,
    compact,
    drop_degenerate,
    edge_table,
    nonmanifold_vertices,
    orient_consistently,
)
from .surface import Surface, bbox_diagonal, canonical_faces, face_areas, signed_volumes

SUPPORTED_EXTENSIONS = (".stl", ".obj", ".ply", ".off", ".3mf")


def load_file(path):
    """Read a triangle mesh file (STL, OBJ, PLY, OFF, 3MF) with trimesh.

    Returns (vertices (N,3) float64 in file units, taken as mm; faces (M,3) int64), unprocessed:
    :func:`validate` does the merging and checks. Raises InputError (one line) when the file is
    missing, empty, unreadable or of an unsupported type.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise InputError(f"Unsupported mesh file type '{ext or path}': use one of "
                         f"{', '.join(SUPPORTED_EXTENSIONS)} (or STEP/FCStd through FreeCAD).",
                         defect="unsupported")
    if not os.path.isfile(path):
        raise InputError(f"File not found: {path}; check the path and try again.",
                         defect="missing")
    if os.path.getsize(path) == 0:
        raise InputError(f"File is empty: {path}; export the model again.", defect="empty")
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
        vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    except Exception as err:  # trimesh raises many types on garbage; the user needs one line
        raise InputError(f"Cannot read {path} as a {ext[1:].upper()} mesh "
                         f"({type(err).__name__}); export it again as a valid mesh file.",
                         defect="unreadable") from err
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError(f"No triangles found in {path}; export the model again as a "
                         "triangle mesh.", defect="empty")
    if not np.isfinite(vertices).all() or faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{path} holds invalid coordinates or indices; export it again.",
                         defect="unreadable")
    return vertices, faces


def merge_vertices(vertices, faces, tolerance_rel=1e-9):
    """Merge vertices closer than ``tolerance_rel`` × bbox diagonal (grid snapping).

    Returns (vertices, faces) with unused vertices removed.
    """
    tol = max(bbox_diagonal(vertices) * tolerance_rel, 1e-300)
    keys = np.round((vertices - vertices.min(axis=0)) / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    return compact(vertices[first], faces)


def validate(vertices, faces, body=None, check_self_intersections=True):
    """Check and clean a triangle mesh so it bounds exactly one solid; return a :class:`Surface`.

    Steps (paper §3.1 needs a closed solid to tetrahedralize): merge duplicate vertices
    (1e-9 × bbox diagonal), drop faces with a repeated vertex and duplicate faces, then reject
    open boundary edges (``open``), edges on more than two faces or vertices joining several
    fans (``nonmanifold``), non-orientable surfaces (``nonmanifold``), then re-orient faces
    consistently and outward per body (an inward mesh is fixed silently), reject bodies with
    (near-)zero volume (``zero_volume``), self-intersections including overlapping shells
    (``self_intersecting``, see :func:`self_intersections`) and several disjoint bodies
    (``multiple_bodies``) unless ``body`` (1-based, bodies sorted by volume, largest first)
    picks one. Every rejection is an InputError with a one-line message naming the fix.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError("The mesh has no triangles; export the model again as a closed "
                         "triangle mesh.", defect="empty")
    if not np.isfinite(vertices).all() or faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError("The mesh has invalid coordinates or face indices; export it again.",
                         defect="unreadable")
    vertices, faces = merge_vertices(vertices, faces)
    faces = drop_degenerate(faces)
    if len(faces) < 4:
        raise InputError("The mesh has fewer than 4 valid triangles, so it cannot enclose a "
                         "volume; export the solid again.", defect="empty")
    vertices, faces = compact(vertices, faces)
    he, face_of, uniq, inverse, counts = edge_table(faces)
    n_open = int(np.count_nonzero(counts == 1))
    if n_open:
        raise InputError(f"The surface is not watertight: {n_open} open boundary edges (holes); "
                         "close them or run again with --repair.", defect="open")
    n_nm = int(np.count_nonzero(counts > 2))
    if n_nm:
        raise InputError(f"The surface is non-manifold: {n_nm} edges are shared by more than two "
                         "triangles; run again with --repair.", defect="nonmanifold")
    faces, orientable = orient_consistently(faces, he, face_of, inverse, counts)
    if not orientable:
        raise InputError("The surface is non-orientable (it has no inside); run again with "
                         "--repair.", defect="nonmanifold")
    he, face_of, uniq, inverse, counts = edge_table(faces)
    n_nmv = len(nonmanifold_vertices(faces, he, face_of, inverse, counts))
    if n_nmv:
        raise InputError(f"The surface is non-manifold: {n_nmv} vertices join separate sheets; "
                         "run again with --repair.", defect="nonmanifold")
    label = bodies(faces, len(vertices))
    _, label = np.unique(label, return_inverse=True)
    n_bodies = int(label.max()) + 1
    vol = np.bincount(label, weights=signed_volumes(vertices, faces), minlength=n_bodies)
    # outward orientation: a body with negative enclosed volume is inside out
    inward = vol[label] < 0
    faces[inward] = faces[inward][:, ::-1]
    vol = np.abs(vol)
    rank = np.argsort(-vol, kind="stable")  # rank[k] = body id of the (k+1)-th largest
    if body is not None:
        body = int(body)
        if not 1 <= body <= n_bodies:
            raise InputError(f"--body {body} is out of range: the mesh has {n_bodies} "
                             f"bod{'y' if n_bodies == 1 else 'ies'}; use 1 to {n_bodies}.",
                             defect="multiple_bodies")
        keep = label == rank[body - 1]
        vertices, faces = compact(vertices, faces[keep])
        vol = vol[rank[body - 1]: rank[body - 1] + 1]
        n_bodies_kept = 1
    else:
        n_bodies_kept = n_bodies
    diag = bbox_diagonal(vertices)
    area = face_areas(vertices, faces).sum()
    # a flat (zero-thickness) body: volume tiny against area × size
    if vol.min() <= 1e-6 * area * diag / n_bodies_kept or vol.min() <= 1e-12 * diag**3:
        raise InputError("The surface encloses (almost) zero volume: it is flat or a sheet; "
                         "model a solid with thickness.", defect="zero_volume")
    if check_self_intersections:
        pairs = self_intersections(vertices, faces, max_pairs=1)
        if len(pairs):
            n_pairs = len(self_intersections(vertices, faces))
            overlap = " (overlapping shells)" if n_bodies_kept > 1 else ""
            where = ", ".join(f"{x:.4g}" for x in vertices[faces[pairs[0]]].mean(axis=(0, 1)))
            raise InputError(f"The surface intersects itself{overlap}: {n_pairs} triangle pairs "
                             f"cross or touch (one near {where} mm); run again with --repair.",
                             defect="self_intersecting")
    if n_bodies_kept > 1:
        raise InputError(f"The mesh holds {n_bodies} separate bodies; pick one with --body N "
                         f"(1 = largest, up to {n_bodies}).", defect="multiple_bodies")
    return Surface(vertices, canonical_faces(faces))


def defect_vertices(vertices, faces):
    """Vertex ids around the defects :func:`validate` would reject, found without raising.

    Edges not on exactly two faces, vertices joining separate fans, every body but the one with
    most faces, and faces crossing another. Empty when the mesh bounds one clean solid.
    """
    faces = drop_degenerate(np.asarray(faces, dtype=np.int64))
    if len(faces) < 4:
        return np.unique(faces)
    he, face_of, uniq, inverse, counts = edge_table(faces)
    bad = [uniq[counts != 2].ravel(),
           nonmanifold_vertices(faces, he, face_of, inverse, counts)]
    label = bodies(faces, int(faces.max()) + 1)
    _, label = np.unique(label, return_inverse=True)
    if label.max() > 0:
        bad.append(faces[label != np.argmax(np.bincount(label))].ravel())
    if not any(len(b) for b in bad):
        bad.append(faces[self_intersections(vertices, faces)].ravel())
    return np.unique(np.concatenate(bad)).astype(np.int64)
