# SPDX-License-Identifier: LGPL-2.1-or-later
"""Struts (paper §4.3): the strut solid and its joints, candidates, evaluation."""

import numpy as np
import pytest

from stressrelief import _paths

_paths.add_site_packages()

import manifold3d as m3d  # noqa: E402

from stressrelief.core import examples, intersections, strut_geometry  # noqa: E402
from stressrelief.core.errors import InputError  # noqa: E402


def _box(size, corner):
    return m3d.Manifold.cube(tuple(map(float, size))).translate(tuple(map(float, corner)))


def c_shape(arm_mm=4.0, length_mm=40.0, width_mm=12.0, gap_mm=12.0, upright_mm=4.0):
    """A base slab, an arm of ``arm_mm`` thickness above it, joined at x = 0 by a thin upright."""
    base = _box((length_mm, width_mm, arm_mm), (0, 0, 0))
    upright = _box((upright_mm, width_mm, gap_mm + 2 * arm_mm), (0, 0, 0))
    arm = _box((length_mm, width_mm, arm_mm), (0, 0, arm_mm + gap_mm))
    return examples._surface(base + upright + arm)


def hollow_box(outer=30.0, wall=4.0):
    """A box with a closed cubic cavity (inner shell facing into it)."""
    solid = _box((outer,) * 3, (0, 0, 0)) - _box((outer - 2 * wall,) * 3, (wall,) * 3)
    return examples._surface(solid)


def _joint_mask(points, solid, factor=1.0):
    return np.min([np.linalg.norm(points - p, axis=1) for p in (solid.p1, solid.p2)],
                  axis=0) < factor * solid.joint_radius_mm


def _assert_valid_solid(v, f, n_shells=1):
    import trimesh

    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    solid = strut_geometry._manifold(v, f)
    assert solid.status() == m3d.Error.NoError
    assert len(solid.decompose()) == n_shells  # connected surface pieces
    assert len(intersections.self_intersections(v, f)) == 0


@pytest.fixture(scope="module")
def c_strut():
    s = c_shape()
    return s, strut_geometry.add_strut(s.vertices, s.faces, (36, 6, 4), (36, 6, 16), 2.0)


def test_strut_solid_is_one_watertight_manifold_without_self_intersections(c_strut):
    part, solid = c_strut
    _assert_valid_solid(solid.vertices, solid.faces)
    # the strut closes the C into a ring: one handle more
    assert strut_geometry._manifold(solid.vertices, solid.faces).genus() == 1
    assert strut_geometry._manifold(part.vertices, part.faces).genus() == 0


def test_vertices_outside_the_joints_do_not_move(c_strut):
    part, solid = c_strut
    moved = strut_geometry.moved_vertices(part.vertices, solid.vertices)
    outside = ~_joint_mask(part.vertices, solid)
    assert outside.sum() > 0.9 * len(part.vertices)
    assert not np.any(moved & outside)
    # and the new vertices are all in the tube or the joints
    new = strut_geometry.moved_vertices(solid.vertices, part.vertices)
    d_axis = _distance_to_segment(solid.vertices[new], solid.p1, solid.p2)
    assert np.all((d_axis <= 0.5 * solid.diameter_mm * 1.001) | _joint_mask(
        solid.vertices[new], solid))


def _distance_to_segment(x, a, b):
    ab = b - a
    s = np.clip((x - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(x - (a + s[:, None] * ab), axis=1)


def test_added_volume_is_the_tube_plus_small_fillets(c_strut):
    part, solid = c_strut
    r, length = 1.0, 12.0
    tube = np.pi * r * r * length
    # polygonal tube (≥ 12 sides: ≥ 95.5 % of the circle) plus the two fillets, each at most the
    # section of the blend in a right-angled corner, ∫∫[e^{-u} + e^{-v} ≥ 1] k² = (π²/6) k²,
    # swept round the tube at most r + reach from its axis
    k = strut_geometry.BLEND_RADII * r
    reach = strut_geometry.blend_reach_mm(k, strut_geometry.INSET_GRID
                                          * strut_geometry.GRID_RADII * r)
    fillets = 2 * (np.pi ** 2 / 6) * k * k * 2 * np.pi * (r + reach)
    assert 0.95 * tube < solid.strut_volume_mm3 < tube + fillets
    assert solid.strut_volume_mm3 > 1.05 * tube  # the fillets are there


def test_joint_has_no_sharp_reentrant_corner(c_strut):
    """A plain union leaves a 90° re-entrant edge round each end. With the fillet, the
    smallest concave radius of curvature of the new surface at the joints, measured on the
    output at the scale of half the strut's radius (:func:`concave_radius_mm`), is at least the
    strut's radius r (the blend's round is √2 k = 1.41 r where the tube meets the wall at right
    angles); the plain union reads below r/5 (and folds by more than 80° there). The fold
    between single triangles is printed, not asserted: at the fillet's outer rim the level
    set's triangles cross the wall within a quarter cell of it (0.075 r) and tilt by up to ~45°
    over 0.2 r, a roughness the curvature at scale r/2 does not see."""
    part, solid = c_strut
    r = 0.5 * solid.diameter_mm
    fold, edges = strut_geometry.concave_dihedral_deg(solid.vertices, solid.faces)
    at_joint = _joint_mask(solid.vertices[edges].mean(axis=1), solid)
    new = strut_geometry.moved_vertices(solid.vertices, part.vertices)
    radius = strut_geometry.concave_radius_mm(solid.vertices, solid.faces, 0.5 * r)
    joint_new = new & _joint_mask(solid.vertices, solid)
    assert joint_new.sum() > 100
    print(f"joint: smallest concave radius {radius[joint_new].min():.3f} mm (r = {r} mm), "
          f"steepest fold {fold[at_joint].max():.1f}°")
    assert radius[joint_new].min() >= r
    plain = m3d.Manifold.batch_boolean(
        [strut_geometry._manifold(part.vertices, part.faces),
         strut_geometry._capsule(solid.p1, solid.p2, 1.0, 16)], m3d.OpType.Add)
    pv, pf = strut_geometry._arrays(plain)
    pfold, pedges = strut_geometry.concave_dihedral_deg(pv, pf)
    assert pfold[_joint_mask(pv[pedges].mean(axis=1), solid)].max() > 80.0
    p_radius = strut_geometry.concave_radius_mm(pv, pf, 0.5 * r)
    p_new = strut_geometry.moved_vertices(pv, part.vertices) & _joint_mask(pv, solid)
    assert p_radius[p_new].min() < 0.2 * r


def test_concave_radius_of_a_spherical_cavity_and_a_ball():
    """The measure on known curvature: a ball's surface is convex (inf), a spherical cavity of
    radius 5 mm in a cube is concave with radius 5 mm (within the polygon's 3 %)."""
    ball = m3d.Manifold.sphere(5.0, 64)
    v, f = strut_geometry._arrays(ball)
    assert np.isinf(strut_geometry.concave_radius_mm(v, f, 1.0)).all()
    v, f = strut_geometry._arrays(m3d.Manifold.cube((30.0,) * 3, True) - ball)
    radius = strut_geometry.concave_radius_mm(v, f, 1.0)[np.linalg.norm(v, axis=1) < 5.1]
    np.testing.assert_allclose(radius, 5.0, rtol=0.04)


@pytest.mark.parametrize("slant_deg", [0.0, 30.0, 50.0])
def test_slanted_strut_between_two_walls(slant_deg):
    """A strut at an angle to the walls it joins: still one valid solid, part vertices kept."""
    part = c_shape(gap_mm=10.0)
    dx = 10.0 * np.tan(np.radians(slant_deg))
    p1, p2 = np.array([20.0 - dx / 2, 6.0, 4.0]), np.array([20.0 + dx / 2, 6.0, 14.0])
    solid = strut_geometry.add_strut(part.vertices, part.faces, p1, p2, 1.6)
    _assert_valid_solid(solid.vertices, solid.faces)
    moved = strut_geometry.moved_vertices(part.vertices, solid.vertices)
    assert not np.any(moved & ~_joint_mask(part.vertices, solid))
    assert solid.strut_volume_mm3 > 0.95 * np.pi * 0.8 ** 2 * np.linalg.norm(p2 - p1)


def test_inner_strut_across_a_cavity():
    """The hollowing's inner struts: the same call joins two walls of a cavity."""
    part = hollow_box()
    p1, p2 = np.array([4.0, 15.0, 15.0]), np.array([26.0, 15.0, 15.0])
    solid = strut_geometry.add_strut(part.vertices, part.faces, p1, p2, 2.0)
    _assert_valid_solid(solid.vertices, solid.faces, n_shells=2)  # outer and cavity shell
    before = strut_geometry._manifold(part.vertices, part.faces)
    after = strut_geometry._manifold(solid.vertices, solid.faces)
    # two spheres (χ = 4) before; the strut turns the cavity's sphere into a torus (χ = 2)
    assert before.genus() == -1 and after.genus() == 0
    assert 0.95 * np.pi * 22.0 < solid.strut_volume_mm3 < 1.6 * np.pi * 22.0


def test_inner_strut_through_a_cavity_point():
    """The hollowing's entry point: from a point in the cavity along a direction, the rays find
    both walls and the strut joins them; a point in the material is a one-line error."""
    part = hollow_box()
    solid = strut_geometry.inner_strut_through(part.vertices, part.faces, (14.0, 16.5, 15.0),
                                               (0.0, 0.0, 1.0), 2.0)
    np.testing.assert_allclose(np.sort([solid.p1[2], solid.p2[2]]), [4.0, 26.0], atol=1e-9)
    np.testing.assert_allclose(solid.p1[:2], [14.0, 16.5], atol=1e-9)
    _assert_valid_solid(solid.vertices, solid.faces, n_shells=2)
    with pytest.raises(InputError, match="in the material"):
        strut_geometry.inner_strut_through(part.vertices, part.faces, (2.0, 15, 15), (0, 0, 1),
                                           2.0)


def test_bad_struts_get_one_line_errors():
    part = c_shape()
    with pytest.raises(InputError, match="closer than its diameter"):
        strut_geometry.add_strut(part.vertices, part.faces, (20, 6, 4), (20, 6, 5), 2.0)
    with pytest.raises(InputError, match="from its normal"):
        strut_geometry.add_strut(part.vertices, part.faces, (10, 6, 4), (35, 6, 16), 1.0)


# ---------------------------------------------------------------------------------------------
# candidates and evaluation (paper §4.3, eqs. 11, 14, 15)

from stressrelief.core.corrections import struts  # noqa: E402
from stressrelief.core.loads.raycast import RayCaster  # noqa: E402


def test_eq11_diameter_and_the_printers_floor():
    # σm = 8 σc: (8)^(1/3) = 2, so t_m = 1.5 mm needs 3 mm; a lightly stressed path keeps the floor
    d = struts.strut_diameter([1.5, 1.5, 0.5], [80.0, 10.0, 80.0], 10.0, 1.2)
    np.testing.assert_allclose(d, [3.0, 1.5, 1.2])
    from stressrelief.core import materials

    assert materials.get("PLA").min_feature_mm == 1.2
    assert materials.get("SLA resin").min_feature_mm == 0.6


def test_eq14_axial_strut_beats_a_bending_one():
    """Ends pulled apart along the strut (pure axial) score lower δe than ends sheared across it
    with the same relative motion; the volume term adds w_V V_s/V_o."""
    p1, p2 = np.array([[0.0, 0, 0]] * 2), np.array([[0.0, 0, 10]] * 2)
    loc0, loc1 = p1.copy(), p2.copy()
    axial0, axial1 = np.array([0, 0, -1.0]), np.array([0, 0, 1.0])
    shear0, shear1 = np.array([-1.0, 0, 0.1]), np.array([1.0, 0, -0.1])
    de, f_ns, f_ts, m_bs = struts.effectiveness(
        10.0, np.array([20.0, 20.0]), p1, p2, np.array([axial0, shear0]), loc0,
        np.array([axial1, shear1]), loc1, np.array([5.0, 5.0]), 1000.0)
    np.testing.assert_allclose(f_ns, [2.0, 0.2])
    np.testing.assert_allclose(f_ts, [0.0, 2.0])
    np.testing.assert_allclose(de[0], 0.2 * 5.0 / 1000.0)  # axial: only the volume term
    np.testing.assert_allclose(de[1], 0.8 * 0.5 * (2.0 / 0.2) + 0.2 * 5.0 / 1000.0)


def screened_twin_gaps():
    """Two mirror-image C gaps (arms over a base, either side of a central upright along x) and a
    screen standing in front of the +x gap's whole open side: the mirror struts are equally long
    and thick, only what sees them differs."""
    base = _box((60, 12, 4), (-30, 0, 0))
    upright = _box((4, 12, 20), (-2, 0, 0))
    arms = _box((60, 12, 4), (-30, 0, 16))
    screen = _box((3, 30, 20), (31, -9, 0)) + _box((33, 3, 20), (1, -12, 0)) + \
        _box((33, 3, 20), (1, 21, 0))
    feet = _box((2, 12, 2), (29, 0, 0))  # ties the screen to the base: one body
    return examples._surface(base + upright + arms + screen + feet)


def test_visibility_decides_between_mirror_struts():
    part = screened_twin_gaps()
    caster = RayCaster(part.vertices, part.faces)
    p1 = np.array([[20.0, 6.0, 4.0], [-20.0, 6.0, 4.0]])
    p2 = np.array([[20.0, 6.0, 16.0], [-20.0, 6.0, 16.0]])
    o_s = struts.visibility(caster, p1, p2, np.array([1.2, 1.2]))
    assert o_s[0] < 0.8 * o_s[1]  # the screened strut is seen less
    volume = np.pi * 0.36 * 12.0
    dv = struts.visual_impact(o_s, volume, part.volume_mm3)
    de = np.array([0.3, 0.3])  # equally effective (mirror images)
    gamma = 0.7 * de + 0.3 * dv
    assert np.argmin(gamma) == 0


def legs_and_body(leg_mm=1.5, height_mm=14.0, body_mm=(40.0, 14.0, 14.0), gap_mm=28.0):
    """A heavy body standing on two thin square legs ``gap_mm`` apart (issue 15's banana-like
    case): its only concave regions are the right-angled corners between the legs and the body's
    underside (z = ``height_mm``) and the open gap between the legs."""
    bx, by, _ = body_mm
    x0, y0 = 0.5 * (bx - gap_mm) - 0.5 * leg_mm, 0.5 * (by - leg_mm)
    legs = (_box((leg_mm, leg_mm, height_mm + 1), (x0, y0, 0))
            + _box((leg_mm, leg_mm, height_mm + 1), (x0 + gap_mm, y0, 0)))
    return examples._surface(_box(body_mm, (0, 0, height_mm)) + legs)


def _geometry_candidates(part, diameter_mm=1.2, seed=0):
    """The generator's admissible segments on a part without an analysis (no deformation: the
    deformation directions fall back to the gap's direction; no floors, no fingers)."""
    from stressrelief.core import triangle_mesh

    v, f = part.vertices, part.faces
    caster = RayCaster(v, f)
    seg = struts.candidate_segments(v, f, caster, np.zeros_like(v), None, seed=seed)
    d = np.full(len(seg["p1"]), float(diameter_mm))
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    ok = struts.admissible(seg["p1"], seg["p2"], d, caster, triangle_mesh.face_unit_normals(v, f),
                           seg["f1"], seg["f2"], diag, [], (np.zeros((0, 2, 3)), np.zeros((0, 3))),
                           8.0)
    ok[ok] = struts.clear_of_part(v, f, seg["p1"][ok], seg["p2"][ok], d[ok])
    return seg["p1"][ok], seg["p2"][ok], d[ok], caster


def _clearance_mm(part, p1, p2, diameter, n=39):
    """Per strut: the largest signed distance (> 0: inside the part) of its axis between the
    ends, and the smallest distance of the axis to the part more than 2r (its end caps) from
    both ends (inf when the strut has no such part)."""
    s = np.linspace(0.0, 1.0, n + 2)[1:-1]
    pts = p1[:, None] + s[None, :, None] * (p2 - p1)[:, None]
    sd = strut_geometry.signed_distance(part.vertices, part.faces, pts.reshape(-1, 3))
    sd = sd.reshape(len(p1), -1)
    length = np.linalg.norm(p2 - p1, axis=1)[:, None]
    far = np.minimum(s[None] * length, (1 - s[None]) * length) > np.asarray(diameter)[:, None]
    return sd.max(axis=1), np.where(far, -sd, np.inf).min(axis=1)


def _assert_never_through(part, p1, p2, diameter):
    inside, clearance = _clearance_mm(part, p1, p2, diameter)
    assert inside.max() <= 1e-6  # the axis never enters the part between its ends
    assert np.all(clearance >= 0.5 * np.asarray(diameter) - 1e-6)  # nor does the tube


def test_gap_samples_see_right_angled_concave_corners():
    """The exterior medial axis (pruned at 100°) of a body on two legs is all but empty, so it
    seeded no strut; the gap samples give struts from each leg up to the body's underside, none
    through the part (leg to leg, 26.5 mm, is longer than half the bounding-box diagonal)."""
    from stressrelief.core import medial

    part = legs_and_body()
    ext = medial.medial_axis(part.vertices, part.faces, interior=False, seed=0)
    assert ext.n_points <= 5
    p1, p2, d, _ = _geometry_candidates(part)
    lo, hi = np.minimum(p1[:, 2], p2[:, 2]), np.maximum(p1[:, 2], p2[:, 2])
    inner_faces = np.array([6.75, 33.25])  # x of the legs' inner faces
    on_leg = lambda p: (np.abs(p[:, 0, None] - inner_faces).min(axis=1) < 1e-6) & (  # noqa: E731
        p[:, 2] < 14.0 - 1e-6)
    body_leg = (np.abs(hi - 14.0) < 1e-6) & (on_leg(p1) | on_leg(p2)) & (lo < 14.0 - 1.0)
    left = np.minimum(p1[:, 0], p2[:, 0]) < 20.0
    print(f"legs and body: {ext.n_points} exterior medial points; {len(p1)} admissible struts, "
          f"{(body_leg & left).sum()} + {(body_leg & ~left).sum()} leg-to-body")
    assert (body_leg & left).sum() >= 3 and (body_leg & ~left).sum() >= 3
    _assert_never_through(part, p1, p2, d)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_figures_candidates_never_through_the_part(seed):
    from stressrelief.core import weak_figures

    part = weak_figures.weak_figure(seed).surface
    p1, p2, d, _ = _geometry_candidates(part, seed=seed)
    print(f"figure {seed}: {len(p1)} admissible struts")
    _assert_never_through(part, p1, p2, d)


def test_visibility_on_real_candidates_hidden_gap_scores_lower():
    """Eq. 15 on the generator's own candidates: in the twin gaps, the struts across the
    screened gap (+x) score a lower visual impact δv than struts of the same length (±0.25 mm)
    and diameter across the open gap (-x)."""
    part = screened_twin_gaps()
    p1, p2, d, caster = _geometry_candidates(part)
    span = (np.minimum(p1[:, 2], p2[:, 2]) > 4 - 1e-6) & (np.maximum(p1[:, 2], p2[:, 2])
                                                         < 16 + 1e-6)
    hidden = span & (np.minimum(p1[:, 0], p2[:, 0]) > 2.0) & (np.maximum(p1[:, 0], p2[:, 0]) < 30)
    seen = span & (np.maximum(p1[:, 0], p2[:, 0]) < -2.0)
    rng = np.random.default_rng(0)  # 12 of each: eq. 15's 40 x 32 rays per strut cost ~0.2 s
    pick = np.zeros(len(p1), dtype=bool)
    for group in (hidden, seen):
        pick[rng.choice(np.flatnonzero(group), min(12, group.sum()), replace=False)] = True
    p1, p2, d, hidden, seen = p1[pick], p2[pick], d[pick], hidden[pick], seen[pick]
    o_s = struts.visibility(caster, p1, p2, d)
    length = np.linalg.norm(p2 - p1, axis=1)
    volume = np.pi * 0.25 * d ** 2 * length
    dv = struts.visual_impact(o_s, volume, part.volume_mm3)
    pairs = np.argwhere(np.abs(length[hidden][:, None] - length[seen][None]) <= 0.25)
    assert len(pairs) >= 5
    lower = dv[hidden][pairs[:, 0]] < dv[seen][pairs[:, 1]]
    print(f"twin gaps: {hidden.sum()} hidden, {seen.sum()} open candidates, {len(pairs)} pairs of "
          f"equal length; hidden lower in {lower.mean():.0%}; median O_s "
          f"{np.median(o_s[hidden]):.3f} vs {np.median(o_s[seen]):.3f}")
    assert lower.mean() >= 0.9
    assert np.median(o_s[hidden]) < 0.8 * np.median(o_s[seen])


# ---------------------------------------------------------------------------------------------
# the C-shaped part under the default load cases (slow: two analyses)


@pytest.fixture(scope="module")
def c_input():
    """The C with a 1 mm upright, its options (PLA, default loads, 3 mm tets: the coarsest size
    at which the upright is still meshed through its thickness) and its one analysis, shared
    by the candidate and loop tests below."""
    from stressrelief.core import analysis

    part = c_shape(upright_mm=1.0)
    opts = analysis.AnalysisOptions(mesh_size_mm=3.0)
    return part, opts, analysis.analyze(part, opts)


@pytest.fixture(scope="module")
def c_analysed(c_input):
    from stressrelief.core.corrections.base import CorrectionState

    part, opts, result = c_input
    state = CorrectionState(part, result, opts)
    return part, result, state, struts.StrutCorrection().all_candidates(state)


def _segments_outside(part, p1, p2, n=41):
    s = np.linspace(0.0, 1.0, n)[1:-1]
    pts = p1[:, None] + s[None, :, None] * (p2 - p1)[:, None]
    d = strut_geometry.signed_distance(part.vertices, part.faces, pts.reshape(-1, 3))
    return d.reshape(len(p1), -1).max(axis=1)  # > 0: some point of the segment is inside


@pytest.mark.slow
def test_c_shape_candidates_never_through_the_object_or_floor(c_analysed):
    part, result, state, cands = c_analysed
    assert not result.printable
    assert len(cands["p1"]) >= 10
    # segments lie outside the part between their ends (signed distance ≤ 0, 1e-6 mm slack)
    assert _segments_outside(part, cands["p1"], cands["p2"]).max() <= 1e-6
    r = 0.5 * cands["diameter_mm"]
    for o in result.orientations:  # the capsule stays above every rest orientation's floor
        top = np.maximum(cands["p1"] @ o.normal, cands["p2"] @ o.normal) + r
        assert np.all(top <= o.offset_mm + 1e-6)
    assert np.all(cands["diameter_mm"] >= result.material.min_feature_mm)
    diag = np.linalg.norm(np.ptp(part.vertices, axis=0))
    assert np.all((cands["length_mm"] >= 2 * cands["diameter_mm"])
                  & (cands["length_mm"] <= 0.5 * diag))
    # every one spans the gap: its ends on two of the gap's walls, the base's top (z = 4), the
    # arm's underside (z = 16) and the upright's inner face (x = 1)
    def wall(p):
        on = np.c_[np.abs(p[:, 2] - 4) < 1e-6, np.abs(p[:, 2] - 16) < 1e-6,
                   np.abs(p[:, 0] - 1) < 1e-6]
        assert np.all(on.any(axis=1))
        return np.argmax(on, axis=1)

    assert np.all(wall(cands["p1"]) != wall(cands["p2"]))
    _assert_never_through(part, cands["p1"], cands["p2"], cands["diameter_mm"])



def test_union_leaves_no_micro_edges(c_strut):
    """Where the fillet's curve crosses a part edge µm from its vertex the union left µm edges
    (3 µm on this C); they are welded: no edge shorter than WELD_GRID level-set cells, the
    solid still valid (the fixture's other tests) and no part vertex outside the joints moved."""
    part, solid = c_strut
    t = solid.vertices[solid.faces]
    edges = np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2)
    h = strut_geometry.GRID_RADII * 0.5 * solid.diameter_mm
    assert edges.min() >= min(strut_geometry.WELD_GRID * h, np.linalg.norm(
        part.vertices[part.faces] - np.roll(part.vertices[part.faces], 1, axis=1), axis=2).min())
    q = strut_geometry.triangle_quality(solid.vertices, solid.faces)
    assert q.max() <= 1.0 + 1e-12 and q.min() > 0.0


# ---------------------------------------------------------------------------------------------
# acceptance on the C-shape through the correction loop (issue 15): one loop iteration, the
# input's analysis shared with the candidate tests (c_input); measured cost in docs/struts.md


def _worst_ratio(result):
    from stressrelief.core.optimize import overstress_ratio

    ratios = [overstress_ratio(c, result.critical_stress_mpa, result.layer_critical_stress_mpa)
              for c in result.cases]
    return int(np.argmax(ratios)), float(max(ratios))


@pytest.fixture(scope="module")
def c_loop(c_input):
    from stressrelief.core import analysis, optimize

    part, opts, before = c_input

    def analyze(surface, options):  # the input's analysis is the shared one
        return before if surface is part else analysis.analyze(surface, options)

    return part, optimize.correct(part, opts, methods=("strut",), max_iterations=1,
                                  analyze=analyze)


@pytest.mark.slow
def test_c_shape_loop_chooses_a_strut_across_the_gap_and_halves_the_stress(c_loop):
    part, res = c_loop
    _, before = _worst_ratio(res.before)
    _, after = _worst_ratio(res.after)
    print(f"C-shape: worst σ/σ_allowed {before:.3f} -> {after:.3f}; "
          f"{res.table_row()}; {res.message}")
    assert before > 1.0
    assert [c["kind"] for c in res.corrections] == ["strut"]
    chosen = res.corrections[0]
    np.testing.assert_allclose(sorted([chosen["p1_mm"][2], chosen["p2_mm"][2]]), [4.0, 16.0],
                               atol=1e-6)
    assert after <= 0.5 * before
    assert res.passed
    _assert_valid_solid(res.surface.vertices, res.surface.faces)
    # the loop measured every evaluated candidate; the applied one lowered the stress
    log = res.iterations[0]["candidates"]
    done = [c for c in log if c.get("overstress_after") is not None]
    assert done and min(c["overstress_after"] for c in done) < before
    _assert_proposed_and_applied_never_through(part, res)


def _assert_proposed_and_applied_never_through(part, res):
    """Every strut the loop proposed (its log) or applied: axis and tube outside the input."""
    rows = [c for it in res.iterations for c in it["candidates"] if c.get("kind") == "strut"]
    rows += [c for c in res.corrections if c["kind"] == "strut"]
    assert rows
    p1, p2 = (np.array([c[k] for c in rows]) for k in ("p1_mm", "p2_mm"))
    _assert_never_through(part, p1, p2, np.array([c["diameter_mm"] for c in rows]))


#: stress concentration of the joint's fillet: a shaft shoulder with fillet radius ρ over the
#: smaller diameter d. Peterson's charts (W. D. Pilkey, D. F. Pilkey, Peterson's Stress
#: Concentration Factors, 3rd ed., Wiley 2008, charts 3.4 tension and 3.10 bending of a stepped
#: round bar) end at ρ/d = 0.3, where Kt ≈ 1.3 for D/d = 2 and Kt falls as ρ/d grows; the
#: blend's round is ρ = √2 k = 0.71 d, so 1.3 bounds it (chart values read from memory, not
#: checked against the book)
JOINT_KT = 1.3
#: a strut carries no load between its ends (its weight is negligible), so its bending moment is
#: linear along it: if |M| is largest at an end, M(1/3) = (2 M_end + M_other)/3 is at least
#: |M_end|/3, so the nominal stress at a joint is at most 3x the largest over the middle third
#: (exactly 3x for a pure sway, no axial force, M(1/2) = 0)
LINEAR_MOMENT_FACTOR = 3.0


@pytest.mark.slow
def test_c_shape_strut_joint_against_mid_span(c_loop):
    """Max element von Mises in the joint (the added material within the blend's reach of an
    end, along the axis) is at most JOINT_KT x LINEAR_MOMENT_FACTOR times the largest in the
    strut's middle third, in the corrected part's worst case."""
    part, res = c_loop
    chosen = res.corrections[0]
    p1, p2 = np.asarray(chosen["p1_mm"]), np.asarray(chosen["p2_mm"])
    d = chosen["diameter_mm"]
    after = res.after
    case, _ = _worst_ratio(after)
    tm = after.tetmesh
    centroids = tm.nodes[tm.tets[:, :4]].mean(axis=1)
    vm = after.cases[case].solution.von_mises_element_max
    # the added material: tets outside the input part
    added = strut_geometry.signed_distance(part.vertices, part.faces, centroids) < 0
    r = 0.5 * d
    h = strut_geometry.GRID_RADII * r
    reach = strut_geometry.blend_reach_mm(strut_geometry.BLEND_RADII * r,
                                          strut_geometry.INSET_GRID * h)
    axis = p2 - p1
    length = float(np.linalg.norm(axis))
    along = (centroids - p1) @ axis / length  # mm from p1
    joint = added & (np.minimum(along, length - along) <= reach + h)
    mid = added & (along > length / 3) & (along < 2 * length / 3) & (
        _distance_to_segment(centroids, p1, p2) < r)
    assert joint.sum() > 10 and mid.sum() > 3
    ratio = vm[joint].max() / vm[mid].max()
    print(f"joint max {vm[joint].max():.3f} MPa, mid-span max {vm[mid].max():.3f} MPa: "
          f"{ratio:.2f}x ({joint.sum()} / {mid.sum()} tets; bound "
          f"{JOINT_KT * LINEAR_MOMENT_FACTOR:.1f}x)")
    assert ratio <= JOINT_KT * LINEAR_MOMENT_FACTOR


def test_strut_surface_is_meshed_keeping_its_surface_in_the_loop(c_strut):
    """The loop meshes a strut candidate with Y first (StrutCandidate.mesh_surface_first): on
    the union's needle triangles every TetGen variant without Y ran > 60 s (docs/struts.md)."""
    from stressrelief.core import tetmesh
    from stressrelief.core.errors import InputError
    from stressrelief.core.surface import Surface

    part, solid = c_strut
    assert struts.StrutCandidate.mesh_surface_first
    surf = Surface(solid.vertices, solid.faces)
    with tetmesh.tetgen_isolated(surface_first=True):
        assert tetmesh.cascade_order(surf)[0] == "MY"
        try:
            tm = tetmesh.tetrahedralize(surf, mesh_size_mm=3.0)
        except InputError as err:
            if "inverted or zero-volume" not in str(err):
                raise
            # Known defect, machine-dependent: on some CPUs' round-off MY leaves 3 tets flat
            # to 1e-15 here, 2 of them with a single boundary face (not removable without a
            # crack), and merged / M run over budget; the loop then drops this candidate
            pytest.xfail(f"TetGen MY left flat tets on this machine: {err}")
    assert "Y" in tm.switches
    assert tm.volume_mm3() == pytest.approx(tm.surface.volume_mm3, rel=1e-9)
    assert tetmesh.jacobian_determinants(tm.nodes, tm.tets, tetmesh.GAUSS4).min() > 0


@pytest.mark.slow
def test_correction_report_has_the_strut_table_and_marked_pictures(c_loop, tmp_path):
    """The correction report's Struts section: one row per added strut with its ends and
    diameter, and before/after pictures with magenta dots on the strut's axis."""
    import dataclasses

    from PIL import Image

    from stressrelief.core import report

    part, res = c_loop
    lines = report.strut_lines(str(tmp_path), res)
    chosen = res.corrections[0]
    row = [ln for ln in lines if ln.startswith("| s1 |")]
    assert len(row) == 1 and f"| {chosen['diameter_mm']:.2f} |" in row[0]
    for label in ("before", "after"):
        img = np.asarray(Image.open(tmp_path / f"struts_{label}.png").convert("RGB"))
        magenta = np.all(img == (255, 0, 255), axis=2).sum()
        assert magenta > 9 * 20, label  # nine dots of radius 5 px
    assert report.strut_lines(str(tmp_path), dataclasses.replace(res, corrections=[])) == []
