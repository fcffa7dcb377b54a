# SPDX-License-Identifier: LGPL-2.1-or-later
"""Parts with cavities: which shells of a surface are outer walls and which are cavity walls.

A solid may be bounded by one outer shell and any number of inner shells nested inside it, each
facing into its cavity (the solid's outward normals point into the void), as a hollow CAD part
or a hollowed STL is. Shells are the vertex-connected components of the faces. Nesting is
decided by the generalized winding number (Jacobson et al. 2013) of each shell at a vertex of
every other shell: a shell inside an odd number of others is a cavity wall, inside an even
number (usually none) an outer wall - the even-odd rule slicers use. A body is an outer shell
with the cavity shells directly inside it, so its volume is net of its cavities, and the
divergence-theorem volume of a correctly oriented surface is that net volume by itself.

Lengths in mm. All vectorized: winding numbers over (point, face) blocks, rays by
Möller-Trumbore over all faces.
"""

import numpy as np

from .mesh_topology import bodies
from .triangle_mesh import face_areas, face_unit_normals, signed_volumes


def shells(faces, n_vertices=None):
    """(label per face (M,), shell count): the vertex-connected components of the faces."""
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64), 0
    n = int(faces.max()) + 1 if n_vertices is None else int(n_vertices)
    _, label = np.unique(bodies(faces, n), return_inverse=True)
    return label.reshape(-1), int(label.max()) + 1


def winding_numbers(vertices, faces, points, face_label=None, n_labels=1, block=4_000_000):
    """Generalized winding numbers (P, n_labels) of the face groups ``face_label`` at ``points``.

    Sum over faces of the signed solid angle (Van Oosterom and Strackee 1983) / 4π: ±1 inside a
    closed shell (sign by its orientation), 0 outside, robust to small gaps.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64)
    label = np.zeros(len(faces), dtype=np.int64) if face_label is None else face_label
    out = np.zeros((len(points), n_labels))
    tri = vertices[faces]
    step = max(1, block // max(1, len(faces)))
    for s in range(0, len(points), step):  # blocks of points, each against every face
        p = points[s:s + step]
        a, b, c = (tri[None, :, k] - p[:, None] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pfj,pfj->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfj,pfj->pf", a, b) * lc
               + np.einsum("pfj,pfj->pf", b, c) * la + np.einsum("pfj,pfj->pf", c, a) * lb)
        omega = 2.0 * np.arctan2(det, den)
        idx = (np.arange(len(p))[:, None] * n_labels + label[None, :]).reshape(-1)
        out[s:s + step] = np.bincount(idx, weights=omega.reshape(-1),
                                      minlength=len(p) * n_labels).reshape(len(p), n_labels)
    return out / (4.0 * np.pi)


def nesting(vertices, faces, label, n_shells):
    """Depth (S,) (how many shells enclose each) and parent (S,) (the innermost one, or -1).

    Shells must not cross (the self-intersection test decides that); each is then tested at
    one of its vertices, which lies on no other shell.
    """
    if n_shells <= 1:
        return np.zeros(n_shells, dtype=np.int64), np.full(n_shells, -1, dtype=np.int64)
    first_face = np.full(n_shells, len(faces))
    np.minimum.at(first_face, label, np.arange(len(faces)))
    reps = vertices[faces[first_face, 0]]
    w = winding_numbers(vertices, faces, reps, label, n_shells)
    inside = np.abs(w) > 0.5
    np.fill_diagonal(inside, False)
    depth = inside.sum(axis=1)
    parent = np.where(inside.any(axis=1),
                      np.argmax(np.where(inside, depth[None, :], -1), axis=1), -1)
    return depth, parent


def bodies_of_shells(vertices, faces, label, n_shells):
    """For each shell: its body id (0..B-1), and whether it is a cavity wall; and the depth.

    Outer walls (even depth) are bodies of their own; a cavity wall (odd depth) belongs to the
    body of the outer wall it sits in directly.
    """
    depth, parent = nesting(vertices, faces, label, n_shells)
    cavity = depth % 2 == 1
    owner = np.where(cavity, parent, np.arange(n_shells))
    _, body = np.unique(owner, return_inverse=True)
    return body.reshape(-1), cavity, depth


def shell_volumes(vertices, faces, label, n_shells):
    """Signed enclosed volume (mm³) of each shell: negative for a cavity wall facing into it."""
    return np.bincount(label, weights=signed_volumes(vertices, faces), minlength=n_shells)


def outer_faces(vertices, faces):
    """(M,) bool: faces of a validated surface that are outer walls, not cavity walls.

    On a valid surface a cavity wall is exactly a shell of negative signed volume.
    """
    label, n = shells(faces, len(vertices))
    if n <= 1:
        return np.ones(len(faces), dtype=bool)
    return (shell_volumes(vertices, faces, label, n) > 0)[label]


def outer_shell(vertices, faces):
    """(vertices, faces) of the outer walls only (the input itself when there is no cavity).

    What a hand or the floor can touch: grip sites and rest faces live there.
    """
    keep = outer_faces(vertices, faces)
    if keep.all():
        return vertices, faces
    used, inv = np.unique(faces[keep], return_inverse=True)
    return vertices[used], inv.reshape(-1, 3)


def cavity_points(vertices, faces, n_tries=8):
    """(K,3) one point strictly inside each cavity of a validated surface (TetGen hole points).

    From the centroids of a cavity wall's ``n_tries`` largest faces a ray goes into the cavity
    (along the solid's outward normal); the point is the middle of the longest free stretch to
    the next face of the whole surface, so it is as far from every wall as that ray allows.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    label, n = shells(faces, len(vertices))
    if n <= 1:
        return np.zeros((0, 3))
    vol = shell_volumes(vertices, faces, label, n)
    cav = np.flatnonzero(vol < 0)
    if len(cav) == 0:
        return np.zeros((0, 3))
    tri = vertices[faces]
    area = face_areas(vertices, faces)
    normal = face_unit_normals(vertices, faces)
    # per cavity its n_tries largest faces: sort by (shell, -area), take the first of each
    order = np.lexsort((-area, label))
    start = np.searchsorted(label[order], cav)
    count = np.bincount(label, minlength=n)[cav]
    take = np.concatenate([order[s:s + min(c, n_tries)] for s, c in zip(start, count)])
    origin = tri[take].mean(axis=1)
    direction = normal[take]
    t = _first_hits(tri, origin, direction, skip=take)
    best = np.full(n, -1)
    length = np.where(np.isfinite(t), t, -1.0)
    which = label[take]
    # the try with the longest free stretch per cavity
    rank = np.lexsort((-length, which))
    first = rank[np.r_[True, which[rank][1:] != which[rank][:-1]]]
    best[which[first]] = first
    pick = best[cav]
    return origin[pick] + 0.5 * length[pick, None] * direction[pick]


def _first_hits(tri, origin, direction, skip, block=2_000_000):
    """(R,) distance along each ray to the nearest face other than ``skip`` (inf: none)."""
    step = max(1, block // max(1, len(tri)))
    return np.concatenate([_first_hits_block(tri, origin[s:s + step], direction[s:s + step],
                                             skip[s:s + step])
                           for s in range(0, len(origin), step)])


def _first_hits_block(tri, origin, direction, skip):
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(direction[:, None, :], e2[None])                  # (R,F,3)
    det = np.einsum("fj,rfj->rf", e1, h)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin[:, None, :] - tri[None, :, 0]
    u = np.einsum("rfj,rfj->rf", s, h) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("rj,rfj->rf", direction, q) * inv
    t = np.einsum("fj,rfj->rf", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    hit[np.arange(len(skip)), skip] = False
    return np.where(hit, t, np.inf).min(axis=1)
