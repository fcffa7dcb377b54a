# SPDX-License-Identifier: LGPL-2.1-or-later
"""Surface samples and shrinking balls: the medial poles of a closed triangle mesh (paper §4.1).

Steps 1-3 of :func:`stressrelief.core.medial.medial_axis`, which prunes and connects what these
return:

- Samples: every smooth mesh vertex plus area-weighted random surface points (seeded), with
  crease-aware normals (faces meeting at a dihedral angle above ``CREASE_DEG`` keep their own
  normal, so box faces stay exactly flat while tessellated curved surfaces get smooth normals).
- Shrinking ball (Ma et al. 2012): for sample p with inward normal n start with a big ball
  c = p + r·n and repeat r <- |p - q|² / (2 n·(q - p)) with q the sample nearest to c until no
  sample lies inside. The centre is p's pole, r its medial radius (local half-thickness, mm).
  All samples iterate together; big balls are tested against sparser subsets (:class:`SampleIndex`).
- Separation angle (Liu et al. 2010): the largest angle between the normals of a ball's contacts.

Lengths in mm.
"""

import numpy as np
from scipy.spatial import cKDTree

from stressrelief.core.errors import InputError
from stressrelief.core.triangle_mesh import face_geometry

CREASE_DEG = 40.0  # dihedral angle above which face normals are not averaged (sharp edge)
MAX_ITERATIONS = 40  # shrinking-ball iterations (converges in ~10-20)
SUBSET_SPACING = 0.25  # a ball of radius r is tested against samples spaced <= this * r
SEARCH_EPS = 0.01  # approximate kd-tree search: balls are empty to within 1 % of their radius
DENOISE_DEG = 25.0  # shrinking-ball steps to contacts closer than this angle are refused
THIN_SPACINGS = 4.0  # a ball thinner than this many sample spacings is refined locally


def corner_normals(v, f, face_n, crease_deg=CREASE_DEG):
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


def points_on_faces(v, f, corner_n, fid, rng):
    """Uniform random points on faces ``fid`` (one each) with interpolated corner normals."""
    u, w = rng.random(len(fid)), rng.random(len(fid))
    su = np.sqrt(u)
    bary = np.stack([1 - su, su * (1 - w), su * w], axis=1)
    pts = np.einsum("ij,ijk->ik", bary, v[f[fid]])
    nrm = np.einsum("ij,ijk->ik", bary, corner_n[fid])
    return pts, nrm / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]


def surface_samples(v, f, n_samples, seed):
    """Smooth vertices + area-weighted random points, with unit outward normals.

    Returns (points (S,3), normals (S,3), area mm², source face (S,) or -1 for a vertex sample,
    corner normals (M,3,3), face areas (M,)).
    """
    _, face_n, face_a = face_geometry(v, f)
    corner_n, smooth = corner_normals(v, f, face_n)
    rng = np.random.default_rng(seed)
    total = face_a.sum()
    if total <= 0:
        raise InputError("Medial axis: the mesh has zero surface area.")
    fid = rng.choice(len(f), size=int(n_samples), p=face_a / total)
    pts, nrm = points_on_faces(v, f, corner_n, fid, rng)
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


def refinement_samples(v, f, corner_n, face_a, src, radii, spacing, thin, budget, seed):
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
    return points_on_faces(v, f, corner_n, np.repeat(faces, count), rng)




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
