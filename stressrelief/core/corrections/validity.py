# SPDX-License-Identifier: LGPL-2.1-or-later
"""Exact-arithmetic-free but strict checks that a displaced triangle mesh is still valid.

Used by local thickening (paper §4.2, "Mesh Displacement") to accept a vertex displacement only
when it keeps the surface an embedded, outward-oriented closed manifold. Only faces that touch a
moved vertex are tested (against every face of the mesh), so the check is local and cheap; faces
that did not move were valid before and stay valid among themselves.

Checks, per face touching a moved vertex:
- not degenerate: area > ``1e-12`` × (mean edge length)²;
- not flipped: new normal · original normal > 0;
- no fold over a shared edge: the two faces on an edge must not become anti-parallel
  (n1·n2 ≥ −0.95, unless they already were);
- no intersection with any other face: every edge of face A is tested against face B and every
  edge of B against A (segment–triangle by orientation predicates, strict with a small relative
  tolerance), so contacts at shared vertices or shared edges of neighbours do not count. Two
  non-coplanar triangles intersect iff one of these six segment tests hits; for neighbours
  sharing a vertex the only possible crossing is through an edge opposite the shared vertex,
  which is tested; the coplanar overlap of neighbours is the fold the edge check rejects.
"""

import numpy as np
from scipy.spatial import cKDTree

from stressrelief.core.triangle_mesh import face_normals_raw as face_normals  # noqa: F401

_TOL = 1e-9


def _unit(a):
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(n > 0, n, 1.0)


def _orient(a, b, c, d):
    """Signed volume ×6 of tetrahedron abcd, row-wise."""
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)


def _segment_hits_triangle(p0, p1, a, b, c, eps):
    """(K,) bool: segment p0–p1 crosses triangle abc strictly (orientation predicates).

    The endpoints must lie strictly on opposite sides of the plane (|orient| > eps) and the
    crossing strictly inside the three edges. An endpoint that is a vertex of the triangle has
    orientation exactly 0, so contacts at shared vertices never count.
    """
    o0, o1 = _orient(a, b, c, p0), _orient(a, b, c, p1)
    cross = ((o0 > eps) & (o1 < -eps)) | ((o0 < -eps) & (o1 > eps))
    s1, s2, s3 = _orient(p0, p1, a, b), _orient(p0, p1, b, c), _orient(p0, p1, c, a)
    inside = ((s1 > eps) & (s2 > eps) & (s3 > eps)) | ((s1 < -eps) & (s2 < -eps) & (s3 < -eps))
    return cross & inside


def _box_overlaps(lo, hi, a, b, chunk=256):
    """(ia, ib): pairs of faces from index arrays ``a`` and ``b`` whose bounding boxes overlap
    (``b`` in chunks: memory chunk × len(a))."""
    ia, ib = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    for b0 in range(0, len(b), chunk):  # chunks of faces, each against all of ``a``
        bb = b[b0:b0 + chunk]
        ov = np.all(lo[bb, None] <= hi[None, a], axis=2) & np.all(lo[None, a] <= hi[bb, None],
                                                                  axis=2)
        i, j = np.nonzero(ov)
        ia.append(a[j])
        ib.append(bb[i])
    return np.concatenate(ia), np.concatenate(ib)


def intersecting_faces(vertices, faces, test_faces):
    """(F,) bool: faces involved in an intersection with one of ``test_faces`` (indices or mask)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    test_idx = np.flatnonzero(test_faces) if np.asarray(test_faces).dtype == bool \
        else np.asarray(test_faces, dtype=np.int64)
    bad = np.zeros(len(faces), dtype=bool)
    if len(test_idx) == 0:
        return bad
    tri = vertices[faces]
    cen = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cen[:, None], axis=2).max(axis=1)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # candidate pairs by centre distance; the few long faces (a CAD strip along a whole neck)
    # would make that radius span the mesh, so they are paired by bounding boxes instead
    big = rad > 4.0 * np.median(rad)
    small = np.flatnonzero(~big)
    ia_parts, ib_parts = [], []
    test_small = test_idx[~big[test_idx]]
    if len(small) and len(test_small):
        pairs = cKDTree(cen[test_small]).sparse_distance_matrix(
            cKDTree(cen[small]), rad[test_small].max() + rad[small].max(),
            output_type="ndarray")
        ia_parts.append(test_small[pairs["i"]])
        ib_parts.append(small[pairs["j"]])
    big_idx, big_test = np.flatnonzero(big), test_idx[big[test_idx]]
    for a, b in ((test_idx, big_idx), (big_test, small)):  # tested x long, long tested x short
        i, j = _box_overlaps(lo, hi, a, b)
        ia_parts.append(i)
        ib_parts.append(j)
    if not ia_parts:
        return bad
    ia = np.concatenate(ia_parts).astype(np.int64)
    ib = np.concatenate(ib_parts).astype(np.int64)
    keep = ia != ib
    keep &= np.all(lo[ia] <= hi[ib], axis=1) & np.all(lo[ib] <= hi[ia], axis=1)
    ia, ib = ia[keep], ib[keep]
    if len(ia) == 0:
        return bad
    hit = np.zeros(len(ia), dtype=bool)
    size = np.maximum(rad[ia], rad[ib])
    eps = 1e-10 * size ** 3  # well above rounding of a determinant of mm-sized edges
    for first, second in ((ia, ib), (ib, ia)):
        t1, t2 = tri[first], tri[second]
        for k in range(3):  # the three edges of the first triangle against the second
            hit |= _segment_hits_triangle(t1[:, k], t1[:, (k + 1) % 3], t2[:, 0], t2[:, 1],
                                          t2[:, 2], eps)
    bad[ia[hit]] = True
    bad[ib[hit]] = True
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
