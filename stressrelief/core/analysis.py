# SPDX-License-Identifier: LGPL-2.1-or-later
"""Printability analysis: load cases, FEM, verdict (paper §3, end to end).

``analyze(surface, options)`` scales the surface, tetrahedralizes it once, builds the rest
orientations and pinch grips of paper §3.1 (:mod:`loads`), solves all load cases with one
stiffness matrix (``fem.Model.solve_many``, paper §3.2) and judges each case (paper §3.2.2):
σc = λ·S_m, printable iff every case's max von Mises stress is ≤ σc. Beyond the paper (which
names anisotropy as a limitation): FDM parts are weaker across their layers, so for a material
with layer factor k_z < 1 the traction on the layer plane (normal n_b, the build direction,
which follows ``up`` unless given) must also pass a quadratic tension-shear interaction
(:func:`layer_stress_qp`): (σ_n⁺/F_t)² + (τ/F_s)² ≤ λ², F_t = k_z·S_m the layer tensile strength
and F_s the material card's layer shear strength.

Units: mm, N, MPa, kg/m³, g, s.
"""

import collections
import hashlib
import time
from dataclasses import dataclass, field

import numpy as np

from stressrelief.core import loads as loads_mod
from stressrelief.core.errors import InputError
from stressrelief.core.progress import report

MIN_PLAUSIBLE_MM = 5.0
MAX_PLAUSIBLE_MM = 2000.0


#: the stress a load case is judged by unless asked otherwise (``--stress-judgement``): see
#: :class:`AnalysisOptions` and docs/verdicts.md
DEFAULT_STRESS_JUDGEMENT = "peak"


@dataclass
class AnalysisOptions:
    """Parameters of :func:`analyze` (CLI flags in brackets).

    material: name known to ``materials.get`` or a ``fem.Material`` [--material];
    lambda_: σc = λ·S_m, in (0, 1] [--lambda]; orientations: rest orientations analysed
    [--orientations]; grips: pinch grips [--grips]; mesh_size_mm: target tet size, None = the
    meshing default [--mesh-size]; scale: factor applied to the input coordinates [--scale];
    build_dir: print build direction for the layer criterion [--build-dir], None (default): the
    ``up`` direction, so the layers follow the model (:attr:`build_direction`); up: the model's
    upright direction (rest default, gravity when held); finger_radius_mm: r_f of paper eq. 1;
    seed: every random choice. site_budget: about how many first grip sites are placed (paper
    §3.1); grip_site_spacing_mm: their grid spacing instead (None: from site_budget and the area;
    the correction loop fixes the input's, so its re-analyses keep the grips of unchanged parts).
    max_pinch_n: the strongest pinch a hand makes (N) [--max-pinch], default
    ``loads.MAX_PINCH_FORCE_N`` (80 N, Mathiowetz et al. 1985): grips needing more are dropped,
    listed and not judged (``loads.find_grips``); None: no cap.
    floor_support: "contact" (the floor carries a rest case over the surface within the ISO
    2768-2 class K flatness of the part's size, ``supports``) or "nodes" (the nodes on the floor
    plane fixed, as the paper does). finger_support [--finger-support]: "soft" (default:
    elastic pads, ``supports.finger_pad_springs``, on the rest cases' factorization by balanced
    CG, ``balanced_springs``) or "rigid" (the finger patches clamped, as the paper does; their
    peak at the patch rim is singular and moves with the mesh).
    stress_judgement [--stress-judgement]: the stress a case is judged by: "peak" (default,
    ``DEFAULT_STRESS_JUDGEMENT``: the largest Gauss-point stress, as the paper does; it grows
    without bound at a sharp corner as the mesh is refined) or "hot_spot" (a stress that
    converges with the mesh: the IIW structural stress near sharp corners and clamp rims and the
    recovered surface stress elsewhere, :mod:`judged_stress`; not yet the default: under it the
    correction loop no longer fixes two test parts, docs/verdicts.md).
    """

    material: object = "PLA"
    lambda_: float = 0.2
    orientations: int = 3
    grips: int = 5
    mesh_size_mm: float = None
    scale: float = 1.0
    build_dir: tuple = None
    up: tuple = (0.0, 0.0, 1.0)
    finger_radius_mm: float = 8.0
    seed: int = 0
    site_budget: int = 2000
    grip_site_spacing_mm: float = None
    max_pinch_n: float = loads_mod.MAX_PINCH_FORCE_N
    tet_backend: str = "tetgen"
    solver_backend: str = None
    floor_support: str = "contact"
    finger_support: str = "soft"
    stress_judgement: str = DEFAULT_STRESS_JUDGEMENT

    @property
    def build_direction(self):
        """(3,) unit build direction: ``build_dir``, or ``up`` when it is None."""
        v = np.asarray(self.up if self.build_dir is None else self.build_dir, dtype=np.float64)
        return v / np.linalg.norm(v)


@dataclass
class CaseResult:
    """Result of one load case (paper §3.2.2). Stresses MPa, positions mm, forces N."""

    id: str
    kind: str
    max_von_mises_mpa: float
    location_mm: np.ndarray
    safety_factor: float
    fixed_nodes: int
    force_n: float
    solution: object
    failed_criterion: str = None
    max_layer_tension_mpa: float = 0.0
    layer_tension_location_mm: np.ndarray = None
    layer_normal_mpa: float = 0.0
    layer_shear_mpa: float = 0.0
    reaction_n: np.ndarray = None
    applied_n: np.ndarray = None
    load: object = None
    contact_area_mm2: float = None
    raw_max_von_mises_mpa: float = None   # the Gauss-point peak (mesh-dependent at corners)
    raw_layer_tension_mpa: float = None
    judgement: object = None              # judged_stress.Judgement of the von Mises stress
    layer_judgement: object = None

    @property
    def stress_raisers(self):
        """Sharp corners and clamp rims at this case's hot spots (judged_stress.StressRaiser)."""
        return list(getattr(self.judgement, "raisers", None) or [])

    def to_json(self):
        out = {"id": self.id, "kind": self.kind,
               "max_von_mises_mpa": float(self.max_von_mises_mpa),
               "location_mm": [float(x) for x in self.location_mm],
               "safety_factor": _finite(self.safety_factor),
               "fixed_nodes": int(self.fixed_nodes), "force_n": float(self.force_n),
               "layer_stress_mpa": float(self.max_layer_tension_mpa),
               "layer_normal_mpa": float(self.layer_normal_mpa),
               "layer_shear_mpa": float(self.layer_shear_mpa),
               "failed_criterion": self.failed_criterion}
        if self.contact_area_mm2 is not None:
            out["contact_area_mm2"] = float(self.contact_area_mm2)
        if self.raw_max_von_mises_mpa is not None:
            out["raw_max_von_mises_mpa"] = float(self.raw_max_von_mises_mpa)
            out["raw_layer_stress_mpa"] = float(self.raw_layer_tension_mpa or 0.0)
        if self.judgement is not None:
            out["judgement"] = self.judgement.to_json()
        if self.layer_judgement is not None:
            out["layer_judgement"] = self.layer_judgement.to_json()
        return out


def _finite(x):
    return float(x) if np.isfinite(x) else None


@dataclass
class AnalysisResult:
    """Everything :func:`analyze` found; ``to_json()`` gives the CLI's JSON (issue 4)."""

    cases: list
    printable: bool
    max_von_mises_mpa: float
    critical_stress_mpa: float
    layer_critical_stress_mpa: float
    tetmesh: object
    surface: object                 # the analysed (scaled) surface
    surface_von_mises_mpa: np.ndarray   # (V,) max over cases at the scaled input vertices
    surface_case_von_mises_mpa: np.ndarray  # (C,V) per case
    material: object
    options: AnalysisOptions
    orientations: list
    grips: list
    volume_mm3: float
    mass_g: float
    n_dofs: int
    timings_s: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    dropped_grips: list = field(default_factory=list)  # over the pinch cap, not judged
    cleanup: dict = None  # the input surface's silent intake clean-up (counts), if known

    @property
    def worst_case(self):
        return max(self.cases, key=lambda c: c.max_von_mises_mpa) if self.cases else None

    def to_json(self):
        mat = self.material
        return {
            "model": {"triangles": int(len(self.surface.faces)),
                      "volume_mm3": float(self.volume_mm3), "mass_g": float(self.mass_g)},
            "material": getattr(mat, "name", "") or str(self.options.material),
            "critical_stress_mpa": float(self.critical_stress_mpa),
            "mesh": {"nodes": int(len(self.tetmesh.nodes)), "tets": int(len(self.tetmesh.tets)),
                     "dofs": int(self.n_dofs)},
            "load_cases": [c.to_json() for c in self.cases],
            "max_pinch_n": _finite(self.options.max_pinch_n
                                   if self.options.max_pinch_n is not None else np.inf),
            "dropped_grips": [dropped_grip_json(g, self.options.max_pinch_n)
                              for g in self.dropped_grips],
            "cleanup": dict(self.cleanup or {}),
            "finger_support": str(getattr(self.options, "finger_support", "soft")),
            "max_von_mises_mpa": float(self.max_von_mises_mpa),
            "raw_max_von_mises_mpa": float(max((c.raw_max_von_mises_mpa or 0.0)
                                               for c in self.cases) if self.cases else 0.0),
            "stress_judgement": str(getattr(self.options, "stress_judgement", "peak")),
            "printable": bool(self.printable),
            "timings_s": {k: round(float(v), 4) for k, v in self.timings_s.items()},
            "warnings": list(self.warnings),
        }


def dropped_grip_json(grip, max_pinch_n):
    """JSON of a grip dropped for needing more than the pinch cap (N)."""
    return {"p1_mm": [float(x) for x in grip.p1], "p2_mm": [float(x) for x in grip.p2],
            "kind": grip.kind, "value": float(grip.value),
            "needed_force_n": float(grip.grip_force_n), "max_pinch_n": float(max_pinch_n)}


def resolve_material(material):
    """A ``fem.Material`` from a name (InputError listing the known names) or a Material."""
    from stressrelief.core import fem

    if isinstance(material, fem.Material):
        return material
    from stressrelief.core import materials

    return materials.get(str(material))


def check_options(options):
    """InputError for options that cannot be used; returns the Material."""
    lam = options.lambda_
    if not (isinstance(lam, int | float) and np.isfinite(lam) and 0.0 < lam <= 1.0):
        raise InputError(f"--lambda must lie in (0, 1] (σc = λ·S_m; the paper uses 0.2), "
                         f"got {lam}.")
    if not (np.isfinite(options.scale) and options.scale > 0):
        raise InputError(f"--scale must be a positive number, got {options.scale}.")
    if int(options.orientations) < 0 or int(options.grips) < 0:
        raise InputError("--orientations and --grips must be >= 0.")
    if int(options.orientations) == 0 and int(options.grips) == 0:
        raise InputError("Nothing to analyse: --orientations 0 and --grips 0; use at least one.")
    if getattr(options, "stress_judgement", "peak") not in ("hot_spot", "peak"):
        raise InputError(f"stress judgement must be 'hot_spot' or 'peak', got "
                         f"{options.stress_judgement!r}.", defect="option")
    if options.mesh_size_mm is not None and not options.mesh_size_mm > 0:
        raise InputError(f"--mesh-size must be > 0 mm, got {options.mesh_size_mm}.")
    cap = options.max_pinch_n
    if cap is not None and not (isinstance(cap, int | float) and cap > 0):
        raise InputError(f"--max-pinch must be a force > 0 N, got {cap}.", defect="option")
    if not options.finger_radius_mm > 0:
        raise InputError(f"finger radius must be > 0 mm, got {options.finger_radius_mm}.")
    if getattr(options, "finger_support", "soft") not in ("soft", "rigid"):
        raise InputError(f"--finger-support must be soft or rigid, got "
                         f"{options.finger_support!r}.", defect="option")
    for name in ("build_dir", "up"):
        if name == "build_dir" and options.build_dir is None:
            continue  # follows up
        v = np.asarray(getattr(options, name), dtype=np.float64)
        if v.shape != (3,) or not np.linalg.norm(v) > 0:
            raise InputError(f"{name} must be a non-zero 3-vector, got {getattr(options, name)}.")
    return resolve_material(options.material)


def size_warnings(surface):
    """A warning when the model's size suggests its units are not mm."""
    ext = float(np.ptp(surface.vertices, axis=0).max())
    if ext < MIN_PLAUSIBLE_MM or ext > MAX_PLAUSIBLE_MM:
        return [f"model is {ext:.4g} mm across; if its units are not mm use --scale"]
    return []


def layer_tension_qp(stress_qp, build_dir):
    """(M,Q) MPa: positive part of σ_nn = nᵀσn, n the unit build direction (Voigt xx..zx)."""
    n = np.asarray(build_dir, dtype=np.float64)
    n = n / np.linalg.norm(n)
    s = stress_qp
    snn = (n[0] ** 2 * s[..., 0] + n[1] ** 2 * s[..., 1] + n[2] ** 2 * s[..., 2]
           + 2 * n[0] * n[1] * s[..., 3] + 2 * n[1] * n[2] * s[..., 4]
           + 2 * n[2] * n[0] * s[..., 5])
    return np.maximum(snn, 0.0)


def _qp_position(solution, e, q):
    from stressrelief.core.fem import tet10_shape

    N, _ = tet10_shape(solution.qp_points[q:q + 1])
    return N[0] @ solution.nodes[solution.tets[e]]


def layer_shear_strength_mpa(material):
    """F_s (MPa): the material card's ``layer_shear_strength``, else F_t/√3 (the von Mises
    relation between shear and tensile strength applied to the layer interface)."""
    fs = getattr(material, "layer_shear_strength", None)
    if fs is not None and np.isfinite(fs) and fs > 0:
        return float(fs)
    k_z = min(float(getattr(material, "layer_factor", 1.0)), 1.0)
    return k_z * material.yield_strength / np.sqrt(3.0)


def layer_stress_qp(stress_qp, build_dir, tensile_mpa, shear_mpa):
    """Layer-plane stresses (M,Q) MPa: (σ_eq, σ_n, τ).

    t = σ n (n the unit build direction, Voigt xx..zx), σ_n = nᵀt the normal stress across the
    layers, τ = |t − σ_n n| the shear on the layer plane. σ_eq = F_t·sqrt((σ_n⁺/F_t)² +
    (τ/F_s)²), the quadratic tension-shear interaction (Hashin's matrix mode; the Tsai-Wu form
    without the compression terms) as a stress: it equals the layer tension when τ = 0, and the
    layer fails when σ_eq > λ·F_t, i.e. (σ_n⁺/F_t)² + (τ/F_s)² > λ². Compression across the
    layers does not open them and does not count.
    """
    n = np.asarray(build_dir, dtype=np.float64)
    n = n / np.linalg.norm(n)
    s = stress_qp
    t = np.stack([s[..., 0] * n[0] + s[..., 3] * n[1] + s[..., 5] * n[2],
                  s[..., 3] * n[0] + s[..., 1] * n[1] + s[..., 4] * n[2],
                  s[..., 5] * n[0] + s[..., 4] * n[1] + s[..., 2] * n[2]], axis=-1)
    sn = t @ n
    tau = np.linalg.norm(t - sn[..., None] * n, axis=-1)
    eq = tensile_mpa * np.sqrt((np.maximum(sn, 0.0) / tensile_mpa) ** 2
                               + (tau / shear_mpa) ** 2)
    return eq, sn, tau


def critical_stresses(material, lambda_):
    """(σc, σc across the layers) MPa: λ·S_m (paper §3.2.2) and λ·k_z·S_m, k_z ≤ 1 the
    material's across-layer strength factor (1: no weaker direction)."""
    k_z = min(float(getattr(material, "layer_factor", 1.0)), 1.0)
    return lambda_ * material.yield_strength, lambda_ * k_z * material.yield_strength


def clamped_nodes(spec):
    """Node ids a case holds rigidly (u = 0): not the floor's pins, not soft fingers."""
    if getattr(spec, "floor", None) is not None or getattr(spec, "springs", None) is not None:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(spec.fixed, dtype=np.int64)


def evaluate_case(spec, solution, material, lambda_, build_dir, geometry=None):
    """CaseResult of one solved load case: paper §3.2.2 plus the layer criterion
    (:func:`layer_stress_qp`, failed_criterion "layer_tension": tension and shear on the layer
    plane together). ``fixed_nodes``: the supported nodes (for a floor contact, the nodes of its
    contact faces).

    ``geometry``: a ``judged_stress.BoundaryGeometry`` of the mesh: the case is then judged by
    the stress that converges with the mesh (``judged_stress.judge``; ``max_von_mises_mpa`` and
    ``max_layer_tension_mpa`` are the judged stresses, the Gauss-point peaks are kept as
    ``raw_*``). None: judged by the Gauss-point peak, as the paper does."""
    from stressrelief.core import fem
    from stressrelief.core import judged_stress as js

    floor = getattr(spec, "floor", None)
    s_m = material.yield_strength
    sc, sc_layer = critical_stresses(material, lambda_)
    vm = solution.von_mises_qp
    e, q = np.unravel_index(int(np.argmax(vm)), vm.shape)
    vmax = raw_vm = float(vm[e, q])
    loc = _qp_position(solution, e, q)
    k_z = float(getattr(material, "layer_factor", 1.0))
    failed = None
    lt_max, lt_loc, l_n, l_tau = 0.0, None, 0.0, 0.0
    judgement = layer_judgement = None
    clamped = clamped_nodes(spec)
    if geometry is not None:
        judgement = js.judge(geometry, solution, fem.von_mises, clamped=clamped)
        vmax, loc = judgement.judged_mpa, np.asarray(judgement.location_mm, dtype=np.float64)
    raw_lt = 0.0
    if k_z < 1.0:
        f_t, f_s = k_z * s_m, layer_shear_strength_mpa(material)
        lt, sn, tau = layer_stress_qp(solution.stress_qp, build_dir, f_t, f_s)
        le, lq = np.unravel_index(int(np.argmax(lt)), lt.shape)
        lt_max, lt_loc = float(lt[le, lq]), _qp_position(solution, le, lq)
        l_n, l_tau = float(sn[le, lq]), float(tau[le, lq])
        raw_lt = lt_max
        if geometry is not None:
            layer_judgement = js.judge(
                geometry, solution, lambda s: layer_stress_qp(s, build_dir, f_t, f_s)[0],
                clamped=clamped)
            lt_max = layer_judgement.judged_mpa
            lt_loc = np.asarray(layer_judgement.location_mm, dtype=np.float64)
    if vmax > sc:
        failed = "von_mises"
    elif k_z < 1.0 and lt_max > sc_layer:
        failed = "layer_tension"
    return CaseResult(
        id=spec.id, kind=spec.kind, max_von_mises_mpa=vmax, location_mm=loc,
        safety_factor=s_m / vmax if vmax > 0 else float("inf"),
        fixed_nodes=int(len(spec.supported_nodes)),
        contact_area_mm2=None if floor is None else floor.area_mm2,
        force_n=float(spec.force_n), solution=solution,
        failed_criterion=failed, max_layer_tension_mpa=lt_max, layer_tension_location_mm=lt_loc,
        layer_normal_mpa=l_n, layer_shear_mpa=l_tau,
        reaction_n=np.asarray(solution.reaction), applied_n=np.asarray(spec.applied_n),
        load=spec, raw_max_von_mises_mpa=raw_vm, raw_layer_tension_mpa=raw_lt,
        judgement=judgement, layer_judgement=layer_judgement)


def solve_specs(nodes, tets, material, specs, backend=None, progress=None, model=None):
    """Solve :class:`loads.LoadSpec` cases with one ``fem.Model`` (one K). Returns (model,
    solutions).

    A spec carried by the floor (``spec.floor``) gets the floor's balancing pressure as its
    ``face_tractions`` (``supports.floor_pressure``, set on the spec) and is held at its six
    pins; its solution counts the floor's force as reaction, not as applied load. ``model``: a
    ``fem.Model`` of these nodes, tets and material already assembled (:func:`_model_of`).
    """
    from stressrelief.core import fem, supports

    if model is None:
        model = fem.Model(nodes, tets, material, backend=backend)
    for s in specs:
        if getattr(s, "floor", None) is not None:
            s.face_tractions, _ = supports.floor_pressure(nodes, s.floor,
                                                          model.body_force(s.gravity))
    cases = [fem.LoadCase(fixed=s.fixed, gravity=tuple(s.gravity),
                          face_tractions=s.face_tractions, name=s.id,
                          fixed_dofs=getattr(s, "pinned_dofs", None),
                          springs=getattr(s, "springs", None)) for s in specs]
    sols = model.solve_many(cases, progress=progress)
    for s, sol in zip(specs, sols):
        if getattr(s, "floor", None) is not None:
            f_floor = model.traction_force(*s.face_tractions)
            sol.reaction_nodal = sol.reaction_nodal + f_floor
            sol.applied_force = sol.applied_force - f_floor.sum(axis=0)
    return model, sols


def nodal_to_points(tetmesh, nodal_values, points):
    """Map nodal values (C,N) of the tet mesh to surface points (P,3) mm → (C,P).

    ``tetmesh.sample_nodal`` (tri6 interpolation on the nearest boundary face), so results on a
    simplified analysis surface reach every vertex of the full-resolution input.
    """
    from stressrelief.core import tetmesh as tetmesh_mod

    vals = np.atleast_2d(np.asarray(nodal_values, dtype=np.float64))
    out = tetmesh_mod.sample_nodal(tetmesh, vals.T, points)
    return np.asarray(out, dtype=np.float64).reshape(len(points), -1).T


def _mesh_spacing(nodes, boundary):
    b = np.asarray(boundary)
    e = np.concatenate([b[:, [0, 1]], b[:, [1, 2]], b[:, [2, 0]]])
    return float(np.median(np.linalg.norm(nodes[e[:, 0]] - nodes[e[:, 1]], axis=1)))


def scaled_surface(surface, scale):
    """The analysed surface: ``surface`` (a Surface or (vertices, faces)) times ``scale`` (mm)."""
    from stressrelief.core.surface import Surface

    if not isinstance(surface, Surface):
        surface = Surface(*surface)
    return Surface(np.asarray(surface.vertices) * float(scale), surface.faces)


@dataclass
class CaseAnalysis:
    """One surface analysed under given load sources (:func:`solve_load_cases`).

    ``surface``: the analysed surface (mm); ``tetmesh``; ``specs`` (``loads.LoadSpec``),
    ``solutions`` (``fem.Solution``) and ``cases`` (:class:`CaseResult`), one each per load case;
    ``surface_case_von_mises_mpa`` (C,V) MPa at the surface's vertices; ``volume_mm3``,
    ``weight_n`` (N) and ``mass_g`` of this surface; ``grips``: the grips as loaded, with the
    grip force of this surface's weight; ``model``: the ``fem.Model`` (its K and timings).
    """

    surface: object
    tetmesh: object
    specs: list
    solutions: list
    cases: list
    surface_case_von_mises_mpa: np.ndarray
    volume_mm3: float
    weight_n: float
    mass_g: float
    grips: list
    model: object = None

    @property
    def surface_von_mises_mpa(self):
        """(V,) MPa: the max over the load cases at each surface vertex."""
        return self.surface_case_von_mises_mpa.max(axis=0)


#: the last tet meshes of :func:`solve_load_cases`, by surface content and meshing options: the
#: correction loop scores a candidate on its mesh, then re-analyses the chosen candidate, the
#: same surface (TetGen is deterministic, so a hit is the mesh it would make again)
_TETMESHES = collections.OrderedDict()
_TETMESHES_KEPT = 4


def _tetmesh_of(surf, options, progress=None):
    from stressrelief.core import tetmesh as tetmesh_mod

    digest = hashlib.sha1(np.ascontiguousarray(surf.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(surf.faces, dtype=np.int64).tobytes())
    key = (digest.hexdigest(), options.mesh_size_mm, options.tet_backend)
    if key in _TETMESHES:
        _TETMESHES.move_to_end(key)
        return _TETMESHES[key]
    tm = tetmesh_mod.tetrahedralize(surf, options.mesh_size_mm, backend=options.tet_backend,
                                    progress=progress)
    _TETMESHES[key] = tm
    while len(_TETMESHES) > _TETMESHES_KEPT:
        _TETMESHES.popitem(last=False)
    return tm


#: the last assembled FEM models, by tet mesh (the object) and material: the correction loop
#: solves a candidate's failing cases on its mesh, then re-analyses the chosen candidate on the
#: same mesh, and K and its fill-reducing node order depend on nothing else
_MODELS = []
_MODELS_KEPT = 2
#: the correction loop sets this (:func:`keeping_factors`): the pinned base factor of a model's
#: spring cases is kept for the next solve on the same model, which offers it to its spring
#: cases (``spring_cases.SpringCases.reusable_base``); at most one is kept in all
_KEEP_FACTORS = [False]


def release_kept_factors(but=None):
    """Free the pinned base factors kept in the models of :data:`_MODELS` (all but ``but``)."""
    for _, _, _, model in _MODELS:  # at most _MODELS_KEPT entries
        solver = model._factors_cache
        if model is not but and solver is not None:
            solver.release_kept_base()


class keeping_factors:
    """``with keeping_factors():`` the analyses inside keep their last pinned base factor for
    another solve on the same tet mesh (:func:`_model_of`); all are freed on exit."""

    def __enter__(self):
        self._was = _KEEP_FACTORS[0]
        _KEEP_FACTORS[0] = True
        return self

    def __exit__(self, *exc):
        _KEEP_FACTORS[0] = self._was
        if not self._was:
            release_kept_factors()
        return False


def _model_of(tm, material, backend):
    """An assembled ``fem.Model`` of the tet mesh ``tm`` (the last ones are kept, by identity),
    with a fresh multi-case solver: K, the node volumes and the node order are reused, and
    (within :class:`keeping_factors`) the pinned base factor of its last spring cases, which
    spring cases not pinned at its pins solve on instead of factoring six pins of their own:
    the same solution to the balanced CG's tolerance (``SpringCases.SPRING_TOL``). Otherwise
    its solutions are those of a new Model."""
    from stressrelief.core import fem

    keep = _KEEP_FACTORS[0]
    for k, (t, mat, be, model) in enumerate(_MODELS):  # at most _MODELS_KEPT entries
        if t is tm and mat == material and be == backend:
            _MODELS.append(_MODELS.pop(k))
            release_kept_factors(but=model)
            old = model._factors_cache
            model._factors_cache = None
            model.timings_s = {"assembly": 0.0}  # K reused
            if keep:
                solver = model._solver()
                solver.keep_base = True
                if old is not None:
                    solver.reusable_base, old.kept_base = old.kept_base, None
            elif old is not None:
                old.release_kept_base()
            return model
    release_kept_factors()  # a new mesh: no kept factor serves it
    model = fem.Model(tm.nodes, tm.tets, material, backend=backend)
    if keep:
        model._solver().keep_base = True
    _MODELS.append((tm, material, backend, model))
    for _, _, _, dropped in _MODELS[:max(0, len(_MODELS) - _MODELS_KEPT)]:
        if dropped._factors_cache is not None:
            dropped._factors_cache.release_kept_base()
    del _MODELS[:max(0, len(_MODELS) - _MODELS_KEPT)]  # _MODELS_KEPT = 0: no reuse (bench peer)
    return model


def solve_load_cases(surf, options, material, orientations, grips, wanted=None, progress=None,
                     timings=None):
    """The one analysis pipeline (paper §3.2): (surface, load sources, options) -> case results.

    ``surf``: the surface to analyse, already scaled (mm); ``orientations``
    (``loads.RestOrientation``) and ``grips`` (``loads.Grip``): the load sources, found on this
    surface (``analyze``) or on the one a candidate corrects (the loop). Steps: the volume,
    weight and centre of mass of ``surf``; every grip's force from that weight
    (``loads.grips_for_weight``, eq. 2); one tet mesh; the floor tolerance 1e-3·size + 0.05·h (h
    the median boundary edge) for the rest cases; the load specs (one per rest orientation, two
    per grip, paper §3.2.1); one K for all cases (eq. 3); each case judged (§3.2.2) and its
    nodal von Mises stress mapped to the surface's vertices. ``wanted``: optional
    [(kind, source)] (a source from ``orientations`` or ``grips``): only those cases, in that
    order. ``timings``: a dict the stage times (s) are added to. Returns a
    :class:`CaseAnalysis`.
    """
    timings = {} if timings is None else timings
    up = np.asarray(options.up, dtype=np.float64)
    volume, com = loads_mod.mass_properties(surf.vertices, surf.faces)
    weight_n = material.density * volume * 1e-9 * loads_mod.G_MS2
    mu_rot = getattr(material, "mu_rot_mm", getattr(material, "mu_rot", 3.0))
    loaded = loads_mod.grips_for_weight(list(grips), weight_n, com, up, material.mu_i, mu_rot)

    t1 = time.perf_counter()
    tm = _tetmesh_of(surf, options, progress)
    timings["tetrahedralize"] = time.perf_counter() - t1
    nodes, boundary = tm.nodes, tm.boundary
    size = float(np.ptp(surf.vertices, axis=0).max())
    floor_tol = 1e-3 * size + 0.05 * _mesh_spacing(nodes, boundary)
    settle = None
    if getattr(options, "floor_support", "contact") == "contact":
        from stressrelief.core.supports import settlement_distance_mm
        settle = settlement_distance_mm(size)
    grip_specs = loads_mod.grip_load_specs(
        nodes, boundary, loaded, weight_n, options.finger_radius_mm, up=up,
        soft_fingers=getattr(options, "finger_support", "soft") == "soft")
    fingers = np.concatenate([np.zeros(0, dtype=np.int64)] + [sp.fixed for sp in grip_specs])
    rest_specs = loads_mod.rest_load_specs(nodes, boundary, orientations, weight_n, floor_tol,
                                           settlement_mm=settle, pin_away_from=fingers)
    specs = rest_specs + grip_specs
    if wanted is not None:  # the grip specs come in pairs per grip: gravity, pressure
        by_source = {("rest", id(o)): sp for o, sp in zip(orientations, rest_specs)}
        by_source.update({(sp.kind, id(g)): sp for g, pair in zip(
            grips, zip(grip_specs[0::2], grip_specs[1::2])) for sp in pair})
        specs = [by_source[(kind, id(src))] for kind, src in wanted]

    # FEM: one K, all cases (paper §3.2.1, eq. 3)
    report(progress, "fem", 0.0)
    t1 = time.perf_counter()
    model, solutions = solve_specs(nodes, tm.tets, material, specs,
                                   backend=options.solver_backend, progress=progress,
                                   model=_model_of(tm, material, options.solver_backend))
    timings["fem"] = time.perf_counter() - t1
    for k, v in getattr(model, "timings_s", {}).items():
        timings[f"fem_{k}"] = v
    report(progress, "fem", 1.0)

    # verdict (paper §3.2.2) and results on the surface
    report(progress, "results", 0.0)
    t1 = time.perf_counter()
    build_dir = options.build_direction
    geometry = None
    if getattr(options, "stress_judgement", "peak") == "hot_spot":
        from stressrelief.core.judged_stress import BoundaryGeometry
        geometry = BoundaryGeometry(nodes, boundary, seed=options.seed)
    cases = [evaluate_case(s, sol, material, float(options.lambda_), build_dir, geometry)
             for s, sol in zip(specs, solutions)]
    per_case = nodal_to_points(tm, np.stack([s.von_mises_nodal for s in solutions]),
                               surf.vertices)
    timings["results"] = time.perf_counter() - t1
    report(progress, "results", 1.0)
    return CaseAnalysis(surf, tm, specs, solutions, cases, per_case, volume, weight_n,
                        material.density * volume * 1e-6, loaded, model)


def analyze(surface, options=None, progress=None):
    """Printability analysis of a closed surface (paper §3). Returns :class:`AnalysisResult`.

    The load sources (rest orientations and pinch grips, paper §3.1) are found on the
    full-resolution surface, then :func:`solve_load_cases` does the rest.
    Stages (progress callback names): "loads", "tetrahedralize", "fem", "results".
    """
    options = options or AnalysisOptions()
    timings = {}
    t0 = time.perf_counter()
    material = check_options(options)
    surf = scaled_surface(surface, options.scale)
    warnings = size_warnings(surf)
    lam = float(options.lambda_)
    up = np.asarray(options.up, dtype=np.float64)
    timings["prepare"] = time.perf_counter() - t0

    # loads on the full-resolution surface (paper §3.1)
    report(progress, "loads", 0.0)
    t1 = time.perf_counter()
    orientations = loads_mod.rest_orientations(surf.vertices, surf.faces, up=up,
                                               n=int(options.orientations))
    if orientations and not orientations[0].stable:
        warnings.append("the default upright orientation is not statically stable (centre of "
                        f"mass {-orientations[0].margin_mm:.3g} mm outside its base); analysed "
                        "anyway")
    timings["rest_orientations"] = time.perf_counter() - t1
    report(progress, "loads", 0.2)
    t1 = time.perf_counter()
    mu_rot = getattr(material, "mu_rot_mm", getattr(material, "mu_rot", 3.0))
    grips = loads_mod.find_grips(surf.vertices, surf.faces, material.density, material.mu_i,
                                 mu_rot, n=int(options.grips), up=up,
                                 finger_radius_mm=options.finger_radius_mm,
                                 site_budget=options.site_budget, seed=options.seed,
                                 site_spacing_mm=options.grip_site_spacing_mm,
                                 max_pinch_n=options.max_pinch_n)
    dropped = list(getattr(grips, "dropped", []))
    if dropped:
        warnings.append(
            f"{len(dropped)} grip(s) would need more than a hand's pinch (max "
            f"{max(g.grip_force_n for g in dropped):.4g} N > --max-pinch "
            f"{options.max_pinch_n:g} N); they are not judged")
    if int(options.grips) > 0 and len(grips) < int(options.grips):
        warnings.append(f"found {len(grips)} of the {int(options.grips)} pinch grips asked for"
                        + (f" below the {options.max_pinch_n:g} N pinch cap" if dropped else ""))
    if any(not g.in_model_range for g in grips):
        warnings.append("some grips exceed the range Kinoshita's grip-force model was measured "
                        "in (F_t <= 3.4 N, T_z <= 50 N·mm); their forces are extrapolated")
    timings["grips"] = time.perf_counter() - t1
    report(progress, "loads", 1.0)

    # tet mesh, load specs, FEM, verdict (paper §3.2)
    ca = solve_load_cases(surf, options, material, orientations, grips, progress=progress,
                          timings=timings)
    cases = ca.cases
    timings["total"] = time.perf_counter() - t0
    sc, sc_layer = critical_stresses(material, lam)
    return AnalysisResult(
        cases=cases, printable=all(c.failed_criterion is None for c in cases),
        max_von_mises_mpa=max(c.max_von_mises_mpa for c in cases),
        critical_stress_mpa=sc, layer_critical_stress_mpa=sc_layer,
        tetmesh=ca.tetmesh, surface=surf, surface_von_mises_mpa=ca.surface_von_mises_mpa,
        surface_case_von_mises_mpa=ca.surface_case_von_mises_mpa, material=material,
        options=options, orientations=orientations, grips=ca.grips, volume_mm3=ca.volume_mm3,
        mass_g=ca.mass_g, n_dofs=3 * len(ca.tetmesh.nodes), timings_s=timings,
        warnings=warnings, dropped_grips=dropped,
        cleanup=getattr(surface, "cleanup", None) or getattr(ca.tetmesh, "cleanup", None))
