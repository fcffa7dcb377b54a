# SPDX-License-Identifier: LGPL-2.1-or-later
"""The medial axis's graph: topology-preserving pruning and the curve skeleton (paper §4.1).

Steps 4-5 of :func:`stressrelief.core.medial.medial_axis`:

- Pruned pieces that the full axis connects are reconnected along the shortest path through
  pruned nodes, so pruning removes branches but never cuts the axis; separate pieces closer than
  ``BRIDGE_FACTOR``·(r_i + r_j) are bridged.
- Nodes whose balls overlap strongly (distance < ``LINK_FACTOR``·min(r_i, r_j)) are neighbours.
  The curve skeleton is the Reeb graph of the geodesic distance (in units of the local radius,
  bands ``BAND_WIDTH`` wide) from an extremal root; loops shorter than ``MIN_CYCLE_BANDS`` bands
  and spurs shorter than ``MIN_SPUR_BANDS`` bands are noise and removed.

Lengths in mm.
"""

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

LINK_FACTOR = 1.0  # nodes i, j are neighbours when |c_i - c_j| < LINK_FACTOR * min(r_i, r_j)
BAND_WIDTH = 1.5  # Reeb band width in units of the local radius (must exceed LINK_FACTOR)
MIN_CYCLE_BANDS = 6  # skeleton loops with fewer bands are noise, not handles
MIN_SPUR_BANDS = 2  # skeleton leaf branches with fewer bands are noise
BRIDGE_FACTOR = 3.0  # a separate axis piece joins the main one when the gap < this x (r_i + r_j)
MIN_PIECE_NODES = 3  # kept pieces smaller than this are noise and are not reconnected


def topology_preserving_prune(points, radius, pairs, lengths, kept):
    """Nodes to keep and bridge edges (B,2): the ``kept`` nodes (separation angle large enough)
    plus the shortest paths through pruned nodes that reconnect pieces of ``kept`` which the
    full axis connects, as in a topology-preserving pruning (Liu et al. 2010).

    Where a thin neck meets a thick body the axis passes through a cone of small angles, and
    near a concave crease no sample yields poles at all; so, to reconnect pieces, a node also
    links to any node whose ball contains its centre (|c_i - c_j| < max(r_i, r_j)). Pieces of
    fewer than MIN_PIECE_NODES nodes are dropped first (noise, not structure).
    """
    n = len(points)
    none = np.zeros((0, 2), np.int64)
    if not kept.any() or n < 2:
        return kept, none
    kept = kept.copy()
    both = kept[pairs[:, 0]] & kept[pairs[:, 1]]
    _, piece = csgraph.connected_components(
        symmetric_adjacency(n, pairs[both], np.ones(int(both.sum()))), directed=False
    )
    size = np.bincount(piece[kept], minlength=n)
    big = size[piece] >= MIN_PIECE_NODES
    if (kept & big).any():
        kept &= big
    # containment links, only used to bridge pieces
    k = min(32, n)
    dist, idx = cKDTree(points).query(points, k=k)
    i = np.repeat(np.arange(n), k)
    j, d = idx.ravel(), dist.ravel()
    ok = (j > i) & (j < n)
    i, j, d = i[ok], j[ok], d[ok]
    contain = d < np.maximum(radius[i], radius[j])
    all_pairs = np.vstack([pairs, np.column_stack([i[contain], j[contain]])])
    all_len = np.r_[lengths, d[contain]]
    g = symmetric_adjacency(n, all_pairs, all_len + 1e-12)
    dist, pred, src = csgraph.dijkstra(
        g, directed=False, indices=np.flatnonzero(kept), min_only=True, return_predecessors=True
    )
    a, b = all_pairs[:, 0], all_pairs[:, 1]
    ok = (src[a] >= 0) & (src[b] >= 0)
    la = np.where(ok, piece[np.maximum(src[a], 0)], -1)
    lb = np.where(ok, piece[np.maximum(src[b], 0)], -1)
    cross = np.flatnonzero(ok & (la != lb))
    if not len(cross):
        return kept, none
    cost = dist[a[cross]] + all_len[cross] + dist[b[cross]]
    lo, hi = np.minimum(la[cross], lb[cross]), np.maximum(la[cross], lb[cross])
    order = np.lexsort((cost, hi, lo))
    key = np.column_stack([lo, hi])[order]
    _, first = np.unique(key, axis=0, return_index=True)
    best = order[first]
    mst = csgraph.minimum_spanning_tree(
        sparse.csr_matrix((cost[best] + 1e-12, (lo[best], hi[best])), shape=(n, n))
    ).tocoo()
    chosen_key = np.minimum(mst.row, mst.col) * n + np.maximum(mst.row, mst.col)
    chosen = cross[best[np.isin(lo[best] * n + hi[best], chosen_key)]]
    add = np.zeros(n, bool)
    bridges = [all_pairs[chosen]]
    walker = np.r_[a[chosen], b[chosen]]
    while len(walker):  # walk the shortest paths back to their sources, all at once
        add[walker] = True
        step = pred[walker]
        has = step >= 0
        bridges.append(np.column_stack([walker[has], step[has]]))
        walker = step[has]
    bridges = np.vstack(bridges)
    return kept | add, np.unique(np.sort(bridges, axis=1), axis=0)


def bridge_pieces(points, radius, pairs):
    """Extra edges (B,2) joining each piece of the graph to the largest piece, from its point
    nearest to it, when the two balls nearly meet (gap below BRIDGE_FACTOR x (r_i + r_j)).

    Tiny features (teeth, claw tips) give axis pieces whose link to the body passes through
    poles too noisy to keep; a walker must still be able to reach them."""
    n = len(points)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    n_comp, label = csgraph.connected_components(
        symmetric_adjacency(n, pairs, np.ones(len(pairs))), directed=False
    )
    if n_comp == 1:
        return np.zeros((0, 2), np.int64)
    main = np.argmax(np.bincount(label))
    in_main = np.flatnonzero(label == main)
    off = np.flatnonzero(label != main)
    dist, j = cKDTree(points[in_main]).query(points[off])
    j = in_main[j]
    order = np.lexsort((dist, label[off]))
    first = np.unique(label[off][order], return_index=True)[1]
    best = order[first]
    a, b, d = off[best], j[best], dist[best]
    ok = d < BRIDGE_FACTOR * (radius[a] + radius[b])
    return np.column_stack([a[ok], b[ok]])


def node_graph(points, radius):
    """Neighbour pairs (balls overlap strongly) with lengths in mm."""
    n = len(points)
    if n < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    tree = cKDTree(points)
    k = min(24, n)
    dist, idx = tree.query(points, k=k)
    i = np.repeat(np.arange(n), k)
    j = idx.ravel()
    d = dist.ravel()
    keep = (
        (j > i) & (j < n) & (d < LINK_FACTOR * np.minimum(radius[i], radius[np.minimum(j, n - 1)]))
    )
    return np.column_stack([i[keep], j[keep]]), d[keep]


def symmetric_adjacency(n, pairs, weights):
    """(n,n) sparse matrix with ``weights`` on both (i, j) and (j, i) of every pair (B,2)."""
    return sparse.csr_matrix(
        (
            np.r_[weights, weights],
            (np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]),
        ),
        shape=(n, n),
    )


def _geodesic_from_extremal_roots(n, pairs, w):
    """Distance (radius units) from an extremal root of each connected component."""
    g = symmetric_adjacency(n, pairs, w)
    n_comp, comp = csgraph.connected_components(g, directed=False)
    # double sweep: farthest node from an arbitrary node of each component becomes the root
    first = np.unique(comp, return_index=True)[1]
    d0 = csgraph.dijkstra(g, directed=False, indices=first, min_only=True)
    order = np.lexsort((-d0, comp))
    far = order[np.unique(comp[order], return_index=True)[1]]
    return csgraph.dijkstra(g, directed=False, indices=far, min_only=True)


def curve_skeleton(points, radius, pairs, lengths):
    """Reeb graph of the geodesic distance; returns (edges, skeleton_node, skeleton_edges)."""
    n = len(points)
    if not len(pairs):
        return np.zeros((0, 2), np.int64), np.arange(n), np.zeros((0, 2), np.int64)
    w = lengths / np.minimum(radius[pairs[:, 0]], radius[pairs[:, 1]]) + 1e-12
    geo = _geodesic_from_extremal_roots(n, pairs, w)
    band = np.floor(geo / BAND_WIDTH).astype(np.int64)
    same = band[pairs[:, 0]] == band[pairs[:, 1]]
    intra = pairs[same]
    within = symmetric_adjacency(n, intra, np.ones(len(intra)))
    _, skel = csgraph.connected_components(within, directed=False)
    # spanning tree inside each skeleton node (weights: lengths in mm)
    weighted = symmetric_adjacency(n, intra, lengths[same] + 1e-12)
    mst = csgraph.minimum_spanning_tree(weighted).tocoo()
    tree_edges = np.column_stack([mst.row, mst.col])
    # one connector (the shortest) per pair of touching skeleton nodes
    inter = pairs[~same]
    inter_len = lengths[~same]
    a, b = skel[inter[:, 0]], skel[inter[:, 1]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    order = np.lexsort((inter_len, hi, lo))
    key = np.column_stack([lo, hi])[order]
    _, first = np.unique(key, axis=0, return_index=True)
    link = key[first]
    connector = inter[order][first]
    link, connector = _prune_skeleton(skel.max() + 1, link, connector)
    edges = np.vstack([tree_edges, connector]).astype(np.int64)
    skel, link = _merge_spurs(skel, link)
    return edges, skel, link.astype(np.int64)


def _merge_spurs(skel, link):
    """Merge skeleton leaves hanging off a junction into it (spurs shorter than
    MIN_SPUR_BANDS bands are noise, e.g. the corner of a band), then renumber the nodes."""
    n_skel = int(skel.max()) + 1
    label = np.arange(n_skel)
    for _ in range(MIN_SPUR_BANDS - 1):  # one round per band of spur length
        if not len(link):
            break
        deg = np.bincount(link.ravel(), minlength=n_skel)
        a, b = link[:, 0], link[:, 1]
        leaf_a = (deg[a] == 1) & (deg[b] >= 3)
        leaf_b = (deg[b] == 1) & (deg[a] >= 3)
        merge = leaf_a | leaf_b
        src = np.where(leaf_a, a, b)[merge]
        dst = np.where(leaf_a, b, a)[merge]
        label[src] = dst
        label = label[label]  # follow chains of merges
        link = link[~merge]
    new_skel = label[skel]
    uniq, new_skel = np.unique(new_skel, return_inverse=True)
    remap = np.full(n_skel, -1)
    remap[uniq] = np.arange(len(uniq))
    link = remap[label[link]] if len(link) else link
    return new_skel.ravel(), link.reshape(-1, 2)


def _prune_skeleton(n_skel, link, connector):
    """Drop short skeleton loops (noise) keeping connectivity; loop over few candidate loops."""
    if not len(link):
        return link, connector
    tree = csgraph.minimum_spanning_tree(
        symmetric_adjacency(n_skel, link, 1.0 + np.arange(len(link)) * 1e-9)
    ).tocoo()
    tree_key = np.minimum(tree.row, tree.col) * n_skel + np.maximum(tree.row, tree.col)
    is_tree = np.isin(link[:, 0] * n_skel + link[:, 1], tree_key)
    keep = is_tree.copy()
    cand = np.flatnonzero(~is_tree)
    if len(cand):
        # closing edge of a short loop: the other path between its ends is short
        current = symmetric_adjacency(n_skel, link[keep], np.ones(int(keep.sum())))
        for c in cand[:1000]:
            u, v = link[c]
            d = csgraph.dijkstra(current, directed=False, indices=u, limit=MIN_CYCLE_BANDS)[v]
            if not np.isfinite(d) or d >= MIN_CYCLE_BANDS - 1:
                keep[c] = True
                current = symmetric_adjacency(n_skel, link[keep], np.ones(int(keep.sum())))
    return link[keep], connector[keep]
