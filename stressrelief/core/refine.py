# SPDX-License-Identifier: LGPL-2.1-or-later
"""Conforming refinement of a triangle mesh: split long edges at their midpoints (mm)."""

import numpy as np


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
