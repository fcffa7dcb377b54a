# SPDX-License-Identifier: LGPL-2.1-or-later
"""Local thickening of thin, overstressed components (paper §4.2, eqs. 10–13).

Component analysis (§4.2): from the location of the maximal stress σm take the interior medial
point associated with the nearest surface vertex; its thickness t_m = 2·radius. Treating the part
as a round beam in bending (σ = c_b/t³, eq. 10), the thickness that brings σm down to σc is
t_d = t_m·∛(σm/σc) (eq. 11); the threshold is t_t = c_t·t_d, c_t = 1.1. The thin component is the
connected set of medial points with 2·radius < t_t reached from that point by walking the medial
graph without passing through a junction (degree > 2), as in the paper's Fig. 7; its surface
region is every vertex whose nearest medial point (``surface_nearest``) is in the component,
plus (as the paper's displacement rule has it) every vertex closer than t_t/2 to one of the
component's medial points — it lies inside the thickened part, e.g. the floor at its foot —
limited to vertices thinner than t_t (2·distance to their medial point < t_t).

Mesh displacement (§4.2), tube-like components (necks, legs, tails: ``tube_map.component_spine``
finds a centre curve that explains every medial point of the component): the paper's smooth
flow is written down as a map in tube coordinates round that curve, ``tube_map.tube_field`` — the
wall grows by (t_t − 2r)/2, detail rides along, the faces the tube meets (a neck's junction,
where a thickened neck's stress concentrates) are pushed aside in their own plane, and the map is
one-to-one by construction. The surface round the component is first refined (midpoint splits
and Delaunay flips between coplanar faces, which leave the shape exactly as it was:
``deform.refine_for_field``, ``deform.flip_coplanar_edges``) so that straight triangles can follow
the map, and flat faces stay exactly flat (``deform.keep_flat_faces_flat``).

Other components (sheets), per vertex: a region vertex v with thickness t_v = 2·|x_v − m_v|
below t_t moves away from its medial point m_v by d_v = (t_t − t_v)/2. Deliberate deviations, so
that surface
*detail* survives (the paper's aim for displacing instead of offsetting) and the field is smooth:
- d_v uses t̄_v, the k-ring mean of t_v over the region (a low-pass of the thickness), instead of
  the raw t_v. With the raw value every vertex lands exactly on the offset surface at distance
  t_t/2 and a bump on the neck would be flattened; with t̄_v the bump (t_v − t̄_v) rides along.
  The paper's gate "only t_v < t_t" is kept as a soft factor clip((t_t − t_v)/((t_t − t̄_v)/2),
  0, 1): 0 at and above t_t, 1 for detail up to half the thickening amount high.
- The direction is the unit vector from m_v to x_v, averaged over the 1-ring a few times (a smooth
  field) instead of the paper's Laplace distance field + Runge–Kutta traversal, made
  perpendicular to the local medial curve (the beam of eq. 10 thickens across its axis), and the
  amount is
  scaled by max(0, cos) of that direction with the smoothed vertex normal: only the normal part of
  a move thickens, and region vertices on a face parallel to the direction (the floor around the
  foot of a neck) would otherwise just slide into their neighbours; those vertices instead make
  room for the thickened wall by relaxing in their own tangent plane (``slide_iterations``).
Validity is *checked*, not assumed: the refinement, flips and checked displacement are the
general mesh deformation of :mod:`stressrelief.core.corrections.deform`. Vertices outside the
region never move (their displacement is exactly 0).

The solid route (a component rebuilt as an offset solid and joined by union, t_t reached by
construction and measured) is :mod:`stressrelief.core.corrections.solid_thickening`; the plug-in
here chooses the route (``ThickenCorrection.ROUTES``).

Evaluation: effectiveness δe (eq. 12) and visual impact δv (eq. 13), see :func:`effectiveness`
and :func:`visual_impact`.
"""

import functools
import itertools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stressrelief.core.corrections import deform, offset_solid, solid_thickening
from stressrelief.core.corrections.base import (
    Candidate,
    Correction,
    mesh_volume_mm3,
    register,
    surface_like,
)
from stressrelief.core.corrections.tube_map import component_spine, tube_field
from stressrelief.core.triangle_mesh import face_normals_raw

C_T = 1.1            # §4.2: t_t = c_t·t_d
W_SIGMA = 0.8        # eq. 12: w_σ^t
W_VOLUME = 0.2       # eq. 12: w_V^t
W_RC = 0.3           # eq. 13: w_rc^t
W_RC_PRIME = 0.7     # eq. 13: w_rc'^t


def target_thickness(t_m, sigma_m, sigma_c, c_t=C_T):
    """(t_d, t_t) in mm: eq. 11 t_d = t_m·∛(σm/σc) and t_t = c_t·t_d (paper §4.2)."""
    t_d = float(t_m) * np.cbrt(float(sigma_m) / float(sigma_c))
    return t_d, c_t * t_d


def effectiveness(sigma_after_mpa, sigma_c_mpa, added_volume_mm3, component_volume_mm3,
                  w_sigma=W_SIGMA, w_volume=W_VOLUME):
    """δe of a thickening made of n_t non-overlapping component thickenings (paper eq. 12).

    δe = w_σ·Π_i (σ_ti/σc) + w_V·(1/n_t)·Σ_i V_ti/V_ci

    σ_ti: max von Mises (MPa) on component i after re-analysis; V_ti: volume added to it (mm³);
    V_ci: its original volume (mm³). Reading of eq. 12: the paper prints the stress ratio as
    σc/σ_ti, which *grows* as the correction lowers the stress — that would make the most effective
    correction the most expensive, while eq. 9 applies the candidate of *lowest* cost. We use the
    inverse, σ_ti/σc, so both terms are "lower is better": less remaining stress (the product is
    < 1 once every component is below σc) and less added material.
    """
    s = np.atleast_1d(np.asarray(sigma_after_mpa, dtype=np.float64))
    vt = np.atleast_1d(np.asarray(added_volume_mm3, dtype=np.float64))
    vc = np.atleast_1d(np.asarray(component_volume_mm3, dtype=np.float64))
    return float(w_sigma * np.prod(s / float(sigma_c_mpa))
                 + w_volume * np.mean(vt / np.maximum(vc, 1e-12)))


def visual_impact(r_o, r_c, r_c_prime, w_rc=W_RC, w_rc_prime=W_RC_PRIME):
    """δv of one thickening from visual profiles over n_v views (paper eq. 13).

    δv = (1/n_v)·Σ_views (w_rc·r_c/r_o + w_rc'·r_c'/r_c)

    r_o, r_c, r_c': pixel counts of the whole object, of the thin component, and of the thickened
    component, one per view (``render.visual_profile``). A view where the component is hidden
    (r_c = 0) counts r_c'/r_c as 1 when it stays hidden, else r_c' against one pixel.
    """
    r_o = np.asarray(r_o, dtype=np.float64)
    r_c = np.asarray(r_c, dtype=np.float64)
    r_cp = np.asarray(r_c_prime, dtype=np.float64)
    grow = np.where(r_c > 0, r_cp / np.maximum(r_c, 1.0), np.where(r_cp > 0, r_cp, 1.0))
    return float(np.mean(w_rc * r_c / np.maximum(r_o, 1.0) + w_rc_prime * grow))


# ---------------------------------------------------------------- component volume

def component_volume_mm3(vertices, faces, medial_points, region):
    """Approximate volume (mm³) of the solid under ``region``: cones from its faces to their medial
    points, V ≈ Σ_f (1/3)·A_f·n_f·(c_f − m_f) over faces with all three vertices in the region."""
    f = np.asarray(faces)[region[faces].all(axis=1)]
    if len(f) == 0:
        return 0.0
    v = vertices[f]
    n2 = face_normals_raw(vertices, f)      # 2·area·normal
    c = v.mean(axis=1)
    m = medial_points[f].mean(axis=1)
    return float(np.abs(np.einsum("ij,ij->i", n2, c - m)).sum() / 6.0)


# ---------------------------------------------------------------- component analysis

def seed_medial_point(axis, vertices, location_mm, min_thickness_mm=0.0):
    """Interior medial point for a stress location: the one of the nearest surface vertex, else
    the nearest medial point in space; -1 when it is degenerate and nothing replaces it.

    Degenerate: thinner (2·radius) than ``min_thickness_mm``, the printer's thinnest pin (the
    material card's ``min_feature_mm``). Such a ball is not a member of the printed part but a
    crease or sliver of its surface (the scanned human at 250 mm: a ball of radius 0.005 mm), and
    eq. 11 from it would thicken a 0.01 mm "component". The seed is then the thinnest ball of
    at least that thickness whose sphere passes within ``min_thickness_mm`` of the location
    (the member the crease lies on, as printed); -1 when there is none (a member thinner than
    the printer makes, for which eq. 11 has no thickness to start from).
    """
    loc = np.asarray(location_mm, dtype=np.float64)
    v = int(cKDTree(vertices).query(loc)[1])
    m = int(axis.surface_nearest[v])
    if m < 0:
        m = int(cKDTree(axis.points).query(loc)[1])
    thick = 2.0 * np.asarray(axis.radius, dtype=np.float64)
    if thick[m] >= min_thickness_mm:
        return m
    gap = np.abs(np.linalg.norm(np.asarray(axis.points) - loc, axis=1) - 0.5 * thick)
    ok = np.flatnonzero((thick >= min_thickness_mm) & (gap <= min_thickness_mm))
    return int(ok[np.argmin(thick[ok])]) if len(ok) else -1


def thin_component(axis, seed, t_t, stop_at_junctions=True):
    """(P,) bool: medial points connected to ``seed`` whose thickness 2·radius < t_t (mm).

    The walk does not pass through junctions (points of degree > 2), paper Fig. 7; the seed is
    always included, so a seed that is itself a junction spreads into each of its branches.
    """
    p = len(axis.points)
    thin = 2.0 * np.asarray(axis.radius) < t_t
    if stop_at_junctions:
        thin &= ~np.asarray(axis.junctions, dtype=bool)
    thin[seed] = True
    e = np.asarray(axis.edges, dtype=np.int64).reshape(-1, 2)
    e = e[thin[e].all(axis=1)]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(p, p))
    _, labels = connected_components(g, directed=False)
    return thin & (labels == labels[seed])


def component_region(axis, component):
    """(V,) bool: surface vertices whose nearest medial point is in ``component``."""
    sn = np.asarray(axis.surface_nearest, dtype=np.int64)
    return (sn >= 0) & component[np.maximum(sn, 0)]


def component_anchors(vertices, axis, component, t_t):
    """Region and anchors of a component for displacement (paper §4.2, "Mesh Displacement").

    Returns ``(region (V,) bool, anchors (V,) int)``. The region is :func:`component_region`
    plus, as in the paper, every vertex closer than t_t/2 to a medial point of the component
    (it lies inside the thickened component, e.g. the floor ring at the foot of a neck); each
    region vertex is displaced away from its nearest medial point *of the component*.
    """
    idx = np.flatnonzero(component)
    sn = np.asarray(axis.surface_nearest, dtype=np.int64)
    anchors = np.full(len(vertices), -1, dtype=np.int64)
    if len(idx) == 0:
        return np.zeros(len(vertices), dtype=bool), anchors
    d, k = cKDTree(np.asarray(axis.points)[idx]).query(np.asarray(vertices, dtype=np.float64))
    own = component_region(axis, component)
    region = own | (d < 0.5 * t_t)
    anchors[region] = idx[k[region]]
    anchors[own] = sn[own]
    # the paper displaces only vertices thinner than t_t: a vertex farther than t_t/2 from its
    # anchor (a far corner that happens to see the component's balls) is not part of it
    far = np.linalg.norm(vertices - np.asarray(axis.points)[np.maximum(anchors, 0)], axis=1)
    region &= far < 0.5 * t_t
    anchors[~region] = -1
    return region, anchors


# ---------------------------------------------------------------- displacement

def medial_tangents(axis):
    """(P,3) unit tangent of the medial curve at each point (0 where undefined).

    Principal direction of Σ d·dᵀ over the point's graph edges (d unit edge vectors), so the sign
    of the edges does not matter; left 0 where that direction does not dominate (a sheet or an
    isolated point).
    """
    pts = np.asarray(axis.points, dtype=np.float64)
    e = np.asarray(axis.edges, dtype=np.int64).reshape(-1, 2)
    out = np.zeros((len(pts), 3))
    if len(e) == 0:
        return out
    d = pts[e[:, 1]] - pts[e[:, 0]]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    dd = d[:, :, None] * d[:, None, :]
    t = np.zeros((len(pts), 3, 3))
    np.add.at(t, e[:, 0], dd)
    np.add.at(t, e[:, 1], dd)
    w, vec = np.linalg.eigh(t)
    ok = w[:, 2] > 2.0 * np.maximum(w[:, 1], 1e-12)
    out[ok] = vec[ok, :, 2]
    return out



def thickening_target(vertices, faces, axis, region, t_t, smooth_rings=None,
                      direction_rings=3, slide_iterations=20, anchors=None, max_amount=None):
    """(V,3) target displacement (mm) thickening ``region`` to t_t (paper §4.2, see module doc).

    ``smooth_rings``: iterations of the region 1-ring mean used for t̄_v; by default enough for the
    averaging to reach about t_t/4 along the surface (at most 50). ``anchors``: (V,) medial point
    each vertex moves away from (default ``axis.surface_nearest``; see :func:`component_anchors`).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    n = len(vertices)
    sn = np.asarray(axis.surface_nearest if anchors is None else anchors, dtype=np.int64)
    region = region & (sn >= 0)
    disp = np.zeros((n, 3))
    if not region.any():
        return disp
    vec = vertices - np.asarray(axis.points)[np.maximum(sn, 0)]
    dist = np.linalg.norm(vec, axis=1)
    t_v = 2.0 * dist
    adj = deform.vertex_adjacency(faces, n)
    avg = deform.mean_operator(adj, region)
    if smooth_rings is None:
        f = np.asarray(faces)[region[faces].all(axis=1)]
        edge = np.linalg.norm(vertices[f] - vertices[np.roll(f, 1, axis=1)], axis=2).mean() \
            if len(f) else 1.0
        smooth_rings = int(np.clip(np.ceil((0.25 * t_t / edge) ** 2), 1, 50))
    t_bar = t_v.copy()
    for _ in range(smooth_rings):  # iterations of a low-pass filter, each vectorised
        t_bar = avg @ t_bar
    u = vec / np.where(dist > 0, dist, 1.0)[:, None]
    # a thin part is a beam (paper eq. 10): thicken it across its axis, i.e. move perpendicular
    # to the medial curve; the ring where a neck meets a flat face then stays in that face
    tan = medial_tangents(axis)[np.maximum(sn, 0)]
    radial = u - np.einsum("ij,ij->i", u, tan)[:, None] * tan
    rn = np.linalg.norm(radial, axis=1, keepdims=True)
    u = np.where(rn > 0.3, radial / np.maximum(rn, 1e-300), u)
    for _ in range(direction_rings):
        u = avg @ u
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    # only the normal part of a move thickens; a region vertex lying on a face that is parallel to
    # the direction (e.g. the floor around the foot of a neck) would merely slide along the
    # surface into its neighbours, so the amount is scaled by cos(u, n̄), n̄ the smoothed normal
    n_bar = deform.vertex_normals(vertices, faces)
    for _ in range(smooth_rings):
        n_bar = avg @ n_bar
    n_bar /= np.maximum(np.linalg.norm(n_bar, axis=1, keepdims=True), 1e-300)
    facing = np.clip(np.einsum("ij,ij->i", u, n_bar), 0.0, 1.0)
    # the paper moves only vertices with t_v < t_t; a soft gate keeps the field continuous there
    # and is 1 for detail up to half the thickening amount above the smoothed thickness
    want = 0.5 * (t_t - t_bar)
    gate = np.clip((t_t - t_v) / np.maximum(want, 1e-12), 0.0, 1.0)
    amount = np.where(region & (t_bar < t_t), want * facing * gate, 0.0)
    if max_amount is not None:  # e.g. (t_t − thinnest thickness of the component)/2
        amount = np.minimum(amount, max_amount)
    disp[region] = amount[region, None] * u[region]
    # region vertices that face away from the move (the floor at the foot of a neck) make room
    # for the thickened wall by sliding in their tangent plane: Jacobi relaxation towards the
    # mean of their neighbours, tangential part only (no normal motion, so no volume change)
    sliders = region & (facing < 0.5) & (t_v < t_t)
    if sliders.any() and slide_iterations and amount.max() > 0:
        x = vertices + disp
        deg = np.asarray(adj.sum(axis=1)).ravel()
        nrm = n_bar[sliders]
        for _ in range(slide_iterations):
            step = (adj @ x)[sliders] / deg[sliders, None] - x[sliders]
            step -= np.einsum("ij,ij->i", step, nrm)[:, None] * nrm
            # never towards the medial axis: that would pinch the component
            step -= np.minimum(np.einsum("ij,ij->i", step, u[sliders]), 0)[:, None] * u[sliders]
            x[sliders] += step
        slide = x[sliders] - vertices[sliders]
        # a slide makes room for the wall, so it never needs to be longer than the thickening
        cap = amount.max() / np.maximum(np.linalg.norm(slide, axis=1), 1e-300)
        disp[sliders] = slide * np.minimum(cap, 1.0)[:, None]
    return disp


# ---------------------------------------------------------------- displacement route

def thicken_region(vertices, faces, axis, region, t_t, anchors=None, **kw):
    """Thickened vertex positions (V,3) mm and info: :func:`thickening_target` then
    ``deform.displace_safely``."""
    target = thickening_target(vertices, faces, axis, region, t_t, anchors=anchors)
    disp, info = deform.displace_safely(vertices, faces, target, **kw)
    info["target_max_mm"] = float(np.linalg.norm(target, axis=1).max())
    return np.asarray(vertices) + disp, info



@dataclass
class Thickening(Candidate):
    """A thickening candidate: vertices displaced, topology kept (paper §4.2).

    ``region_vertices``: (V,) bool mask of the vertices it changes (its components);
    ``displacement``: (V,3) mm, how each vertex moves (zero outside the region);
    ``component_volume_mm3``: volume of the thickened components (eq. 12);
    ``base_vertices``/``faces``: set when the surface was refined before the displacement (new
    points on the old faces, the original vertices first with their indices); ``displacement``
    and ``region_vertices`` then refer to that refined mesh. ``parts`` hold each component's
    region and volumes.
    """

    region_vertices: np.ndarray = None
    displacement: np.ndarray = None
    component_volume_mm3: float = 0.0
    base_vertices: np.ndarray = None
    faces: np.ndarray = None

    def region_faces(self, faces):
        """(F,) bool: faces with at least one vertex in the region."""
        return self.region_vertices[np.asarray(faces)].any(axis=1)

    def overlaps(self, other):
        return bool(np.any(self.region_vertices & other.region_vertices))

    def apply(self, surface):
        """The thickened Surface (new object; ``surface`` is not modified)."""
        v = np.asarray(surface.vertices)
        if self.faces is not None:
            base = np.asarray(self.base_vertices)
            if len(base) < len(v) or not np.array_equal(base[:len(v)], v):
                raise ValueError("candidate was proposed for a different surface")
            out = surface_like(surface, base + self.displacement)
            out.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
            return out
        if len(v) != len(self.displacement):
            raise ValueError("candidate was proposed for a different surface")
        return surface_like(surface, v + self.displacement)

    def base_of(self, surface):
        """(vertices, faces) the displacement applies to (the refined mesh, if any)."""
        if self.faces is not None:
            return np.asarray(self.base_vertices), np.asarray(self.faces)
        return np.asarray(surface.vertices), np.asarray(surface.faces)

    def summary_fields(self):
        d = self.displacement
        if d is None:
            return {"vertices_moved": None, "max_displacement_mm": 0.0,
                    "component_volume_mm3": float(self.component_volume_mm3)}
        return {"vertices_moved": int(np.count_nonzero(np.any(d != 0, axis=1))),
                "max_displacement_mm": float(np.linalg.norm(d, axis=1).max()) if len(d) else 0.0,
                "component_volume_mm3": float(self.component_volume_mm3)}


# ---------------------------------------------------------------- plug-in

def min_seed_thickness_mm(state):
    """Floor (mm) of a component's seed thickness: the material card's ``min_feature_mm`` (the
    thinnest pin the process prints, 1.2 mm FDM), 0 when the analysis has no material."""
    material = getattr(state.analysis, "material", None)
    return float(getattr(material, "min_feature_mm", 0.0) or 0.0)


class ThickenCorrection(Correction):
    """Local thickening as a correction kind (paper §4.2).

    Proposes one component per overstressed load case (its σmax location, worst first) and per
    overstressed medial point not yet covered (``medial.stress_mpa`` > σc), up to
    ``max_components``; then every combination of non-overlapping components (eq. 12).
    """

    kind = "thicken"
    letter = "t"

    #: how a component is thickened: "solid" builds it (module ``solid_thickening``),
    #: "displace" moves the surface (tube map / per-vertex field and ``deform.displace_safely``);
    #: "auto" (the default) builds the components when every one is a tube
    #: (:func:`component_spine`) and displaces them otherwise. On every route a candidate is
    #: measured (the ball radius at its component's medial points on the new surface). A
    #: displacement more than 5 % short of t_t (``displace_safely`` held vertices back: the
    #: plane's wing reached 2.12 of 3.25 mm) is rebuilt as a solid with ``repair=True``, dropped
    #: with its reason with ``repair=False``, and (``repair=None``, the default until the
    #: Table 1 rows are re-run under the rule) proposed as it is, its measured value in its
    #: description; a solid still short after its rebuild is always dropped (issue 12)
    ROUTES = ("auto", "solid", "displace")

    def __init__(self, weight=1.0, max_components=4, c_t=C_T, stop_at_junctions=True,
                 n_steps=4, min_region_vertices=3, route="auto", seed=0, repair=None):
        super().__init__(weight)
        self.repair = None if repair is None else bool(repair)
        if route not in self.ROUTES:
            raise ValueError(f"thicken route must be one of {self.ROUTES}")
        self.route = route
        self.seed = int(seed)
        self.max_components = int(max_components)
        self.c_t = float(c_t)
        self.stop_at_junctions = bool(stop_at_junctions)
        self.n_steps = int(n_steps)
        self.min_region_vertices = int(min_region_vertices)

    # -- component analysis
    def components(self, surface, axis, seeds, sigma_c, min_thickness_mm=0.0):
        """Thin components for ``seeds`` [(location_mm, σm MPa, label)], non-overlapping, worst
        first. Each: dict(seed, t_m, t_d, t_t, sigma_m, medial (P,) bool, region (V,) bool).
        No component starts from a medial point thinner than ``min_thickness_mm`` (mm, see
        :func:`seed_medial_point`); a seed with none is left out."""
        out = []
        covered = np.zeros(len(axis.points), dtype=bool)
        for loc, sigma_m, label in seeds:  # loop over a handful of seeds
            if len(out) >= self.max_components:
                break
            m0 = seed_medial_point(axis, surface.vertices, loc, min_thickness_mm)
            if m0 < 0 or covered[m0]:
                continue
            t_m = 2.0 * float(axis.radius[m0])
            t_d, t_t = target_thickness(t_m, sigma_m, sigma_c, self.c_t)
            comp = thin_component(axis, m0, t_t, self.stop_at_junctions)
            region, anchors = component_anchors(surface.vertices, axis, comp, t_t)
            if region.sum() < self.min_region_vertices or any(
                    np.any(region & c["region"]) for c in out):
                covered |= comp
                continue
            covered |= comp
            anchor_pts = np.asarray(axis.points)[np.maximum(anchors, 0)]
            out.append({"seed": m0, "label": label, "location_mm": np.asarray(loc, float),
                        "t_m": t_m, "t_d": t_d, "t_t": t_t, "sigma_m": float(sigma_m),
                        "t_min": 2.0 * float(np.min(np.asarray(axis.radius)[comp])),
                        "medial": comp, "region": region, "anchors": anchors,
                        "component_volume_mm3": component_volume_mm3(
                            surface.vertices, surface.faces, anchor_pts, region)})
        return out

    def seeds(self, state, axis):
        sc = state.critical_stress_mpa
        seeds = []
        for c in state.overstressed_cases():  # loop over load cases
            ratio, loc = state.overstress(c)
            seeds.append((loc, ratio * sc, f"case {c.id}"))  # σm as the same ratio of σc
        stress = getattr(axis, "stress_mpa", None)
        if stress is not None:
            hot = np.flatnonzero(np.asarray(stress) > sc)
            hot = hot[np.argsort(-np.asarray(stress)[hot])]
            seeds += [(axis.points[i], float(stress[i]), f"medial point {i}") for i in hot]
        return seeds

    def propose(self, state):
        surface = state.surface
        axis = state.medial(interior=True)
        comps = self.components(surface, axis, self.seeds(state, axis),
                                state.critical_stress_mpa, min_seed_thickness_mm(state))
        route = self.route
        if route == "auto":
            tubes = [component_spine(axis, c["medial"], c["t_t"]) is not None for c in comps]
            route = "solid" if comps and all(tubes) else "displace"
        if route == "solid":
            return self.solid_candidates_for(surface, axis, comps)
        return self.candidates_for(surface, axis, comps)

    def solid_candidates_for(self, surface, axis, comps):
        """The solid route's candidates (:func:`solid_thickening.solid_candidates`)."""
        return solid_thickening.solid_candidates(surface, axis, comps, kind=self.kind,
                                                 seed=self.seed)

    def candidates_for(self, surface, axis, comps):
        """One candidate per non-empty subset of ``comps`` (they are pairwise disjoint).

        A candidate whose measured thickness misses t_t by more than
        ``solid_thickening.REACHED_TOLERANCE`` is replaced by the solid route's candidate of
        the same components (``repair=True``), or carries ``info["dropped"]``
        (``repair=False``); with ``repair=None`` it is kept as it is.
        A tube-like component (:func:`component_spine`) gets the tube map of
        :func:`tube_field`, after the surface round it is refined so that straight triangles
        follow it (``deform.refine_for_field``); other components (sheets) the per-vertex field of
        :func:`thickening_target`.
        """
        v0, f0 = np.asarray(surface.vertices), np.asarray(surface.faces)
        vol0 = mesh_volume_mm3(v0, f0)
        fields = []
        for c in comps:
            spine = component_spine(axis, c["medial"], c["t_t"])
            c["spine"] = spine
            if spine is not None:
                fields.append(functools.partial(
                    tube_field, spine=spine, t_t=c["t_t"],
                    max_amount=0.5 * (c["t_t"] - c["t_min"]), with_direction=True))

        def all_fields(points, normals):
            d, u = np.zeros_like(points), np.zeros_like(points)
            for fld in fields:  # a handful of components
                di, ui = fld(points, normals)
                d += di
                u = np.where(np.any(ui != 0, axis=1)[:, None], ui, u)
            return d, u

        v, f = v0, f0
        if fields:
            # triangles a quarter of the growth across follow the map; smaller ones would only
            # make the tet mesh finer (TetGen grades from the smallest surface feature)
            grow = max(0.5 * (c["t_t"] - c["t_min"]) for c in comps if c["spine"] is not None)
            v, f, _ = deform.refine_for_field(v0, f0, all_fields,
                                              min_edge_mm=max(0.05, 0.25 * grow))
        refined = len(v) > len(v0) or not np.array_equal(f, f0)
        normals = deform.unit_vertex_normals(v, f)
        targets, regions = [], []
        for c in comps:
            pad = np.zeros(len(v) - len(v0), dtype=bool)
            if c["spine"] is not None:
                tgt = tube_field(v, normals, c["spine"], c["t_t"],
                                 max_amount=0.5 * (c["t_t"] - c["t_min"]))
            else:
                anchors = np.concatenate([c["anchors"], np.full(len(pad), -1)])
                tgt = thickening_target(v, f, axis, np.concatenate([c["region"], pad]),
                                        c["t_t"], anchors=anchors,
                                        max_amount=0.5 * (c["t_t"] - c["t_min"]))
            targets.append(deform.keep_flat_faces_flat(v, f, tgt))
            regions.append(np.concatenate([c["region"], pad]) | np.any(tgt != 0, axis=1))
        out, solid_added = [], {}
        for k in range(1, len(comps) + 1):
            for subset in itertools.combinations(range(len(comps)), k):  # ≤ 2^4 − 1 subsets
                target = np.sum([targets[i] for i in subset], axis=0)
                disp, info = deform.displace_safely(v, f, target, n_steps=self.n_steps)
                if not np.any(disp):
                    continue
                parts = []
                for i in subset:
                    c = comps[i]
                    part_disp = np.where(regions[i][:, None], disp, 0.0)
                    parts.append({
                        "region": regions[i], "t_t": c["t_t"], "t_m": c["t_m"],
                        "t_d": c["t_d"], "sigma_m": c["sigma_m"], "label": c["label"],
                        "tube": c["spine"] is not None,
                        "added_volume_mm3": mesh_volume_mm3(v + part_disp, f) - vol0,
                        "component_volume_mm3": float(c["component_volume_mm3"]),
                    })
                region = np.any([p["region"] for p in parts], axis=0)
                desc = "; ".join(f"thicken {p['label']}: {p['t_m']:.2f} → {p['t_t']:.2f} mm"
                                 for p in parts)
                # no vertex moves farther than the thickest-needed increase (t_t − t_min)/2
                info.update(n_components=len(parts), route="displace",
                            tube_components=int(sum(p["tube"] for p in parts)),
                            t_t_mm=float(max(p["t_t"] for p in parts)),
                            refined_vertices=int(len(v) - len(v0)),
                            thickening_amount_mm=float(max(0.5 * (comps[i]["t_t"]
                                                                  - comps[i]["t_min"])
                                                           for i in subset)))
                # what the displaced surface reaches, measured as on the solid route
                reached = [float(np.min(offset_solid.reached_thickness_mm(
                    v + disp, f, np.asarray(axis.points)[comps[i]["medial"]]))) for i in subset]
                info.update(reached_min_mm=float(min(reached)),
                            reached_over_target=float(min(r / comps[i]["t_t"] for r, i in
                                                          zip(reached, subset))))
                # the description says what the surface reaches, not only what was aimed at
                desc = "; ".join(f"thicken {p['label']}: {p['t_m']:.2f} → {p['t_t']:.2f} mm "
                                 f"(measured {r:.2f} mm)" for p, r in zip(parts, reached))
                miss = [(p, r) for p, r in zip(parts, reached)
                        if r < (1.0 - solid_thickening.REACHED_TOLERANCE) * p["t_t"]]
                if miss and self.repair is True:
                    # issue 12: a candidate is what it says. The displacement stopped short
                    # (displace_safely held vertices back), so the subset is rebuilt as a solid,
                    # whose thickness is measured in turn (dropped, with the reason, if short)
                    why = "; ".join(f"{p['label']}: displacement reached {r:.2f} of "
                                    f"{p['t_t']:.2f} mm" for p, r in miss)
                    sol = solid_thickening.solid_candidate(
                        surface, axis, comps, subset, kind=self.kind, seed=self.seed,
                        single_added=solid_added)
                    sol.info["repaired_from"] = f"{why}; rebuilt as a solid"
                    sol.description += " (rebuilt as a solid: the displacement reached " + \
                        ", ".join(f"{r:.2f}" for _, r in miss) + " mm)"
                    out.append(sol)
                    continue
                if miss and self.repair is False:
                    info["dropped"] = "; ".join(
                        f"{p['label']}: measured {r:.2f} mm < 0.95·t_t {p['t_t']:.2f} mm"
                        for p, r in miss)
                out.append(Thickening(
                    kind=self.kind, description=desc, region_vertices=region,
                    displacement=disp, added_volume_mm3=mesh_volume_mm3(v + disp, f) - vol0,
                    component_volume_mm3=float(sum(p["component_volume_mm3"] for p in parts)),
                    sigma_before_mpa=float(max(p["sigma_m"] for p in parts)),
                    info=info, parts=parts,
                    base_vertices=v if refined else None, faces=f if refined else None))
        return out

    # -- evaluation
    def effectiveness(self, candidate, evaluation, state):
        s = np.asarray(evaluation.surface_von_mises_mpa, dtype=np.float64)
        sig = [float(s[p["region"]].max()) for p in candidate.parts]
        candidate.info["sigma_components_after_mpa"] = ", ".join(f"{x:.3f}" for x in sig)
        return effectiveness(sig, state.critical_stress_mpa,
                             [p["added_volume_mm3"] for p in candidate.parts],
                             [p["component_volume_mm3"] for p in candidate.parts])

    def visual_impact(self, candidate, evaluation, state):
        from stressrelief.core import render

        up = getattr(state.options, "up", (0, 0, 1)) if state.options is not None else (0, 0, 1)
        v0, f = candidate.base_of(state.surface)
        r_o = render.visual_profile(v0, f, np.ones(len(f), dtype=bool), up=up)
        vals = []
        if isinstance(candidate, solid_thickening.SolidThickening):
            v1, f1 = candidate.new_vertices, candidate.new_faces
            for p in candidate.parts:  # a handful of components
                r_c = render.visual_profile(v0, f, p["region_before"][f].all(axis=1), up=up)
                r_cp = render.visual_profile(v1, f1, p["region"][f1].all(axis=1), up=up)
                vals.append(visual_impact(r_o, r_c, r_cp))
            return float(np.mean(vals))
        v1 = v0 + candidate.displacement
        for p in candidate.parts:  # a handful of components
            fm = p["region"][f].all(axis=1)
            r_c = render.visual_profile(v0, f, fm, up=up)
            r_cp = render.visual_profile(v1, f, fm, up=up)
            vals.append(visual_impact(r_o, r_c, r_cp))
        return float(np.mean(vals))


register(ThickenCorrection.kind, ThickenCorrection)
