# SPDX-License-Identifier: LGPL-2.1-or-later
"""General deformation of a closed triangle mesh: refinement, flips and checked displacement.

Used by the vertex-displacement thickening (paper §4.2, "Mesh Displacement"), but nothing here
knows about medial axes or thin components:

- :func:`flip_coplanar_edges` and :func:`refine_for_field` change the triangulation without
  changing the shape (Delaunay flips between coplanar faces, midpoint splits on the old faces),
  so that straight triangles can follow a smooth displacement field;
- :func:`keep_flat_faces_flat` removes the out-of-plane part of a move that slides a flat face
  in its own plane;
- :func:`displace_safely` applies a displacement in increments and *checks* validity after each:
  every face touching a vertex moved in an increment is tested (``validity.invalid_faces``: no
  degenerate or flipped face, no fold, no intersection with any other face of the mesh).
  Vertices of failing faces fall back to their last valid position and retry with half the
  step; after ``max_halvings`` they stop where they are. Since the input surface is valid and
  every accepted state passes the checks against the whole mesh, the output is a closed,
  outward-oriented, self-intersection-free manifold with the input's connectivity. It does not
  promise that the target displacement is reached (``info["vertices_stopped"]`` says where not).
"""

import numpy as np
import scipy.sparse as sp

from stressrelief.core.corrections import validity
from stressrelief.core.triangle_mesh import vertex_normals as unit_vertex_normals


def vertex_adjacency(faces, n_vertices):
    """Symmetric (V,V) sparse 0/1 adjacency of the mesh edges."""
    f = np.asarray(faces, dtype=np.int64)
    i = f[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = f[:, [1, 2, 0, 0, 1, 2]].ravel()
    a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    a.data[:] = 1.0
    return a


def mean_operator(adjacency, mask):
    """Row-stochastic operator: mean of each masked vertex and its masked 1-ring (identity else)."""
    n = adjacency.shape[0]
    m = sp.diags(mask.astype(np.float64))
    a = m @ adjacency @ m + sp.identity(n, format="csr")
    deg = np.asarray(a.sum(axis=1)).ravel()
    return sp.diags(1.0 / deg) @ a


def vertex_normals(vertices, faces):
    """(V,3) area-weighted vertex normals (not normalised)."""
    return unit_vertex_normals(vertices, faces, unit=False)


def flip_coplanar_edges(vertices, faces, live=None, max_rounds=50, cos_coplanar=1.0 - 1e-10):
    """Delaunay edge flips between coplanar faces (the shape is unchanged exactly).

    Mesh booleans and edge splitting leave flat faces fanned into slivers, which a smooth
    displacement flips however small it is. An interior edge ab with opposite corners c, d is
    flipped to cd when its two faces are coplanar and the angles at c and d sum to more than π
    (then the quad is convex and cd is the Delaunay diagonal), repeated until none is left.
    Each round flips an independent set (no face twice), vectorised. ``live``: (V,) bool, only
    edges with an end in it. Returns new faces (orientation kept).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    n = len(v)
    for _ in range(max_rounds):  # rounds of independent flips, each vectorised
        a = f.ravel()
        b = np.roll(f, -1, axis=1).ravel()
        c = np.roll(f, -2, axis=1).ravel()
        fid = np.repeat(np.arange(len(f)), 3)
        key = np.minimum(a, b) * n + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        ks = key[order]
        pair = np.flatnonzero(ks[1:] == ks[:-1])
        h1, h2 = order[pair], order[pair + 1]       # the two half-edges of an interior edge
        ea, eb, ec, ed = a[h1], b[h1], c[h1], c[h2]
        f1, f2 = fid[h1], fid[h2]
        ok = ec != ed
        if live is not None:
            ok &= live[ea] | live[eb]
        nrm = validity._unit(validity.face_normals(v, f))
        ok &= np.einsum("ij,ij->i", nrm[f1], nrm[f2]) > cos_coplanar

        def angle(p, q, r):  # at p, between q and r
            u, w = v[q] - v[p], v[r] - v[p]
            return np.arctan2(np.linalg.norm(np.cross(u, w), axis=1),
                              np.einsum("ij,ij->i", u, w))

        score = angle(ec, ea, eb) + angle(ed, ea, eb) - np.pi
        ok &= score > 1e-9
        ok &= ~np.isin(np.minimum(ec, ed) * n + np.maximum(ec, ed), key)  # cd not yet an edge
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            break
        # independent set: an edge flips when it has the best score on both its faces
        rank = np.empty(len(idx), dtype=np.int64)
        rank[np.argsort(-score[idx], kind="stable")] = np.arange(len(idx))
        best = np.full(len(f), len(idx), dtype=np.int64)
        np.minimum.at(best, f1[idx], rank)
        np.minimum.at(best, f2[idx], rank)
        pick = idx[(best[f1[idx]] == rank) & (best[f2[idx]] == rank)]
        # also no two flips creating the same new edge in one round
        new_key = np.minimum(ec[pick], ed[pick]) * n + np.maximum(ec[pick], ed[pick])
        _, first = np.unique(new_key, return_index=True)
        pick = pick[np.sort(first)]
        f[f1[pick]] = np.column_stack([ea[pick], ed[pick], ec[pick]])
        f[f2[pick]] = np.column_stack([ed[pick], eb[pick], ec[pick]])
    return f


def keep_flat_faces_flat(vertices, faces, displacement, max_tilt=0.2):
    """Displacement that keeps flat faces flat where it pushes a vertex nearly in their plane.

    The tube map pushes a face that a thin part meets (the body face round a neck's foot, and
    the ring where the neck's wall meets it) aside in that face's plane; a spine a little off
    the face normal would tilt the push by a few µm, the face would no longer be flat and TetGen
    could no longer merge it into one facet. Per moved vertex, of its incident faces whose plane
    the move nearly lies in (normal part below ``max_tilt`` of the move), the one nearest in
    plane has the normal part removed. A vertex inside one flat facet of a tessellated tube
    moves along that facet's normal and is left alone. Returns a new (V,3) array.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    d = np.array(displacement, dtype=np.float64)
    nf = validity._unit(validity.face_normals(v, f))
    norm = np.linalg.norm(d, axis=1)
    corner_v = f.ravel()
    corner_n = np.repeat(nf, 3, axis=0)
    tilt = np.abs(np.einsum("ij,ij->i", d[corner_v], corner_n)) / np.maximum(norm[corner_v],
                                                                              1e-300)
    ok = (norm[corner_v] > 0) & (tilt < max_tilt)
    best = np.full(len(v), np.inf)
    np.minimum.at(best, corner_v[ok], tilt[ok])
    pick = ok & (tilt == best[corner_v])
    vi, first = np.unique(corner_v[pick], return_index=True)
    n = corner_n[np.flatnonzero(pick)[first]]
    d[vi] -= np.einsum("ij,ij->i", d[vi], n)[:, None] * n
    return d


def refine_for_field(vertices, faces, field, rel=0.25, max_turn_deg=15.0, min_edge_mm=0.05,
                     max_rounds=10):
    """Split edges (at midpoints, conforming) where the displacement field varies too fast for
    straight triangles to follow it. ``field(points, normals) -> (displacement, direction)``.

    The map of :func:`tube_field` is one-to-one, but a straight triangle only follows it when its
    corners move alike: a long body-face sliver fanning from a neck's foot round the neck flips
    when its apex moves out. An edge is split when the move directions at its ends differ by
    more than ``max_turn_deg`` (it spans too wide an angle round the spine), or the field at its
    midpoint departs from the mean of its ends by more than ``rel``·length (it spans the moving
    zone), and it is longer than ``min_edge_mm``. New points lie on the old faces: the shape is
    unchanged, original vertices keep their indices. Returns (vertices, faces, displacement).
    """
    from stressrelief.core.surface import split_long_edges

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    cos_turn = np.cos(np.radians(max_turn_deg))
    d0 = field(v, unit_vertex_normals(v, f))[0]
    f = flip_coplanar_edges(v, f, live=np.any(d0 != 0, axis=1))
    for _ in range(max_rounds):  # rounds of refinement, each vectorised
        nm = unit_vertex_normals(v, f)
        d, u = field(v, nm)

        def should_split(vv, edges, length, d=d, u=u, nm=nm):
            a, b = edges[:, 0], edges[:, 1]
            nmid = nm[a] + nm[b]
            nmid /= np.maximum(np.linalg.norm(nmid, axis=1, keepdims=True), 1e-300)
            dm, um = field(0.5 * (vv[a] + vv[b]), nmid)
            live = np.any(d[a] != 0, axis=1) | np.any(d[b] != 0, axis=1) \
                | np.any(dm != 0, axis=1)
            bend = np.linalg.norm(dm - 0.5 * (d[a] + d[b]), axis=1)
            # the direction at a still end is unknown: compare the other end with the midpoint
            ua = np.where(np.any(u[a] != 0, axis=1)[:, None], u[a], um)
            ub = np.where(np.any(u[b] != 0, axis=1)[:, None], u[b], um)
            turn = np.einsum("ij,ij->i", ua, ub) < cos_turn
            return live & (length > min_edge_mm) & ((bend > rel * length) | turn)

        v2, f2 = split_long_edges(v, f, np.inf, max_rounds=1, should_split=should_split)
        if len(v2) == len(v):
            break
        v = v2
        d2 = field(v, unit_vertex_normals(v, f2))[0]
        f = flip_coplanar_edges(v, f2, live=np.any(d2 != 0, axis=1))
    return v, f, field(v, unit_vertex_normals(v, f))[0]


def displace_safely(vertices, faces, target, n_steps=4, max_halvings=5):
    """Apply ``target`` (V,3) mm in increments, keeping the mesh valid after each (see module doc).

    Returns ``(displacement, info)``: the achieved displacement (exactly 0 where the target is 0)
    and {"fraction_applied_min", "fraction_applied_mean", "checks", "vertices_stopped"}.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    moving = np.any(target != 0, axis=1)
    frac = np.zeros(len(vertices))
    step = np.where(moving, 1.0 / n_steps, 0.0)
    halvings = np.zeros(len(vertices), dtype=np.int64)
    ref_n = validity._unit(validity.face_normals(vertices, faces))
    pairs = validity.edge_face_pairs(faces)
    ref_dots = np.einsum("ij,ij->i", ref_n[pairs[:, 0]], ref_n[pairs[:, 1]])
    checks = 0
    for _ in range(4 * n_steps * (max_halvings + 1)):  # bounded number of increments
        active = moving & (frac < 1.0) & (halvings <= max_halvings)
        if not active.any():
            break
        trial = np.where(active, np.minimum(frac + step, 1.0), frac)
        for _ in range(max_halvings + 2):  # revert offending vertices until the state is valid
            x = vertices + trial[:, None] * target
            changed = trial != frac
            if not changed.any():
                break
            # only faces touching a vertex moved in this trial can have become invalid: the
            # others are as in the last accepted state, valid among themselves, and every pair
            # with a changed face is tested (against the whole mesh)
            bad = validity.invalid_faces(x, faces, ref_n, changed, pairs, ref_dots)
            checks += 1
            if not bad.any():
                break
            culprit = np.zeros(len(vertices), dtype=bool)
            culprit[faces[bad].ravel()] = True
            culprit &= changed
            if not culprit.any():  # cannot happen (a bad face touches a changed vertex): safety
                culprit = changed
            trial = np.where(culprit, frac, trial)
            step = np.where(culprit, 0.5 * step, step)
            halvings += culprit
        frac = trial
    disp = frac[:, None] * target
    info = {
        "fraction_applied_min": float(frac[moving].min()) if moving.any() else 1.0,
        "fraction_applied_mean": float(frac[moving].mean()) if moving.any() else 1.0,
        "checks": int(checks),
        "vertices_stopped": int(np.count_nonzero(moving & (frac < 1.0))),
    }
    return disp, info
