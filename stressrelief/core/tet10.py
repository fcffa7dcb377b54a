# SPDX-License-Identifier: LGPL-2.1-or-later
"""The 10-node (quadratic) tetrahedron and its 6-node triangle faces: node order, shape
functions, their gradients and the quadrature rules (paper §3.2: "Gaussian quadrature").

Node order: C3D10 / VTK quadratic tetra, corners 0-3 then edge nodes 01, 12, 20, 03, 13, 23;
barycentric shape functions N_i = L_i (2 L_i − 1) (corners) and N_ij = 4 L_i L_j (edges);
reference coordinates ξ = (L1, L2, L3). Tri6: corners 0-2 then edges 01, 12, 20.
"""

import numpy as np

# Edge nodes 4..9 lie on these corner pairs (C3D10 order).
TET10_EDGES = np.array([[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]])
TRI6_EDGES = np.array([[0, 1], [1, 2], [2, 0]])
# The four faces of a tet10 as tri6 (corners then edges 01,12,20), outward for positive tets.
TET10_FACES = np.array([[0, 2, 1, 6, 5, 4], [0, 1, 3, 4, 8, 7],
                        [1, 2, 3, 5, 9, 8], [0, 3, 2, 7, 9, 6]])


def _perm_points(a, b, kind):
    if kind == "aaab":
        return [[a, a, a, b], [a, a, b, a], [a, b, a, a], [b, a, a, a]]
    # "aabb": the 6 arrangements of two a and two b
    return [[a, a, b, b], [a, b, a, b], [a, b, b, a], [b, a, a, b], [b, a, b, a], [b, b, a, a]]


def tet_rule(name):
    """(barycentric points (Q,4), weights (Q,) summing to 1/6 = reference-tet volume)."""
    if name == "tet4":
        a, b = 0.5854101966249685, 0.1381966011250105
        pts = np.array([[a, b, b, b], [b, a, b, b], [b, b, a, b], [b, b, b, a]])
        w = np.full(4, 0.25)
    elif name == "tet14":  # degree 5
        a1 = 0.0927352503108912
        a2 = 0.3108859192633006
        c = 0.0455037041256496
        pts = np.array(_perm_points(a1, 1 - 3 * a1, "aaab") + _perm_points(a2, 1 - 3 * a2, "aaab")
                       + _perm_points(c, 0.5 - c, "aabb"))
        w = np.array([0.0734930431163619] * 4 + [0.1126879257180159] * 4
                     + [0.0425460207770815] * 6)
    else:
        raise ValueError(name)
    return pts, w / w.sum() / 6.0


def tri_rule():
    """Dunavant degree-4, 6 points: (barycentric (6,3), weights summing to 1/2)."""
    a, b = 0.445948490915965, 0.091576213509771
    pts = np.array([[a, a, 1 - 2 * a], [a, 1 - 2 * a, a], [1 - 2 * a, a, a],
                    [b, b, 1 - 2 * b], [b, 1 - 2 * b, b], [1 - 2 * b, b, b]])
    w = np.array([0.223381589678011] * 3 + [0.109951743655322] * 3)
    return pts, w / w.sum() / 2.0


def _quadratic_shape(L, edges):
    """Values (Q,n) and barycentric derivatives dN/dL (Q,n,nc) of quadratic Lagrange functions."""
    nc = L.shape[1]
    Q = len(L)
    N = np.concatenate([L * (2 * L - 1), 4 * L[:, edges[:, 0]] * L[:, edges[:, 1]]], axis=1)
    dL = np.zeros((Q, nc + len(edges), nc))
    dL[:, np.arange(nc), np.arange(nc)] = 4 * L - 1
    k = nc + np.arange(len(edges))
    dL[:, k, edges[:, 0]] = 4 * L[:, edges[:, 1]]
    dL[:, k, edges[:, 1]] = 4 * L[:, edges[:, 0]]
    return N, dL


def tet10_shape(L):
    """N (Q,10) and dN/dξ (Q,10,3) at barycentric points L (Q,4); ξ = (L1, L2, L3)."""
    N, dL = _quadratic_shape(np.asarray(L, dtype=np.float64), TET10_EDGES)
    return N, dL[:, :, 1:] - dL[:, :, :1]


def tri6_shape(L):
    """N (Q,6) and dN/dξ (Q,6,2) at barycentric points L (Q,3); ξ = (L1, L2)."""
    N, dL = _quadratic_shape(np.asarray(L, dtype=np.float64), TRI6_EDGES)
    return N, dL[:, :, 1:] - dL[:, :, :1]


def curved_elements(nodes, tets, rtol=1e-9):
    """(M,) bool: element has an edge node off its edge midpoint by more than rtol·edge length."""
    x = nodes[tets]
    mid = 0.5 * (x[:, TET10_EDGES[:, 0]] + x[:, TET10_EDGES[:, 1]])
    length = np.linalg.norm(x[:, TET10_EDGES[:, 0]] - x[:, TET10_EDGES[:, 1]], axis=2)
    off = np.linalg.norm(x[:, 4:] - mid, axis=2)
    return np.any(off > rtol * length, axis=1)


def shape_gradients(X, dNref):
    """Physical shape gradients G (C,Q,10,3) and det J (C,Q) for element coords X (C,10,3)."""
    J = np.einsum("cai,qaj->cqij", X, dNref)
    Jinv, det = inv3(J)
    G = np.einsum("qaj,cqjk->cqak", dNref, Jinv)
    return G, det


def inv3(J):
    """Inverse and determinant of (..., 3, 3) matrices by cofactors (vectorized, no LAPACK
    call per matrix). Singular matrices give inf/nan in the inverse and det 0."""
    a, b, c = J[..., 0, 0], J[..., 0, 1], J[..., 0, 2]
    d, e, f = J[..., 1, 0], J[..., 1, 1], J[..., 1, 2]
    g, h, i = J[..., 2, 0], J[..., 2, 1], J[..., 2, 2]
    co = np.empty_like(J)
    co[..., 0, 0] = e * i - f * h
    co[..., 0, 1] = c * h - b * i
    co[..., 0, 2] = b * f - c * e
    co[..., 1, 0] = f * g - d * i
    co[..., 1, 1] = a * i - c * g
    co[..., 1, 2] = c * d - a * f
    co[..., 2, 0] = d * h - e * g
    co[..., 2, 1] = b * g - a * h
    co[..., 2, 2] = a * e - b * d
    det = a * co[..., 0, 0] + b * co[..., 1, 0] + c * co[..., 2, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return co / det[..., None, None], det


def node_pairs():
    """(55, 2) local node pairs (a, b) with a <= b of a 10-node element."""
    return np.array([(a, b) for a in range(10) for b in range(a, 10)])
