# SPDX-License-Identifier: LGPL-2.1-or-later
"""Seeded generator of weak figures: a heavy body carried by one thin limb (manifold3d).

A figure is a body (box, sphere or capsule) standing on the floor (z = 0, +Z up), a thin limb
leaving it and a head (a ball or a cube) at the limb's far end, like the paper's figures that
break at a neck or a leg (paper Fig. 1, §4.2). Everything is drawn from ``seed``
(``numpy.random.default_rng``):

- body: a box 30–45 × 25–35 × 20–30 mm, a sphere of radius 14–19 mm, or a capsule (radius
  11–14 mm, 34–46 mm long, along X);
- site: on a box the limb leaves from a face (top or side, 6 mm clear of its edges), from an
  edge (a top edge, along the mean of the two face normals) or near a corner (on the top face,
  3–5 mm from both edges); on a sphere or capsule from a point of its upper half;
- limb: 1.5–3 mm thick (the minor axis of an elliptic section, aspect 1.3–1.7, or a circle),
  10–40 mm long from the body surface to the head surface, at 0–75° to the body's normal at the
  site, straight or bent once (20–45°, at 40–60 % of its length);
- head: a ball of radius 4–6 mm or a cube of side 8–12 mm.

A drawn figure is kept only when it is *weak* and *clean*: the limb clears the body and the
floor, and the beam estimate of the limb's bending stress when the figure is held by its head,
σ ≈ W·(L + ℓ)/S (W body weight in PLA, L limb length, ℓ horizontal reach from the limb's root to
the body's centre, S the limb's section modulus about its weak axis), is above
``WEAK_FACTOR``·σc for PLA at λ = 0.2 (9.9 MPa). Otherwise the next draw of the same generator
is used, so a seed always gives the same figure.
"""

from dataclasses import dataclass

import numpy as np

from stressrelief import _paths

_paths.add_site_packages()

import manifold3d as m3d  # noqa: E402

from stressrelief.core.corrections.deform import remove_slivers  # noqa: E402
from stressrelief.core.refine import split_long_edges  # noqa: E402
from stressrelief.core.surface import Surface  # noqa: E402

#: the beam estimate must exceed this multiple of PLA's σc (9.9 MPa): a margin over the estimate's
#: error (the load search may hold the figure elsewhere than exactly at its head)
WEAK_FACTOR = 1.5
PLA_DENSITY_KG_M3 = 1240.0
PLA_SIGMA_C_MPA = 0.2 * 49.5
G_MS2 = 9.81
#: longest facet edge (mm) of the generated figures: as examples.weak_figure in the correction
#: tests, a coarse tet mesh but vertices on every part
MAX_EDGE_MM = 4.5
#: the union's needles (edges down to 1e-4 mm, angles of 0.01° where the tessellated limb
#: crosses the tessellated body; TetGen stops on them with "recoversubfaces") are removed to
#: this tolerance (mm): a thirtieth of the thinnest limb, which moves no vertex farther
SLIVER_TOLERANCE_MM = 0.05


def _surface(solid, max_edge_mm):
    """The figure's surface: the manifold's triangles, long edges split to ``max_edge_mm``,
    without slivers (``deform.remove_slivers``; after the split, which turns a needle's long
    edge into two and a short one from its midpoint to the apex)."""
    mesh = solid.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    if max_edge_mm:
        v, f = split_long_edges(v, f, max_edge_mm)
    return Surface(*remove_slivers(v, f, SLIVER_TOLERANCE_MM))


#: the loads a family member must fail under (``stressrelief.core.analysis.AnalysisOptions``):
#: the correction tests' coarse ones, one rest orientation, four pinch grips, 10 mm tets
FAMILY_ANALYSIS = dict(orientations=1, grips=4, mesh_size_mm=10.0)
#: the family of issue 12: the first 12 seeds (of 0, 1, 2, ...) whose figure fails through its limb
#: under FAMILY_ANALYSIS (:func:`failing_limb_cases`), found by that analysis on main after
#: f723fa4 (``bench/correct.py`` without ``--seeds`` searches again). Left out: 4, 5, 7, 11 and
#: 12 (no load case fails at the limb: σmax 0.15, 4.96, 0.23, 0.21, 0.39 MPa against σc 9.9)
#: and 13 (its input's tet mesh is refused: one inverted tet). Whoever uses the list analyses
#: each seed and checks that it is still a member
FAMILY_SEEDS = (0, 1, 2, 3, 6, 8, 9, 10, 14, 15, 16, 17)


def failing_limb_cases(fig, result):
    """The failing load cases of the analysis ``result`` of ``fig`` whose σmax (or layer
    tension) lies at the limb: within its half-width plus 6 mm of its axis (the limb and its two
    junctions). A figure with none is not weak *under those loads* (the beam estimate assumes a
    grip on the head; the grip search may choose other sites), so it is no family member."""
    reach = 0.5 * fig.limb_thickness_mm * fig.limb_aspect + 6.0
    out = []
    for c in result.cases:  # loop over load cases
        if c.failed_criterion is None:
            continue
        loc = c.layer_tension_location_mm if c.failed_criterion == "layer_tension" \
            else c.location_mm
        if np.min(np.linalg.norm(fig.limb_axis_mm - np.asarray(loc), axis=1)) < reach:
            out.append(c)
    return out


@dataclass
class WeakFigure:
    """A generated figure and what it is made of (mm).

    ``limb_axis_mm``: (K,3) points along the limb's centre line from the body surface to the head
    surface; ``limb_thickness_mm``: its minor thickness; ``limb_length_mm``: that line's length.
    """

    surface: Surface
    seed: int
    body: str
    site: str
    limb_thickness_mm: float
    limb_aspect: float
    limb_length_mm: float
    angle_deg: float
    bend_deg: float
    head: str
    limb_axis_mm: np.ndarray
    beam_stress_estimate_mpa: float

    def describe(self):
        bend = f"bent {self.bend_deg:.0f}°" if self.bend_deg else "straight"
        sec = "circular" if self.limb_aspect == 1.0 else f"elliptic {self.limb_aspect:.2f}"
        return (f"seed {self.seed}: {self.body} body, limb from a {self.site}, "
                f"{self.limb_thickness_mm:.2f} mm {sec}, {self.limb_length_mm:.1f} mm {bend}, "
                f"{self.angle_deg:.0f}° to the normal, {self.head} head")


def _frame(direction):
    """(3,3) rotation whose third column is the unit ``direction``."""
    z = np.asarray(direction, dtype=np.float64)
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _segment(start, direction, length, radius, aspect, roll, segments):
    """Cylinder (elliptic: semi-axes radius, aspect·radius) from ``start`` along ``direction``."""
    cyl = m3d.Manifold.cylinder(float(length), float(radius), float(radius), int(segments))
    cyl = cyl.scale((1.0, float(aspect), 1.0)).rotate((0.0, 0.0, float(roll)))
    rot = _frame(direction)
    mat = np.column_stack([rot, np.asarray(start, dtype=np.float64)])
    return cyl.transform(mat.tolist())


class _Body:
    """Analytic body: its manifold, signed distance (mm, negative inside) and surface sites."""

    def __init__(self, kind, rng):
        self.kind = kind
        if kind == "box":
            self.size = np.array([rng.uniform(30, 45), rng.uniform(25, 35), rng.uniform(20, 30)])
            self.lo = np.array([-self.size[0] / 2, -self.size[1] / 2, 0.0])
            self.manifold = m3d.Manifold.cube(tuple(self.size)).translate(tuple(self.lo))
        elif kind == "sphere":
            self.r = rng.uniform(14, 19)
            self.c = np.array([0.0, 0.0, self.r])
            self.manifold = m3d.Manifold.sphere(self.r, 48).translate(tuple(self.c))
        else:
            self.r, self.len = rng.uniform(11, 14), rng.uniform(34, 46)
            self.a = np.array([-self.len / 2 + self.r, 0.0, self.r])
            self.b = np.array([self.len / 2 - self.r, 0.0, self.r])
            cyl = _segment(self.a, (1, 0, 0), self.len - 2 * self.r, self.r, 1.0, 0.0, 48)
            ball = m3d.Manifold.sphere(self.r, 48)
            self.manifold = cyl + ball.translate(tuple(self.a)) + ball.translate(tuple(self.b))
        self.volume_mm3 = float(self.manifold.volume())

    def sdf(self, x):
        x = np.atleast_2d(x)
        if self.kind == "box":
            c = self.lo + self.size / 2
            q = np.abs(x - c) - self.size / 2
            return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        if self.kind == "sphere":
            return np.linalg.norm(x - self.c, axis=1) - self.r
        ab = self.b - self.a
        t = np.clip((x - self.a) @ ab / (ab @ ab), 0, 1)
        return np.linalg.norm(x - (self.a + t[:, None] * ab), axis=1) - self.r

    @property
    def centre(self):
        return self.lo + self.size / 2 if self.kind == "box" else (
            self.c if self.kind == "sphere" else 0.5 * (self.a + self.b))

    def site(self, rng):
        """(site kind, point on the surface, outward unit normal there)."""
        if self.kind != "box":
            while True:  # rejection sampling of an upper-half direction (a few draws)
                u = rng.normal(size=3)
                u /= np.linalg.norm(u)
                if u[2] > 0.2:
                    break
            if self.kind == "sphere":
                return "curved face", self.c + self.r * u, u
            t = rng.uniform(0, 1)
            p = self.a + t * (self.b - self.a)
            u[0] = 0.0 if 0.0 < t < 1.0 else u[0]
            u /= np.linalg.norm(u)
            return "curved face", p + self.r * u, u
        lo, hi = self.lo, self.lo + self.size
        kind = ("face", "edge", "corner")[rng.integers(3)]
        if kind == "face":
            axis = (2, 0, 1)[rng.integers(3)] if rng.uniform() < 0.7 else 2
            side = 1 if axis == 2 else (1 if rng.uniform() < 0.5 else -1)
            n = np.zeros(3)
            n[axis] = side
            p = np.array([rng.uniform(lo[k] + 6, hi[k] - 6) for k in range(3)])
            p[axis] = hi[axis] if side > 0 else lo[axis]
            if axis != 2:
                p[2] = rng.uniform(lo[2] + 6, hi[2] - 4)
            return "face", p, n
        if kind == "edge":
            axis = rng.integers(2)                   # a top edge along X (0) or Y (1)
            other = 1 - axis
            side = 1 if rng.uniform() < 0.5 else -1
            p = np.zeros(3)
            p[axis] = rng.uniform(lo[axis] + 6, hi[axis] - 6)
            p[other] = hi[other] if side > 0 else lo[other]
            p[2] = hi[2]
            n = np.zeros(3)
            n[other], n[2] = side, 1.0
            return "edge", p, n / np.linalg.norm(n)
        sx, sy = (1 if rng.uniform() < 0.5 else -1), (1 if rng.uniform() < 0.5 else -1)
        p = np.array([(hi[0] if sx > 0 else lo[0]) - sx * rng.uniform(3, 5),
                      (hi[1] if sy > 0 else lo[1]) - sy * rng.uniform(3, 5), hi[2]])
        return "corner", p, np.array([0.0, 0.0, 1.0])


def _rotate(v, axis, deg):
    """``v`` turned by ``deg`` about the unit ``axis`` (Rodrigues)."""
    a = np.radians(deg)
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))


def _draw(rng, segments):
    """One drawn figure: (pieces, spec dict) or None when it is not clean."""
    body = _Body(("box", "sphere", "capsule")[rng.integers(3)], rng)
    site, p, n = body.site(rng)
    d = rng.uniform(1.5, 3.0)
    aspect = 1.0 if rng.uniform() < 0.5 else rng.uniform(1.3, 1.7)
    length = rng.uniform(10, 40)
    angle = rng.uniform(0, 75)
    bent = rng.uniform() < 0.5
    bend = rng.uniform(20, 45) if bent else 0.0
    roll = rng.uniform(0, 180)
    head = "ball" if rng.uniform() < 0.5 else "cube"
    head_size = rng.uniform(4, 6) if head == "ball" else rng.uniform(8, 12)
    # direction: angle to the normal, azimuth at random round it
    e = _frame(n)
    az = rng.uniform(0, 2 * np.pi)
    d1 = np.cos(np.radians(angle)) * n + np.sin(np.radians(angle)) * (
        np.cos(az) * e[:, 0] + np.sin(az) * e[:, 1])
    r = 0.5 * d
    if bent:
        l1 = length * rng.uniform(0.4, 0.6)
        w = np.cross(d1, rng.normal(size=3))
        w /= np.linalg.norm(w)
        d2 = _rotate(d1, w, bend)
    else:
        l1, d2 = length, d1
    joint = p + l1 * d1
    end = joint + (length - l1) * d2
    # the limb starts deep enough in the body that its start disc is covered at any angle
    depth = r * aspect * np.tan(np.radians(angle)) + 1.0
    start = p - depth * d1
    pieces = [body.manifold,
              _segment(start, d1, l1 + depth + (0.0 if bent else 1.0), r, aspect, roll,
                       segments)]
    if bent:
        seg2 = _segment(joint, d2, length - l1 + 1.0, r, aspect, roll, segments)
        seg1_end = _segment(joint - 0.05 * d1, d1, 0.05, r, aspect, roll, segments)
        seg2_start = _segment(joint, d2, 0.05, r, aspect, roll, segments)
        pieces += [seg2, m3d.Manifold.batch_hull([seg1_end, seg2_start])]
    hc = end + (head_size if head == "ball" else 0.5 * head_size) * d2
    if head == "ball":
        pieces.append(m3d.Manifold.sphere(head_size, 32).translate(tuple(hc)))
    else:
        pieces.append(m3d.Manifold.cube((head_size,) * 3, True).translate(tuple(hc)))
    # clean: the limb beyond 3 thicknesses and the head clear the body by 2 mm, nothing below
    # the floor
    s = np.linspace(0, 1, 40)[:, None]
    axis_pts = np.vstack([p + s * (joint - p), joint + s * (end - joint)])
    arc = np.r_[s.ravel() * l1, l1 + s.ravel() * (length - l1)]
    far = axis_pts[arc > 3 * d]
    half_head = head_size if head == "ball" else 0.87 * head_size
    if np.any(body.sdf(far) < r * aspect + 2.0) or body.sdf(hc)[0] < half_head + 2.0:
        return None
    if np.min(axis_pts[:, 2]) < r * aspect + 1.0 or hc[2] < half_head + 1.0:
        return None
    # beam estimate when held by the head: the body hangs from the limb
    weight_n = PLA_DENSITY_KG_M3 * body.volume_mm3 * 1e-9 * G_MS2
    lever = length + np.linalg.norm((body.centre - p)[:2])
    sec = np.pi * (r * aspect) * r ** 2 / 4.0     # weak axis of the ellipse, mm³
    sigma = weight_n * lever / sec
    if sigma < WEAK_FACTOR * PLA_SIGMA_C_MPA:
        return None
    keep = np.r_[True, np.linalg.norm(np.diff(axis_pts, axis=0), axis=1) > 1e-9]
    return pieces, dict(body=body.kind, site=site, limb_thickness_mm=float(d),
                        limb_aspect=float(aspect), limb_length_mm=float(length),
                        angle_deg=float(angle), bend_deg=float(bend), head=head,
                        limb_axis_mm=axis_pts[keep], beam_stress_estimate_mpa=float(sigma))


def weak_figure(seed, max_edge_mm=MAX_EDGE_MM, segments=20, max_draws=200, surface=True):
    """The weak figure of ``seed`` (see module doc): a :class:`WeakFigure` (``surface=False``:
    its spec only, ``surface`` None, without the boolean)."""
    rng = np.random.default_rng(int(seed))
    for _ in range(int(max_draws)):  # rejection sampling: a few draws
        drawn = _draw(rng, segments)
        if drawn is not None:
            break
    else:
        raise RuntimeError(f"no clean weak figure in {max_draws} draws of seed {seed}")
    pieces, spec = drawn
    if not surface:
        return WeakFigure(surface=None, seed=int(seed), **spec)
    solid = m3d.Manifold.batch_boolean(pieces, m3d.OpType.Add)
    return WeakFigure(surface=_surface(solid, max_edge_mm), seed=int(seed), **spec)


def inclined_neck_figure(neck_diameter_mm=2.0, ball_diameter_mm=9.0, angle_deg=45.0,
                         neck_length_mm=20.0, max_edge_mm=MAX_EDGE_MM, segments=20):
    """The figure of issue 12: a box body on two legs, a 2 mm neck at 45° from its top, a 9 mm
    ball at the neck's end. Returns a :class:`WeakFigure` (seed −1)."""
    body = m3d.Manifold.cube((40.0, 30.0, 25.0)).translate((-20.0, -15.0, 10.0))
    legs = [m3d.Manifold.cube((8.0, 8.0, 11.0)).translate((x, -4.0, 0.0)) for x in (-16.0, 8.0)]
    a = np.radians(angle_deg)
    d1 = np.array([np.sin(a), 0.0, np.cos(a)])
    p = np.array([5.0, 0.0, 35.0])
    r = 0.5 * neck_diameter_mm
    start = p - (r * np.tan(a) + 1.0) * d1
    neck = _segment(start, d1, neck_length_mm + r * np.tan(a) + 2.0, r, 1.0, 0.0, segments)
    end = p + neck_length_mm * d1
    ball = m3d.Manifold.sphere(0.5 * ball_diameter_mm, 32).translate(
        tuple(end + 0.5 * ball_diameter_mm * d1))
    solid = m3d.Manifold.batch_boolean([body, *legs, neck, ball], m3d.OpType.Add)
    s = np.linspace(0, 1, 40)[:, None]
    return WeakFigure(surface=_surface(solid, max_edge_mm), seed=-1, body="box on two legs",
                      site="face", limb_thickness_mm=neck_diameter_mm, limb_aspect=1.0,
                      limb_length_mm=neck_length_mm, angle_deg=angle_deg, bend_deg=0.0,
                      head="ball", limb_axis_mm=p + s * (end - p),
                      beam_stress_estimate_mpa=float("nan"))
