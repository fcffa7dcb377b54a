# SPDX-License-Identifier: LGPL-2.1-or-later
"""Self-intersection test of a triangle mesh: which face pairs cross each other.

Broad phase: uniform-grid hashing of face bounding boxes; narrow phase: orientation predicates,
vectorized over all candidate pairs. Lengths in mm.
"""

import numpy as np

from .surface import bbox_diagonal


def candidate_pairs(lo, hi, budget_per_face=24):
    """Face pairs whose boxes overlap: uniform-grid broad phase, all vectorized.

    The cell size starts at the median box extent and doubles until the number of (face, cell)
    entries is at most ``budget_per_face`` × faces, so a few large faces cannot explode it.
    """
    m = len(lo)
    cell = max(float(np.median(np.max(hi - lo, axis=1))), 1e-300)
    origin = lo.min(axis=0)
    while True:
        c0 = np.floor((lo - origin) / cell).astype(np.int64)
        c1 = np.floor((hi - origin) / cell).astype(np.int64)
        span = c1 - c0 + 1
        n_cells = span.prod(axis=1)
        if n_cells.sum() <= budget_per_face * m:
            break
        cell *= 2.0
    total = int(n_cells.sum())
    face = np.repeat(np.arange(m), n_cells)
    local = np.arange(total) - np.repeat(np.cumsum(n_cells) - n_cells, n_cells)
    sx, sy = span[face, 0], span[face, 1]
    ix = c0[face, 0] + local % sx
    iy = c0[face, 1] + (local // sx) % sy
    iz = c0[face, 2] + local // (sx * sy)
    dims = c1.max(axis=0) + 2
    key = (ix * dims[1] + iy) * dims[2] + iz
    order = np.lexsort((face, key))
    key, face = key[order], face[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    sizes = np.diff(np.r_[starts, total])
    group_end = np.repeat(starts + sizes, sizes)
    per = group_end - np.arange(total) - 1  # partners after this entry in its cell
    n_pairs = int(per.sum())
    if n_pairs == 0:
        return np.zeros((0, 2), dtype=np.int64)
    first = np.repeat(np.arange(total), per)
    second = first + 1 + (np.arange(n_pairs) - np.repeat(np.cumsum(per) - per, per))
    a, b = face[first], face[second]
    pairs = np.unique(np.minimum(a, b) * m + np.maximum(a, b))
    a, b = pairs // m, pairs % m
    overlap = np.all((lo[a] <= hi[b]) & (lo[b] <= hi[a]), axis=1)
    return np.column_stack([a[overlap], b[overlap]])


def orient3(a, b, c, d):
    """Signed volume ×6 of tets (a,b,c,d), row-wise."""
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))


def _segments_cross_triangles(p, q, a, b, c, tol):
    """Segment pq properly crosses triangle abc (strict, non-coplanar), row-wise.

    Signed distances of p and q to the plane must have strictly opposite signs (so a segment
    from a shared vertex never counts), and the line pq must pass strictly inside the three
    edges (signs of orient3(p,q,edge) all agree beyond ``tol``). A crossing exactly through an
    edge is therefore missed (measure zero; real overlaps also cross faces properly), but
    near-coincident edges of scanned meshes (bunny hole fill, 5e-4 mm) are not false alarms.
    """
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=1) + 1e-300
    dp = np.einsum("ij,ij->i", p - a, n) / nn
    dq = np.einsum("ij,ij->i", q - a, n) / nn
    cross_plane = ((dp > tol) & (dq < -tol)) | ((dp < -tol) & (dq > tol))
    lpq = np.linalg.norm(q - p, axis=1) + 1e-300
    s = []
    for u, v in ((a, b), (b, c), (c, a)):
        s.append(orient3(p, q, u, v) / (lpq * (np.linalg.norm(v - u, axis=1) + 1e-300)))
    s = np.column_stack(s)
    inside = np.all(s > tol, axis=1) | np.all(s < -tol, axis=1)
    return cross_plane & inside


def _coplanar_overlap(t1, t2, n, tol):
    """Coplanar triangles overlap with positive area (strict 2D tests), row-wise."""
    drop = np.argmax(np.abs(n), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]
    rows = np.arange(len(t1))[:, None, None]
    p1 = t1[rows, np.arange(3)[None, :, None], keep[:, None, :]]  # (K,3,2) projected to 2D
    p2 = t2[rows, np.arange(3)[None, :, None], keep[:, None, :]]

    def orient2(a, b, c):
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    hit = np.zeros(len(t1), dtype=bool)
    scale = tol * tol
    for i in range(3):  # edges of t1 against edges of t2: proper crossings only
        a, b = p1[:, i], p1[:, (i + 1) % 3]
        for j in range(3):
            c, d = p2[:, j], p2[:, (j + 1) % 3]
            o1, o2 = orient2(a, b, c), orient2(a, b, d)
            o3, o4 = orient2(c, d, a), orient2(c, d, b)
            hit |= (o1 * o2 < -scale) & (o3 * o4 < -scale)

    def strictly_inside(pt, tri):
        s = np.column_stack([orient2(tri[:, k], tri[:, (k + 1) % 3], pt) for k in range(3)])
        return np.all(s > scale, axis=1) | np.all(s < -scale, axis=1)

    for k in range(3):  # one triangle inside the other (checks every vertex: shared ones fail)
        hit |= strictly_inside(p1[:, k], p2) | strictly_inside(p2[:, k], p1)
    return hit


def self_intersections(vertices, faces, max_pairs=None, chunk=500_000):
    """Pairs of faces (K,2) that intersect other than along a shared vertex or edge.

    Broad phase: uniform-grid hashing of face bounding boxes (:func:`candidate_pairs`). Narrow
    phase, vectorized over all candidate pairs (the edge–triangle formulation of the
    Möller 1997 test: two non-coplanar triangles intersect iff an edge of one crosses the
    other): six strict segment–triangle tests; coplanar pairs get strict 2D edge-crossing and
    containment tests. Pairs sharing an edge intersect only when folded flat onto each other
    (opposite vertices coplanar and on the same side); pairs sharing a vertex use the same
    strict tests, which ignore the shared point. Touching without crossing is not reported;
    the tolerance is 1e-7 × bbox diagonal and zero-area faces are skipped.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    pairs = candidate_pairs(tri.min(axis=1), tri.max(axis=1))
    # 1e-7 × diagonal: above float32 round-off of STL coordinates, far below print resolution
    tol = 1e-7 * bbox_diagonal(vertices)
    found = []
    n_found = 0
    for s in range(0, len(pairs), chunk):
        fa, fb = pairs[s:s + chunk, 0], pairs[s:s + chunk, 1]
        hit = _intersect_pairs(vertices, faces, fa, fb, tol)
        found.append(pairs[s:s + chunk][hit])
        n_found += int(hit.sum())
        if max_pairs is not None and n_found >= max_pairs:
            break
    out = np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)
    return out[:max_pairs] if max_pairs is not None else out


def _intersect_pairs(vertices, faces, fa, fb, tol):
    A, B = faces[fa], faces[fb]
    shared = (A[:, :, None] == B[:, None, :])  # (K,3,3)
    n_shared = shared.sum(axis=(1, 2))
    t1, t2 = vertices[A], vertices[B]
    n1 = np.cross(t1[:, 1] - t1[:, 0], t1[:, 2] - t1[:, 0])
    n2 = np.cross(t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0])
    l1 = np.linalg.norm(n1, axis=1)
    l2 = np.linalg.norm(n2, axis=1)
    # zero-area (collinear) faces, e.g. T-junction fillers, have no plane: skip them
    valid = (l1 > 2 * tol * np.max(np.ptp(t1, axis=1), axis=1)) & (
        l2 > 2 * tol * np.max(np.ptp(t2, axis=1), axis=1))
    d1 = np.einsum("kij,kj->ki", t1 - t2[:, :1], n2) / (l2[:, None] + 1e-300)  # t1 to plane 2
    d2 = np.einsum("kij,kj->ki", t2 - t1[:, :1], n1) / (l1[:, None] + 1e-300)
    coplanar = np.all(np.abs(d1) <= tol, axis=1) & np.all(np.abs(d2) <= tol, axis=1)
    hit = np.zeros(len(fa), dtype=bool)

    # shared edge: only a flat fold (opposite vertices coplanar, on the same side of the edge)
    e = valid & (n_shared == 2)
    if e.any():
        idx = np.flatnonzero(e)
        own_a = ~shared[idx].any(axis=2)  # vertex of A not in B
        own_b = ~shared[idx].any(axis=1)
        pa = t1[idx][own_a]
        pb = t2[idx][own_b]
        dist_b = np.abs(np.einsum("kj,kj->k", pb - t1[idx, 0], n1[idx])) / l1[idx]
        same_side = np.einsum("kj,kj->k", n1[idx], n2[idx]) < 0  # folded: normals opposite
        span = np.linalg.norm(pa - t1[idx].mean(axis=1), axis=1)
        hit[idx] = (dist_b <= 1e-6 * span + tol) & same_side

    # separating planes: all (unshared) vertices of one triangle strictly on one side of the
    # other's plane → no contact beyond a shared vertex. This discards most candidates cheaply.
    sh_a, sh_b = shared.any(axis=2), shared.any(axis=1)
    sep = (np.all((d1 > tol) | sh_a, axis=1) | np.all((d1 < -tol) | sh_a, axis=1)
           | np.all((d2 > tol) | sh_b, axis=1) | np.all((d2 < -tol) | sh_b, axis=1))
    g = valid & (n_shared <= 1) & (~sep | coplanar)
    if g.any():
        idx = np.flatnonzero(g)
        cop = coplanar[idx]
        ncop = idx[~cop]
        h = np.zeros(len(ncop), dtype=bool)
        if len(ncop):
            a1, b1, c1 = t1[ncop, 0], t1[ncop, 1], t1[ncop, 2]
            a2, b2, c2 = t2[ncop, 0], t2[ncop, 1], t2[ncop, 2]
            for p, q in ((a1, b1), (b1, c1), (c1, a1)):
                h |= _segments_cross_triangles(p, q, a2, b2, c2, tol)
            for p, q in ((a2, b2), (b2, c2), (c2, a2)):
                h |= _segments_cross_triangles(p, q, a1, b1, c1, tol)
            hit[ncop] = h
        ycop = idx[cop]
        if len(ycop):
            hit[ycop] = _coplanar_overlap(t1[ycop], t2[ycop], n1[ycop], tol)
    return hit
