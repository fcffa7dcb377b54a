# SPDX-License-Identifier: LGPL-2.1-or-later
"""The solid route of thickening (issue 12; paper §4.2's t_t reached by construction).

A thin component is not thickened by moving its surface but rebuilt as a solid of its own: its
core (a tube's smoothed medial curve extended into the parts it joins, or a sheet's medial
points, :func:`component_core`) offset to t_t/2 and round-blended into the part by a level set,
joined by manifold3d's union (:func:`offset_solid.offset_union`). The thickness the new surface
reaches is then *measured* at the component's medial points; a component more than
``REACHED_TOLERANCE`` short is rebuilt once, thicker by the measured miss, and, if still short,
its candidate is dropped with the reason (:func:`build_solid_thickening`). :func:`solid_candidates`
makes one :class:`SolidThickening` per non-empty subset of the proposed components (eq. 12).
"""

import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from stressrelief.core.corrections import offset_solid
from stressrelief.core.corrections.base import Candidate, mesh_volume_mm3
from stressrelief.core.corrections.tube_map import component_spine

#: a candidate whose measured thickness misses t_t by more than this fraction is rebuilt once
#: for the missing amount, then dropped (issue 12: candidates are what they say)
REACHED_TOLERANCE = 0.05


@dataclass
class SolidThickening(Candidate):
    """A thickening built as a solid and joined by union (:mod:`offset_solid`): the candidate
    carries its whole new surface (``new_vertices``, ``new_faces``, mm) for the surface of
    ``input_vertex_count`` vertices it was proposed for. ``region_vertices``: (V,) bool over the
    input's vertices it replaces or covers; ``component_volume_mm3``: volume of the thickened
    components (eq. 12). ``parts[i]["region"]`` is a mask over the *new* vertices (where the
    loop's per-vertex stress of the new surface is read); ``parts[i]["region_before"]`` over the
    input's."""

    region_vertices: np.ndarray = None
    component_volume_mm3: float = 0.0
    new_vertices: np.ndarray = None
    new_faces: np.ndarray = None
    input_vertex_count: int = 0

    def apply(self, surface):
        if len(np.asarray(surface.vertices)) != self.input_vertex_count:
            raise ValueError("candidate was proposed for a different surface")
        return dataclasses.replace(surface, vertices=np.array(self.new_vertices),
                                   faces=np.array(self.new_faces))

    def base_of(self, surface):
        """(vertices, faces) of the input the candidate was proposed for."""
        return np.asarray(surface.vertices), np.asarray(surface.faces)

    def overlaps(self, other):
        return bool(np.any(self.region_vertices & other.region_vertices))

    def summary_fields(self):
        return {"vertices_moved": None, "max_displacement_mm": 0.0,
                "component_volume_mm3": float(self.component_volume_mm3)}


def component_core(axis, comp, vertices, faces, step_mm):
    """Core points (mm) of a component for :func:`offset_solid.offset_union` and whether it is
    a tube: the smoothed medial curve (:func:`component_spine`) extended into the parts it joins
    and resampled every ``step_mm``, with the component's medial points, or (a sheet) the
    component's medial points alone."""
    spine = component_spine(axis, comp["medial"], comp["t_t"])
    if spine is None:
        return np.asarray(axis.points)[comp["medial"]], False
    ext = offset_solid.extend_spine(spine["points"], vertices, faces, comp["t_t"], step_mm)
    # the smoothed curve cuts the corner of a bend (seed 2's 31° bend: 0.24 mm inside the limb's
    # axis, so its medial points measured 0.94·t_t); the component's own medial points are part
    # of the core too, so the offset holds a ball of t_t/2 at every one of them by construction
    medial = np.asarray(axis.points)[comp["medial"]]
    return np.vstack([offset_solid.tube_core(ext, step_mm), medial]), True


def build_solid_thickening(vertices, faces, axis, comps, seed=0):
    """New surface thickening every component of ``comps`` by construction, measured.

    Returns ``(vertices, faces, parts, info)``; each part records ``t_t``, the measured
    ``reached_min_mm`` (:func:`offset_solid.reached_thickness_mm` at the component's medial
    points), the fillet radius and the smallest concave curvature radius along its joint. A
    part that misses t_t by more than ``REACHED_TOLERANCE`` is rebuilt once, thicker by the
    measured miss; ``info["dropped"]`` gives the reason when it still misses.
    """
    from stressrelief.core.proximity import closest_points

    v0, f0 = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    targets = [c["t_t"] for c in comps]
    cores = []
    for c in comps:  # a handful of components
        step = 0.25 * float(np.clip(offset_solid.EDGE_PER_THICKNESS * c["t_t"],
                                    offset_solid.EDGE_MIN_MM, offset_solid.EDGE_MAX_MM))
        cores.append(component_core(axis, c, v0, f0, step))
    build = list(targets)
    info = {}
    for attempt in range(2):  # build, then at most one repair
        v, f, info = offset_solid.offset_union(v0, f0, [k[0] for k in cores], build, seed=seed)
        reached = []
        for c in comps:  # measure every component on the new surface
            t = offset_solid.reached_thickness_mm(v, f, np.asarray(axis.points)[c["medial"]])
            reached.append(float(np.min(t)))
        short = [i for i, (r, t) in enumerate(zip(reached, targets))
                 if r < (1.0 - REACHED_TOLERANCE) * t]
        if attempt == 0:
            info_first = [float(r) for r in reached]
        if not short or attempt == 1:
            break
        for i in short:
            # build thicker by the measured miss, so at most t_t more: a miss is the facets'
            # and the core's shortfall (a few % of t_t); scaled by t_t/reached instead, a build
            # that reaches ~0 (a degenerate component) grows without bound, and its grid with it
            build[i] = build[i] + targets[i] - max(reached[i], 0.0)
    info["repaired"] = bool(attempt == 1)
    info["reached_first_build_mm"] = ", ".join(f"{r:.3f}" for r in info_first)
    if short:
        info["dropped"] = "; ".join(
            f"{comps[i]['label']}: measured {reached[i]:.2f} mm < 0.95·t_t "
            f"{targets[i]:.2f} mm" for i in short)
    tree_new = [cKDTree(k[0]) for k in cores]
    parts = []
    for i, c in enumerate(comps):  # per component: regions, joint check
        reach = 0.5 * build[i] + info["fillet_mm"] + 2.0 * info["edge_mm"]
        near_new = tree_new[i].query(v, distance_upper_bound=reach)[0] < reach
        near_old = tree_new[i].query(v0, distance_upper_bound=reach)[0] < reach
        # the joint: the faces round the component that lie within a fillet radius (and a
        # level-set edge) of the rest of the part, i.e. the fillets and the faces they meet, not
        # the inside of a bend of the thickened limb
        own = (tree_new[i].query(v0, distance_upper_bound=0.5 * build[i])[0]
               < 0.5 * build[i])[f0].all(axis=1)
        fm = near_new[f].all(axis=1)
        if fm.any() and (~own).any():
            cen = v[f[fm]].mean(axis=1)
            gap = closest_points(v0, f0[~own], cen, k=6, k_vertices=1)[1]
            fm[np.flatnonzero(fm)] = gap <= info["fillet_mm"] + info["edge_mm"]
        parts.append({
            "t_t": float(targets[i]), "t_built_mm": float(build[i]),
            "reached_min_mm": reached[i], "t_m": c["t_m"], "t_d": c["t_d"],
            "sigma_m": c["sigma_m"], "label": c["label"], "tube": bool(cores[i][1]),
            "region": near_new, "region_before": c["region"] | near_old,
            "joint_min_concave_radius_mm": offset_solid.min_concave_radius_mm(
                v, f, fm, scale_mm=info["edge_mm"]),
        })
    return v, f, parts, info


def solid_candidate(surface, axis, comps, subset, kind="thicken", seed=0, single_added=None):
    """The :class:`SolidThickening` of the components ``comps[i] for i in subset``, built by
    :func:`build_solid_thickening` and measured; it carries ``info["dropped"]`` when its
    measured thickness still misses t_t (the loop lists it, unevaluated). ``single_added``
    ({i: mm³}) holds what each component alone adds (V_ti of eq. 12); filled in for a single."""
    v0, f0 = np.asarray(surface.vertices), np.asarray(surface.faces)
    vol0 = mesh_volume_mm3(v0, f0)
    single_added = {} if single_added is None else single_added
    chosen = [comps[i] for i in subset]
    v, f, parts, info = build_solid_thickening(v0, f0, axis, chosen, seed=seed)
    added = mesh_volume_mm3(v, f) - vol0
    if len(subset) == 1:  # V_ti of eq. 12: what the component alone adds
        single_added[subset[0]] = added
    for i, c, p in zip(subset, chosen, parts):  # component volumes (eq. 12)
        p["component_volume_mm3"] = float(c["component_volume_mm3"])
        p["added_volume_mm3"] = float(single_added.get(i, added / len(subset)))
    desc = "; ".join(
        f"thicken {p['label']}: {p['t_m']:.2f} → {p['t_t']:.2f} mm "
        f"(measured {p['reached_min_mm']:.2f} mm)" for p in parts)
    info.update(
        n_components=len(parts), route="solid",
        tube_components=int(sum(p["tube"] for p in parts)),
        t_t_mm=float(min(p["t_t"] for p in parts)),
        reached_min_mm=float(min(p["reached_min_mm"] for p in parts)),
        reached_over_target=float(min(p["reached_min_mm"] / p["t_t"] for p in parts)),
        joint_min_concave_radius_mm=float(min(p["joint_min_concave_radius_mm"]
                                              for p in parts)),
        vertices_after=int(len(v)),
        # how far the new surface can lie from the input: the tube's growth over the thinnest
        # medial point, plus the fillet and a level-set edge (checked as a Hausdorff bound)
        thickening_amount_mm=float(max(0.5 * (p["t_built_mm"] - p["t_m"]) for p in parts)
                                   + info["fillet_mm"] + info["edge_mm"]))
    region = np.any([p["region_before"] for p in parts], axis=0)
    return SolidThickening(
        kind=kind, description=desc, region_vertices=region, added_volume_mm3=added,
        component_volume_mm3=float(sum(p["component_volume_mm3"] for p in parts)),
        sigma_before_mpa=float(max(p["sigma_m"] for p in parts)),
        info=info, parts=parts, new_vertices=v, new_faces=f, input_vertex_count=len(v0))


def solid_candidates(surface, axis, comps, kind="thicken", seed=0):
    """One :class:`SolidThickening` per non-empty subset of ``comps`` (dicts of
    ``ThickenCorrection.components``, with ``component_volume_mm3``): :func:`solid_candidate`
    of each, singles first."""
    single_added = {}
    return [solid_candidate(surface, axis, comps, subset, kind=kind, seed=seed,
                            single_added=single_added)
            for k in range(1, len(comps) + 1)
            for subset in itertools.combinations(range(len(comps)), k)]  # ≤ 2^4 − 1 subsets
