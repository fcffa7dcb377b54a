# SPDX-License-Identifier: LGPL-2.1-or-later
"""Surface intake: read a triangle mesh, check that it bounds one solid, repair or simplify it.

The analysis of paper §3 (FEM on a tetrahedral mesh of the object's interior, §3.1) needs a
closed, outward-oriented, 2-manifold surface without self-intersections that bounds a single
body. :func:`validate` merges vertices, re-orients the faces consistently and outward, and
rejects every other defect with an :class:`InputError` naming the defect and the fix
(``--repair``). :func:`repair` wraps fTetWild (pytetwild), whose envelope output is valid for
any triangle soup. :func:`simplify_for_analysis` builds a coarser analysis surface
("analysis resolution is not display resolution") with bounded Hausdorff distance and bounded
local-thickness change, so thin parts — the ones paper §4 cares about — survive.

Units: mm for lengths, mm² for areas, mm³ for volumes. Everything is vectorized numpy/scipy.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from .errors import InputError
from .progress import report

SUPPORTED_EXTENSIONS = (".stl", ".obj", ".ply", ".off", ".3mf")


@dataclass
class Surface:
    """Closed, outward-oriented, manifold triangle mesh.

    vertices: (N,3) float64 mm; faces: (M,3) int64, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    @property
    def volume_mm3(self):
        """Enclosed volume in mm³ (divergence theorem, positive for outward faces)."""
        return float(_signed_volumes(self.vertices, self.faces).sum())

    @property
    def area_mm2(self):
        """Surface area in mm²."""
        return float(_face_areas(self.vertices, self.faces).sum())

    @property
    def bounds(self):
        """(2,3) array: min corner and max corner in mm."""
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def to_trimesh(self):
        """The same mesh as a ``trimesh.Trimesh`` (no processing, so indices stay)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


# --------------------------------------------------------------------------- small geometry
def _face_normals_raw(vertices, faces):
    t = vertices[faces]
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def _face_areas(vertices, faces):
    return 0.5 * np.linalg.norm(_face_normals_raw(vertices, faces), axis=1)


def _signed_volumes(vertices, faces):
    """Signed volume of the tet (origin, face) per face; the sum is the enclosed volume."""
    t = vertices[faces]
    c = t.mean(axis=(0, 1)) if len(t) else np.zeros(3)  # shift origin to cut round-off
    a, b, d = t[:, 0] - c, t[:, 1] - c, t[:, 2] - c
    return np.einsum("ij,ij->i", a, np.cross(b, d)) / 6.0


def _diag(vertices):
    if len(vertices) == 0:
        return 0.0
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


# --------------------------------------------------------------------------- file input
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


# --------------------------------------------------------------------------- validation
def merge_vertices(vertices, faces, tolerance_rel=1e-9):
    """Merge vertices closer than ``tolerance_rel`` × bbox diagonal (grid snapping).

    Returns (vertices, faces) with unused vertices removed.
    """
    tol = max(_diag(vertices) * tolerance_rel, 1e-300)
    keys = np.round((vertices - vertices.min(axis=0)) / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    return _compact(vertices[first], faces)


def _compact(vertices, faces):
    used, inv = np.unique(faces, return_inverse=True)
    return vertices[used], inv.reshape(faces.shape).astype(np.int64)


def _drop_degenerate(faces):
    """Drop faces with a repeated vertex index, and duplicate faces (same vertex set).

    A vertex set used an odd number of times keeps one face; an even number of times (a
    doubled, zero-volume sheet such as a decimation-collapsed fin) keeps none, because the
    copies cancel each other topologically.
    """
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[ok]
    _, first, inv, cnt = np.unique(np.sort(faces, axis=1), axis=0, return_index=True,
                                   return_inverse=True, return_counts=True)
    keep = first[cnt % 2 == 1]
    return faces[np.sort(keep)]


def _edges(faces):
    """Directed half-edges (3M,2), their face id, and undirected unique edges + inverse + counts."""
    he = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    face_of = np.repeat(np.arange(len(faces)), 3)
    und = np.sort(he, axis=1)
    uniq, inverse, counts = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    return he, face_of, uniq, inverse.reshape(-1), counts


def _manifold_pairs(he, face_of, inverse, counts):
    """For edges used by exactly two faces: (half-edge i, half-edge j) index pairs."""
    order = np.argsort(inverse, kind="stable")
    sorted_edge = inverse[order]
    two = counts[sorted_edge] == 2
    idx = order[two].reshape(-1, 2)  # consecutive after sorting by edge id
    return idx[:, 0], idx[:, 1]


def _orient_consistently(faces, he, face_of, inverse, counts):
    """Flip faces so every interior edge is used once in each direction (doubled-graph trick).

    Face f has two states f+ (as given) and f- (flipped). Neighbours sharing an edge in the same
    direction are inconsistent: link f+–g- and f-–g+; otherwise f+–g+ and f-–g-. The components
    of this graph give each face's state without a traversal loop. Returns (faces, orientable).
    """
    m = len(faces)
    i, j = _manifold_pairs(he, face_of, inverse, counts)
    fi, fj = face_of[i], face_of[j]
    same_dir = np.all(he[i] == he[j], axis=1)  # same direction → inconsistent pair
    a = np.where(same_dir, fj + m, fj)
    rows = np.concatenate([fi, fi + m])
    cols = np.concatenate([a, np.where(same_dir, fj, fj + m)])
    g = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * m, 2 * m))
    _, label = csgraph.connected_components(g, directed=False)
    if np.any(label[:m] == label[m:]):
        return faces, False
    # canonical state per face component: the state of the lowest-index face of the component
    _, body = csgraph.connected_components(
        sparse.coo_matrix((np.ones(len(fi)), (fi, fj)), shape=(m, m)), directed=False)
    first_face = np.full(body.max() + 1, m)
    np.minimum.at(first_face, body, np.arange(m))
    flip = label[:m] != label[first_face[body]]
    faces = faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return faces, True


def _nonmanifold_vertex_count(faces, he, face_of, inverse, counts):
    """Vertices whose incident faces form more than one edge-connected fan."""
    return len(_nonmanifold_vertices(faces, he, face_of, inverse, counts))


def _nonmanifold_vertices(faces, he, face_of, inverse, counts):
    """Ids of the vertices whose incident faces form more than one edge-connected fan."""
    m = len(faces)
    i, j = _manifold_pairs(he, face_of, inverse, counts)
    # corner id = 3*face + local index; half-edge k of face f starts at corner 3f + k%3
    start_i, end_i = i, 3 * face_of[i] + (i % 3 + 1) % 3
    start_j, end_j = j, 3 * face_of[j] + (j % 3 + 1) % 3
    cv = faces.reshape(-1)
    # pair corners holding the same vertex
    a1 = np.where(cv[start_i] == cv[start_j], start_j, end_j)
    a2 = np.where(cv[end_i] == cv[start_j], start_j, end_j)
    rows = np.concatenate([start_i, end_i])
    cols = np.concatenate([a1, a2])
    g = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    _, label = csgraph.connected_components(g, directed=False)
    fans = np.unique(np.column_stack([cv, label]), axis=0)
    per_vertex = np.bincount(fans[:, 0])
    return np.flatnonzero(per_vertex > 1)


def _bodies(faces, n_vertices):
    """Connected components of faces through shared vertices: (count, body id per face)."""
    m = len(faces)
    rows = np.repeat(np.arange(m), 3)
    g = sparse.coo_matrix((np.ones(3 * m), (rows, faces.reshape(-1))), shape=(m, n_vertices))
    n, label = csgraph.connected_components(sparse.bmat([[None, g], [g.T, None]]),
                                            directed=False)
    return label[:m]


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
    faces = _drop_degenerate(faces)
    if len(faces) < 4:
        raise InputError("The mesh has fewer than 4 valid triangles, so it cannot enclose a "
                         "volume; export the solid again.", defect="empty")
    vertices, faces = _compact(vertices, faces)
    he, face_of, uniq, inverse, counts = _edges(faces)
    n_open = int(np.count_nonzero(counts == 1))
    if n_open:
        raise InputError(f"The surface is not watertight: {n_open} open boundary edges (holes); "
                         "close them or run again with --repair.", defect="open")
    n_nm = int(np.count_nonzero(counts > 2))
    if n_nm:
        raise InputError(f"The surface is non-manifold: {n_nm} edges are shared by more than two "
                         "triangles; run again with --repair.", defect="nonmanifold")
    faces, orientable = _orient_consistently(faces, he, face_of, inverse, counts)
    if not orientable:
        raise InputError("The surface is non-orientable (it has no inside); run again with "
                         "--repair.", defect="nonmanifold")
    he, face_of, uniq, inverse, counts = _edges(faces)
    n_nmv = _nonmanifold_vertex_count(faces, he, face_of, inverse, counts)
    if n_nmv:
        raise InputError(f"The surface is non-manifold: {n_nmv} vertices join separate sheets; "
                         "run again with --repair.", defect="nonmanifold")
    label = _bodies(faces, len(vertices))
    _, label = np.unique(label, return_inverse=True)
    n_bodies = int(label.max()) + 1
    vol = np.bincount(label, weights=_signed_volumes(vertices, faces), minlength=n_bodies)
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
        vertices, faces = _compact(vertices, faces[keep])
        vol = vol[rank[body - 1]: rank[body - 1] + 1]
        n_bodies_kept = 1
    else:
        n_bodies_kept = n_bodies
    diag = _diag(vertices)
    area = _face_areas(vertices, faces).sum()
    # a flat (zero-thickness) body: volume tiny against area × size
    if vol.min() <= 1e-6 * area * diag / n_bodies_kept or vol.min() <= 1e-12 * diag**3:
        raise InputError("The surface encloses (almost) zero volume: it is flat or a sheet; "
                         "model a solid with thickness.", defect="zero_volume")
    if check_self_intersections:
        pairs = self_intersections(vertices, faces, max_pairs=1)
        if len(pairs):
            n_pairs = len(self_intersections(vertices, faces))
            shells = " (overlapping shells)" if n_bodies_kept > 1 else ""
            raise InputError(f"The surface intersects itself{shells}: {n_pairs} crossing "
                             "triangle pairs; run again with --repair.",
                             defect="self_intersecting")
    if n_bodies_kept > 1:
        raise InputError(f"The mesh holds {n_bodies} separate bodies; pick one with --body N "
                         f"(1 = largest, up to {n_bodies}).", defect="multiple_bodies")
    return Surface(vertices, canonical_faces(faces))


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


# --------------------------------------------------------------------------- self-intersections
def _candidate_pairs(lo, hi, budget_per_face=24):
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


def _orient3(a, b, c, d):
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
        s.append(_orient3(p, q, u, v) / (lpq * (np.linalg.norm(v - u, axis=1) + 1e-300)))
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

    Broad phase: uniform-grid hashing of face bounding boxes (:func:`_candidate_pairs`). Narrow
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
    pairs = _candidate_pairs(tri.min(axis=1), tri.max(axis=1))
    # 1e-7 × diagonal: above float32 round-off of STL coordinates, far below print resolution
    tol = 1e-7 * _diag(vertices)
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


# --------------------------------------------------------------------------- repair (fTetWild)
def _ftetwild_module():
    """pytetwild's compiled extension, loaded directly (its package imports pyvista)."""
    from .. import _paths

    _paths.add_site_packages()
    spec = importlib.util.find_spec("pytetwild")
    if spec is None or not spec.submodule_search_locations:
        raise InputError("fTetWild (pytetwild) is not installed; run tools/setup.sh.",
                         defect="missing_dependency")
    folder = list(spec.submodule_search_locations)[0]
    so = [f for f in os.listdir(folder) if f.startswith("PyfTetWildWrapper") and f.endswith(".so")]
    if not so:
        raise InputError("pytetwild's PyfTetWildWrapper extension is missing; reinstall it with "
                         "tools/setup.sh.", defect="missing_dependency")
    ext_spec = importlib.util.spec_from_file_location("PyfTetWildWrapper",
                                                      os.path.join(folder, so[0]))
    module = importlib.util.module_from_spec(ext_spec)
    ext_spec.loader.exec_module(module)
    return module


def python_executable():
    """A Python interpreter that can run the core in a child process (same version as this one).

    Inside FreeCAD both ``sys.executable`` and ``sys._base_executable`` are ``freecadcmd`` or
    ``FreeCAD`` (measured on 0.20.2), which would start a second FreeCAD, so only names starting
    with "python" count; then ``python3.X`` / ``python3`` next to ``sys.base_prefix`` (FreeCAD's
    Python on Debian is /usr/bin/python3.11) and on PATH. The version must match: the child
    loads the same compiled extensions (numpy, pytetwild).
    """
    ver = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    cands = [sys.executable, getattr(sys, "_base_executable", None)]
    for name in (ver, f"python{sys.version_info[0]}"):
        cands += [os.path.join(sys.base_prefix, "bin", name), shutil.which(name)]
    for c in cands:
        if c and os.path.basename(c).startswith("python") and os.access(c, os.X_OK):
            if c == sys.executable or os.path.basename(c) == ver or \
                    _python_version(c) == sys.version_info[:2]:
                return c
    raise InputError(f"No {ver} interpreter found to run fTetWild in; install {ver}.",
                     defect="missing_dependency")


def _python_version(exe):
    try:
        out = subprocess.run([exe, "-c", "import sys; print(*sys.version_info[:2])"],
                             capture_output=True, text=True, timeout=30, check=True).stdout
        return tuple(int(x) for x in out.split())
    except (OSError, ValueError, subprocess.SubprocessError):
        return None


#: ``python -c`` program of the fTetWild child: ask the kernel to kill it with its parent (it
#: cannot watch the parent itself while fTetWild holds its GIL), then run :func:`_ftetwild_child`
_CHILD_CODE = """\
import ctypes, os, signal, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
except (OSError, AttributeError):
    pass
if os.getppid() != int(sys.argv[3]):
    sys.exit(3)
sys.path.insert(0, sys.argv[4])
from stressrelief.core import surface
surface._ftetwild_child(sys.argv[1], sys.argv[2])
"""


def _ftetwild_call(mod, v, f, params):
    """The one pytetwild call, in the child or in-process: the same arguments either way."""
    return mod.tetrahedralize_mesh(
        v, f, True, False, 0.05, float(params[0]), float(params[1]), float(params[2]), False,
        int(params[3]), int(params[4]), 6, True, False, False,
        np.empty((0, 3), dtype=np.float64), np.empty((0, 4), dtype=np.int32),
        np.empty(0, dtype=np.float64))


def _ftetwild_child(in_npz, out_npz):
    """Child process: read the input, run fTetWild, write nodes and tets (or the error)."""
    d = np.load(in_npz)
    try:
        nodes, tets = _ftetwild_call(_ftetwild_module(), d["vertices"], d["faces"],
                                     d["params"])
        out = {"nodes": np.asarray(nodes), "tets": np.asarray(tets)}
    except Exception as err:  # reported by the parent as one line
        out = {"error": np.array(f"{type(err).__name__}: {err}")}
    tmp = out_npz + ".part.npz"
    np.savez(tmp, **out)
    os.replace(tmp, out_npz)  # the parent never sees a half-written file


def _run_ftetwild_child(v, f, params, progress, stage, est):
    """Run fTetWild in a child Python process; report progress; kill it on cancel.

    pytetwild keeps the GIL for the whole call, so in a thread neither the progress callback nor
    a cancel (the callback raising :class:`errors.Cancelled`) could run until it returned. In
    a child process the parent stays free: it polls every 0.25 s, reports an estimated
    fraction, and kills the child if the callback raises (or on KeyboardInterrupt).
    """
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with tempfile.TemporaryDirectory(prefix="sr_ftetwild_") as wd:
        in_npz, out_npz = os.path.join(wd, "in.npz"), os.path.join(wd, "out.npz")
        np.savez(in_npz, vertices=v, faces=f, params=np.asarray(params, dtype=np.float64))
        with open(os.path.join(wd, "stderr.txt"), "w+b") as err_file:
            cmd = [python_executable(), "-c", _CHILD_CODE, in_npz, out_npz, str(os.getpid()),
                   root]
            t0 = time.perf_counter()
            # own session: a Ctrl-C in the terminal reaches only the parent, which kills it
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=err_file, start_new_session=True)
            try:
                report(progress, stage, 0.0)
                while True:
                    try:
                        rc = proc.wait(timeout=0.25)
                        break
                    except subprocess.TimeoutExpired:
                        pass
                    frac = 0.95 * (1.0 - np.exp(-(time.perf_counter() - t0) / est))
                    report(progress, stage, frac)
            finally:
                if proc.poll() is None:  # cancelled or interrupted: never leave it running
                    proc.kill()
                    proc.wait()
            err_file.seek(0)
            err_text = err_file.read().decode("utf-8", "replace").strip().splitlines()
        if rc != 0 or not os.path.exists(out_npz):
            why = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
            last = f": {err_text[-1]}" if err_text else ""
            raise InputError(f"fTetWild crashed on this mesh ({why}{last}); check the input "
                             "file.", defect="repair_failed")
        with np.load(out_npz) as out:
            if "error" in out:
                raise InputError(f"fTetWild failed on this mesh ({out['error']}); check the "
                                 "input file.", defect="repair_failed")
            return out["nodes"], out["tets"]


def ftetwild_tets(vertices, faces, edge_length_mm=None, epsilon_rel=2e-3, num_opt_iter=10,
                  stop_energy=20.0, progress=None, stage="fTetWild", expected_s=None,
                  num_threads=1, in_process=False):
    """Run fTetWild with bounded effort; return (nodes (N,3) mm, tets (M,4) positive orientation).

    Bounded effort: envelope ``epsilon_rel`` = 2e-3 of the bbox diagonal (fTetWild default 1e-3),
    at most ``num_opt_iter`` = 10 optimisation passes (default 80) and stop energy 20 (default
    10). fTetWild runs in a child process (:func:`_run_ftetwild_child`), so ``progress`` gets
    an estimated fraction meanwhile and can cancel it, and a crash of fTetWild (it segfaults on
    a single triangle) is an InputError instead of the end of FreeCAD. ``in_process`` makes the
    same call here (no progress, no cancel; the tests compare). fTetWild itself is not
    bit-reproducible: repeated runs on one input differ by a few % in tet count.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    diag = _diag(v)
    params = (float(edge_length_mm or 0.0), float(epsilon_rel), float(stop_energy),
              int(num_threads), int(num_opt_iter))
    est = expected_s or max(2.0, 2e-4 * len(f) + (0.0 if not edge_length_mm else
                                                   1e-5 * (diag / edge_length_mm) ** 3))
    if in_process:
        try:
            nodes, tets = _ftetwild_call(_ftetwild_module(), v, f, params)
        except Exception as err:  # one line for the user
            raise InputError(f"fTetWild failed on this mesh ({err}); check the input file.",
                             defect="repair_failed") from err
    else:
        _ftetwild_module()  # a missing install is reported here, not as a child crash
        nodes, tets = _run_ftetwild_child(v, f, params, progress, stage, est)
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        raise InputError("fTetWild produced no tetrahedra (the input encloses no volume); check "
                         "the model.", defect="repair_failed")
    p = nodes[tets]
    neg = _orient3(p[:, 0], p[:, 1], p[:, 2], p[:, 3]) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    report(progress, stage, 1.0)
    return nodes, tets


def tet_boundary_faces(tets):
    """Outward boundary triangles (K,3) of positively oriented linear tets (faces used once)."""
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])  # outward for orient3 > 0
    tri = tets[:, local].reshape(-1, 3)
    _, inv, cnt = np.unique(np.sort(tri, axis=1), axis=0, return_inverse=True,
                            return_counts=True)
    return tri[cnt[inv.reshape(-1)] == 1]


def repair(vertices, faces, progress=None, body=None):
    """Make any triangle soup valid: fTetWild envelope, then the boundary of its tet mesh.

    fTetWild (Hu et al. 2020) tetrahedralizes the inside (by generalized winding number) of the
    input within an envelope of 2e-3 × bbox diagonal, so holes, overlaps, self-intersections and
    non-manifold parts are resolved. Effort is bounded (see :func:`ftetwild_tets`). The surface
    returned is the boundary of that tet mesh, checked again by :func:`validate`.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError("The mesh has no triangles to repair; export the model again.",
                         defect="empty")
    vertices, faces = merge_vertices(vertices, faces)
    faces = _drop_degenerate(faces)
    nodes, tets = ftetwild_tets(vertices, faces, progress=progress, stage="repair (fTetWild)")
    v, f = _compact(nodes, tet_boundary_faces(manifold_tet_set(tets)))
    return validate(v, f, body=body)


def manifold_tet_set(tets, max_rounds=20):
    """Drop the few tets that make the boundary of a tet set non-manifold; returns the tets kept.

    fTetWild's inside/outside filtering can leave two tets meeting only along an edge or at a
    vertex (seen about every other run on a box with a hole). Those tets are peeled off until
    every boundary edge has two faces and every boundary vertex one fan; each round removes
    only tets touching an offending edge or vertex, so the change is local (one tet deep).
    """
    tets = np.asarray(tets, dtype=np.int64)
    for _ in range(max_rounds):
        bf = tet_boundary_faces(tets)
        if len(bf) == 0:
            break
        he, face_of, uniq, inverse, counts = _edges(bf)
        bad_edges = uniq[counts != 2]
        bad_v = _nonmanifold_vertices(bf, he, face_of, inverse, counts)
        if len(bad_edges) == 0 and len(bad_v) == 0:
            break
        mark = np.zeros(int(tets.max()) + 1, dtype=bool)
        mark[bad_v] = True
        drop = mark[tets].any(axis=1)
        if len(bad_edges):
            n = np.int64(len(mark))
            bad_key = bad_edges[:, 0] * n + bad_edges[:, 1]
            for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):  # the 6 tet edges
                lo = np.minimum(tets[:, a], tets[:, b])
                hi = np.maximum(tets[:, a], tets[:, b])
                drop |= np.isin(lo * n + hi, bad_key)
        if drop.all():
            break
        tets = tets[~drop]
    return tets


def split_long_edges(vertices, faces, max_edge_mm, max_rounds=30, should_split=None):
    """Split every edge longer than ``max_edge_mm`` at its midpoint until none is (conforming).

    ``should_split(vertices, edges (E,2), lengths (E,)) -> (E,) bool`` replaces the length test
    (e.g. refine only where a displacement field varies fast); original vertices keep their
    indices, new ones are appended.

    Each round splits the long edges of the whole mesh at once; a face with 1, 2 or 3 split
    edges becomes 2, 3 (the quad cut along its shorter diagonal) or 4 faces, so neighbours
    always agree and no T-junction appears. New points lie on the old faces: the shape, its
    volume and its winding are unchanged. Used to give long CAD-like facets (a cylinder made of
    full-length strips) vertices that a displacement field can move.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    for _ in range(max_rounds):
        e = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        inv = inv.reshape(-1, 3)
        length = np.linalg.norm(v[uniq[:, 1]] - v[uniq[:, 0]], axis=1)
        long_ = (length > max_edge_mm if should_split is None
                 else np.asarray(should_split(v, uniq, length), dtype=bool))
        if not long_.any():
            break
        mid = np.full(len(uniq), -1)
        mid[long_] = len(v) + np.arange(long_.sum())
        v = np.vstack([v, 0.5 * (v[uniq[long_, 0]] + v[uniq[long_, 1]])])
        m = mid[inv]                  # (F,3) midpoint of edge k (k: 01, 12, 20) or -1
        nsplit = (m >= 0).sum(axis=1)
        out = [f[nsplit == 0]]
        # one split: rotate so the split edge is 01
        one = np.flatnonzero(nsplit == 1)
        k = np.argmax(m[one] >= 0, axis=1)
        a, b, c = (f[one, (k + j) % 3] for j in range(3))
        mm = m[one, k]
        out += [np.column_stack([a, mm, c]), np.column_stack([mm, b, c])]
        # two splits: rotate so the unsplit edge is 20 (edges 01 and 12 split)
        two = np.flatnonzero(nsplit == 2)
        k = (np.argmin(m[two] >= 0, axis=1) + 1) % 3   # unsplit edge index u -> start at u+1
        a, b, c = (f[two, (k + j) % 3] for j in range(3))
        m01, m12 = m[two, k], m[two, (k + 1) % 3]
        out.append(np.column_stack([m01, b, m12]))
        # quad a, m01, m12, c: cut along the shorter diagonal
        d1 = np.linalg.norm(v[a] - v[m12], axis=1)
        d2 = np.linalg.norm(v[m01] - v[c], axis=1)
        s = d1 <= d2
        out += [np.column_stack([a, m01, m12])[s], np.column_stack([a, m12, c])[s],
                np.column_stack([a, m01, c])[~s], np.column_stack([m01, m12, c])[~s]]
        three = np.flatnonzero(nsplit == 3)
        a, b, c = f[three, 0], f[three, 1], f[three, 2]
        m01, m12, m20 = m[three, 0], m[three, 1], m[three, 2]
        out += [np.column_stack([a, m01, m20]), np.column_stack([m01, b, m12]),
                np.column_stack([m20, m12, c]), np.column_stack([m01, m12, m20])]
        f = np.vstack(out)
    return v, f


# --------------------------------------------------------------------------- simplification
def _sample_surface(vertices, faces, n, rng):
    """Area-weighted random points on the surface and their face ids."""
    area = _face_areas(vertices, faces)
    fid = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.column_stack([1 - s, s * (1 - r2), s * r2])
    pts = np.einsum("ki,kij->kj", w, vertices[faces[fid]])
    return pts, fid


def _vertex_face_table(faces, n_vertices, cap=24):
    """(N, cap) faces incident to each vertex, padded with -1 (a fan wider than cap is cut)."""
    v = faces.reshape(-1)
    f = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(v, kind="stable")
    v, f = v[order], f[order]
    start = np.searchsorted(v, np.arange(n_vertices))
    rank = np.arange(len(v)) - start[v]
    keep = rank < cap
    table = np.full((n_vertices, cap), -1, dtype=np.int64)
    table[v[keep], rank[keep]] = f[keep]
    return table


def closest_points(vertices, faces, points, k=8, k_vertices=2, refine_above=None):
    """Closest points on a triangle mesh: (points (P,3), distances (P,), face ids (P,)).

    Candidate faces: those of the ``k`` nearest face representatives (centroid and three inner
    points per face) plus all faces around the
    ``k_vertices`` nearest vertices (cKDTree); among them the exact point–triangle distance
    decides. Missing the true face can only overestimate a distance; distances above
    ``refine_above`` (mm) are recomputed exactly with trimesh's rtree query.
    """
    import trimesh
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = vertices[faces]
    # each face is represented by its centroid and three inner points, so slivers get found
    w = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                  [1 / 6, 1 / 6, 2 / 3]])
    reps = np.einsum("wk,mkj->wmj", w, tri).reshape(-1, 3)
    k = int(min(k, len(reps)))
    _, cand = cKDTree(reps).query(points, k=k)
    cand = cand % len(faces)
    _, near_v = cKDTree(vertices).query(points, k=int(min(k_vertices, len(vertices))))
    table = _vertex_face_table(faces, len(vertices), cap=8)
    cand = np.hstack([cand.reshape(len(points), -1),
                      table[near_v.reshape(len(points), -1)].reshape(len(points), -1)])
    valid = cand >= 0
    cand = np.where(valid, cand, cand[:, :1])  # pad with a real candidate
    kk = cand.shape[1]
    flat = np.repeat(points, kk, axis=0)
    cp = trimesh.triangles.closest_point(tri[cand.ravel()], flat)
    d = np.linalg.norm(cp - flat, axis=1).reshape(len(points), kk)
    best = np.argmin(d, axis=1)
    rows = np.arange(len(points))
    out_p = cp.reshape(len(points), kk, 3)[rows, best]
    out_d, out_f = d[rows, best], cand[rows, best]
    if refine_above is not None:  # exact (rtree) answer where the estimate looks too large
        redo = np.flatnonzero(out_d > refine_above)
        if len(redo):
            import trimesh.proximity

            mesh = trimesh.Trimesh(vertices, faces, process=False)
            p2, d2, f2 = trimesh.proximity.closest_point(mesh, points[redo])
            better = d2 < out_d[redo]
            out_p[redo[better]], out_d[redo[better]] = p2[better], d2[better]
            out_f[redo[better]] = f2[better]
    return out_p, out_d, out_f


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals (N,3)."""
    n = _face_normals_raw(vertices, faces)  # length = 2 × area
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], n)
    return vn / (np.linalg.norm(vn, axis=1, keepdims=True) + 1e-300)


def smooth_normals_at(vertices, faces, points, face_ids):
    """Unit normals at surface points, interpolated from vertex normals (barycentric)."""
    import trimesh

    bary = trimesh.triangles.points_to_barycentric(vertices[faces[face_ids]], points)
    n = np.einsum("pk,pkj->pj", bary, vertex_normals(vertices, faces)[faces[face_ids]])
    return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-300)


def ball_thickness(vertices, faces, points, normals, n_cloud=30000, iters=16, seed=0,
                   max_mm=None):
    """Local thickness (mm) = diameter of the largest inside ball tangent at each point.

    Shrinking-ball method (Ma et al. 2012) on a dense surface sample: the ball sits on the
    (smooth, vertex-interpolated) inward normal and is shrunk to pass through the nearest
    sample inside it. Samples on the same side close to the point (closer than 3 sample
    spacings or 1.5 mean edge lengths, normals agreeing) are ignored, so facet edges do not
    fake thin spots; opposite walls (normals disagreeing) always count. 2r is the
    local wall thickness — the medial-axis radius that paper §4 uses to find thin parts.
    ``max_mm`` caps the result (balls start there), which keeps the search fast.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    cloud, cf = _sample_surface(vertices, faces, n_cloud, rng)
    cloud_n = smooth_normals_at(vertices, faces, cloud, cf)
    tree = cKDTree(cloud)
    spacing = np.sqrt(_face_areas(vertices, faces).sum() / len(cloud))
    edge = np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1).mean()
    rho = max(3.0 * spacing, 1.5 * edge)  # same-side samples this close are facet noise
    r0 = 0.5 * (max_mm if max_mm else _diag(vertices))
    r = np.full(len(points), r0)
    kq = 8
    for _ in range(iters):
        c = points - r[:, None] * normals
        # approximate search (eps): exact NN degenerates when the ball is nearly inscribed
        d, idx = tree.query(c, k=kq, eps=0.05, distance_upper_bound=r0)
        idx = np.minimum(idx, len(cloud) - 1)  # misses come back as len(cloud), d = inf
        q = cloud[idx]  # (P,k,3)
        pq = points[:, None, :] - q
        dist_pq = np.linalg.norm(pq, axis=2)
        same_side = (dist_pq < rho) & (np.einsum("pj,pkj->pk", normals, cloud_n[idx]) > 0)
        d = np.where(same_side, np.inf, d)
        pick = np.argmin(d, axis=1)
        rows = np.arange(len(points))
        d_min, pq_min = d[rows, pick], pq[rows, pick]
        pq_min = np.where(np.isfinite(d_min)[:, None], pq_min, 0.0)
        denom = 2.0 * np.einsum("ij,ij->i", normals, pq_min)
        r_new = np.where(denom > 1e-12, np.einsum("ij,ij->i", pq_min, pq_min)
                         / np.maximum(denom, 1e-300), r)
        shrink = np.isfinite(d_min) & (d_min < r * (1 - 1e-4)) & (r_new < r)
        if not shrink.any():
            break
        r = np.where(shrink, r_new, r)
    return 2.0 * r


def _face_unit_normals(vertices, faces):
    n = _face_normals_raw(vertices, faces)
    return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-300)


def _reference_samples(original, n_samples, n_thickness, seed, max_mm):
    """Samples of the original surface and their thickness, reused across decimation tries."""
    rng = np.random.default_rng(seed)
    po, fo = _sample_surface(original.vertices, original.faces, n_samples, rng)
    k = n_thickness
    n_o = smooth_normals_at(original.vertices, original.faces, po[:k], fo[:k])
    t_o = ball_thickness(original.vertices, original.faces, po[:k], n_o, seed=seed,
                         max_mm=max_mm)
    vsub = original.vertices[rng.permutation(len(original.vertices))[:n_samples]]
    return {"points": np.vstack([po, vsub]), "thickness": t_o, "k": k,
            "rng": rng}


def surface_deviation(original, simplified, mesh_size_mm, n_samples=6000, n_thickness=2000,
                      seed=0, reference=None):
    """How far ``simplified`` is from ``original`` (both Surfaces, mm).

    hausdorff_mm: two-sided max of exact point–surface distances at ``n_samples`` area-weighted
    samples of each surface plus up to ``n_samples`` of its vertices. Thickness:
    :func:`ball_thickness` at ``n_thickness`` samples of the original and at their closest
    points on the simplified surface (capped at 4 × mesh size); reported over the *thin*
    samples (original thickness < 3 × mesh size, where a mesh-size decimation could erase a
    part): relative change p50, p95 and max, and their thinnest (1st percentile) thickness
    before and after (all samples when fewer than 1 % are thin).
    """
    ref = reference or _reference_samples(original, n_samples, n_thickness, seed,
                                          4.0 * mesh_size_mm)
    k = ref["k"]
    ps, _ = _sample_surface(simplified.vertices, simplified.faces, n_samples,
                            np.random.default_rng(seed + 1))
    vsub = simplified.vertices[np.random.default_rng(seed + 2).permutation(
        len(simplified.vertices))[:n_samples]]
    ps_all = np.vstack([ps, vsub])
    lim = 0.1 * mesh_size_mm  # only distances near the acceptance bound need to be exact
    cs, ds, fs = closest_points(simplified.vertices, simplified.faces, ref["points"],
                                refine_above=lim)
    _, do, _ = closest_points(original.vertices, original.faces, ps_all, refine_above=lim)
    n_s = smooth_normals_at(simplified.vertices, simplified.faces, cs[:k], fs[:k])
    t_o = ref["thickness"]
    t_s = ball_thickness(simplified.vertices, simplified.faces, cs[:k], n_s, seed=seed,
                         max_mm=4.0 * mesh_size_mm)
    thin = t_o < 3.0 * mesh_size_mm
    rel = np.abs(t_s - t_o) / np.maximum(t_o, 1e-12)
    n_thin = int(thin.sum())
    if n_thin < 0.01 * len(thin):  # no thin region: a few stray samples are noise
        thin = np.zeros_like(thin)
    rel_thin = rel[thin] if thin.any() else np.zeros(1)
    return {"hausdorff_mm": float(max(ds.max(), do.max())),
            "thin_samples": n_thin,
            "thickness_change_p50": float(np.percentile(rel_thin, 50)),
            "thickness_change_p95": float(np.percentile(rel_thin, 95)),
            "thickness_change_max": float(rel_thin.max()),
            "thin_mm_p1_original": float(np.percentile(t_o[thin], 1)) if thin.any() else None,
            "thin_mm_p1_simplified": float(np.percentile(t_s[thin], 1)) if thin.any() else None}


#: a scan-like surface with at most this many faces is analysed as it is (CAD-like ones are still
#: simplified, see tetmesh.tetrahedralize): it meshes within the dofs
#: budget unsimplified (the plane at 250 mm, 17,456 faces: 41.5k tets) and decimating it to
#: triangles of the mesh size can put 6.8 mm triangles on a 3 mm wing, where TetGen then made
#: 0.1° slivers and the peak stress of one load case swung 5.4-48.6 MPa between mesh sizes
#: (10.85-10.92 MPa at four sizes on the full surface). Spot's 23,062 faces kept gave 338k dofs
#: after 5 rounds, over the budget: above this count the surface is decimated as before
KEEP_FACES = 20000


def simplify_for_analysis(surface, mesh_size_mm, hausdorff_frac=0.1, thickness_tol=0.10,
                          seed=0, progress=None, return_stats=False, accept=None,
                          keep_faces=KEEP_FACES):
    """Decimate ``surface`` to an analysis budget without erasing thin features.

    Budget: triangles of edge ≈ mesh size, i.e. faces ≈ 2.3 × area / mesh_size² (at least 500).
    If the input has at most 1.5× that many faces, or at most ``keep_faces``, it is returned
    unchanged. Otherwise quadric
    decimation (fast_simplification) at the budget's reduction is accepted only if
    (1) the two-sided Hausdorff distance (:func:`surface_deviation`) ≤ ``hausdorff_frac`` ×
    mesh size; (2) the local thickness (:func:`ball_thickness`, inside-ball diameter) at the thin
    samples (thinner than 3 × mesh size) changes by ≤ ``thickness_tol`` relative on their median
    (the sampled measure itself scatters by ~10 % at the 95th percentile, so p95 is only
    reported), and the thinnest 1 % stays within ``thickness_tol`` — a thin leg stays a leg;
    (3) the result passes :func:`validate` (watertight, manifold, no self-intersection) and
    ``accept(surface)`` if given (the mesher's own check: TetGen also refuses faces that
    touch without crossing, which :func:`self_intersections` lets pass on purpose).
    If any fails, the reduction is bisected towards 0 (up to 5 tries) and the largest accepted
    reduction wins; if none passes the original is returned. ``return_stats`` also returns the
    measured numbers.
    """
    import fast_simplification

    h = float(mesh_size_mm)
    target = int(max(500, 2.3 * surface.area_mm2 / h**2))
    stats = {"faces_in": len(surface.faces), "target_faces": target, "reduction": 0.0,
             "faces_out": len(surface.faces), "tries": 0}
    if len(surface.faces) <= max(1.5 * target, keep_faces or 0):
        return (surface, stats) if return_stats else surface
    hi = 1.0 - target / len(surface.faces)
    lo = 0.0
    best, best_stats = None, None
    reference = _reference_samples(surface, 6000, 2000, seed, 4.0 * h)
    r = hi
    for step in range(5):
        report(progress, "simplify", step / 5)
        stats["tries"] += 1
        ok, cand, dev = _try_simplify(fast_simplification, surface, r, h, hausdorff_frac,
                                      thickness_tol, seed, reference, accept)
        stats.setdefault("rejected", [])
        if ok:
            best, best_stats, lo = cand, dev, r
            if r == hi:
                break
        else:
            hi = r
            stats["rejected"].append({"reduction": r, **(dev or {"invalid": True})})
        r = 0.5 * (lo + hi)
        if hi - lo < 0.05:
            break
    report(progress, "simplify", 1.0)
    if best is None:
        return (surface, stats) if return_stats else surface
    stats.update(best_stats, reduction=lo, faces_out=len(best.faces))
    return (best, stats) if return_stats else best


def _defect_vertices(vertices, faces):
    """Vertex ids around the defects :func:`validate` would reject, found without raising.

    Edges not on exactly two faces, vertices joining separate fans, every body but the one with
    most faces, and faces crossing another. Empty when the mesh bounds one clean solid.
    """
    faces = _drop_degenerate(np.asarray(faces, dtype=np.int64))
    if len(faces) < 4:
        return np.unique(faces)
    he, face_of, uniq, inverse, counts = _edges(faces)
    bad = [uniq[counts != 2].ravel(),
           _nonmanifold_vertices(faces, he, face_of, inverse, counts)]
    label = _bodies(faces, int(faces.max()) + 1)
    _, label = np.unique(label, return_inverse=True)
    if label.max() > 0:
        bad.append(faces[label != np.argmax(np.bincount(label))].ravel())
    if not any(len(b) for b in bad):
        bad.append(faces[self_intersections(vertices, faces)].ravel())
    return np.unique(np.concatenate(bad)).astype(np.int64)


def decimate(surface, reduction, max_rounds=6, min_kept=0.8):
    """Quadric decimation (fast_simplification) that never pinches the surface.

    fast_simplification collapses edges without the link condition, so a few collapses can
    join two sheets along an edge or at a vertex, pinch off a sliver body or fold faces through
    each other (measured on the dragon: 1-8 non-manifold edges at every reduction from 6 % to
    90 %). A valid result is returned as it is. Otherwise the defects are located
    (:func:`_defect_vertices`), every collapse that merged an original vertex into a defective
    vertex or one within two rings of it is dropped from the collapse history, and the rest are
    replayed; repeated until the result is valid. The surface near a defect then stays at input
    resolution - a local, conservative change. Returns a validated :class:`Surface`, or None
    if ``max_rounds`` did not suffice or the reduction reached is below ``min_kept`` ×
    ``reduction``.
    """
    import fast_simplification

    v = np.ascontiguousarray(surface.vertices, dtype=np.float64)
    f = np.ascontiguousarray(surface.faces, dtype=np.int32)
    pts, tris, collapses = fast_simplification.simplify(v, f, float(reduction),
                                                        return_collapses=True)
    collapses = np.asarray(collapses)
    # the decimation itself first: the replay places merged vertices a little differently
    # (up to 4e-5 mm on spot) and that alone can make faces cross (weak figure at 60 %:
    # valid as decimated, 153 crossing vertices as replayed)
    pts, tris = np.asarray(pts, dtype=np.float64), np.asarray(tris, dtype=np.int64)
    bad = _defect_vertices(pts, tris)
    if len(bad) == 0:
        try:  # the crossing check just ran in _defect_vertices: not twice
            return validate(pts, tris, check_self_intersections=False)
        except InputError:  # e.g. coincident vertices merged by validate
            pass
    for _ in range(max_rounds):
        if len(collapses) == 0:
            return None
        pts, tris, vmap = fast_simplification.replay_simplification(v, f, collapses)
        pts, tris = np.asarray(pts, dtype=np.float64), np.asarray(tris, dtype=np.int64)
        if 1.0 - len(tris) / len(f) < min_kept * reduction:
            # defects all over (the weak figure's flat fans at 96 %: 24 of 13.7k collapses
            # were left): that is no decimation at this reduction, and rounds only drop more
            return None
        bad = _defect_vertices(pts, tris)
        if len(bad) == 0:
            try:  # the crossing check just ran in _defect_vertices: not twice
                return validate(pts, tris, check_self_intersections=False)
            except InputError:  # e.g. coincident vertices merged by validate: give up
                return None
        # two rings around each defect: dropping only the defect's own collapses often just
        # moves the pinch next door (measured: 4-8 rounds instead of 2-5)
        for _ in range(2):
            mark = np.zeros(len(pts), dtype=bool)
            mark[bad] = True
            bad = np.unique(tris[mark[tris].any(axis=1)])
        hit = np.isin(np.asarray(vmap), bad)
        collapses = collapses[~(hit[collapses[:, 0]] | hit[collapses[:, 1]])]
    return None


def _try_simplify(fast_simplification, surface, reduction, h, hausdorff_frac, thickness_tol,
                  seed, reference, accept=None):
    # which reductions leave defects that the replay in decimate() cannot remove is erratic,
    # so a nearby reduction is tried as well
    cand = None
    for r in (reduction, reduction - 0.02):
        if not 0.0 < r < 1.0:
            continue
        cand = decimate(surface, r)
        if cand is not None and accept is not None and not accept(cand):
            cand = None
        if cand is not None:
            break
    if cand is None:
        return False, None, None
    dev = surface_deviation(surface, cand, h, seed=seed, reference=reference)
    thin_o, thin_s = dev["thin_mm_p1_original"], dev["thin_mm_p1_simplified"]
    ok = (dev["hausdorff_mm"] <= hausdorff_frac * h
          and dev["thickness_change_p50"] <= thickness_tol
          and (thin_o is None or abs(thin_s - thin_o) <= thickness_tol * thin_o))
    return ok, cand, dev
