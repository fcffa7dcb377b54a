# SPDX-License-Identifier: LGPL-2.1-or-later
"""The judged stress of a load case: a stress that converges under mesh refinement (issue 14).

Why not the raw peak. At a sharp re-entrant corner of the input, or at the rim of a rigid clamp,
the linear-elastic stress is singular (a 90-degree corner: σ ~ r^-0.46, Williams 1952), so the
largest Gauss-point stress grows without bound as the mesh is refined; the paper (§3.2.2) judges
that peak, and its verdict then depends on the mesh. Where the field is smooth, the peak
converges and is kept.

Method: the structural ("hot-spot") stress of the IIW recommendations for welded joints
(Hobbacher, *Recommendations for fatigue design of welded joints and components*, IIW
document XIII-2460-13, 2016, §2.2.3; Niemi, Fricke, Maddox, *Structural hot-spot stress
approach to fatigue analysis of welded components*, IIW doc. XIII-2236-08, 2018). The surface
stress is read at two reference distances from the singular line, proportional to the local
thickness t of the member (0.4 t and 1.0 t, the IIW "fine mesh" reference points), and
extrapolated linearly to the line: σ_hs = σ(d_a) + (σ(d_a) − σ(d_b))·d_a/(d_b − d_a), with d_a,
d_b the distances actually read (= 1.67 σ(0.4t) − 0.67 σ(1.0t) when they are exact). Both
readings lie outside the notch's singular zone, so σ_hs converges with the mesh; at the root of
a cantilever, where the section stress is linear along the member, it is the beam-theory stress
M·c/I of the root section. The notch itself is then reported as a stress raiser
(:class:`StressRaiser`): raw peak over judged stress, the corner's angle, and a proposed
fillet. Constants and where they are from:

- ``READ_NEAR_T = 0.4``, ``READ_FAR_T = 1.0``: IIW fine-mesh reference points (sources above).
- ``SHARP_EDGE_DEG = 30``: a concave boundary edge whose faces turn by more than 30 degrees is a
  corner; below it the re-entrant angle is < 210 degrees and the singularity is weak
  (eigenvalue > 0.8, Williams 1952). Our choice, not from a standard.
- ``FILLET_T = 0.2``: the proposed fillet radius is 0.2 t, where a stepped bar in bending has
  K_t ≈ 1.4-1.5 (Peterson's Stress Concentration Factors, shoulder-fillet charts; from memory,
  to be checked against the charts). ``PRINTER_MIN_RADIUS_MM = 0.2``: half a 0.4 mm FDM nozzle
  line, the smallest concave radius an FDM printer makes (from memory, typical slicer
  geometry); the proposal is never below it.

The reading distances come from the thickness of the member's *section*
(:meth:`BoundaryGeometry.section_thickness`: the local ball thickness collapses where a convex
edge meets the line, e.g. a square rod's corners at its root), of the thinner of the two members
the line joins (it carries the stress), and the readings are taken on that member only. A hot
spot is never above the notch's own recovered peak on the same mesh: the structural stress
leaves the notch out, it does not add to it.

Singular set S of a case: the sharp concave edges of the analysed surface, and the rim of every
clamped support (boundary nodes held fixed that share a boundary face with free ones). Floor
contact (a pressure) and soft fingers (springs) are not clamps. Where S is empty the judged
stress is the largest nodal (recovered) von Mises stress on the boundary.

Convergence indicator reported per case (one mesh cannot measure convergence itself): the
inter-element stress jump at the reading nodes (Zienkiewicz & Zhu 1987: the difference between
elements' own stresses at a node estimates the discretization error of the recovered stress),
as a fraction of the judged stress, and the resolution d_a/h (IIW asks h <= 0.4 t, d_a/h >= 1).

Units: mm, MPa.
"""

from dataclasses import dataclass

import numpy as np

READ_NEAR_T = 0.4
READ_FAR_T = 1.0
SHARP_EDGE_DEG = 30.0
FILLET_T = 0.2
PRINTER_MIN_RADIUS_MM = 0.2
#: a reading node lies on the member of thickness tt when its ball thickness is at most
#: MEMBER_T·tt (the ball never exceeds its member's thickness; the ball thickness is a noisy
#: estimate, hence the margin)
MEMBER_T = 1.5
MAX_HOT_SPOTS = 6  # candidate notch regions evaluated per case, strongest raw stress first


@dataclass
class StressRaiser:
    """A corner the printer cannot make as sharp as the input, at a judged hot spot (mm, MPa)."""

    location_mm: np.ndarray
    kind: str                 # "corner" (sharp concave edge) or "clamp" (rim of a rigid support)
    turn_deg: float           # how far the faces turn at the edge (0 for a clamp rim)
    raw_mpa: float            # the raw peak near it (mesh-dependent)
    judged_mpa: float         # the hot-spot stress
    thickness_mm: float
    fillet_mm: float          # proposed fillet radius

    def to_json(self):
        return {"location_mm": [float(x) for x in self.location_mm], "kind": self.kind,
                "turn_deg": float(self.turn_deg), "raw_mpa": float(self.raw_mpa),
                "judged_mpa": float(self.judged_mpa), "thickness_mm": float(self.thickness_mm),
                "proposed_fillet_mm": float(self.fillet_mm)}


@dataclass
class Judgement:
    """The judged stress of one scalar field (von Mises or layer stress) of one case."""

    raw_mpa: float            # max over the Gauss points (the paper's peak)
    judged_mpa: float
    location_mm: np.ndarray
    method: str               # "peak" (no singular line near the max) or "hot_spot"
    thickness_mm: float = None
    readings: tuple = None    # ((d_a mm, σ_a MPa), (d_b mm, σ_b MPa)) of the hot spot
    error_estimate: float = None   # inter-element jump at the reading nodes / judged
    resolution: float = None  # d_a / h
    raisers: list = None

    def to_json(self):
        out = {"raw_mpa": float(self.raw_mpa), "judged_mpa": float(self.judged_mpa),
               "location_mm": [float(x) for x in self.location_mm], "method": self.method}
        if self.method == "hot_spot":
            out.update({"thickness_mm": float(self.thickness_mm),
                        "readings_mm_mpa": [[float(a), float(b)] for a, b in self.readings],
                        "error_estimate": float(self.error_estimate),
                        "resolution_d_over_h": float(self.resolution)})
        out["stress_raisers"] = [r.to_json() for r in (self.raisers or [])]
        return out


def sharp_concave_edges(nodes, boundary, turn_deg=SHARP_EDGE_DEG, with_faces=False):
    """Sharp re-entrant edges of the boundary: (E,2) node ids and (E,) turn angles (degrees),
    and with ``with_faces`` the (E,2) boundary faces on either side.

    ``boundary``: tri6 (or tri3) faces, outward. An edge is concave when the opposite corner of
    one face lies outside the other face's plane; it is sharp when the normals turn by more
    than ``turn_deg``.
    """
    from stressrelief.core.mesh_topology import edge_face_pairs
    from stressrelief.core.triangle_mesh import face_unit_normals

    tri = np.asarray(boundary)[:, :3]
    n = face_unit_normals(nodes, tri)
    key, f1, f2, o2 = edge_face_pairs(tri)
    turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n[f1], n[f2]), -1.0, 1.0)))
    outward = np.einsum("ij,ij->i", nodes[o2] - nodes[key[:, 0]], n[f1])
    keep = (turn > turn_deg) & (outward > 0)
    if with_faces:
        return key[keep], turn[keep], np.column_stack([f1[keep], f2[keep]])
    return key[keep], turn[keep]


def sharp_edges(nodes, boundary, turn_deg=SHARP_EDGE_DEG):
    """Every boundary edge, convex or concave, whose faces turn by more than ``turn_deg``:
    (E,2) node ids and (E,) turn angles (degrees)."""
    from stressrelief.core.mesh_topology import edge_face_pairs
    from stressrelief.core.triangle_mesh import face_unit_normals

    tri = np.asarray(boundary)[:, :3]
    n = face_unit_normals(nodes, tri)
    key, f1, f2, _ = edge_face_pairs(tri)
    turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n[f1], n[f2]), -1.0, 1.0)))
    keep = turn > turn_deg
    return key[keep], turn[keep]


def clamp_rim_nodes(boundary, fixed):
    """Boundary nodes of a clamped set that share a boundary face with a free node."""
    fixed = np.asarray(fixed, dtype=np.int64)
    if fixed.size == 0:
        return fixed
    b = np.asarray(boundary)
    is_fixed = np.zeros(int(max(b.max(), fixed.max())) + 1, dtype=bool)
    is_fixed[fixed] = True
    f = is_fixed[b]
    mixed = f.any(axis=1) & ~f.all(axis=1)
    return np.unique(b[mixed][f[mixed]])


class BoundaryGeometry:
    """What the judgement needs of a tet mesh once (shared by all its cases): boundary nodes,
    their thickness (mm), the sharp concave edges (sampled as points), the median edge h."""

    def __init__(self, nodes, boundary, seed=0):
        from stressrelief.core.triangle_mesh import vertex_normals

        self.nodes = np.asarray(nodes, dtype=np.float64)
        self.boundary = np.asarray(boundary, dtype=np.int64)
        tri = self.boundary[:, :3]
        self.ids = np.unique(self.boundary)          # corner and midside nodes
        corners = np.unique(tri)
        e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]]])
        self.h_mm = float(np.median(np.linalg.norm(self.nodes[e[:, 0]] - self.nodes[e[:, 1]],
                                                   axis=1)))
        # shrinking-ball thickness at the corners of the boundary, carried to midside nodes
        from scipy.spatial import cKDTree

        from stressrelief.core.proximity import ball_thickness

        vn = vertex_normals(self.nodes, tri)
        t_c = ball_thickness(self.nodes, tri, self.nodes[corners], vn[corners], seed=seed)
        _, near = cKDTree(self.nodes[corners]).query(self.nodes[self.ids])
        self.thickness_mm = t_c[near]
        self.normals = vn[corners][near]
        self._tree = cKDTree(self.nodes[self.ids])
        # vertex normals on a sharp crease are averages, and the ball there is held by the
        # crease: such nodes say nothing of their member's thickness
        creased = np.zeros(len(self.nodes), dtype=bool)
        creased[sharp_edges(self.nodes, self.boundary)[0].ravel()] = True
        self.creased = creased[corners][near]
        self._tri = tri
        self._rays = None
        edges, turn, faces = sharp_concave_edges(self.nodes, self.boundary, with_faces=True)
        self.edge_nodes = edges
        self.edge_turn_deg = turn
        self.edge_faces = faces  # (E,2) the boundary face on either side of each edge
        # points along the sharp edges, h/4 apart, so distances to the edge are to the line
        a, b = self.nodes[edges[:, 0]], self.nodes[edges[:, 1]]
        s = np.linspace(0.0, 1.0, 5)
        self.points_per_edge = len(s)
        self.edge_points = (a[:, None, :] * (1 - s)[None, :, None]
                            + b[:, None, :] * s[None, :, None]).reshape(-1, 3)
        self.edge_point_turn = np.repeat(turn, len(s))


    def ray_thickness(self, i):
        """Distance (mm) from boundary node ``ids[i]`` to the opposite wall along its inward
        normal (inf when the ray leaves nothing behind)."""
        return self._wall_across(self.nodes[self.ids[i]], self.normals[i])

    def _wall_across(self, p, n):
        """Distance (mm) from the surface point ``p`` to the next wall along -``n``."""
        if self._rays is None:
            import trimesh

            self._rays = trimesh.Trimesh(self.nodes, self._tri, process=False).ray
        n = n / max(np.linalg.norm(n), 1e-300)
        loc, _, _ = self._rays.intersects_location([p - 1e-6 * self.h_mm * n], [-n])
        dist = np.linalg.norm(loc - p, axis=1) if len(loc) else np.zeros(0)
        dist = dist[dist > 1e-3 * self.h_mm]
        return float(dist.min()) if dist.size else np.inf

    def edge_member_thickness(self, k):
        """The thinner of the two members that meet at sharp edge ``k`` (mm): the wall across
        each of its two faces, straight in from the face's centroid along its normal.

        A sharp concave edge is where two members meet (a stem and a ball, a rod and its wall,
        the legs of an L), one face on each. Their nodes one to three elements off the line
        may all lie on the thicker member when the thinner one's surface has no nodes there
        (a stem whose faces run its whole length), and the face itself still says which member
        it bounds."""
        from stressrelief.core.triangle_mesh import face_unit_normals

        f = self.edge_faces[k]
        tri = self._tri[f]
        n = face_unit_normals(self.nodes, tri)
        c = self.nodes[tri].mean(axis=1)
        return min(self._wall_across(c[j], n[j]) for j in range(2))

    def section_thickness(self, i):
        """The thickness (mm) of the member whose surface holds boundary node ``ids[i]``.

        The ball thickness at a node is the member's only where the ball touches mid-face: on a
        square section of side a it is a − 2|y| off the face's middle, nothing at its edges. So
        the member's thickness is the largest ball thickness of the surface around the node that
        faces the same way (normals within 60°, creases excluded), in a radius grown to that
        thickness (three times, from 3 h), and never more than the wall straight across
        (:meth:`ray_thickness`), which keeps the balls of a bigger neighbour out."""
        t = float(self.thickness_mm[i])
        cap = self.ray_thickness(i)
        radius = 3.0 * self.h_mm
        for _ in range(3):
            near = np.asarray(self._tree.query_ball_point(self.nodes[self.ids[i]], radius),
                              dtype=np.int64)
            near = near[~self.creased[near] & (self.normals[near] @ self.normals[i] > 0.5)]
            if near.size:
                t = max(t, float(self.thickness_mm[near].max()))
            t = min(t, cap)
            radius = max(3.0 * self.h_mm, t)
        return t


def _element_node_jump(solution, field_fn):
    """(N,) MPa: max − min over elements of each node's own (unaveraged) field value."""
    from stressrelief.core.fem import TET10_EDGES

    L = solution.qp_points
    corner = np.einsum("kq,eqs->eks", np.linalg.inv(L), solution.stress_qp)
    at = np.concatenate([corner, 0.5 * (corner[:, TET10_EDGES[:, 0]]
                                        + corner[:, TET10_EDGES[:, 1]])], axis=1)
    v = field_fn(at).ravel()
    n = len(solution.nodes)
    hi = np.full(n, -np.inf)
    lo = np.full(n, np.inf)
    t = solution.tets.ravel()
    np.maximum.at(hi, t, v)
    np.minimum.at(lo, t, v)
    return np.where(np.isfinite(hi), hi - lo, 0.0)


def judge(geometry, solution, field_fn, clamped=()):
    """:class:`Judgement` of the scalar field ``field_fn(stress (...,6)) -> (...)`` MPa of one
    solved case on its mesh's :class:`BoundaryGeometry`. ``clamped``: node ids held rigidly
    (their rim is singular). See the module docstring for the method."""
    from scipy.spatial import cKDTree

    g = geometry
    qp = field_fn(solution.stress_qp)
    e, q = np.unravel_index(int(np.argmax(qp)), qp.shape)
    raw = float(qp[e, q])
    sigma = field_fn(solution.stress_nodal[g.ids])
    pos = g.nodes[g.ids]
    rim = clamp_rim_nodes(g.boundary, clamped)
    # a clamped face is no free surface: its stresses are not read
    held = np.isin(g.ids, np.asarray(clamped, dtype=np.int64))
    sigma = np.where(held, -np.inf, sigma)
    sing = np.concatenate([g.edge_points, g.nodes[rim]])
    sing_turn = np.concatenate([g.edge_point_turn, np.zeros(len(rim))])
    top = int(np.argmax(sigma))
    if len(sing) == 0:
        return Judgement(raw, float(sigma[top]), pos[top], "peak", raisers=[])
    tree = cKDTree(sing)
    d, near = tree.query(pos)
    foot = sing[near]  # each node's nearest singular point
    t = g.thickness_mm
    # the notch zone: nearer the line than the first reading, and never less than two elements
    # (where the recovered stress is polluted by the singularity, whatever t says)
    notch = (d < np.maximum(READ_NEAR_T * t, 2.0 * g.h_mm)) & ~held
    # the nodes a hot spot stands for; every other node, in a notch zone or not, is judged by
    # its recovered stress: a notch whose hot spot cannot be read is not left out
    covered = np.zeros(len(pos), dtype=bool)
    hot = []
    raisers = []
    open_ = notch.copy()
    free = ~held  # nodes not yet read for a stronger hot spot: each node is read for one only
    jump = None
    delta_h = 0.3 * g.h_mm
    for _ in range(MAX_HOT_SPOTS):
        if not open_.any():
            break
        c = np.nonzero(open_)[0][np.argmax(sigma[open_])]
        s_c = sing[near[c]]
        # the thickness of the member that carries the stress: at the most stressed node just
        # off the line (one to three edges away), then at the far reading (iterated)
        around = ((np.linalg.norm(foot - s_c, axis=1) < 3 * g.h_mm) & (d > g.h_mm)
                  & (d < 3 * g.h_mm) & free)
        # a line joins two members; the thinner carries the stress (a rod in a wall, a neck on
        # a body): the least section thickness among the line's most stressed nodes
        cand = np.nonzero(around)[0]
        cand = cand[np.argsort(-sigma[cand])[:20]] if cand.size else [c]
        tt = min(g.section_thickness(i) for i in cand)
        if near[c] < len(g.edge_points):  # a sharp edge: its two faces name the two members
            tt = min(tt, g.edge_member_thickness(near[c] // g.points_per_edge))
        reading = None
        for _ in range(3):
            # read from this stretch of the singular line only, on the member of thickness tt
            # (the thicker one's balls are bigger; the member's own never are)
            local = free & (np.linalg.norm(foot - s_c, axis=1) < tt) & (t <= MEMBER_T * tt)
            delta = max(0.1 * tt, delta_h)
            band_a = local & (np.abs(d - READ_NEAR_T * tt) < delta)
            band_b = local & (np.abs(d - READ_FAR_T * tt) < delta)
            if not (band_a.any() and band_b.any()):
                break
            ia = np.nonzero(band_a)[0][np.argmax(sigma[band_a])]
            ib = np.nonzero(band_b)[0][np.argmax(sigma[band_b])]
            reading = (ia, ib)
            tt = g.section_thickness(ib)
        stretch = np.linalg.norm(foot - s_c, axis=1) < tt
        # the notch's own recovered peak: the notch zone within the first reading of s_c
        own = notch & (np.linalg.norm(pos - s_c, axis=1) < max(READ_NEAR_T * tt, 2.0 * g.h_mm))
        peak_near = float(sigma[own].max()) if own.any() else 0.0
        region = np.linalg.norm(pos - s_c, axis=1) <= 2.0 * tt
        open_ &= ~region
        free &= ~stretch
        if reading is None or d[reading[1]] <= d[reading[0]]:
            continue
        # what this hot spot stands for (the notch it closed to further candidates) is not
        # read again as the smooth field
        covered |= (notch & region) | (stretch & (d < READ_NEAR_T * tt))
        ia, ib = reading
        da, db, sa, sb = d[ia], d[ib], sigma[ia], sigma[ib]
        hs = float(sa + (sa - sb) * da / (db - da))
        # the structural stress leaves the notch out, it never adds to it: at most the notch's
        # own recovered peak on this mesh (readings that rise towards a mild corner would
        # otherwise extrapolate above it); and never below the stresses it read, which are
        # the member's own
        if peak_near > 0:
            hs = min(hs, peak_near)
        hs = max(hs, float(sa), float(sb))
        if jump is None:
            jump = _element_node_jump(solution, field_fn)
        err = float(max(jump[g.ids[ia]], jump[g.ids[ib]]) / max(abs(hs), 1e-300))
        turn = float(sing_turn[near[c]])
        raisers.append(StressRaiser(location_mm=s_c, kind="corner" if turn > 0 else "clamp",
                                    turn_deg=turn, raw_mpa=peak_near, judged_mpa=hs,
                                    thickness_mm=tt,
                                    fillet_mm=max(FILLET_T * tt, PRINTER_MIN_RADIUS_MM)))
        hot.append(Judgement(raw, hs, s_c, "hot_spot", thickness_mm=tt,
                             readings=((da, sa), (db, sb)), error_estimate=err,
                             resolution=float(da / g.h_mm)))
    far = ~held & ~covered
    best = Judgement(raw, float(sigma[far].max()) if far.any() else 0.0,
                     pos[np.nonzero(far)[0][np.argmax(sigma[far])]] if far.any() else pos[top],
                     "peak")
    for h in hot:
        if h.judged_mpa > best.judged_mpa:
            best = h
    best.raisers = sorted(raisers, key=lambda r: -r.judged_mpa)
    return best
