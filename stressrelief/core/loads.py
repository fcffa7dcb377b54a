# SPDX-License-Identifier: LGPL-2.1-or-later
"""Structural load cases of a printed object (paper §3.1): rest orientations and pinch grips.

*Permanent loads* (paper §3.1, after Fu et al. 2008): the object rests on a face of its convex hull
when the orthogonal projection of its centre of mass falls inside that face. *Imposed loads*: a
two-finger pinch grip, valued by eq. 1 (alignment of the finger patch normals with the grip axis
times ambient-occlusion accessibility), with a grip force from Kinoshita et al.'s empirical model
(eq. 2). Each grip gives two FEM load cases (paper §3.2.1): gravity with both finger patches fixed,
and the grip force alone, spread over the second patch by eq. 5.

Units: mm, N, N·mm, MPa (= N/mm²), kg/m³, gravity in m/s². Random choices are seeded.
This module only builds geometry and load descriptions (:class:`LoadSpec`); ``analysis`` turns
them into ``fem.LoadCase`` objects.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import ConvexHull, cKDTree

G_MS2 = 9.81  # standard gravity, m/s^2

# Kinoshita et al. 1997 measured tangential forces 0-3.4 N and tangential torques 0-50 N·mm.
KINOSHITA_FT_MAX_N = 3.4
KINOSHITA_TZ_MAX_NMM = 50.0
KINOSHITA_CROSS_PER_NMM = 0.011  # coefficient of F_t·|T_z| in eq. 2, 1/(N·mm)


# --------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------

def _unit(v, axis=-1):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def mass_properties(vertices, faces):
    """Volume (mm³) and centre of mass (mm) of a closed, outward mesh of uniform density.

    Sum of signed tetrahedra (origin, triangle); exact for a closed surface.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    origin = tri.reshape(-1, 3).mean(axis=0)  # shift: less cancellation far from 0
    a, b, c = tri[:, 0] - origin, tri[:, 1] - origin, tri[:, 2] - origin
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = vol6.sum() / 6.0
    centre = (vol6[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol6.sum()) + origin
    return float(volume), centre


def face_geometry(vertices, faces):
    """Centroids (F,3) mm, unit outward normals (F,3), areas (F,) mm² of a triangle mesh."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cr, axis=1)
    return tri.mean(axis=1), cr / np.where(area2 > 0, area2, 1.0)[:, None], 0.5 * area2


class RayCaster:
    """Vectorized ray–triangle intersection with a three-level bounding-box hierarchy.

    Triangles are sorted along a Morton curve into buckets of ``bucket`` triangles, buckets into
    groups of ``group`` buckets. A batch of rays is slab-tested against the group boxes, then
    against the bucket boxes of the groups it crosses, then (Möller–Trumbore) against the
    triangles of the buckets it crosses. All numpy batches, no loop over rays or triangles.
    """

    def __init__(self, vertices, faces, bucket=16, group=16):
        tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
        cen = tri.mean(axis=1)
        lo, hi = cen.min(axis=0), cen.max(axis=0)
        q = ((cen - lo) / np.where(hi > lo, hi - lo, 1.0) * 1023).astype(np.uint64)
        code = np.zeros(len(tri), dtype=np.uint64)
        for bit in range(10):  # interleave 10 bits of x, y, z (loop over bits, not triangles)
            for k in range(3):
                code |= ((q[:, k] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + k)
        order = np.argsort(code, kind="stable")
        per_group = bucket * group
        ng = -(-len(tri) // per_group)
        pad = ng * per_group - len(tri)
        ids = np.concatenate([order, np.full(pad, -1, dtype=np.int64)])
        tri_s = tri[order]
        if pad:
            tri_s = np.concatenate([tri_s, np.repeat(tri_s[-1:], pad, axis=0)])
        nb = ng * group
        self.group = group
        self.face_ids = ids.reshape(nb, bucket)
        self.v0 = tri_s[:, 0].reshape(nb, bucket, 3)
        self.e1 = (tri_s[:, 1] - tri_s[:, 0]).reshape(nb, bucket, 3)
        self.e2 = (tri_s[:, 2] - tri_s[:, 0]).reshape(nb, bucket, 3)
        boxes = tri_s.reshape(nb, bucket * 3, 3)
        self.box_lo, self.box_hi = boxes.min(axis=1), boxes.max(axis=1)
        self.group_lo = self.box_lo.reshape(ng, group, 3).min(axis=1)
        self.group_hi = self.box_hi.reshape(ng, group, 3).max(axis=1)
        self.size = float(np.linalg.norm(np.ptp(tri.reshape(-1, 3), axis=0)))

    @staticmethod
    def _slab(o, inv, lo, hi, t_max):
        """Ray/box overlap for paired rows: o, inv (P,3) against boxes lo, hi (P,k,3)."""
        t1 = (lo - o[:, None]) * inv[:, None]
        t2 = (hi - o[:, None]) * inv[:, None]
        t1 = np.where(np.isnan(t1), -np.inf, t1)
        t2 = np.where(np.isnan(t2), np.inf, t2)
        tnear = np.minimum(t1, t2).max(axis=2)
        tfar = np.maximum(t1, t2).min(axis=2)
        return (tfar >= np.maximum(tnear, 0.0)) & (tnear <= t_max[:, None])

    def intersect(self, origins, directions, t_max=np.inf, ray_chunk=4096, pair_chunk=4096):
        """All hits of rays ``origins + t·directions`` (t in (eps, t_max]).

        Returns (ray index, t, face index), sorted by ray then t; t is in units of |direction|.
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        t_max = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (len(o),)).copy()
        eps_t = 1e-9 * self.size / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        out_r, out_t, out_f = [], [], []
        gsub = np.arange(self.group)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv_all = 1.0 / d
            for r0 in range(0, len(o), ray_chunk):  # batches of rays, not single rays
                sl = slice(r0, r0 + ray_chunk)
                hit = self._slab(o[sl], inv_all[sl], self.group_lo[None], self.group_hi[None],
                                 t_max[sl])
                rg, gg = np.nonzero(hit)
                rg = rg + r0
                for q0 in range(0, len(rg), pair_chunk):
                    r1, g1 = rg[q0:q0 + pair_chunk], gg[q0:q0 + pair_chunk]
                    bidx = g1[:, None] * self.group + gsub[None]
                    hb = self._slab(o[r1], inv_all[r1], self.box_lo[bidx], self.box_hi[bidx],
                                    t_max[r1])
                    pi, bj = np.nonzero(hb)
                    r, b = r1[pi], bidx[pi, bj]
                    for p0 in range(0, len(r), pair_chunk):
                        rp, bp = r[p0:p0 + pair_chunk], b[p0:p0 + pair_chunk]
                        self._triangles(o, d, rp, bp, eps_t, t_max, out_r, out_t, out_f)
        if not out_r:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64)
        r, t, f = np.concatenate(out_r), np.concatenate(out_t), np.concatenate(out_f)
        order = np.lexsort((t, r))
        r, t, f = r[order], t[order], f[order]
        # a ray through a shared edge or vertex hits two or more triangles at the same t
        dup = np.zeros(len(r), dtype=bool)
        dup[1:] = (r[1:] == r[:-1]) & (np.abs(t[1:] - t[:-1]) <= 1e-9 * (1.0 + np.abs(t[1:])))
        return r[~dup], t[~dup], f[~dup]

    def _triangles(self, o, d, r, b, eps_t, t_max, out_r, out_t, out_f):
        """Möller–Trumbore for ray r[i] against the triangles of bucket b[i]."""
        dr = np.broadcast_to(d[r][:, None], self.e1[b].shape)
        e1, e2 = self.e1[b], self.e2[b]
        pvec = np.cross(dr, e2)
        det = np.einsum("pbk,pbk->pb", e1, pvec)
        inv_det = 1.0 / det
        tvec = o[r][:, None] - self.v0[b]
        u = np.einsum("pbk,pbk->pb", tvec, pvec) * inv_det
        qvec = np.cross(tvec, e1)
        v = np.einsum("pbk,pbk->pb", dr, qvec) * inv_det
        t = np.einsum("pbk,pbk->pb", e2, qvec) * inv_det
        ok = ((np.abs(det) > 1e-300) & (u >= 0) & (v >= 0) & (u + v <= 1)
              & (t > eps_t[r][:, None]) & (t <= t_max[r][:, None]) & (self.face_ids[b] >= 0))
        pi, bi = np.nonzero(ok)
        out_r.append(r[pi])
        out_t.append(t[pi, bi])
        out_f.append(self.face_ids[b[pi], bi])

    def occluded(self, origins, directions, t_max=np.inf):
        """(R,) bool: does the ray hit any triangle within t_max?"""
        r, _, _ = self.intersect(origins, directions, t_max)
        hit = np.zeros(len(np.asarray(origins).reshape(-1, 3)), dtype=bool)
        hit[r] = True
        return hit


# --------------------------------------------------------------------------------------------
# permanent loads: rest orientations (paper §3.1)
# --------------------------------------------------------------------------------------------

@dataclass
class RestOrientation:
    """A face of the convex hull the object can stand on (paper §3.1, Fig. 3).

    normal: unit outward normal of the hull face; it points to the floor, so gravity is
    ``G_MS2 · normal`` (m/s²). ``offset_mm``: the floor plane is ``normal · x = offset_mm``.
    margin_mm: distance of the projected centre of mass inside the face polygon (negative when
    outside). polygon_mm: (k,3) corners of the hull face.
    """

    normal: np.ndarray
    offset_mm: float
    area_mm2: float
    margin_mm: float
    stable: bool
    is_default: bool
    polygon_mm: np.ndarray
    centre_of_mass_mm: np.ndarray

    @property
    def gravity(self):
        """Gravity in m/s² when resting on this face."""
        return G_MS2 * self.normal

    @property
    def contact_point_mm(self):
        """Projection of the centre of mass on the floor plane (mm)."""
        c = self.centre_of_mass_mm
        return c + (self.offset_mm - self.normal @ c) * self.normal


def hull_faces(vertices, faces, up=(0, 0, 1), margin_frac=0.01, coplanar_deg=3.0,
               default_max_tilt_deg=30.0):
    """All planar faces of the convex hull, each tested for stability (paper §3.1).

    Hull triangles whose normals lie within ``coplanar_deg`` of the largest remaining triangle's
    normal are merged into one face (greedy clustering on the Gauss map; on a convex hull such a
    set is one connected cap), so a scanned model on four slightly uneven feet has one base.
    A face is stable when the centre of mass, projected orthogonally onto its plane, lies inside
    the face polygon by at least ``margin_frac`` × the largest extent of the object (default 1 %),
    so that a tiny tilt does not topple it. The default face is the stable face whose outward
    normal is closest to −up, if within ``default_max_tilt_deg`` of it (a scanned base is rarely
    exactly level), else the face closest to −up, stable or not.
    Returns a list of :class:`RestOrientation` in hull order.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    _, com = mass_properties(vertices, faces)
    hull = ConvexHull(vertices)
    normals = hull.equations[:, :3]
    simp = hull.simplices
    tri = vertices[simp]
    size = float(np.ptp(vertices, axis=0).max())
    n_tri = len(simp)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    nb = hull.neighbors  # neighbour opposite vertex k
    # greedy clustering on the Gauss map, largest triangle first (loop over clusters)
    cos_tol = np.cos(np.radians(coplanar_deg))
    comp = np.full(n_tri, -1, dtype=np.int64)
    by_area = np.argsort(-area, kind="stable")
    n_comp = 0
    while True:
        free = by_area[comp[by_area] < 0]
        if len(free) == 0:
            break
        seed = free[0]
        members = free[normals[free] @ normals[seed] > cos_tol]
        comp[members] = n_comp
        n_comp += 1
    acc = np.zeros((n_comp, 3))
    np.add.at(acc, comp, area[:, None] * normals)
    c_normal = _unit(acc)
    c_offset = np.full(n_comp, -np.inf)
    np.maximum.at(c_offset, np.repeat(comp, 3), np.einsum(
        "ij,ij->i", tri.reshape(-1, 3), np.repeat(c_normal[comp], 3, axis=0)))
    comp_area = np.bincount(comp, weights=area, minlength=n_comp)
    n_t = c_normal[comp]  # face normal seen by each hull triangle
    # centre of mass projected on the face plane; inside test per triangle along the face normal
    q = com[None] - (n_t @ com - c_offset[comp])[:, None] * n_t
    e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]
    s0 = np.einsum("ij,ij->i", np.cross(e0, q - tri[:, 0]), n_t)
    s1 = np.einsum("ij,ij->i", np.cross(e1, q - tri[:, 1]), n_t)
    s2 = np.einsum("ij,ij->i", np.cross(e2, q - tri[:, 2]), n_t)
    sign = np.sign(np.einsum("ij,ij->i", np.cross(e0, -e2), n_t))  # Qhull winding varies
    inside_tri = (s0 * sign >= 0) & (s1 * sign >= 0) & (s2 * sign >= 0)
    inside = np.bincount(comp, weights=inside_tri.astype(float), minlength=n_comp) > 0
    # distance from the projected centre to the face boundary (edges shared with other faces)
    edge_a = np.stack([tri[:, 1], tri[:, 2], tri[:, 0]], axis=1)  # edge opposite vertex k
    edge_b = np.stack([tri[:, 2], tri[:, 0], tri[:, 1]], axis=1)
    boundary = comp[nb] != comp[:, None]
    seg = edge_b - edge_a
    w = q[:, None] - edge_a
    w = w - np.einsum("ijk,ik->ij", w, n_t)[..., None] * n_t[:, None]  # in the face plane
    s = np.clip(np.einsum("ijk,ijk->ij", w, seg) / np.maximum(
        np.einsum("ijk,ijk->ij", seg, seg), 1e-300), 0.0, 1.0)
    dist = np.linalg.norm(w - s[..., None] * seg, axis=2)
    dist = np.where(boundary, dist, np.inf).min(axis=1)
    margin = np.full(n_comp, np.inf)
    np.minimum.at(margin, comp, dist)
    margin = np.where(inside, margin, -margin)
    stable = margin >= margin_frac * size
    up = _unit(up)
    down = -(c_normal @ up)
    default = int(np.argmax(np.where(stable, down, -np.inf))) if stable.any() else -1
    if default < 0 or down[default] < np.cos(np.radians(default_max_tilt_deg)):
        default = int(np.argmax(down))
    order = np.argsort(comp, kind="stable")
    starts = np.searchsorted(comp[order], np.arange(n_comp + 1))
    out = []
    for k in range(n_comp):  # loop over hull faces (planar facets), few
        corners = np.unique(simp[order[starts[k]:starts[k + 1]]].ravel())
        out.append(RestOrientation(
            normal=c_normal[k].copy(), offset_mm=float(c_offset[k]),
            area_mm2=float(comp_area[k]), margin_mm=float(margin[k]), stable=bool(stable[k]),
            is_default=(k == default), polygon_mm=vertices[corners],
            centre_of_mass_mm=com.copy()))
    return out


def rest_orientations(vertices, faces, up=(0, 0, 1), n=3, margin_frac=0.01):
    """The ``n`` most probable rest orientations (paper §3.1).

    Stable hull faces sorted by decreasing area, the default upright one (outward normal closest
    to −up) moved to the head. The default is kept first even when it is not statically stable
    (the user modelled it upright; its ``stable`` flag says so), so there is always one.
    """
    allf = hull_faces(vertices, faces, up=up, margin_frac=margin_frac)
    default = [f for f in allf if f.is_default]
    others = sorted((f for f in allf if f.stable and not f.is_default), key=lambda f: -f.area_mm2)
    return (default + others)[:max(int(n), 0)]


def _spread_ok(points, min_spread):
    """At least 3 points and not (nearly) collinear: 2nd principal RMS spread ≥ min_spread."""
    if len(points) < 3:
        return False
    c = points - points.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[1] / np.sqrt(len(points)) >= min_spread


def floor_nodes(nodes, orientation, tol_mm, candidates=None):
    """Node ids within ``tol_mm`` of the floor plane of ``orientation`` (paper §3.2.1).

    The tolerance is doubled until the set has at least 3 non-collinear nodes (RMS spread in the
    second principal direction ≥ 1e-3 × object size), so the rigid-body motion is held.
    ``candidates``: optional node ids to choose from (e.g. boundary nodes).
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    ids = np.arange(len(nodes)) if candidates is None else np.asarray(candidates)
    h = nodes[ids] @ orientation.normal
    top = h.max()  # the floor: the mesh may sit a hair off the exact hull plane
    size = float(np.ptp(nodes, axis=0).max())
    tol = float(tol_mm)
    for _ in range(40):
        sel = ids[h >= top - tol]
        if _spread_ok(nodes[sel], 1e-3 * size):
            return sel
        tol *= 2.0
    return sel


# --------------------------------------------------------------------------------------------
# imposed loads: pinch grips (paper §3.1, eqs. 1-2)
# --------------------------------------------------------------------------------------------

def kinoshita_grip_force(f_t_n, t_z_nmm, mu_i, mu_rot_mm, min_force_n=0.5, clamp_cross=True):
    """Grip force (N) of a two-finger pinch, Kinoshita et al. 1997 as used in paper eq. 2.

    F_grip = F_t/μi + |T_z|/μrot − 0.011/μi · F_t·|T_z|, with F_t the tangential force (N), T_z
    the tangential torque (N·mm), μi the skin friction (dimensionless) and μrot the torque per unit
    normal force (mm). The model was fitted for F_t ≤ 3.4 N and |T_z| ≤ 50 N·mm; beyond that its
    negative cross term would make the force fall and even turn negative as the load grows, so
    with ``clamp_cross`` the cross term is evaluated at min(F_t, 3.4 N)·min(|T_z|, 50 N·mm) (the
    linear terms keep growing). A grip always squeezes a little: the result is at least
    ``min_force_n`` (default 0.5 N, a light hold).
    """
    f_t = np.abs(np.asarray(f_t_n, dtype=np.float64))
    t_z = np.abs(np.asarray(t_z_nmm, dtype=np.float64))
    if clamp_cross:
        cross = np.minimum(f_t, KINOSHITA_FT_MAX_N) * np.minimum(t_z, KINOSHITA_TZ_MAX_NMM)
    else:
        cross = f_t * t_z
    force = f_t / mu_i + t_z / mu_rot_mm - KINOSHITA_CROSS_PER_NMM / mu_i * cross
    return np.maximum(force, min_force_n)


def grip_tangential_loads(weight_n, axis, p1, p2, centre_of_mass, gravity_dir):
    """F_t (N) and T_z (N·mm) of a grip (paper §3.1, below eq. 2).

    F_t = F_g·|l_G × ĝ|: the weight's component across the grip axis, carried by friction.
    T_z = F_g·Σ_{i=1,2} l_G·((p_i − c_o) × ĝ), the paper's formula as printed (p in mm). Because
    p2 − p1 is parallel to l_G the two terms are equal, so this is twice the torque of the weight
    about the grip axis. Arrays broadcast over grips: axis, p1, p2 (G,3).
    """
    g = _unit(gravity_dir)
    axis = _unit(axis)
    f_t = weight_n * np.linalg.norm(np.cross(axis, g), axis=-1)
    t_z = weight_n * (np.einsum("...k,...k->...", axis, np.cross(p1 - centre_of_mass, g))
                      + np.einsum("...k,...k->...", axis, np.cross(p2 - centre_of_mass, g)))
    return f_t, t_z


@dataclass
class Grip:
    """A pinch grip: first finger at p1, second at p2, axis l_G = unit(p2 − p1) (paper §3.1).

    kind: which axis produced it, "com" (toward the centre of mass), "com_level" (toward the
    centre of mass moved to the site's height) or "medial" (toward the nearest medial point).
    value: Λ of eq. 1 before the diversity penalty. Forces in N, torque in N·mm.
    """

    p1: np.ndarray
    p2: np.ndarray
    axis: np.ndarray
    kind: str
    value: float
    alignment: tuple
    occlusion: tuple
    tangential_force_n: float
    tangential_torque_nmm: float
    grip_force_n: float
    in_model_range: bool
    face1: int = -1
    face2: int = -1
    meta: dict = field(default_factory=dict)

    @property
    def width_mm(self):
        return float(np.linalg.norm(self.p2 - self.p1))


# --------------------------------------------------------------------------------------------
# grip sites placed by position (a local shape change leaves the other sites where they were)
# --------------------------------------------------------------------------------------------

#: sites per h² of surface, measured 0.74-0.97 on four shapes (sphere, box, dumbbell, human) at
#: h = 2 and 4 mm
SITES_PER_CELL_AREA = 0.85
SPACING_STEPS_PER_OCTAVE = 8  # the spacing is rounded to 2^(k/8) mm


def _splitmix64(x):
    """A 64-bit integer hash (splitmix64 finaliser) of uint64 arrays, wrapping arithmetic."""
    with np.errstate(over="ignore"):  # the wrap-around is the hash
        z = np.asarray(x, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def hash_uniform(keys, salt):
    """Numbers in [0, 1) fixed by (integer key, salt): a seeded draw that depends on a position
    key instead of a draw order. ``keys`` (N,) uint64, ``salt`` int or (M,) ints -> (N,) or (N,M).
    """
    keys = np.asarray(keys, dtype=np.uint64)
    salt = np.asarray(salt, dtype=np.uint64)
    z = _splitmix64(keys[:, None] ^ _splitmix64(np.atleast_1d(salt) + np.uint64(1))[None])
    u = (z >> np.uint64(11)).astype(np.float64) * 2.0 ** -53
    return u if salt.ndim else u[:, 0]


def _pack_cells(cells):
    c = (np.asarray(cells, dtype=np.int64) + (1 << 20)) & ((1 << 21) - 1)  # 21 bits per axis
    return ((c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]).astype(np.uint64)


def cell_keys(points, spacing_mm):
    """uint64 key of the grid cell (side ``spacing_mm``, corner at the origin) of each point.

    Unique within ±2^20 cells per axis (±2 km at a 1 mm spacing).
    """
    return _pack_cells(np.floor(np.asarray(points, dtype=np.float64) / spacing_mm))


def grip_site_spacing_mm(area_mm2, site_budget):
    """Grid spacing h (mm) that spreads about ``site_budget`` sites over ``area_mm2``.

    h² = area / (budget · SITES_PER_CELL_AREA), rounded to the ladder 2^(k/8) mm so that a
    small change of the area (a local correction) keeps the same h, hence the same sites.
    """
    h = np.sqrt(float(area_mm2) / (max(int(site_budget), 1) * SITES_PER_CELL_AREA))
    k = np.round(SPACING_STEPS_PER_OCTAVE * np.log2(h))
    return float(2.0 ** (k / SPACING_STEPS_PER_OCTAVE))


def grid_sites(vertices, faces, spacing_mm, seed=0, max_pairs=2_000_000):
    """Surface points spread by position: at most one per cell of a jittered grid.

    Each grid cell c (side h = ``spacing_mm``, fixed to the origin, not to the model) has a
    point q_c drawn from a hash of (c, ``seed``). Its site is the orthogonal projection of q_c
    onto the plane of a face that crosses c, kept when it falls inside both the face and c;
    of several, the one nearest q_c. A site therefore depends only on the surface inside its
    own cell: re-meshing or changing the shape elsewhere leaves it, its face normal and its
    key exactly as they were (a face index or a draw order would change everywhere). The
    density is about ``SITES_PER_CELL_AREA`` per h² of surface, with no preference for edges.
    Returns (points (S,3) mm, face ids (S,), cell keys (S,) uint64), sorted by key.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    h = float(spacing_mm)
    tri = v[f]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cr, axis=1)
    nrm = cr / np.where(area2 > 0, area2, 1.0)[:, None]
    lo = np.floor(tri.min(axis=1) / h).astype(np.int64)
    span = np.floor(tri.max(axis=1) / h).astype(np.int64) - lo + 1
    count = np.where(area2 > 0, span.prod(axis=1), 0)
    keys, dist, pts, fids = [], [], [], []
    salt = np.array([3 * seed, 3 * seed + 1, 3 * seed + 2])
    start = 0
    csum = np.cumsum(count)
    while start < len(f):  # loop over chunks of faces (bounded memory)
        stop = int(np.searchsorted(csum, (csum[start - 1] if start else 0) + max_pairs,
                                   side="right"))
        stop = max(stop, start + 1)
        sl = np.arange(start, min(stop, len(f)))
        fi = np.repeat(sl, count[sl])
        first = np.cumsum(count[sl]) - count[sl]
        r = np.arange(len(fi)) - np.repeat(first, count[sl])   # rank of the cell in the bbox
        sp = span[fi]
        off = np.column_stack([r // (sp[:, 1] * sp[:, 2]), (r // sp[:, 2]) % sp[:, 1],
                               r % sp[:, 2]])
        cell = lo[fi] + off
        key = _pack_cells(cell)
        q = (cell + hash_uniform(key, salt)) * h
        n = nrm[fi]
        a = tri[fi, 0]
        p = q - np.einsum("ij,ij->i", q - a, n)[:, None] * n
        inside = np.all((p >= cell * h) & (p <= (cell + 1) * h), axis=1)
        # barycentric test of the projection against the face (a point on a shared edge is in
        # both faces: the lexsort below keeps the lower face id)
        e0, e1 = tri[fi, 1] - a, tri[fi, 2] - a
        w = p - a
        d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
        d20, d21 = np.einsum("ij,ij->i", w, e0), np.einsum("ij,ij->i", w, e1)
        den = d00 * d11 - d01 * d01
        bu = (d11 * d20 - d01 * d21) / np.where(den > 0, den, 1.0)
        bv = (d00 * d21 - d01 * d20) / np.where(den > 0, den, 1.0)
        inside &= (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (den > 0)
        keys.append(key[inside])
        dist.append(np.abs(np.einsum("ij,ij->i", q - a, n))[inside])
        pts.append(p[inside])
        fids.append(fi[inside])
        start = int(sl[-1]) + 1
    keys, dist, pts, fids = (np.concatenate(x) for x in (keys, dist, pts, fids))
    order = np.lexsort((fids, dist, keys))   # per cell the nearest projection (ties: lower id)
    keys, pts, fids = keys[order], pts[order], fids[order]
    first = np.r_[True, keys[1:] != keys[:-1]]
    return pts[first], fids[first], keys[first]


def _patch_normals(centroids, normals, areas, sites, site_normals, radius, tree=None):
    """Area-weighted mean outward normal (length ≤ 1) and area (mm²) of each finger patch.

    The patch of a site: faces whose centroids lie within ``radius`` (Euclidean) of it and face
    the same way (normal · site normal > 0), paper eq. 1's A_p.
    """
    tree = tree or cKDTree(centroids)
    st = cKDTree(sites)
    dm = st.sparse_distance_matrix(tree, radius, output_type="coo_matrix")
    r, c = dm.row, dm.col
    same = np.einsum("ij,ij->i", normals[c], site_normals[r]) > 0
    r, c = r[same], c[same]
    w = areas[c]
    acc = np.zeros((len(sites), 3))
    np.add.at(acc, r, w[:, None] * normals[c])
    patch_area = np.bincount(r, weights=w, minlength=len(sites))
    return acc / np.maximum(patch_area, 1e-300)[:, None], patch_area


def ambient_occlusion(caster, points, normals, n_rays=16, max_distance_mm=np.inf, seed=0,
                      offset_mm=1e-3, keys=None):
    """Fraction (0..1) of K cosine-weighted hemisphere rays from each point that escape.

    ``max_distance_mm``: occluders farther than this do not block a finger. One batch for all
    points (paper §3.1: accessibility O_G(p) of eq. 1). ``keys`` (P,) uint64: draw each point's
    rays from a hash of its key and ``seed`` (e.g. its :func:`cell_keys`), so a point keeps its
    rays when other points are added or removed; without keys, one seeded draw for the batch.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = _unit(normals)
    if keys is None:
        rng = np.random.default_rng(seed)
        u1 = rng.random((len(pts), n_rays))
        u2 = rng.random((len(pts), n_rays))
    else:  # the rays of a point depend on its key, not on its index in the batch
        salt = 2 * (int(seed) * 1024 + np.arange(n_rays))
        u1, u2 = hash_uniform(keys, salt), hash_uniform(keys, salt + 1)
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1 - u1, 0))], -1)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = _unit(np.cross(n, helper))
    t2 = np.cross(n, t1)
    dirs = (local[..., :1] * t1[:, None] + local[..., 1:2] * t2[:, None]
            + local[..., 2:] * n[:, None])
    origins = np.repeat(pts + offset_mm * n, n_rays, axis=0)
    hit = caster.occluded(origins, dirs.reshape(-1, 3), t_max=max_distance_mm)
    return 1.0 - hit.reshape(len(pts), n_rays).mean(axis=1)


def _edge_graph(vertices, faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    n = len(vertices)
    return sparse.coo_matrix((length, (e[:, 0], e[:, 1])), (n, n)).tocsr()


def find_grips(vertices, faces, density_kg_m3, mu_i, mu_rot_mm, n=5, up=(0, 0, 1),
               finger_radius_mm=8.0, site_budget=2000, ao_rays=12, ao_distance_mm=None,
               min_occlusion=0.25, min_patch_frac=0.1, max_width_mm=150.0, min_width_mm=0.5,
               max_contact_angle_deg=60.0, medial_points=None, min_force_n=0.5, seed=0,
               caster=None, site_spacing_mm=None):
    """Choose ``n`` pinch grips (paper §3.1, eqs. 1-2).

    1. First sites P1: :func:`grid_sites`, one per cell of a jittered grid of spacing
       ``site_spacing_mm`` (default :func:`grip_site_spacing_mm`: about ``site_budget`` sites),
       so sampling is uniform over the surface and fixed by position: a local change of the
       shape (a correction) or another tessellation keeps the sites, and their ambient
       occlusion rays, everywhere else. The correction loop passes the input's spacing.
    2. Three axes per site: toward the centre of mass c_o; toward c_o moved along ``up`` to the
       site's height; toward the nearest interior medial point — ``medial_points`` (P,3) if given,
       else the midpoint of the inward ray along the finger patch's mean normal (a Voronoi-pole
       approximation, so the axis is the inward patch normal).
    3. Each axis is cast through the surface; every exit point (the surface faces away from P1)
       is a second site P2, if the grip width lies in [min_width_mm, max_width_mm] (a hand's
       thumb–index span).
    4. Λ = Π_p (n̄_Ap · ĥ_p) O(p) (eq. 1), n̄_Ap the area-weighted mean outward normal over faces
       within ``finger_radius_mm`` on the same side (length ≤ 1, so curved patches score less),
       ĥ_p the outward grip direction at p (−l_G at P1, +l_G at P2); grips with a negative
       alignment are dropped, as are sites whose occlusion O < ``min_occlusion`` or whose patch
       is smaller than ``min_patch_frac`` × π r_f² (no room for a fingertip), or where the
       touched face itself is more than ``max_contact_angle_deg`` off the axis (a fingertip on
       a grazing face slides off; this also drops rays that only skim the surface). O: ``ao_rays``
       cosine-weighted rays, occluders within ``ao_distance_mm`` (default 4 r_f: a finger's reach).
    5. Greedy choice: take the best Λ; multiply the rest by sqrt(d / D), d the mean geodesic
       distance between the matched sites of the two grips, ½·min(d(a1,b1)+d(a2,b2),
       d(a1,b2)+d(a2,b1)) (Dijkstra on the mesh edge graph from the chosen sites only), D the
       bounding-box diagonal, so the factor is dimensionless; repeat.
    6. Grip force: :func:`kinoshita_grip_force` with F_t, T_z from :func:`grip_tangential_loads`,
       the weight F_g = ρ·V·g and gravity along −up.
    Returns a list of :class:`Grip`, best first.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if n <= 0:
        return []
    up = _unit(up)
    g_dir = -up
    volume, com = mass_properties(vertices, faces)
    weight_n = density_kg_m3 * volume * 1e-9 * G_MS2
    cen, nrm, area = face_geometry(vertices, faces)
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    rf = float(finger_radius_mm)
    ao_distance_mm = 4.0 * rf if ao_distance_mm is None else ao_distance_mm
    caster = caster or RayCaster(vertices, faces)
    tree = cKDTree(cen)
    h = (grip_site_spacing_mm(area.sum(), site_budget) if site_spacing_mm is None
         else float(site_spacing_mm))
    s_pos, s_face, s_key = grid_sites(vertices, faces, h, seed=seed)
    s_nbar, s_parea = _patch_normals(cen, nrm, area, s_pos, nrm[s_face], rf, tree)
    ok1 = s_parea >= min_patch_frac * np.pi * rf ** 2
    s_face, s_pos, s_nbar, s_key = s_face[ok1], s_pos[ok1], s_nbar[ok1], s_key[ok1]
    # three grip axes per site
    to_com = com[None] - s_pos
    level = com[None] - ((com[None] - s_pos) @ up)[:, None] * up[None] - s_pos
    if medial_points is not None and len(medial_points):
        _, mi = cKDTree(medial_points).query(s_pos)
        medial = np.asarray(medial_points)[mi] - s_pos
    else:
        medial = -s_nbar
    axes = np.concatenate([to_com, level, medial])
    kinds = np.repeat(np.arange(3), len(s_pos))
    site = np.tile(np.arange(len(s_pos)), 3)
    alen = np.linalg.norm(axes, axis=1)
    keep = alen > 1e-6 * diag
    axes, kinds, site = _unit(axes[keep]), kinds[keep], site[keep]
    # P1 alignment: outward direction at P1 is −l_G
    a1 = -np.einsum("ij,ij->i", s_nbar[site], axes)
    cos_contact = np.cos(np.radians(max_contact_angle_deg))
    keep = (a1 > 0) & (-np.einsum("ij,ij->i", nrm[s_face[site]], axes) >= cos_contact)
    axes, kinds, site, a1 = axes[keep], kinds[keep], site[keep], a1[keep]
    # cast the axes: every exit point is a second site
    off = 1e-6 * diag
    r, t, f = caster.intersect(s_pos[site] + off * axes, axes, t_max=max_width_mm)
    exits = np.einsum("ij,ij->i", nrm[f], axes[r]) >= cos_contact
    width = t + off
    ok = exits & (width >= min_width_mm) & (width <= max_width_mm)
    r, f, width = r[ok], f[ok], width[ok]
    if len(r) == 0:
        return []
    g_axis, g_kind, g_site, g_a1 = axes[r], kinds[r], site[r], a1[r]
    p2 = s_pos[g_site] + width[:, None] * g_axis
    p2_nbar, p2_area = _patch_normals(cen, nrm, area, p2, nrm[f], rf, tree)
    a2 = np.einsum("ij,ij->i", p2_nbar, g_axis)
    ok = (a2 > 0) & (p2_area >= min_patch_frac * np.pi * rf ** 2)
    g_axis, g_kind, g_site, g_a1, p2, a2, f2 = (x[ok] for x in (g_axis, g_kind, g_site, g_a1,
                                                                  p2, a2, f))
    if len(p2) == 0:
        return []
    # accessibility: ambient occlusion at the used first sites and at every second site
    used1 = np.unique(g_site)
    o1 = np.zeros(len(s_pos))
    o1[used1] = ambient_occlusion(caster, s_pos[used1], nrm[s_face[used1]], ao_rays,
                                  ao_distance_mm, seed=seed + 1, offset_mm=1e-4 * diag,
                                  keys=s_key[used1])
    o2 = ambient_occlusion(caster, p2, nrm[f2], ao_rays, ao_distance_mm, seed=seed + 2,
                           offset_mm=1e-4 * diag, keys=cell_keys(p2, h))
    occ1 = o1[g_site]
    value = g_a1 * a2 * occ1 * o2
    value = np.where((occ1 >= min_occlusion) & (o2 >= min_occlusion), value, 0.0)
    # greedy selection with the geodesic diversity penalty
    graph = _edge_graph(vertices, faces)
    v1 = faces[s_face[g_site], 0]
    v2 = faces[f2, 0]
    score = value.copy()
    chosen = []
    for _ in range(n):  # loop over the grips chosen
        best = int(np.argmax(score))
        if score[best] <= 0:
            break
        chosen.append(best)
        dist = csgraph.dijkstra(graph, directed=False, indices=[v1[best], v2[best]])
        dist = np.where(np.isfinite(dist), dist, diag)
        d = 0.5 * np.minimum(dist[0, v1] + dist[1, v2], dist[0, v2] + dist[1, v1])
        score = score * np.sqrt(d / diag)
        score[best] = 0.0
    idx = np.array(chosen, dtype=np.int64)
    p1c = s_pos[g_site[idx]]
    f_t, t_z = grip_tangential_loads(weight_n, g_axis[idx], p1c, p2[idx], com, g_dir)
    force = kinoshita_grip_force(f_t, t_z, mu_i, mu_rot_mm, min_force_n=min_force_n)
    names = ("com", "com_level", "medial")
    out = []
    for j, i in enumerate(idx):  # loop over the chosen grips
        out.append(Grip(
            p1=p1c[j].copy(), p2=p2[i].copy(), axis=g_axis[i].copy(), kind=names[g_kind[i]],
            value=float(value[i]), alignment=(float(g_a1[i]), float(a2[i])),
            occlusion=(float(occ1[i]), float(o2[i])), tangential_force_n=float(f_t[j]),
            tangential_torque_nmm=float(t_z[j]), grip_force_n=float(force[j]),
            in_model_range=bool(f_t[j] <= KINOSHITA_FT_MAX_N
                                and abs(t_z[j]) <= KINOSHITA_TZ_MAX_NMM),
            face1=int(s_face[g_site[i]]), face2=int(f2[i]),
            meta={"weight_n": weight_n, "candidates": int(len(value)),
                  "site_spacing_mm": h, "sites": int(len(s_pos))}))
    return out


# --------------------------------------------------------------------------------------------
# load cases on the tetrahedral mesh (paper §3.2.1)
# --------------------------------------------------------------------------------------------

@dataclass
class LoadSpec:
    """One FEM load case, independent of the solver.

    kind: "rest" | "grip_gravity" | "grip_pressure". fixed: node ids (all three dofs held).
    gravity: m/s². face_tractions: (tri6 (K,6) node ids, (K,3) N/mm²) or None.
    force_n: the load's size (weight for gravity cases, grip force for pressure cases).
    applied_n: (3,) N, the total external load the reactions must balance.
    """

    id: str
    kind: str
    fixed: np.ndarray
    gravity: np.ndarray
    face_tractions: tuple
    force_n: float
    applied_n: np.ndarray
    source: object = None
    patch_faces: tuple = ()


def boundary_face_geometry(nodes, boundary):
    """Corner centroids (K,3) mm and unit outward normals (K,3) of tri6 boundary faces."""
    return face_geometry(nodes, np.asarray(boundary)[:, :3])[:2]


def finger_patch(nodes, boundary, point, outward, radius_mm, centroids=None, normals=None):
    """Boundary tri6 faces under a fingertip at ``point`` (paper §3.2.1, Γ_G).

    Faces whose corner centroid lies within ``radius_mm`` of the point and whose outward normal
    has a positive component along ``outward`` (the side the finger touches). On a mesh coarser
    than the finger, the nearest such face is taken. Returns face indices into ``boundary``.
    """
    if centroids is None or normals is None:
        centroids, normals = boundary_face_geometry(nodes, boundary)
    outward = _unit(outward)
    facing = normals @ outward > 0
    d = np.linalg.norm(centroids - point, axis=1)
    sel = np.flatnonzero(facing & (d <= radius_mm))
    if len(sel) == 0:
        cand = np.flatnonzero(facing)
        sel = cand[[int(np.argmin(d[cand]))]] if len(cand) else np.array([int(np.argmin(d))])
    return sel


def grip_tractions(nodes, boundary, patch, force_vec):
    """Face tractions (N/mm²) spreading ``force_vec`` (N) over a patch by paper eq. 5.

    t_τ = F · max(0, −n_τ·F̂) / Σ_γ A_γ max(0, −n_γ·F̂), so Σ A_τ t_τ = F exactly; the face
    areas A are the integrals of the tri6 shape functions (the FEM's own quadrature).
    """
    from stressrelief.core.fem import face_node_weights

    faces6 = np.asarray(boundary)[patch]
    area = face_node_weights(nodes, faces6).sum(axis=1)
    _, normals = boundary_face_geometry(nodes, faces6)
    fhat = _unit(force_vec)
    w = np.maximum(0.0, -(normals @ fhat))
    if not np.any(w > 0):  # no face opposes the force: spread by area alone
        w = np.ones(len(patch))
    t = np.outer(w / np.sum(area * w), force_vec)
    return faces6, t


def rest_load_specs(nodes, boundary, orientations, weight_n, tol_mm):
    """One gravity load case per rest orientation, floor nodes fixed (paper §3.2.1)."""
    bnodes = np.unique(np.asarray(boundary).ravel())
    out = []
    for k, o in enumerate(orientations):  # loop over load cases
        fixed = floor_nodes(nodes, o, tol_mm, candidates=bnodes)
        g = o.gravity
        out.append(LoadSpec(id=f"rest{k}", kind="rest", fixed=fixed, gravity=g,
                            face_tractions=None, force_n=float(weight_n),
                            applied_n=weight_n * _unit(g), source=o))
    return out


def grip_load_specs(nodes, boundary, grips, weight_n, finger_radius_mm, up=(0, 0, 1)):
    """Two load cases per grip (paper §3.2.1): gravity with both patches fixed, and the grip
    force F_grip·l_G alone, the first patch fixed and the second loaded by eq. 5."""
    boundary = np.asarray(boundary)
    cen, nrm = boundary_face_geometry(nodes, boundary)
    g = -G_MS2 * _unit(up)
    out = []
    for k, gr in enumerate(grips):  # loop over grips
        f1 = finger_patch(nodes, boundary, gr.p1, -gr.axis, finger_radius_mm, cen, nrm)
        f2 = finger_patch(nodes, boundary, gr.p2, gr.axis, finger_radius_mm, cen, nrm)
        n1 = np.unique(boundary[f1].ravel())
        n2 = np.unique(boundary[f2].ravel())
        out.append(LoadSpec(id=f"grip{k}_gravity", kind="grip_gravity",
                            fixed=np.union1d(n1, n2), gravity=g, face_tractions=None,
                            force_n=float(weight_n), applied_n=weight_n * _unit(g), source=gr,
                            patch_faces=(f1, f2)))
        force_vec = -gr.grip_force_n * gr.axis  # the second finger pushes toward the first
        out.append(LoadSpec(id=f"grip{k}_pressure", kind="grip_pressure", fixed=n1,
                            gravity=np.zeros(3),
                            face_tractions=grip_tractions(nodes, boundary, f2, force_vec),
                            force_n=float(gr.grip_force_n), applied_n=force_vec, source=gr,
                            patch_faces=(f1, f2)))
    return out
