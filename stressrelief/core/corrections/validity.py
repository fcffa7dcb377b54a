# SPDX-License-Identifier: LGPL-2.1-or-later
"""Strict checks that a displaced triangle mesh is still valid.

Used by local thickening (paper §4.2, "Mesh Displacement") to accept a vertex displacement only
when it keeps the surface an embedded, outward-oriented closed manifold. Only faces that touch a
moved vertex are tested (against every face of the mesh), so the check is local and cheap; faces
that did not move were valid before and stay valid among themselves.

Checks, per face touching a moved vertex:
- not degenerate: area > ``1e-12`` × (mean edge length)²;
- not flipped: new normal · original normal > 0;
- no fold over a shared edge: the two faces on an edge must not become anti-parallel
  (n1·n2 ≥ −0.95, unless they already were);
- no intersection with any other face: the exact test of :mod:`..intersections` (contacts
  beyond a shared vertex or edge count, including touching and crossings on an edge).
"""

import numpy as np

from stressrelief.core.triangle_mesh import face_normals_raw as face_normals  # noqa: F401

from ..intersections import self_intersections


def _unit(a):
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(n > 0, n, 1.0)


def intersecting_faces(vertices, faces, test_faces):
    """(F,) bool: faces involved in an intersection with one of ``test_faces`` (indices or mask).

    The project's one self-intersection test (:func:`intersections.self_intersections`, exact),
    limited to the pairs that hold a tested face.
    """
    faces = np.asarray(faces, dtype=np.int64)
    bad = np.zeros(len(faces), dtype=bool)
    pairs = self_intersections(vertices, faces, test_faces=test_faces)
    bad[pairs.ravel()] = True
    return bad


def edge_face_pairs(faces):
    """(E,2) indices of the two faces on each interior edge of a closed manifold mesh."""
    faces = np.asarray(faces, dtype=np.int64)
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    fid = np.repeat(np.arange(len(faces)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    es, fs = e[order], fid[order]
    same = np.all(es[1:] == es[:-1], axis=1)
    i = np.flatnonzero(same)
    return np.stack([fs[i], fs[i + 1]], axis=1)


def invalid_faces(vertices, faces, ref_normals, moved_vertices, edge_pairs=None,
                  ref_edge_dots=None):
    """(F,) bool: faces touching a moved vertex that fail a validity check (see module doc).

    ``ref_normals``: unit normals of the original mesh; ``moved_vertices``: (V,) bool.
    """
    faces = np.asarray(faces, dtype=np.int64)
    test = moved_vertices[faces].any(axis=1)
    bad = np.zeros(len(faces), dtype=bool)
    if not test.any():
        return bad
    n = face_normals(vertices, faces)
    area2 = np.linalg.norm(n, axis=1)
    tri = vertices[faces]
    edge_len = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).mean()
    bad |= test & (area2 < 2e-12 * edge_len ** 2)
    un = _unit(n)
    bad |= test & (np.einsum("ij,ij->i", un, ref_normals) <= 0.0)
    if edge_pairs is None:
        edge_pairs = edge_face_pairs(faces)
    sel = test[edge_pairs].any(axis=1)
    ep = edge_pairs[sel]
    dots = np.einsum("ij,ij->i", un[ep[:, 0]], un[ep[:, 1]])
    ref = np.full(len(ep), 1.0) if ref_edge_dots is None else ref_edge_dots[sel]
    fold = (dots < -0.95) & (ref >= -0.95)
    bad[ep[fold].ravel()] = True
    bad |= intersecting_faces(vertices, faces, test)
    return bad
