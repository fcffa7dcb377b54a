# SPDX-License-Identifier: LGPL-2.1-or-later
"""Local thickening (paper §4.2): component analysis, displacement, validity, eqs. 11–13.

Geometry: an analytic surface of revolution — two round blocks (radius 8 mm) joined by a thin
neck (radius 2 mm, 20 mm long) with a small bump on the neck — and its analytic medial axis (points
on the z axis with the local radius), so every expected number is known in closed form.
"""

from dataclasses import dataclass

import numpy as np
import pytest

from stressrelief.core.corrections import (
    base,
    deform,
    solid_thickening,
    thicken,
    tube_map,
    validity,
)

R_BLOCK, R_NECK = 8.0, 2.0
Z_NECK = (10.0, 30.0)   # neck between z = 10 and z = 30 mm
Z_TOP = 40.0
BUMP = dict(z=20.0, theta=0.0, height=0.3, width=0.8)  # mm


def _profile(h):
    """Closed profile (rho, z) from the bottom pole to the top pole, sampled every ~h mm."""
    a, b = Z_NECK
    corners = np.array([[0, 0], [R_BLOCK, 0], [R_BLOCK, a], [R_NECK, a], [R_NECK, b],
                        [R_BLOCK, b], [R_BLOCK, Z_TOP], [0, Z_TOP]], dtype=float)
    pts = [corners[:1]]
    for p, q in zip(corners[:-1], corners[1:]):
        n = max(1, int(round(np.linalg.norm(q - p) / h)))
        s = np.linspace(0, 1, n + 1)[1:, None]
        pts.append(p + s * (q - p))
    return np.vstack(pts)


def dumbbell(h=0.5, n_theta=48, bump=True):
    """(vertices, faces, on_neck) of the revolved profile; faces outward."""
    prof = _profile(h)
    ring = prof[1:-1]                      # rho > 0 rows
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    rho = np.repeat(ring[:, 0], n_theta)
    z = np.repeat(ring[:, 1], n_theta)
    tt = np.tile(th, len(ring))
    a, b = Z_NECK
    on_neck = (np.abs(rho - R_NECK) < 1e-9) & (z > a + 1e-9) & (z < b - 1e-9)
    if bump:
        dth = np.angle(np.exp(1j * (tt - BUMP["theta"])))
        d2 = (z - BUMP["z"]) ** 2 + (R_NECK * dth) ** 2
        rho = rho + np.where(on_neck, BUMP["height"] * np.exp(-d2 / BUMP["width"] ** 2), 0.0)
    v = np.column_stack([rho * np.cos(tt), rho * np.sin(tt), z])
    v = np.vstack([[0, 0, 0], v, [0, 0, Z_TOP]])
    nr = len(ring)
    idx = 1 + np.arange(nr * n_theta).reshape(nr, n_theta)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 3)
    bottom = np.stack([np.zeros(n_theta, int), nxt[0], idx[0]], -1)
    top = np.stack([np.full(n_theta, len(v) - 1), idx[-1], nxt[-1]], -1)
    f = np.vstack([bottom, quads_a, quads_b, top]).astype(np.int64)
    if base.mesh_volume_mm3(v, f) < 0:
        f = f[:, ::-1]
    on_neck = np.r_[False, on_neck, False]
    return v, f, on_neck


@dataclass
class AxisStub:
    """Analytic medial axis with the MedialAxis fields thickening reads."""

    points: np.ndarray
    radius: np.ndarray
    edges: np.ndarray
    surface_nearest: np.ndarray
    junctions: np.ndarray
    stress_mpa: np.ndarray = None
    interior: bool = True


def analytic_axis(v, h=0.5):
    """Points on the z axis every h; radius R_NECK inside the neck, R_BLOCK in the blocks.
    Each vertex maps to the axis point at its height (block vertices to a block point)."""
    a, b = Z_NECK
    z = np.arange(h / 2, Z_TOP, h)
    neck = (z > a) & (z < b)
    pts = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    rad = np.where(neck, R_NECK, R_BLOCK)
    edges = np.column_stack([np.arange(len(z) - 1), np.arange(1, len(z))])
    k = np.clip(np.round((v[:, 2] - h / 2) / h).astype(int), 0, len(z) - 1)
    rho = np.hypot(v[:, 0], v[:, 1])
    vneck = (v[:, 2] > a + 1e-9) & (v[:, 2] < b - 1e-9) & (rho < R_NECK + 0.5)
    block_k = np.where(v[:, 2] <= a + 1e-9, np.flatnonzero(~neck & (z < a)).max(),
                       np.flatnonzero(~neck & (z > b)).min())
    k = np.where(vneck, np.clip(k, np.flatnonzero(neck).min(), np.flatnonzero(neck).max()),
                 np.where((v[:, 2] > a - 1e-9) & (v[:, 2] < b + 1e-9), block_k, k))
    return AxisStub(pts, rad, edges, k, np.zeros(len(z), bool))


def test_eq11_threshold():
    t_d, t_t = thicken.target_thickness(4.0, 3.375 * 2.0, 2.0)
    assert t_d == pytest.approx(6.0)
    assert t_t == pytest.approx(6.6)


def test_component_is_the_neck_and_stops_at_junctions():
    v, f, on_neck = dumbbell(bump=False)
    ax = analytic_axis(v)
    seed = thicken.seed_medial_point(ax, v, [R_NECK, 0, 12.0])
    assert ax.points[seed, 2] == pytest.approx(12.0, abs=0.3)
    comp = thicken.thin_component(ax, seed, t_t=6.6)
    assert np.all(comp == (ax.radius < 3.3))           # exactly the neck points
    region = thicken.component_region(ax, comp)
    assert np.array_equal(region, on_neck)
    # a junction in the middle of the neck limits the walk to one side of it
    ax.junctions[np.argmin(np.abs(ax.points[:, 2] - 20.0))] = True
    half = thicken.thin_component(ax, seed, t_t=6.6)
    assert half.sum() < comp.sum() and ax.points[half, 2].max() < 20.0


def _hausdorff(v0, f, v1):
    import trimesh

    a = trimesh.Trimesh(v0, f, process=False)
    b = trimesh.Trimesh(v1, f, process=False)
    d1 = np.abs(trimesh.proximity.signed_distance(b, v0)).max()
    d2 = np.abs(trimesh.proximity.signed_distance(a, v1)).max()
    return max(d1, d2)


def test_thicken_neck_to_threshold_keeping_detail_and_validity():
    import manifold3d

    from stressrelief.core import surface

    v, f, on_neck = dumbbell(bump=True)
    ax = analytic_axis(v)
    t_t = 6.6
    region = thicken.component_region(ax, thicken.thin_component(ax, 40, t_t))
    assert ax.radius[40] == R_NECK
    v1, info = thicken.thicken_region(v, f, ax, region, t_t)
    d = np.linalg.norm(v1 - v, axis=1)
    # vertices outside the region do not move at all
    assert np.all(d[~region] == 0.0)
    # the neck radius reaches t_t/2 = 3.3 mm away from the bump and the neck ends
    rho0, rho1 = np.hypot(v[:, 0], v[:, 1]), np.hypot(v1[:, 0], v1[:, 1])
    z = v[:, 2]
    away = on_neck & (np.abs(z - BUMP["z"]) > 3) & (z > 13) & (z < 27)
    assert np.allclose(rho1[away], t_t / 2, atol=0.05), (rho1[away].min(), rho1[away].max())
    # the bump is still there relative to its neighbourhood (same height within 25 %)
    tip = np.argmax(np.where(on_neck, rho0, 0))
    ring = on_neck & (np.abs(z - z[tip]) < 0.01)
    far = ring & (np.abs(np.angle(np.exp(1j * np.arctan2(v[:, 1], v[:, 0])))) > 1.5)
    bump0 = rho0[tip] - rho0[far].mean()
    bump1 = rho1[tip] - rho1[far].mean()
    assert bump0 == pytest.approx(0.3, abs=0.02)
    assert bump1 == pytest.approx(bump0, rel=0.25), (bump0, bump1)
    # watertight, manifold, no self-intersections (manifold3d + the surface validator)
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v1.astype(np.float32),
                                            tri_verts=f.astype(np.uint32)))
    assert m.status() == manifold3d.Error.NoError
    assert m.volume() > base.mesh_volume_mm3(v, f)
    s = surface.validate(v1, f)
    assert len(s.faces) == len(f)
    assert len(surface.self_intersections(v1, f)) == 0
    # Hausdorff distance to the input is below the thickening amount (t_t/2 - r = 1.3 mm)
    amount = t_t / 2 - R_NECK
    h = _hausdorff(v, f, v1)
    assert 0.9 * amount < h <= amount + 1e-6, (h, amount, info)


def test_validity_check_rejects_intersection_and_flip():
    v, f, on_neck = dumbbell(h=1.0, n_theta=24, bump=False)
    ref = validity._unit(validity.face_normals(v, f))
    assert not validity.invalid_faces(v, f, ref, np.ones(len(v), bool)).any()
    # push one neck vertex through the opposite wall of the neck: must be caught
    i = np.flatnonzero(on_neck)[5]
    v2 = v.copy()
    v2[i, :2] *= -2.0
    moved = np.zeros(len(v), bool)
    moved[i] = True
    assert validity.invalid_faces(v2, f, ref, moved).any()
    # the stepping refuses that move: the vertex stops where the mesh is still valid
    target = np.zeros_like(v)
    target[i] = v2[i] - v[i]
    disp, info = deform.displace_safely(v, f, target)
    assert info["vertices_stopped"] == 1
    assert not validity.invalid_faces(v + disp, f, ref, moved).any()
    assert np.all(disp[np.arange(len(v)) != i] == 0)


def test_effectiveness_eq12_hand_computation():
    # two components: stresses after 1.5 and 1.0 MPa, σc = 2 MPa; added 10/40 and 5/50 mm³
    de = thicken.effectiveness([1.5, 1.0], 2.0, [10.0, 5.0], [40.0, 50.0])
    assert de == pytest.approx(0.8 * (0.75 * 0.5) + 0.2 * 0.5 * (0.25 + 0.1))
    # lower remaining stress => lower cost
    assert thicken.effectiveness([1.0], 2.0, [1], [10]) < thicken.effectiveness([1.9], 2.0, [1],
                                                                                [10])


def test_visual_impact_eq13_and_gamma_eq9_hand_computation():
    r_o = np.array([1000, 800, 800, 800, 800])
    r_c = np.array([100, 50, 50, 0, 40])
    r_cp = np.array([150, 60, 50, 0, 80])
    dv = thicken.visual_impact(r_o, r_c, r_cp)
    hand = np.mean([0.3 * 0.1 + 0.7 * 1.5, 0.3 * 50 / 800 + 0.7 * 1.2, 0.3 * 50 / 800 + 0.7,
                    0.0 + 0.7 * 1.0, 0.3 * 40 / 800 + 0.7 * 2.0])
    assert dv == pytest.approx(hand)
    assert base.gamma_cost(2.0, 0.5, dv) == pytest.approx(2.0 * (0.7 * 0.5 + 0.3 * hand))


def test_registry():
    from stressrelief.core import corrections

    assert "thicken" in corrections.available()
    assert isinstance(corrections.get("thicken"), thicken.ThickenCorrection)
    from stressrelief.core.errors import InputError

    with pytest.raises(InputError):
        corrections.get("nonsense")


# ---------------------------------------------------------------- tube map (junctions)

def _neck_component(v, t_t=6.6):
    ax = analytic_axis(v)
    return ax, thicken.thin_component(ax, 40, t_t)


def test_component_spine_follows_the_neck_axis():
    v, _, _ = dumbbell(bump=False)
    ax, comp = _neck_component(v)
    spine = tube_map.component_spine(ax, comp, 6.6)
    p, r = spine["points"], spine["radius"]
    assert np.allclose(p[:, :2], 0.0, atol=1e-12) and np.allclose(r, R_NECK)
    assert sorted([p[0, 2], p[-1, 2]]) == pytest.approx([10.25, 29.75])
    assert np.diff(p[:, 2]).max() <= 6.6 / 4 + 1e-9
    # a sheet (medial points spread across a plane, no dominant path) is not a tube
    g = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1).reshape(-1, 2)
    idx = np.arange(100).reshape(10, 10)
    grid = np.vstack([np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()]),
                      np.column_stack([idx[:-1].ravel(), idx[1:].ravel()])])
    sheet = AxisStub(np.column_stack([g, np.zeros(len(g))]), np.full(len(g), 0.5), grid,
                     np.zeros(0, int), np.zeros(len(g), bool))
    assert tube_map.component_spine(sheet, np.ones(len(g), bool), 1.0) is None


def _strip_axis(half_width_mm, radius_mm, scatter_mm=0.0, length_mm=20.0, seed=0):
    """Medial points of a straight bar 20 mm long: 3 rows across ±half_width (the medial ridge
    of a flat w × h cross-section has half-width (w − h)/2, radius h/2), 0.5 mm apart along it;
    a round bar is half-width 0 (its tessellation scatters the points by ``scatter_mm``)."""
    zs = np.arange(0.0, length_mm + 1e-9, 0.5)
    xs = np.array([-half_width_mm, 0.0, half_width_mm])
    pts = np.array([[x, 0.0, z] for z in zs for x in xs])
    pts[:, :2] += np.random.default_rng(seed).normal(0.0, scatter_mm, (len(pts), 2))
    idx = np.arange(len(pts)).reshape(len(zs), 3)
    edges = np.vstack([np.column_stack([idx[:-1].ravel(), idx[1:].ravel()]),
                       np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()])])
    return AxisStub(pts, np.full(len(pts), radius_mm), edges, np.zeros(0, int),
                    np.zeros(len(pts), bool))


def test_a_flat_bar_is_not_a_tube_but_a_tessellated_round_one_is():
    # the human's arm at 250 mm: about 12 × 8 mm, ridge half-width 2 mm, radius 4 mm; its tube
    # map folded the wide sides (95 faces), so it must go to the per-vertex (sheet) field
    flat = _strip_axis(2.0, 4.0)
    assert tube_map.component_spine(flat, np.ones(len(flat.points), bool), 9.0) is None
    # a round bar's medial points on the axis, scattered by 3 % of the radius: a tube
    rnd = _strip_axis(0.0, 2.0, scatter_mm=0.06)
    spine = tube_map.component_spine(rnd, np.ones(len(rnd.points), bool), 4.4)
    assert spine is not None
    assert np.abs(spine["points"][:, :2]).max() < 0.25 and np.allclose(spine["radius"], 2.0)


def test_tube_thickening_grows_the_neck_into_its_junctions_and_stays_valid():
    import functools

    import manifold3d

    from stressrelief.core import surface

    t_t = 6.6
    amount = t_t / 2 - R_NECK                       # 1.3 mm
    v, f, on_neck = dumbbell(bump=True)
    ax, comp = _neck_component(v, t_t)
    spine = tube_map.component_spine(ax, comp, t_t)
    fld = functools.partial(tube_map.tube_field, spine=spine, t_t=t_t, with_direction=True)
    v2, f2, target = deform.refine_for_field(v, f, fld, min_edge_mm=0.25 * amount)
    assert np.array_equal(v2[:len(v)], v)           # original vertices keep their indices
    target = deform.keep_flat_faces_flat(v2, f2, target)
    disp, info = deform.displace_safely(v2, f2, target)
    assert info["vertices_stopped"] == 0 and info["fraction_applied_min"] == 1.0
    v3 = v2 + disp
    rho0, rho1 = np.hypot(v2[:, 0], v2[:, 1]), np.hypot(v3[:, 0], v3[:, 1])
    z = v2[:, 2]
    # the neck reaches t_t/2 along its whole length, the two rings at the block faces included
    ring = (np.abs(rho0 - R_NECK) < 1e-9) & (np.abs(np.abs(z - 20.0) - 10.0) < 1e-9)
    away = (np.abs(rho0 - R_NECK) < 1e-9) & (np.abs(z - 20.0) < 10.0) \
        & (np.abs(z - BUMP["z"]) > 3)
    assert ring.sum() == 96
    assert np.allclose(rho1[ring], t_t / 2, rtol=0.02), (rho1[ring].min(), rho1[ring].max())
    assert np.allclose(rho1[away], t_t / 2, rtol=0.02)
    # the block faces the neck meets are pushed aside in their own plane: still exactly flat
    face = (np.abs(np.abs(z - 20.0) - 10.0) < 1e-9) & (rho0 > R_NECK + 1e-9)
    assert np.abs(v3[face, 2] - z[face]).max() < 1e-9
    assert rho1[face].min() > t_t / 2                # nothing overrun by the grown ring
    # the push fades out: block-face vertices beyond r + 2.5·amount did not move at all
    d = np.linalg.norm(disp, axis=1)
    assert np.all(d[face & (rho0 > R_NECK + 2.5 * amount + 1e-9)] == 0.0)
    assert np.all(d[np.abs(z - 20.0) > 10.0 + 1e-9] == 0.0)   # the blocks themselves
    assert d.max() <= amount + 1e-9                  # nothing moves farther than the growth
    # the bump rides along (same height within 25 %)
    tip = np.argmax(np.where(on_neck, rho0[:len(v)], 0))
    bump1 = rho1[tip] - t_t / 2
    assert bump1 == pytest.approx(BUMP["height"], rel=0.25)
    # closed, manifold, no self-intersection; added volume = the grown cylinder (within 5 %)
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v3.astype(np.float32),
                                            tri_verts=f2.astype(np.uint32)))
    assert m.status() == manifold3d.Error.NoError
    assert len(surface.self_intersections(v3, f2)) == 0
    added = base.mesh_volume_mm3(v3, f2) - base.mesh_volume_mm3(v, f)
    assert added == pytest.approx(np.pi * ((t_t / 2) ** 2 - R_NECK ** 2) * 20.0, rel=0.05)


def test_flip_coplanar_edges_makes_a_flat_fan_delaunay_and_keeps_the_shape():
    # a unit square with 17 points on each of its two far sides, fanned from the corner (0, 0)
    s = np.linspace(0.0, 1.0, 17)
    ring = np.vstack([[[0.0, 0.0]], np.column_stack([1 + 0 * s, s]),
                      np.column_stack([s[::-1], 1 + 0 * s])[1:]])
    v = np.column_stack([ring, np.zeros(len(ring))])
    f = np.array([[0, i, i + 1] for i in range(1, len(v) - 1)])
    assert np.all(validity.face_normals(v, f)[:, 2] > 0)
    f2 = deform.flip_coplanar_edges(v, f)
    n1 = validity.face_normals(v, f2)
    assert np.all(n1[:, 2] > 0)                       # orientation kept, nothing flipped over
    assert np.linalg.norm(n1, axis=1).sum() == pytest.approx(2.0)  # same area (2·1 mm²)
    # Delaunay: for every interior edge the two opposite angles sum to at most π
    def opposite_angle_sums(faces):
        sums = {}
        for tri in faces:
            for k in range(3):
                a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
                u, w = v[a] - v[c], v[b] - v[c]
                ang = np.arctan2(np.linalg.norm(np.cross(u, w)), u @ w)
                sums.setdefault(tuple(sorted((a, b))), []).append(ang)
        return [sum(x) for x in sums.values() if len(x) == 2]
    assert max(opposite_angle_sums(f)) > np.pi + 0.5     # the fan is far from Delaunay
    assert max(opposite_angle_sums(f2)) <= np.pi + 1e-9
    # faces that are not coplanar are never flipped (that would change the shape)
    tent = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0.5], [0.5, -1, 0.5]], dtype=float)
    ft = np.array([[0, 1, 2], [1, 0, 3]])
    assert np.array_equal(deform.flip_coplanar_edges(tent, ft), ft)


def test_intersection_with_a_long_face_is_found():
    # 200 small triangles in a row, and one 100 mm strip above them; pushing a small one up
    # through the strip must be caught even though the strip's size dwarfs the pair search
    k = np.arange(200)
    small = np.stack([np.column_stack([0.5 * k, 0 * k, 0 * k]),
                      np.column_stack([0.5 * k + 0.4, 0 * k, 0 * k]),
                      np.column_stack([0.5 * k + 0.2, 0.4 + 0 * k, 0 * k])], axis=1)
    strip = np.array([[[-1.0, -1.0, 1.0], [101.0, -1.0, 1.0], [50.0, 3.0, 1.0]]])
    tri = np.vstack([small, strip])
    v = tri.reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    assert not validity.intersecting_faces(v, f, np.arange(200)).any()
    v2 = v.copy()
    v2[3 * 150 + 2, 2] = 2.0          # apex of small face 150 pokes through the strip
    hit = validity.intersecting_faces(v2, f, [150])
    assert hit[150] and hit[200] and hit.sum() == 2


# ---------------------------------------------------------------- thickening by construction

def test_round_union_is_a_circular_fillet_of_radius_r_between_perpendicular_planes():
    from stressrelief.core.corrections import offset_solid

    r = 2.0
    # planes x = 0 and y = 0 (a = x, b = y distances): the zero set in the corner is the circle
    # of radius r round (r, r), tangent to both planes at distance r from the corner
    th = np.linspace(np.pi, 1.5 * np.pi, 50)
    x, y = r + r * np.cos(th), r + r * np.sin(th)
    assert np.allclose(offset_solid.round_union(x, y, r), 0.0, atol=1e-12)
    # beyond the fillet it is the plain union (min)
    assert offset_solid.round_union(np.array([3.0]), np.array([-1.0]), r)[0] == -1.0


def _neck_core(fig_zc=34.0, x0=-27.0, x1=2.0, step=0.2):
    from stressrelief.core.corrections import offset_solid

    return offset_solid.tube_core(np.array([[x0, 0.0, fig_zc], [x1, 0.0, fig_zc]]), step)


def test_offset_union_thickens_the_neck_to_t_t_with_fillets_and_keeps_the_rest():
    """The built-in weak figure's 3 mm neck built to 5 mm: the output is one closed manifold
    without self-intersections; measured thickness along the neck ≥ t_t; the joints' concave
    radius is near the fillet radius; input vertices away from the neck are kept exactly."""
    from stressrelief.core import examples, intersections
    from stressrelief.core.corrections import offset_solid

    fig = examples.weak_figure(max_edge_mm=4.5)
    v0, f0 = fig.vertices, fig.faces
    t_t = 5.0
    core = _neck_core()
    v, f, info = offset_solid.offset_union(v0, f0, [core], t_t)
    assert info["fillet_mm"] == pytest.approx(0.5 * t_t)
    # closed, consistently oriented, manifold: every edge on exactly two faces, opposite ways
    e = np.sort(np.column_stack([f.ravel(), np.roll(f, -1, axis=1).ravel()]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert len(intersections.self_intersections(v, f)) == 0
    assert base.mesh_volume_mm3(v, f) > base.mesh_volume_mm3(v0, f0)
    # thickness along the neck (between the fillets), measured on the output
    on_neck = core[(core[:, 0] > -23.0) & (core[:, 0] < -3.0)]
    t = offset_solid.reached_thickness_mm(v, f, on_neck)
    assert t.min() >= t_t and t.max() < 1.08 * t_t
    # joints without notches: the smallest concave radius round the neck, at the level-set
    # resolution, is most of the fillet radius (5° kink where the fillet runs out, see doc)
    near = np.linalg.norm(v[:, None, 1:] - np.array([0.0, 34.0]), axis=2).ravel() < 8.0
    fm = near[f].all(axis=1) & (v[f][:, :, 0] > -31).all(axis=1) & (v[f][:, :, 0] < 6).all(axis=1)
    rad = offset_solid.min_concave_radius_mm(v, f, fm, scale_mm=info["edge_mm"])
    assert rad > 0.9 * info["fillet_mm"]
    # every input vertex farther than t_t/2 + r_f + 2h from the core is in the output, exactly
    reach = 0.5 * t_t + info["fillet_mm"] + 2 * info["edge_mm"]
    from scipy.spatial import cKDTree

    far = cKDTree(core).query(v0)[0] > reach
    d = cKDTree(v).query(v0[far])[0]
    assert np.all(d == 0.0)
    # and nothing of the output lies farther from the core than that, except input vertices
    new = cKDTree(v0).query(v)[0] > 0
    assert np.all(cKDTree(core).query(v[new])[0] <= reach + 1e-9)


def test_grid_signed_distance_sign_agrees_with_ray_tests():
    from stressrelief.core import examples
    from stressrelief.core.corrections import offset_solid

    fig = examples.weak_figure(max_edge_mm=4.5)
    v, f = fig.vertices, fig.faces
    ax = [np.linspace(v.min(0)[k] - 2, v.max(0)[k] + 2, 24) + 0.0123 for k in range(3)]
    pts = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
    sd = offset_solid.grid_signed_distance(v, f, pts)
    assert np.array_equal(sd < 0, fig.to_trimesh().contains(pts))
    # |sd| is the distance to the mesh (box body: interior points below its top face); the
    # k-nearest-face search may pick a neighbour of the nearest face: under 1 µm more
    inside_body = (pts[:, 0] > 1) & (pts[:, 0] < 49) & (np.abs(pts[:, 1]) < 19) \
        & (pts[:, 2] > 1) & (pts[:, 2] < 20)
    want = np.min(np.column_stack([pts[:, 0], 50 - pts[:, 0], 20 - np.abs(pts[:, 1]),
                                   pts[:, 2], 40 - pts[:, 2]]), axis=1)
    err = -sd[inside_body] - want[inside_body]
    assert np.all(err > -1e-9) and np.all(err < 1e-3)  # mm


def test_offset_union_thickens_a_sheet_from_its_medial_surface():
    """A 1.2 mm plate standing on a block, its mid-plane as the core, built to 3 mm: measured
    thickness over the plate ≥ t_t, one closed manifold."""
    from stressrelief import _paths

    _paths.add_site_packages()
    import manifold3d as m3d

    from stressrelief.core.corrections import offset_solid

    block = m3d.Manifold.cube((30.0, 20.0, 10.0)).translate((-15.0, -10.0, 0.0))
    plate = m3d.Manifold.cube((20.0, 1.2, 16.0)).translate((-10.0, -0.6, 9.0))
    mesh = (block + plate).to_mesh64()
    v0 = np.asarray(mesh.vert_properties)[:, :3]
    f0 = np.asarray(mesh.tri_verts, dtype=np.int64)
    xs, zs = np.meshgrid(np.arange(-9.0, 9.01, 0.25), np.arange(10.0, 24.51, 0.25))
    core = np.column_stack([xs.ravel(), np.zeros(xs.size), zs.ravel()])
    t_t = 3.0
    v, f, info = offset_solid.offset_union(v0, f0, [core], t_t)
    e = np.sort(np.column_stack([f.ravel(), np.roll(f, -1, axis=1).ravel()]), axis=1)
    assert np.all(np.unique(e, axis=0, return_counts=True)[1] == 2)
    inner = core[(np.abs(core[:, 0]) < 7.0) & (core[:, 2] > 12.0) & (core[:, 2] < 22.0)]
    t = offset_solid.reached_thickness_mm(v, f, inner)
    assert t.min() >= 0.99 * t_t and np.median(t) < 1.1 * t_t


def test_both_routes_report_the_thickness_they_reach_and_the_solid_one_reaches_t_t():
    """The dumbbell's 4 mm neck to t_t = 6.6 mm (σm/σc = 3.375·1.1³... via eq. 11): the solid
    route's candidate measures ≥ 0.95·t_t on its own surface and says so; the displacement
    route's candidate reports what it reaches too."""
    from stressrelief.core.surface import Surface

    v, f, _ = dumbbell(bump=False)
    ax = analytic_axis(v)
    surf = Surface(v, f)
    loc = np.array([R_NECK, 0.0, 20.0])
    for route in ("solid", "displace"):
        pl = thicken.ThickenCorrection(route=route)
        comps = pl.components(surf, ax, [(loc, 3.375 * 2.0, "neck")], 2.0)
        assert len(comps) == 1 and comps[0]["t_t"] == pytest.approx(6.6)
        cands = (pl.solid_candidates_for if route == "solid" else pl.candidates_for)(
            surf, ax, comps)
        assert len(cands) == 1
        c = cands[0]
        reached = c.info["reached_min_mm"]
        if route == "solid":
            assert isinstance(c, solid_thickening.SolidThickening)
            assert 0.95 * 6.6 <= reached < 1.1 * 6.6
            assert "dropped" not in c.info
            assert f"measured {reached:.2f} mm" in c.description
            new = c.apply(surf)
            assert base.mesh_volume_mm3(new.vertices, new.faces) == pytest.approx(
                base.mesh_volume_mm3(v, f) + c.added_volume_mm3)
            assert c.summary()["reached_min_mm"] == reached
            with pytest.raises(ValueError):
                c.apply(Surface(v[:-1], f[:10]))
        else:
            assert 0.0 < reached <= 1.1 * 6.6


#: generated figures of the lean family check (``weak_figures``): a capsule with a straight
#: round limb, a box with a bent limb from near a corner, a capsule with a bent limb (seeds 5
#: and 6 stopped TetGen before the generator removed the union's slivers)
LEAN_SEEDS = (1, 3, 6)


def _limb_solid_candidate(fig, growth=1.6):
    """The solid route's candidate for ``fig``'s limb, seeded at the limb's middle with σm
    chosen so that t_t = ``growth``·t_m (eq. 11), on the figure's own medial axis."""
    from stressrelief.core import medial
    from stressrelief.core.surface import Surface

    v0, f0 = fig.surface.vertices, fig.surface.faces
    axis = medial.medial_axis(v0, f0, interior=True, seed=0)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(fig.limb_axis_mm, axis=0), axis=1))]
    mid = fig.limb_axis_mm[np.argmin(np.abs(arc - 0.5 * arc[-1]))]
    # the seed location is a surface point of the limb's middle, as a σmax location is
    loc = v0[np.argmin(np.linalg.norm(v0 - mid, axis=1))]
    sigma_c = 9.9
    sigma_m = sigma_c * (growth / thicken.C_T) ** 3
    pl = thicken.ThickenCorrection(route="solid")
    comps = pl.components(Surface(v0, f0), axis, [(loc, sigma_m, "limb")], sigma_c)
    assert len(comps) == 1, fig.describe()
    return comps[0], pl.solid_candidates_for(Surface(v0, f0), axis, comps)


@pytest.mark.slow
def test_solid_thickening_of_generated_limbs_reaches_t_t_and_meshes():
    """Issue 12 on shapes the thickening was not developed on (``LEAN_SEEDS``), without the FEM
    loop: the solid candidate for each generated limb is one watertight, self-intersection-free
    solid; the limb measured on it (largest ball centred on its own axis, 10-90 % of its length)
    is ≥ 0.95·t_t; every input vertex farther than 2·t_t from the limb is kept exactly; TetGen
    meshes it at the correction tests' 10 mm. The full loop on 12 figures is
    ``test_family_*.py`` (``family_check``)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from stressrelief.core import intersections, tetmesh, weak_figures
    from stressrelief.core.corrections import offset_solid
    from stressrelief.core.surface import Surface

    rows = []
    for seed in LEAN_SEEDS:  # three figures
        fig = weak_figures.weak_figure(seed)
        comp, cands = _limb_solid_candidate(fig)
        assert len(cands) == 1
        c = cands[0]
        t_t = comp["t_t"]
        assert "dropped" not in c.info, (fig.describe(), c.info["dropped"])
        assert c.info["reached_min_mm"] >= 0.95 * t_t
        v, f = c.new_vertices, c.new_faces
        e = np.sort(np.column_stack([f.ravel(), np.roll(f, -1, axis=1).ravel()]), axis=1)
        assert np.all(np.unique(e, axis=0, return_counts=True)[1] == 2), fig.describe()
        assert len(intersections.self_intersections(v, f)) == 0, fig.describe()
        a = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(v),) * 2)
        assert connected_components(a, directed=False)[0] == 1
        axis = fig.limb_axis_mm
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(axis, axis=0), axis=1))]
        inner = axis[(arc > 0.1 * arc[-1]) & (arc < 0.9 * arc[-1])]
        limb_t = offset_solid.reached_thickness_mm(v, f, inner)
        assert limb_t.min() >= 0.95 * t_t, (fig.describe(), limb_t.min(), t_t)
        v0 = fig.surface.vertices
        far = cKDTree(axis).query(v0)[0] > 2.0 * t_t
        assert np.all(cKDTree(v).query(v0[far])[0] == 0.0), fig.describe()
        tm = tetmesh.tetrahedralize(Surface(v, f), 10.0)
        rows.append((seed, t_t, limb_t.min(), c.info["joint_min_concave_radius_mm"],
                     c.info["fillet_mm"], len(tm.tets)))
        print(f"seed {seed}: t_m {comp['t_m']:.2f} → t_t {t_t:.2f} mm, limb measured "
              f"{limb_t.min():.2f} mm, joint concave radius "
              f"{c.info['joint_min_concave_radius_mm']:.2f} mm (fillet "
              f"{c.info['fillet_mm']:.2f}), {len(tm.tets)} tets")
    assert len(rows) == len(LEAN_SEEDS)


def test_a_displacement_short_of_t_t_is_rebuilt_as_a_solid_or_dropped():
    """Issue 12 item 2: a 2 mm rod 0.5 mm from a wall cannot be displaced to t_t (its surface
    would cross the wall; ``displace_safely`` holds it back at ~2.0 mm). The displacement
    route's candidate is then rebuilt as a solid (the union takes the wall in), measured
    ≥ 0.95·t_t, and says what happened; with the repair off it is dropped with its reason."""
    from stressrelief import _paths

    _paths.add_site_packages()
    import manifold3d as m3d

    from stressrelief.core import medial
    from stressrelief.core.refine import split_long_edges
    from stressrelief.core.surface import Surface

    floor = m3d.Manifold.cube((30.0, 20.0, 6.0)).translate((-15.0, -10.0, 0.0))
    rod = m3d.Manifold.cylinder(22.0, 1.0, 1.0, 16).translate((0.0, 0.0, 4.0))
    wall = m3d.Manifold.cube((20.0, 6.0, 22.0)).translate((-10.0, 1.5, 4.0))
    head = m3d.Manifold.cube((12.0, 14.0, 5.0)).translate((-6.0, -4.0, 24.0))
    mesh = (floor + rod + wall + head).to_mesh64()
    v, f = split_long_edges(np.asarray(mesh.vert_properties)[:, :3],
                            np.asarray(mesh.tri_verts, dtype=np.int64), 2.0)
    surf = Surface(v, f)
    ax = medial.medial_axis(v, f, interior=True, seed=0)
    loc = v[np.argmin(np.linalg.norm(v - [1.0, 0.0, 15.0], axis=1))]
    sigma_m = 9.9 * (2.0 / thicken.C_T) ** 3            # eq. 11: t_t = 2·t_m
    out = {}
    for repair in (True, False):
        pl = thicken.ThickenCorrection(route="displace", repair=repair)
        comps = pl.components(surf, ax, [(loc, sigma_m, "rod")], 9.9)
        assert len(comps) == 1 and comps[0]["t_t"] == pytest.approx(2.0 * comps[0]["t_m"])
        assert 1.8 < comps[0]["t_m"] < 2.05
        cands = pl.candidates_for(surf, ax, comps)
        assert len(cands) == 1
        out[repair] = (comps[0]["t_t"], cands[0])
    t_t, fixed = out[True]
    assert isinstance(fixed, solid_thickening.SolidThickening)
    assert "dropped" not in fixed.info
    assert fixed.info["reached_min_mm"] >= 0.95 * t_t
    assert "displacement reached" in fixed.info["repaired_from"]
    assert "rebuilt as a solid" in fixed.description
    assert fixed.summary()["repaired_from"] == fixed.info["repaired_from"]
    t_t, short = out[False]
    assert isinstance(short, thicken.Thickening)
    assert short.info["reached_min_mm"] < 0.95 * t_t
    assert short.info["dropped"].startswith("rod: measured")


def test_component_analysis_never_starts_from_a_sliver():
    """A 2 mm rod between a floor and a head carries a knife-edge fin (2 mm out from the axis,
    0.12 mm at its root, a 3.4° wedge), as a scan's sliver or a sharp edge does: the fin's medial
    balls are 0.02–0.06 mm across, and a stress location on the fin maps to one of them. With
    the printer's floor (PLA's card: 1.2 mm, the thinnest pin FDM prints) the component starts
    from the rod's own axis instead (t_m within 10 % of 2 mm), and t_t follows from it."""
    from stressrelief import _paths

    _paths.add_site_packages()
    import manifold3d as m3d

    from stressrelief.core import materials, medial
    from stressrelief.core.refine import split_long_edges
    from stressrelief.core.surface import Surface

    floor = m3d.Manifold.cube((30.0, 20.0, 6.0)).translate((-15.0, -10.0, 0.0))
    rod = m3d.Manifold.cylinder(22.0, 1.0, 1.0, 16).translate((0.0, 0.0, 4.0))
    head = m3d.Manifold.cube((12.0, 14.0, 5.0)).translate((-6.0, -7.0, 24.0))
    wedge = m3d.CrossSection([[(0.5, -0.06), (2.5, 0.0), (0.5, 0.06)]])
    fin = m3d.Manifold.extrude(wedge, 10.0).translate((0.0, 0.0, 10.0))
    mesh = (floor + rod + head + fin).to_mesh64()
    v, f = split_long_edges(np.asarray(mesh.vert_properties)[:, :3],
                            np.asarray(mesh.tri_verts, dtype=np.int64), 0.5)
    ax = medial.medial_axis(v, f, interior=True, seed=0)
    thick = 2.0 * np.asarray(ax.radius)
    floor_mm = materials.get("PLA").min_feature_mm
    assert floor_mm == 1.2
    pl = thicken.ThickenCorrection()
    sigma_c = 9.9
    sigma_m = sigma_c * (1.6 / thicken.C_T) ** 3          # eq. 11: t_t = 1.6·t_m
    for x in (1.2, 1.6, 2.0):  # stress locations on the fin, root to near its tip
        loc = v[np.argmin(np.linalg.norm(v - [x, 0.0, 15.0], axis=1))]
        # the sliver is there: without the floor the seed is a fin ball far below it
        raw = thicken.seed_medial_point(ax, v, loc)
        assert thick[raw] < 0.1
        # with it, the rod: its axis point, its thickness, and t_t = 1.6·t_m from it
        comps = pl.components(Surface(v, f), ax, [(loc, sigma_m, "fin")], sigma_c,
                              min_thickness_mm=floor_mm)
        assert len(comps) == 1
        c = comps[0]
        assert c["t_m"] >= floor_mm and c["t_m"] == pytest.approx(2.0, rel=0.1), (x, c["t_m"])
        assert np.linalg.norm(ax.points[c["seed"], :2]) < 0.2
        assert c["t_t"] == pytest.approx(1.6 * c["t_m"])
    # a location whose every nearby ball is below the floor (the fin's tip, 1.5 mm off the
    # rod's surface) starts no component at all
    tip = v[np.argmin(np.linalg.norm(v - [2.5, 0.0, 15.0], axis=1))]
    assert thicken.seed_medial_point(ax, v, tip, floor_mm) == -1
    assert pl.components(Surface(v, f), ax, [(tip, sigma_m, "tip")], sigma_c,
                         min_thickness_mm=floor_mm) == []
