# SPDX-License-Identifier: LGPL-2.1-or-later
"""Topology of triangle meshes: edge tables, consistent orientation, fans, connected bodies.

Faces are (M,3) int64 vertex ids. Everything works on index arrays only (no coordinates) and is
vectorized: graphs are scipy sparse matrices, their components give orientations and bodies.
"""

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph


def compact(vertices, faces):
    used, inv = np.unique(faces, return_inverse=True)
    return vertices[used], inv.reshape(faces.shape).astype(np.int64)


def drop_degenerate(faces):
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


def edge_table(faces):
    """Directed half-edges (3M,2), their face id, and undirected unique edges + inverse + counts."""
    he = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    face_of = np.repeat(np.arange(len(faces)), 3)
    und = np.sort(he, axis=1)
    uniq, inverse, counts = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    return he, face_of, uniq, inverse.reshape(-1), counts


def manifold_pairs(he, face_of, inverse, counts):
    """For edges used by exactly two faces: (half-edge i, half-edge j) index pairs."""
    order = np.argsort(inverse, kind="stable")
    sorted_edge = inverse[order]
    two = counts[sorted_edge] == 2
    idx = order[two].reshape(-1, 2)  # consecutive after sorting by edge id
    return idx[:, 0], idx[:, 1]


def orient_consistently(faces, he, face_of, inverse, counts):
    """Flip faces so every interior edge is used once in each direction (doubled-graph trick).

    Face f has two states f+ (as given) and f- (flipped). Neighbours sharing an edge in the same
    direction are inconsistent: link f+–g- and f-–g+; otherwise f+–g+ and f-–g-. The components
    of this graph give each face's state without a traversal loop. Returns (faces, orientable).
    """
    m = len(faces)
    i, j = manifold_pairs(he, face_of, inverse, counts)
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


def nonmanifold_vertices(faces, he, face_of, inverse, counts):
    """Ids of the vertices whose incident faces form more than one edge-connected fan."""
    m = len(faces)
    i, j = manifold_pairs(he, face_of, inverse, counts)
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


def bodies(faces, n_vertices):
    """Connected components of faces through shared vertices: (count, body id per face)."""
    m = len(faces)
    rows = np.repeat(np.arange(m), 3)
    g = sparse.coo_matrix((np.ones(3 * m), (rows, faces.reshape(-1))), shape=(m, n_vertices))
    n, label = csgraph.connected_components(sparse.bmat([[None, g], [g.T, None]]),
                                            directed=False)
    return label[:m]
