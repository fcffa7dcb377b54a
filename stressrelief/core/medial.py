# SPDX-License-Identifier: LGPL-2.1-or-later
"""Approximate interior / exterior medial axis of a closed triangle mesh (paper §4.1).

The paper builds the medial axis from Voronoi poles of dense surface samples (Dey and Zhao 2003)
and prunes it with a separation-angle criterion (Liu et al. 2010). We compute the same poles with
the *shrinking-ball* method (Ma et al. 2012), which is cheaper than a 3D Voronoi diagram and needs
no ragged Voronoi cells:

1. Samples: every smooth mesh vertex plus ``n_samples`` area-weighted random surface points
   (seeded), with crease-aware normals (faces meeting at a dihedral angle above ``CREASE_DEG``
   keep their own normal, so box faces stay exactly flat while tessellated curved surfaces get
   interpolated smooth normals).
2. Shrinking ball: for sample p with inward normal n (outward for the exterior axis) start with a
   big ball c = p + r·n and repeat r ← |p − q|² / (2 n·(q − p)) with q the sample nearest to c,
   until no sample lies inside the ball. The centre c is the medial point (the pole of p) and r
   its medial radius = local half-thickness in mm. All samples iterate together (vectorized);
   big balls are tested against a sparser subset of the samples (:class:`SampleIndex`).
3. Separation angle (Liu et al. 2010 style): the largest angle between the normals of the
   ball's contact samples. Poles below ``separation_angle_deg`` are pruned: small surface bumps
   give poles with small angles, so a larger angle prunes more and keeps only bigger detail;
   90° box edges are pruned by the default 100°, slabs and tubes (≈180°) are kept.
   Points: poles are merged into nodes by an adaptive voxel grid whose cell is 1/4–1/2 of the
   local radius (the radius of a node is re-measured as its distance to the nearest sample).
4. Topology-preserving pruning: pieces of the kept axis that the full axis connects are
   reconnected along the shortest path through pruned nodes (e.g. the cone of small angles
   where a thin neck joins a thick body), so pruning removes branches but never cuts the axis.
5. Graph: nodes whose balls overlap strongly (distance < ``LINK_FACTOR``·min(r_i, r_j)) are
   neighbours. To get a walkable curve skeleton with the right loops we build the Reeb graph of
   the geodesic distance (in units of the local radius) from an extremal root: nodes in a band of
   that distance that are connected form one skeleton node; bands that touch are linked. The
   returned ``edges`` are a spanning tree inside every skeleton node plus one edge per skeleton
   link, so cycles of ``edges`` are exactly the skeleton's loops (a torus gives one loop).
   Skeleton loops shorter than ``MIN_CYCLE_BANDS`` bands and skeleton spurs shorter than
   ``MIN_SPUR_BANDS`` bands are noise and are removed. A junction is a point whose skeleton node
   has more than two skeleton neighbours: where the pruned axis branches. A junction skeleton
   node is a whole band piece, so all its points are flagged.

Limitations: features thinner than the local sample spacing are not resolved (raise
``n_samples``); a medial sheet (a plate) is walkable but its skeleton is a chain of bands across
it, not a surface.

Lengths are in mm (the units of ``vertices``); stresses in MPa.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from stressrelief.core.errors import InputError
from stressrelief.core.triangle_mesh import face_geometry

CREASE_DEG = 40.0  # dihedral angle above which face normals are not averaged (sharp edge)
SEPARATION_ANGLE_DEG = 100.0  # default pruning angle; 90° box edges are pruned, slabs kept
LINK_FACTOR = 1.0  # nodes i, j are neighbours when |c_i - c_j| < LINK_FACTOR * min(r_i, r_j)
BAND_WIDTH = 1.5  # Reeb band width in units of the local radius (must exceed LINK_FACTOR)
MIN_CYCLE_BANDS = 6  # skeleton loops with fewer bands are noise, not handles
MIN_SPUR_BANDS = 2  # skeleton leaf branches with fewer bands are noise
MAX_ITERATIONS = 40  # shrinking-ball iterations (converges in ~10-20)
SUBSET_SPACING = 0.25  # a ball of radius r is tested against samples spaced <= this * r
SEARCH_EPS = 0.01  # approximate kd-tree search: balls are empty to within 1 % of their radius
EMPTY_TOLERANCE = 0.02  # a pole's ball may hold samples only this fraction inside its radius
DENOISE_DEG = 25.0  # shrinking-ball steps to contacts closer than this angle are refused
GRAPH_MIN_ANGLE_DEG = 15.0  # poles below this angle are noise, not even used to connect pieces
THIN_SPACINGS = 4.0  # a ball thinner than this many sample spacings is refined locally
REFINE_BUDGET = 2.0  # at most this many x n_samples extra samples in thin regions
BRIDGE_FACTOR = 3.0  # a separate axis piece joins the main one when the gap < this x (r_i + r_j)
MIN_PIECE_NODES = 3  # kept pieces smaller than this are noise and are not reconnected


@dataclass
class MedialAxis:
    """Pruned medial axis as points with radii and a walkable graph (paper §4.1)."""

    points: np.ndarray  # (P,3) mm medial points (shrinking-ball poles, pruned, merged)
    radius: np.ndarray  # (P,) mm distance to the surface = local half-thickness
    edges: np.ndarray  # (E,2) int graph edges between medial points (walkable)
    interior: bool
    surface_nearest: np.ndarray  # (V,) int medial point touching each surface vertex (-1: none)
    stress_mpa: np.ndarray | None = None  # (P,) max von Mises of the nearest tets, or None
    skeleton_node: np.ndarray = field(default=None, repr=False)  # (P,) curve-skeleton node id
    skeleton_edges: np.ndarray = field(default=None, repr=False)  # (S,2) curve-skeleton links
    separation_angle_deg: float = SEPARATION_ANGLE_DEG

    def __post_init__(self):
        p = len(self.points)
        if self.skeleton_node is None:
            self.skeleton_node = np.arange(p, dtype=np.int64)
        if self.skeleton_edges is None:
            self.skeleton_edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)

    @property
    def n_points(self):
        return len(self.points)

    @property
    def degree(self):
        """(P,) number of graph neighbours of each medial point."""
        return np.bincount(self.edges.ravel(), minlength=self.n_points)

    @property
    def junctions(self):
        """(P,) bool: the axis branches here (skeleton degree > 2 after pruning)."""
        n_skel = int(self.skeleton_node.max()) + 1 if self.n_points else 0
        skel_degree = np.bincount(self.skeleton_edges.ravel(), minlength=n_skel)
        return skel_degree[self.skeleton_node] > 2 if self.n_points else np.zeros(0, bool)

    def adjacency(self):
        """Symmetric (P,P) sparse adjacency matrix of ``edges``."""
        p = self.n_points
        e = self.edges
        data = np.ones(2 * len(e))
        return sparse.csr_matrix(
            (data, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(p, p)
        )

    def neighbors(self, i):
        """Indices of the graph neighbours of medial point ``i``."""
        e = self.edges
        return np.unique(np.r_[e[e[:, 0] == i, 1], e[e[:, 1] == i, 0]])

    def cycle_rank(self):
        """First Betti number of the graph: E - V + (number of connected components)."""
        n_comp = csgraph.connected_components(self.adjacency(), directed=False)[0]
        return len(self.edges) - self.n_points + n_comp


# ----------------------------------------------------------------------------------------------
# input and surface samples


def _check_mesh(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
        raise InputError("Medial axis needs (N,3) finite vertex coordinates in mm, N >= 4.")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4 or not np.issubdtype(f.dtype, np.integer):
        raise InputError("Medial axis needs (M,3) integer triangle indices, M >= 4.")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError("Medial axis: a face index is out of range; validate the mesh first.")
    return v, f.astype(np.int64)


def _corner_normals(v, f, face_n, crease_deg=CREASE_DEG):
    """Crease-aware normals at each face corner (M,3,3) and a smooth-vertex flag (V,).

    The normal at corner (f, v) is the angle-weighted mean (independent of how a quad strip is
    split into triangles) of the normals of the faces around v that make an angle below
    ``crease_deg`` with face f (vectorized over all vertex-face pairs).
    """
    tri = v[f]
    e1 = np.roll(tri, -1, axis=1) - tri
    e2 = np.roll(tri, 1, axis=1) - tri
    cos_corner = np.einsum("ijk,ijk->ij", e1, e2) / np.maximum(
        np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2), 1e-300
    )
    corner_angle = np.arccos(np.clip(cos_corner, -1.0, 1.0)).ravel()
    n_v = len(v)
    inc_v = f.ravel()
    inc_f = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(inc_v, kind="stable")
    sv, sf = inc_v[order], inc_f[order]
    counts = np.bincount(sv, minlength=n_v)
    starts = np.cumsum(counts) - counts
    deg = counts[sv]
    pair_a = np.repeat(np.arange(len(sv)), deg)
    offs = np.arange(len(pair_a)) - np.repeat(np.cumsum(deg) - deg, deg)
    pair_b = starts[sv[pair_a]] + offs
    fa, fb = sf[pair_a], sf[pair_b]
    cosang = np.einsum("ij,ij->i", face_n[fa], face_n[fb])
    cos_crease = np.cos(np.radians(crease_deg))
    w = (cosang >= cos_crease) * corner_angle[order[pair_b]]
    acc = np.stack(
        [np.bincount(pair_a, w * face_n[fb, k], minlength=len(sv)) for k in range(3)], axis=1
    )
    acc /= np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]
    corner = np.empty_like(acc)
    corner[order] = acc
    sharp = np.zeros(n_v, bool)
    sharp[sv[pair_a[cosang < cos_crease]]] = True
    return corner.reshape(-1, 3, 3), ~sharp


def _points_on_faces(v, f, corner_n, fid, rng):
    """Uniform random points on faces ``fid`` (one each) with interpolated corner normals."""
    u, w = rng.random(len(fid)), rng.random(len(fid))
    su = np.sqrt(u)
    bary = np.stack([1 - su, su * (1 - w), su * w], axis=1)
    pts = np.einsum("ij,ijk->ik", bary, v[f[fid]])
    nrm = np.einsum("ij,ijk->ik", bary, corner_n[fid])
    return pts, nrm / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]


def _surface_samples(v, f, n_samples, seed):
    """Smooth vertices + area-weighted random points, with unit outward normals.

    Returns (points (S,3), normals (S,3), area mm², source face (S,) or -1 for a vertex sample,
    corner normals (M,3,3), face areas (M,)).
    """
    _, face_n, face_a = face_geometry(v, f)
    corner_n, smooth = _corner_normals(v, f, face_n)
    rng = np.random.default_rng(seed)
    total = face_a.sum()
    if total <= 0:
        raise InputError("Medial axis: the mesh has zero surface area.")
    fid = rng.choice(len(f), size=int(n_samples), p=face_a / total)
    pts, nrm = _points_on_faces(v, f, corner_n, fid, rng)
    # vertex samples with the vertex normal (mean of the corner normals: all equal when smooth)
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], corner_n[:, k] * face_a[:, None])
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    keep_v = smooth & used & (np.linalg.norm(vn, axis=1) > 0)
    pts = np.vstack([v[keep_v], pts])
    nrm = np.vstack([vn[keep_v], nrm])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    # a face of each vertex sample (to refine around it)
    vertex_face = np.zeros(len(v), dtype=np.int64)
    vertex_face[f.ravel()] = np.repeat(np.arange(len(f)), 3)
    src = np.r_[vertex_face[keep_v], fid]
    # drop coincident samples (they would give zero-radius balls)
    scale = np.ptp(v, axis=0).max()
    _, first = np.unique(np.round(pts / (scale * 1e-9)), axis=0, return_index=True)
    first.sort()
    return pts[first], nrm[first], total, src[first], corner_n, face_a


def _refinement_samples(v, f, corner_n, face_a, src, radii, spacing, thin, budget, seed):
    """Extra samples on the faces under the ``thin`` balls, dense enough for a spacing of about
    r / THIN_SPACINGS there."""
    if not thin.any() or budget <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    target = np.full(len(f), np.inf)  # wanted spacing per face, mm
    np.minimum.at(target, src[thin], np.maximum(radii[thin], 0.25 * spacing[thin]) / THIN_SPACINGS)
    # spread to the faces sharing a vertex, so the whole thin region is refined
    per_vertex = np.full(len(v), np.inf)
    for k in range(3):
        np.minimum.at(per_vertex, f[:, k], target)
    target = per_vertex[f].min(axis=1)
    faces = np.flatnonzero(np.isfinite(target))
    want = face_a[faces] / target[faces] ** 2
    if want.sum() > budget:
        want *= budget / want.sum()
    rng = np.random.default_rng(seed + 1)
    count = np.floor(want + rng.random(len(want))).astype(np.int64)
    return _points_on_faces(v, f, corner_n, np.repeat(faces, count), rng)


# ----------------------------------------------------------------------------------------------
# shrinking balls (Ma et al. 2012)


class SampleIndex:
    """Surface samples with kd-trees over nested random subsets (each 1/4 of the previous).

    A large ball is tested against a subset whose spacing is at most ``SUBSET_SPACING``·r: a
    surface that enters the ball by more than ~1 % of r is still hit by subset samples, and the
    search stays small. Testing a big ball against all samples is the kd-tree worst case (a deep
    centre is nearly equidistant to every sample on a whole shell). Limitation: a surface detail
    thinner than that spacing that pokes deep into a large ball can be missed.
    """

    def __init__(self, points, directions, area_mm2, seed=0):
        self.points = points
        self.directions = directions
        n = len(points)
        self.perm = np.random.default_rng(seed).permutation(n)
        self.spacing0 = np.sqrt(area_mm2 / max(n, 1))  # mean sample spacing, mm
        self.trees, self.sizes = [], []
        size = n
        while True:
            self.sizes.append(size)
            self.trees.append(cKDTree(points[self.perm[:size]]))
            if size < 256:
                break
            size //= 4

    def level_for(self, radii):
        """Coarsest subset level whose spacing is at most SUBSET_SPACING * radius."""
        ratio = np.maximum(radii, 1e-300) * SUBSET_SPACING / self.spacing0
        level = np.floor(np.log2(np.maximum(ratio, 1.0))).astype(np.int64)
        return np.clip(level, 0, len(self.trees) - 1)

    def query(self, centres, radii, k, bound_factor, self_idx=None):
        """k nearest samples (global indices; -1 / inf when none) within bound_factor·radius,
        skipping ``self_idx``; each centre is searched in the subset chosen by its radius."""
        m = len(centres)
        kk = k + (self_idx is not None)
        out_d = np.full((m, kk), np.inf)
        out_i = np.full((m, kk), -1, dtype=np.int64)
        level = self.level_for(radii)
        rbin = np.floor(np.log(np.maximum(radii, 1e-300)) / np.log(1.25)).astype(np.int64)
        groups = np.unique(np.column_stack([level, rbin]), axis=0) if m else np.zeros((0, 2))
        for lev, rb in groups:  # loop over (subset level, radius bin) groups, not over samples
            sel = np.flatnonzero((level == lev) & (rbin == rb))
            tree = self.trees[lev]
            kq = min(kk, tree.n)
            bound = radii[sel].max() * bound_factor * (1.0 + 1e-9)
            dist, idx = tree.query(
                centres[sel], k=kq, eps=SEARCH_EPS, distance_upper_bound=bound, workers=-1
            )
            dist, idx = dist.reshape(len(sel), kq), idx.reshape(len(sel), kq)
            found = idx < tree.n
            gidx = np.where(found, self.perm[np.minimum(idx, tree.n - 1)], -1)
            out_d[sel, :kq] = np.where(found, dist, np.inf)
            out_i[sel, :kq] = gidx
        if self_idx is not None:
            # drop self (if found) and keep the first k of the others
            is_self = out_i == np.asarray(self_idx)[:, None]
            out_d = np.where(is_self, np.inf, out_d)
            order = np.argsort(out_d, axis=1, kind="stable")[:, :k]
            rows = np.arange(m)[:, None]
            out_d, out_i = out_d[rows, order], out_i[rows, order]
            out_i = np.where(np.isfinite(out_d), out_i, -1)
        return out_d, out_i


def shrinking_balls(
    index, directions, r_init, max_iterations=MAX_ITERATIONS, denoise_deg=DENOISE_DEG,
    subset=None,
):
    """Largest empty ball touching each sample p on the side of ``directions`` (unit).

    Each step moves to r = |p − q|² / (2 n·(q − p)) with q the nearest sample inside the ball;
    r only decreases. A step whose new contact q would make a separation angle below
    ``denoise_deg`` is refused and the previous ball kept (Ma et al. 2012 denoising): such a q
    is a neighbour of p that lies in the ball only because a flat facet carries an interpolated
    normal. ``index`` is a :class:`SampleIndex` of the samples.
    Returns centres (S,3) mm, radii (S,) mm, and the index of the second contact sample q (S,)
    (-1 when the ball never met another sample, i.e. it is unbounded up to ``r_init``);
    only for the samples ``subset`` (indices) when given.
    """
    points = index.points
    if subset is not None:
        points = points[subset]
        directions = directions[subset]
    n = len(points)
    self_global = np.arange(n) if subset is None else np.asarray(subset)
    cos_denoise = np.cos(np.radians(denoise_deg))
    r = np.full(n, float(r_init))
    q = np.full(n, -1, dtype=np.int64)
    tol = 1e-9 * r_init
    active = np.arange(n)
    for _ in range(max_iterations):
        if not len(active):
            break
        p, d = points[active], directions[active]
        c = p + r[active, None] * d
        qd, qi = index.query(c, r[active], 1, 1.0, self_idx=self_global[active])
        qd, qi = qd[:, 0], qi[:, 0]
        inside = (qi >= 0) & (qd < r[active] - tol)
        qi = np.maximum(qi, 0)
        pq = index.points[qi] - p
        dot = np.einsum("ij,ij->i", d, pq)
        pq2 = np.einsum("ij,ij->i", pq, pq)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_new = pq2 / (2.0 * dot)
            # angle at the new centre between p and q: cos = 1 - |pq|^2 / (2 r^2)
            cos_sep = 1.0 - pq2 / (2.0 * r_new**2)
        ok = inside & (dot > 0) & np.isfinite(r_new)
        ok &= (cos_sep <= cos_denoise) | (q[active] < 0)
        r_new = np.where(ok, np.minimum(r_new, r[active]), r[active])
        progressed = ok & (r_new < r[active] * (1 - 1e-9))
        r[active] = r_new
        q[active[ok]] = qi[ok]
        active = active[progressed]
    return points + r[:, None] * directions, r, q


def contact_angle_deg(centres, radii, p_dir, index, directions, k=16, band=0.03):
    """Separation angle (degrees) of each medial ball: the largest angle ∠(p, c, s) over its
    contact samples s, measured between the sample normals (for a tangent contact c - s is along
    the inward normal of s, and the normals carry no sampling offset). A contact lies within
    ``band``·r of the sphere and its tangent plane is within ``band``·r of touching it,
    ``(c - s)·n_in(s) ≈ r``, as for a true tangent contact.

    A ball inside a round tube touches a whole ring of samples, so one contact q alone would give
    an arbitrary angle; the largest over the contacts is the angle Liu et al. (2010) prune with.
    The tangent-plane test rejects samples where an under-sampled ball pokes through the surface
    (it would make the 90° edge sheets of a box look like wide-angle medial sheets).
    """
    dist, idx = index.query(centres, radii, k, 1.0 + band)
    safe = np.maximum(idx, 0)
    cs = centres[:, None, :] - index.points[safe]
    plane = np.einsum("ijk,ijk->ij", cs, directions[safe])  # distance to the tangent plane
    contact = (idx >= 0) & (dist <= radii[:, None] * (1.0 + band))
    contact &= plane >= radii[:, None] * (1.0 - band)
    cos = np.where(contact, np.einsum("ik,ijk->ij", p_dir, directions[safe]), 1.0).min(axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ----------------------------------------------------------------------------------------------
# nodes and graph


def _merge_poles(centres, radii, r_floor, group):
    """Adaptive voxel merge: cell = 1/4..1/2 of the local radius; poles of different ``group``
    (int) never merge. Returns the node of each pole."""
    level = np.floor(np.log2(np.maximum(radii, r_floor) / r_floor)).astype(np.int64)
    cell = 0.5 * r_floor * 2.0**level
    keys = np.column_stack([group, level, np.floor(centres / cell[:, None]).astype(np.int64)])
    _, node = np.unique(keys, axis=0, return_inverse=True)
    return node.ravel()


def _topology_preserving_prune(points, radius, pairs, lengths, kept):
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
        _sym(n, pairs[both], np.ones(int(both.sum()))), directed=False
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
    g = _sym(n, all_pairs, all_len + 1e-12)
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


def _bridge_pieces(points, radius, pairs):
    """Extra edges (B,2) joining each piece of the graph to the largest piece, from its point
    nearest to it, when the two balls nearly meet (gap below BRIDGE_FACTOR x (r_i + r_j)).

    Tiny features (teeth, claw tips) give axis pieces whose link to the body passes through
    poles too noisy to keep; a walker must still be able to reach them."""
    n = len(points)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    n_comp, label = csgraph.connected_components(
        _sym(n, pairs, np.ones(len(pairs))), directed=False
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


def _node_graph(points, radius):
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


def _sym(n, pairs, weights):
    return sparse.csr_matrix(
        (
            np.r_[weights, weights],
            (np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]),
        ),
        shape=(n, n),
    )


def _geodesic_from_extremal_roots(n, pairs, w):
    """Distance (radius units) from an extremal root of each connected component."""
    g = _sym(n, pairs, w)
    n_comp, comp = csgraph.connected_components(g, directed=False)
    # double sweep: farthest node from an arbitrary node of each component becomes the root
    first = np.unique(comp, return_index=True)[1]
    d0 = csgraph.dijkstra(g, directed=False, indices=first, min_only=True)
    order = np.lexsort((-d0, comp))
    far = order[np.unique(comp[order], return_index=True)[1]]
    return csgraph.dijkstra(g, directed=False, indices=far, min_only=True)


def _skeleton(points, radius, pairs, lengths):
    """Reeb graph of the geodesic distance; returns (edges, skeleton_node, skeleton_edges)."""
    n = len(points)
    if not len(pairs):
        return np.zeros((0, 2), np.int64), np.arange(n), np.zeros((0, 2), np.int64)
    w = lengths / np.minimum(radius[pairs[:, 0]], radius[pairs[:, 1]]) + 1e-12
    geo = _geodesic_from_extremal_roots(n, pairs, w)
    band = np.floor(geo / BAND_WIDTH).astype(np.int64)
    same = band[pairs[:, 0]] == band[pairs[:, 1]]
    intra = pairs[same]
    _, skel = csgraph.connected_components(_sym(n, intra, np.ones(len(intra))), directed=False)
    # spanning tree inside each skeleton node (weights: lengths in mm)
    mst = csgraph.minimum_spanning_tree(_sym(n, intra, lengths[same] + 1e-12)).tocoo()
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
        _sym(n_skel, link, 1.0 + np.arange(len(link)) * 1e-9)
    ).tocoo()
    tree_key = np.minimum(tree.row, tree.col) * n_skel + np.maximum(tree.row, tree.col)
    is_tree = np.isin(link[:, 0] * n_skel + link[:, 1], tree_key)
    keep = is_tree.copy()
    cand = np.flatnonzero(~is_tree)
    if len(cand):
        # closing edge of a short loop: the other path between its ends is short
        current = _sym(n_skel, link[keep], np.ones(int(keep.sum())))
        for c in cand[:1000]:
            u, v = link[c]
            d = csgraph.dijkstra(current, directed=False, indices=u, limit=MIN_CYCLE_BANDS)[v]
            if not np.isfinite(d) or d >= MIN_CYCLE_BANDS - 1:
                keep[c] = True
                current = _sym(n_skel, link[keep], np.ones(int(keep.sum())))
    return link[keep], connector[keep]


# ----------------------------------------------------------------------------------------------
# public API


def medial_axis(
    vertices,
    faces,
    interior=True,
    n_samples=20000,
    separation_angle_deg=SEPARATION_ANGLE_DEG,
    seed=0,
):
    """Interior (or exterior) medial axis of a closed, outward-oriented mesh (paper §4.1).

    vertices (N,3) mm, faces (M,3). ``n_samples`` random surface samples are added to the smooth
    vertices (seeded by ``seed``). Poles whose separation angle is below
    ``separation_angle_deg`` are pruned: the larger the angle, the less surface detail is kept.
    The exterior axis is limited to balls of radius below twice the bounding-box diagonal.
    """
    v, f = _check_mesh(vertices, faces)
    if not 0.0 < float(separation_angle_deg) < 180.0:
        raise InputError("separation_angle_deg must be between 0 and 180 degrees.")
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    pts, nrm, area, src, corner_n, face_a = _surface_samples(v, f, int(n_samples), seed)
    sign = -1.0 if interior else 1.0
    index = SampleIndex(pts, sign * nrm, area, seed=seed)
    # an interior ball fits in the bounding box, so its diameter is below the smallest extent
    r_init = 0.505 * float(np.ptp(v, axis=0).min()) if interior else 2.0 * diag
    centres, radii, q = shrinking_balls(index, index.directions, r_init)
    spacing = index.trees[0].query(pts, k=4, workers=-1)[0][:, 3]
    # thin walls the samples do not resolve (ball under THIN_SPACINGS spacings whose contact q
    # faces p at a wide angle: a plate, not a bump or a crease) get denser samples, then their
    # balls are redone
    cos_pq = np.einsum("ij,ij->i", index.directions, index.directions[np.maximum(q, 0)])
    thin = (q >= 0) & (radii < THIN_SPACINGS * spacing)
    thin &= cos_pq <= np.cos(np.radians(separation_angle_deg))
    extra_p, extra_n = _refinement_samples(
        v, f, corner_n, face_a, src, radii, spacing, thin, REFINE_BUDGET * int(n_samples), seed
    )
    if len(extra_p):
        redo = np.r_[np.flatnonzero(thin), len(pts) + np.arange(len(extra_p))]
        pts, nrm = np.vstack([pts, extra_p]), np.vstack([nrm, extra_n])
        index = SampleIndex(pts, sign * nrm, area, seed=seed)
        c2, r2, q2 = shrinking_balls(index, index.directions, r_init, subset=redo)
        centres = np.vstack([centres, np.zeros((len(extra_p), 3))])
        radii, q = np.r_[radii, np.zeros(len(extra_p))], np.r_[q, np.full(len(extra_p), -1)]
        centres[redo], radii[redo], q[redo] = c2, r2, q2
        spacing = index.trees[0].query(pts, k=4, workers=-1)[0][:, 3]
    direction = index.directions
    valid = (q >= 0) & (radii > 1e-6 * diag) & (radii < r_init * (1 - 1e-6))
    # balls smaller than the local sample spacing are not resolved by the samples; balls that
    # still hold samples (a refused noisy step) are not empty: both give unreliable poles
    nearest = index.query(centres, radii, 1, 1.0)[0][:, 0]
    valid &= (radii >= spacing) & (nearest >= (1.0 - EMPTY_TOLERANCE) * radii)
    angle = np.zeros(len(pts))
    angle[valid] = contact_angle_deg(
        centres[valid], radii[valid], direction[valid], index, direction
    )
    # poles with a clear angle form the candidate graph; the pruning keeps those above the
    # separation angle plus what is needed to keep them connected (topology preserving)
    cand = np.flatnonzero(valid & (angle >= GRAPH_MIN_ANGLE_DEG))
    sample_node = np.full(len(pts), -1, dtype=np.int64)
    if len(cand):
        strong = (angle[cand] >= separation_angle_deg).astype(np.int64)
        pole_node = _merge_poles(centres[cand], radii[cand], 1e-3 * diag, strong)
        n_nodes = pole_node.max() + 1
        counts = np.bincount(pole_node, minlength=n_nodes)
        points = (
            np.stack(
                [np.bincount(pole_node, centres[cand, k], minlength=n_nodes) for k in range(3)], 1
            )
            / counts[:, None]
        )
        pole_r = np.bincount(pole_node, radii[cand], minlength=n_nodes) / counts
        radius = index.query(points, pole_r, 1, 2.0)[0][:, 0]
        radius = np.where(np.isfinite(radius), radius, pole_r)
        node_angle = np.zeros(n_nodes)
        np.maximum.at(node_angle, pole_node, angle[cand])
        pairs, lengths = _node_graph(points, radius)
        keep, bridges = _topology_preserving_prune(
            points, radius, pairs, lengths, node_angle >= separation_angle_deg
        )
        renumber = np.full(n_nodes, -1, dtype=np.int64)
        renumber[keep] = np.arange(int(keep.sum()))
        both = keep[pairs[:, 0]] & keep[pairs[:, 1]]
        bridge_len = np.linalg.norm(points[bridges[:, 0]] - points[bridges[:, 1]], axis=1)
        pairs = renumber[np.vstack([pairs[both], bridges])]
        lengths = np.r_[lengths[both], bridge_len]
        points, radius = points[keep], radius[keep]
        sample_node[cand] = renumber[pole_node]
    else:
        points, radius = np.zeros((0, 3)), np.zeros(0)
        pairs, lengths = np.zeros((0, 2), np.int64), np.zeros(0)
    bridges = _bridge_pieces(points, radius, pairs)
    if len(bridges):
        pairs = np.vstack([pairs, bridges])
        gap = np.linalg.norm(points[bridges[:, 0]] - points[bridges[:, 1]], axis=1)
        lengths = np.r_[lengths, gap]
    edges, skel, skel_edges = _skeleton(points, radius, pairs, lengths)
    nearest = _surface_nearest(v, points, radius, index, sample_node, interior)
    return MedialAxis(
        points=points,
        radius=radius,
        edges=edges,
        interior=bool(interior),
        surface_nearest=nearest,
        stress_mpa=None,
        skeleton_node=np.asarray(skel, dtype=np.int64),
        skeleton_edges=skel_edges,
        separation_angle_deg=float(separation_angle_deg),
    )


def _touching(points, radius, query, extra=None, k=8):
    """For each query point the medial point minimising |x - c| - r, and that gap (mm).

    Candidates: the k nearest centres, and the k nearest in power distance |x - c|² - r², found
    exactly as nearest neighbours of the lifted centres (c, sqrt(R² - r²)), R = max r. Without
    the second set a big ball touching x is missed behind many small centres nearer to x.
    """
    kk = min(k, len(points))
    _, near = cKDTree(points).query(query, k=kk)
    lift = np.sqrt(np.maximum(radius.max() ** 2 - radius**2, 0.0))
    _, power = cKDTree(np.column_stack([points, lift])).query(
        np.column_stack([query, np.zeros(len(query))]), k=kk
    )
    cand = [near.reshape(len(query), kk), power.reshape(len(query), kk)]
    if extra is not None:
        cand.append(extra)
    cand = np.hstack(cand)
    safe = np.maximum(cand, 0)
    gap = np.linalg.norm(query[:, None, :] - points[safe], axis=2) - radius[safe]
    gap[cand < 0] = np.inf
    best = np.argmin(gap, axis=1)
    rows = np.arange(len(query))
    return safe[rows, best], gap[rows, best]


def _surface_nearest(v, points, radius, sample_index, sample_node, interior):
    if not len(points):
        return np.full(len(v), -1, dtype=np.int64)
    _, near = sample_index.trees[0].query(v, k=4)
    near_samples = sample_index.perm[near]
    idx, gap = _touching(points, radius, v, extra=sample_node[near_samples])
    scale = np.ptp(v, axis=0).max()
    if interior:
        return idx.astype(np.int64)
    # a vertex far from every exterior ball (a convex part: its ball is unbounded) has none
    return np.where(gap <= 0.5 * radius[idx] + 1e-6 * scale, idx, -1).astype(np.int64)


def connected_within(axis, start, allowed):
    """(P,) bool: the medial points reachable from point ``start`` along graph edges through
    points where ``allowed`` (P,) bool is True (``start`` itself must be allowed).

    For the thin components of paper §4.2: ``allowed = 2 * axis.radius < t_t`` (and
    ``~axis.junctions`` to stop at the axis's branchings).
    """
    allowed = np.asarray(allowed, bool)
    if allowed.shape != (axis.n_points,):
        raise InputError("connected_within: allowed needs one boolean per medial point.")
    out = np.zeros(axis.n_points, bool)
    if not 0 <= int(start) < axis.n_points or not allowed[start]:
        return out
    e = axis.edges
    e = e[allowed[e[:, 0]] & allowed[e[:, 1]]]
    _, label = csgraph.connected_components(_sym(axis.n_points, e, np.ones(len(e))), directed=False)
    return allowed & (label == label[start])


def thickness_at(axis, points_mm):
    """Local thickness (mm) at points: 2·radius of the medial ball that best touches each point."""
    q = np.atleast_2d(np.asarray(points_mm, dtype=np.float64))
    if not axis.n_points:
        return np.full(len(q), np.nan)
    idx, _ = _touching(axis.points, axis.radius, q)
    return 2.0 * axis.radius[idx]


def attach_stress(axis, tet_centroids_mm, tet_von_mises_max_mpa, k=4):
    """Max von Mises stress (MPa) of the ``k`` tets nearest each interior medial point (§4.1)."""
    if not axis.interior:
        raise InputError("Stress is attached to the interior medial axis only.")
    cent = np.asarray(tet_centroids_mm, dtype=np.float64).reshape(-1, 3)
    vm = np.asarray(tet_von_mises_max_mpa, dtype=np.float64).ravel()
    if len(cent) != len(vm) or not len(cent):
        raise InputError("attach_stress needs one von Mises value (MPa) per tet centroid.")
    if not axis.n_points:
        return replace(axis, stress_mpa=np.zeros(0))
    kk = int(min(max(k, 1), len(cent)))
    _, idx = cKDTree(cent).query(axis.points, k=kk)
    stress = vm[idx.reshape(axis.n_points, kk)].max(axis=1)
    return replace(axis, stress_mpa=stress)
