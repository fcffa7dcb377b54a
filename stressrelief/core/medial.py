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

Steps 1-3 (samples, shrinking balls, separation angle) live in :mod:`medial_poles`, steps 4-5
(pruning, graph, skeleton) in :mod:`medial_graph`; this module merges poles into points and
answers queries on the axis.

Lengths are in mm (the units of ``vertices``); stresses in MPa.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from stressrelief.core import medial_graph, medial_poles
from stressrelief.core.errors import InputError

SEPARATION_ANGLE_DEG = 100.0  # default pruning angle; 90° box edges are pruned, slabs kept
EMPTY_TOLERANCE = 0.02  # a pole's ball may hold samples only this fraction inside its radius
GRAPH_MIN_ANGLE_DEG = 15.0  # poles below this angle are noise, not even used to connect pieces
REFINE_BUDGET = 2.0  # at most this many x n_samples extra samples in thin regions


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
    pts, nrm, area, src, corner_n, face_a = medial_poles.surface_samples(v, f, int(n_samples), seed)
    sign = -1.0 if interior else 1.0
    index = medial_poles.SampleIndex(pts, sign * nrm, area, seed=seed)
    # an interior ball fits in the bounding box, so its diameter is below the smallest extent
    r_init = 0.505 * float(np.ptp(v, axis=0).min()) if interior else 2.0 * diag
    centres, radii, q = medial_poles.shrinking_balls(index, index.directions, r_init)
    spacing = index.trees[0].query(pts, k=4, workers=-1)[0][:, 3]
    # thin walls the samples do not resolve (ball under THIN_SPACINGS spacings whose contact q
    # faces p at a wide angle: a plate, not a bump or a crease) get denser samples, then their
    # balls are redone
    cos_pq = np.einsum("ij,ij->i", index.directions, index.directions[np.maximum(q, 0)])
    thin = (q >= 0) & (radii < medial_poles.THIN_SPACINGS * spacing)
    thin &= cos_pq <= np.cos(np.radians(separation_angle_deg))
    extra_p, extra_n = medial_poles.refinement_samples(
        v, f, corner_n, face_a, src, radii, spacing, thin, REFINE_BUDGET * int(n_samples), seed
    )
    if len(extra_p):
        redo = np.r_[np.flatnonzero(thin), len(pts) + np.arange(len(extra_p))]
        pts, nrm = np.vstack([pts, extra_p]), np.vstack([nrm, extra_n])
        index = medial_poles.SampleIndex(pts, sign * nrm, area, seed=seed)
        c2, r2, q2 = medial_poles.shrinking_balls(index, index.directions, r_init, subset=redo)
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
    angle[valid] = medial_poles.contact_angle_deg(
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
        pairs, lengths = medial_graph.node_graph(points, radius)
        keep, bridges = medial_graph.topology_preserving_prune(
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
    bridges = medial_graph.bridge_pieces(points, radius, pairs)
    if len(bridges):
        pairs = np.vstack([pairs, bridges])
        gap = np.linalg.norm(points[bridges[:, 0]] - points[bridges[:, 1]], axis=1)
        lengths = np.r_[lengths, gap]
    edges, skel, skel_edges = medial_graph.curve_skeleton(points, radius, pairs, lengths)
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
    adjacency = medial_graph.symmetric_adjacency(axis.n_points, e, np.ones(len(e)))
    _, label = csgraph.connected_components(adjacency, directed=False)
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
