# SPDX-License-Identifier: LGPL-2.1-or-later
"""The correction loop (paper §4): analyse, correct the worst load case, repeat.

``correct(surface, options)``:
1. analyse every load case (``analysis.analyze``); a printable model is returned unchanged;
2. build a :class:`~stressrelief.core.corrections.base.CorrectionState` (paper §4: corrections are
   generated for the load with the highest stress) and collect candidates from every enabled
   correction kind (plug-ins, ``corrections.available()``);
3. build each candidate's surface (``candidate.apply(surface)``, the only thing the loop asks of
   a candidate), evaluate it under the worst failing load case(s) only (``eval_cases``, default
   1: the same rest orientation / pinch grip re-applied by the analysis pipeline
   ``analysis.solve_load_cases`` to a new tet mesh, with the candidate's own weight and grip
   force, :func:`evaluate_cases`) and score it with its kind's δe and δv, which see that whole
   evaluation, γ = wψ(0.7·δe + 0.3·δv) (eq. 9);
4. of the candidates that lower σ/σ_allowed of the failed criterion (von Mises or layer
   tension, :func:`overstress_ratio`), apply the lowest-γ one of those that bring it to ≤ 1
   (if any do; else the lowest-γ one) and re-analyse it fully (every
   load case, grips and rest orientations re-derived from the new shape, the grip sites on the
   input's grid, so grips away from the change stay where they were): the next state. A
   candidate whose surface cannot be meshed is skipped.
   A lone candidate (nothing to rank it against) is analysed in full at once, and that
   analysis judges it too (:func:`evaluation_within`: the judged cases whose rest face or
   grip comes back in it; when one does not, it is evaluated as above). Either way the
   verdict of a step comes from a full analysis of its output;
5. stop when every case is ≤ σc (passed), or when ``max_iterations`` corrections were applied,
   the added material would exceed ``max_added_volume_frac`` of the input volume, no candidate is
   left, or none lowers the stress (not passed; the message names the case still too weak and
   by how much). A grip pressure case whose mean contact pressure p under the finger would
   stress even an infinitely thick part above σc (0.64·p, :func:`contact_limited_cases`) stops
   the loop before any proposal, unless an enabled kind says it can lower p
   (``Correction.can_lower_contact_pressure``; thickening cannot).

Evaluation cost: one tet mesh + ``eval_cases`` solves per candidate, plus one full analysis per
iteration (whose tet mesh and assembled K are the evaluation's); a lone candidate costs its
full analysis only, or, when a judged case's load source does not come back in it, also the
judged cases solved on that analysis' pinned base factor (no factorization:
``analysis.keeping_factors``). ``CorrectionResult.timings_s`` and each iteration's
``timings_s`` give the wall and CPU seconds per stage (:class:`StageClock`). Thickening
proposes ``2^k − 1`` combinations of k ≤ ``max_components`` components.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from stressrelief.core import corrections, tetmesh
from stressrelief.core.corrections.base import CorrectionState
from stressrelief.core.errors import InputError
from stressrelief.core.progress import report


def _tet_volumes_mm3(tetmesh):
    x = tetmesh.nodes[tetmesh.tets[:, :4]]
    return np.abs(np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]),
                            x[:, 3] - x[:, 0])) / 6.0


def worst_case(result):
    """The CaseResult with the highest max von Mises stress."""
    return max(result.cases, key=lambda c: c.max_von_mises_mpa)


def average_stress_mpa(result):
    """Volume-weighted mean von Mises stress (MPa) over the tets, for the worst load case.

    Per tet the value is ``solution.von_mises_element_max`` (its max over quadrature points), so
    this is the mean of the per-element maxima weighted by linear tet volume (Table 1, "avg").
    """
    case = worst_case(result)
    w = _tet_volumes_mm3(result.tetmesh)
    return float(np.sum(w * case.solution.von_mises_element_max) / np.sum(w))


def overstress_ratio(case, critical_stress_mpa, layer_critical_stress_mpa):
    """σ/σ_allowed of one CaseResult under both criteria of analysis §3.2.2 (dimensionless).

    max(von Mises / σc, layer tension / (λ·k_z·S_m)): a case passes exactly when this is ≤ 1,
    whichever criterion fails. A candidate is judged by this ratio, not by its von Mises stress
    alone: a case that fails on layer tension (a wing held at its tip, bent across the layers)
    can be fixed while its von Mises stress, already below σc, does not drop.
    """
    ratio = float(case.max_von_mises_mpa) / float(critical_stress_mpa)
    lt = float(case.max_layer_tension_mpa or 0.0)  # 0 when the material has no weak direction
    if lt > 0.0:
        ratio = max(ratio, lt / float(layer_critical_stress_mpa))
    return ratio


def contact_pressure_mpa(result, case):
    """Mean contact pressure (MPa) under the loaded finger of a grip pressure case, else 0.

    F_grip over the area (mm², linear faces) of the patch it is spread on (``patch_faces[1]``
    of the tet mesh boundary). The compressive normal stress under the finger averages this
    pressure whatever the shape behind it, and a thickening changes neither term: the grip
    force comes from the weight and its torque about the grip axis (eq. 2; thickening only
    adds weight) and the patch is the fingertip's (radius r_f, paper §3.1). See
    :func:`contact_limited_cases` for when that pressure alone breaks the part.
    """
    spec = case.load
    if case.kind != "grip_pressure" or spec is None or len(spec.patch_faces) < 2:
        return 0.0
    from stressrelief.core import loads as loads_mod  # lazy, as this module's other imports

    tm = result.tetmesh
    tri = np.asarray(tm.boundary)[np.asarray(spec.patch_faces[1])][:, :3]
    area = float(loads_mod.face_geometry(tm.nodes, tri)[2].sum())
    return float(spec.force_n) / area if area > 0 else float("inf")


def halfspace_von_mises_factor(nu):
    """max von Mises / p under a uniform pressure p on a disc of an elastic half-space.

    On the axis at depth z (patch radius 1) σ_z = −p(1 − z³/s³) and
    σ_r = σ_θ = −p/2 ((1 + 2ν) − 2(1 + ν) z/s + z³/s³), s = √(1 + z²) (Timoshenko & Goodier
    §138), so von Mises = |σ_z − σ_r|; its maximum, 0.64 at z ≈ 0.66 for ν = 0.36 (0.666 for
    ν = 0.3), lies below the surface. A thicker part tends to this half-space, so it is the
    least von Mises stress a finger's mean pressure p causes whatever the shape behind it.
    """
    z = np.linspace(0.0, 3.0, 3001)
    s = np.sqrt(1.0 + z * z)
    sz = -(1.0 - z ** 3 / s ** 3)
    sr = -0.5 * ((1.0 + 2.0 * nu) - 2.0 * (1.0 + nu) * z / s + z ** 3 / s ** 3)
    return float(np.abs(sz - sr).max())


def contact_limited_cases(result, kinds=()):
    """Failing grip pressure cases that no enabled correction can save: [(case, pressure MPa)].

    The mean contact pressure p under the finger (:func:`contact_pressure_mpa`) causes at least
    ``halfspace_von_mises_factor(ν)``·p (0.64·p for ν = 0.36) of von Mises stress even in an
    arbitrarily thick body; when that is above σc, a correction that keeps p (thickening: it
    adds weight and keeps the patch) cannot make the case pass. Such a case is listed unless one
    of ``kinds`` (the enabled ``Correction`` s) says it can lower p
    (``Correction.can_lower_contact_pressure``).
    """
    sc = float(result.critical_stress_mpa)
    k = halfspace_von_mises_factor(float(result.material.nu))
    out = []
    for c in result.cases:  # loop over load cases
        if c.failed_criterion != "von_mises":  # a pressure is compressive, not layer tension
            continue
        p = contact_pressure_mpa(result, c)
        if k * p > sc and not any(kd.can_lower_contact_pressure(result, c) for kd in kinds):
            out.append((c, p))
    return out


@dataclass
class CaseEvaluation:
    """A candidate's whole evaluation under a few load cases (see :func:`evaluate_cases`).

    ``analysis``: its ``analysis.CaseAnalysis`` (surface, tet mesh, load specs, solutions,
    per-case results, volume, weight, mass, grips with their forces); ``max_overstress``: the
    largest :func:`overstress_ratio` of the evaluated cases.
    """

    analysis: object
    max_overstress: float = 0.0

    @property
    def cases(self):
        return self.analysis.cases

    @property
    def max_von_mises_mpa(self):
        return max(c.max_von_mises_mpa for c in self.analysis.cases)

    @property
    def surface_von_mises_mpa(self):
        """(V,) MPa at the candidate surface's vertices, max over the evaluated cases."""
        return self.analysis.surface_von_mises_mpa

    @property
    def tetmesh(self):
        return self.analysis.tetmesh

    @property
    def tets(self):
        return len(self.analysis.tetmesh.tets)

    @property
    def mass_g(self):
        return self.analysis.mass_g


def evaluate_cases(surface, options, cases, timings=None):
    """Re-analyse ``surface`` under the *same* load sources as ``cases`` (CaseResults).

    Used to score candidates (paper §4: corrections are evaluated for the load with the highest
    stress): the rest orientation or pinch grip of each case (``case.load.source``) is re-applied
    to a new tet mesh of the candidate by the analysis pipeline
    (``analysis.solve_load_cases``), with the candidate's own weight, hence its own grip force
    (eq. 2); the grip search and the other load cases are skipped. Returns a
    :class:`CaseEvaluation`; its cases keep the ids of ``cases``. ``timings``: a dict the
    stage times (s) of ``analysis.solve_load_cases`` are added to.
    """
    import dataclasses

    from stressrelief.core import analysis

    material = analysis.check_options(options)
    surf = analysis.scaled_surface(surface, options.scale)
    orientations = _unique(c.load.source for c in cases if c.kind == "rest")
    grips = _unique(c.load.source for c in cases if c.kind != "rest")
    ca = analysis.solve_load_cases(surf, options, material, orientations, grips,
                                   wanted=[(c.kind, c.load.source) for c in cases],
                                   timings=timings)
    ca.cases = [dataclasses.replace(r, id=c.id) for r, c in zip(ca.cases, cases)]
    sc, sc_layer = analysis.critical_stresses(material, float(options.lambda_))
    ratio = max(overstress_ratio(c, sc, sc_layer) for c in ca.cases)
    return CaseEvaluation(ca, ratio)


class StageClock:
    """Wall and CPU seconds per stage of the loop, summed over its calls (``timings_s``).

    ``with clock("propose"):`` adds to ``propose_wall_s`` and ``propose_cpu_s`` (CPU: this
    process, every thread, so a BLAS or ordering thread counts); :meth:`add` adds the wall
    seconds of an analysis' own stages (``AnalysisResult.timings_s``) under a prefix.
    """

    def __init__(self):
        self.seconds = {}

    def __call__(self, stage):
        import contextlib

        @contextlib.contextmanager
        def timed():
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                yield
            finally:
                self._add(f"{stage}_wall_s", time.perf_counter() - t0)
                self._add(f"{stage}_cpu_s", time.process_time() - c0)
        return timed()

    def _add(self, key, value):
        self.seconds[key] = self.seconds.get(key, 0.0) + float(value)

    def add(self, prefix, timings):
        for k, v in (timings or {}).items():  # a dozen stage names
            if k != "total" and isinstance(v, int | float):
                self._add(f"{prefix}.{k}", v)


def _same_source(a, b, tol_mm):
    """Is load source ``a`` the load source ``b`` again: the same rest face (normal, floor
    plane within ``tol_mm``) or the same pinch grip (both fingers within ``tol_mm``)?"""
    if hasattr(a, "normal") and hasattr(b, "normal"):
        return bool(np.dot(a.normal, b.normal) >= 1.0 - 1e-12
                    and abs(float(a.offset_mm) - float(b.offset_mm)) <= tol_mm)
    if hasattr(a, "p1") and hasattr(b, "p1"):
        return bool(np.linalg.norm(np.subtract(a.p1, b.p1)) <= tol_mm
                    and np.linalg.norm(np.subtract(a.p2, b.p2)) <= tol_mm)
    return False


def evaluation_within(result, cases, tol_mm):
    """The :class:`CaseEvaluation` of ``cases`` (CaseResults of the shape a candidate corrects)
    read from ``result``, the candidate's full analysis, or None when a case's load source is
    not among ``result``'s.

    A full analysis re-derives its rest faces and grips from the new shape; the grip sites lie
    on the input's grid, so a grip away from the change comes back at the same sites, its axis
    turned only by the shift of the centre of mass. A case of ``result`` stands for one of
    ``cases`` when it has its kind and the same source (:func:`_same_source`: rest face normal
    and floor plane, or both fingers within ``tol_mm``, the loop uses 5 % of the finger
    radius). The cases keep the ids of ``cases``; the evaluation has no ``model``.
    """
    import dataclasses

    from stressrelief.core import analysis
    from stressrelief.core.loads import G_MS2

    picked = []
    for c in cases:  # the one or few judged cases
        j = next((i for i, r in enumerate(result.cases)
                  if r.kind == c.kind and r.load is not None and c.load is not None
                  and _same_source(r.load.source, c.load.source, tol_mm)), None)
        if j is None:
            return None
        picked.append(j)
    chosen = [result.cases[j] for j in picked]
    ca = analysis.CaseAnalysis(
        surface=result.surface, tetmesh=result.tetmesh, specs=[r.load for r in chosen],
        solutions=[r.solution for r in chosen],
        cases=[dataclasses.replace(r, id=c.id) for r, c in zip(chosen, cases)],
        surface_case_von_mises_mpa=np.asarray(result.surface_case_von_mises_mpa)[picked],
        volume_mm3=float(result.volume_mm3), weight_n=float(result.mass_g) * 1e-3 * G_MS2,
        mass_g=float(result.mass_g), grips=list(result.grips), model=None)
    ratio = max(overstress_ratio(r, result.critical_stress_mpa,
                                 result.layer_critical_stress_mpa) for r in ca.cases)
    return CaseEvaluation(ca, ratio)


def _unique(objects):
    """The distinct objects (by identity), in first-seen order."""
    seen, out = set(), []
    for o in objects:  # a few load sources
        if id(o) not in seen:
            seen.add(id(o))
            out.append(o)
    return out


def _density_kg_m3(options):
    mat = getattr(options, "material", "PLA")
    if isinstance(mat, str):
        from stressrelief.core import materials

        mat = materials.get(mat)
    return float(mat.density)


def _change_pct(before, after):
    return 100.0 * (after - before) / before if before else 0.0


@dataclass
class CorrectionResult:
    """Outcome of :func:`correct`.

    ``surface``: corrected Surface (the input object itself when nothing was applied);
    ``corrections``: one dict per applied correction (kind, description, stresses, volume, γ);
    ``before``/``after``: AnalysisResult of the input and of the output (all load cases);
    ``passed``: every load case of ``after`` is ≤ σc; ``message``: one line for the user;
    ``iterations``: per iteration, the evaluated candidates and their cost terms.
    """

    surface: object
    corrections: list
    before: object
    after: object
    passed: bool
    message: str = ""
    input_surface: object = None
    density_kg_m3: float = 1240.0
    iterations: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)

    def corrections_code(self):
        """Table 1 notation, e.g. ``1t`` or ``1t, 1s`` ('' when none)."""
        counts = {}
        for c in self.corrections:
            counts[c["kind"]] = counts.get(c["kind"], 0) + c.get("count", 1)
        return ", ".join(f"{n}{corrections.letter(k)}" for k, n in counts.items())

    def table_row(self):
        """The paper's Table 1 columns for this model (MPa, g)."""
        src = self.input_surface if self.input_surface is not None else self.surface
        smax0, smax1 = float(self.before.max_von_mises_mpa), float(self.after.max_von_mises_mpa)
        savg0, savg1 = average_stress_mpa(self.before), average_stress_mpa(self.after)
        g = self.density_kg_m3 * 1e-6  # g per mm³
        return {
            "polygons_before": int(len(src.faces)),
            "polygons_after": int(len(self.surface.faces)),
            "corrections": self.corrections_code(),
            "max_stress_before_mpa": smax0,
            "max_stress_after_mpa": smax1,
            "max_stress_change_pct": _change_pct(smax0, smax1),
            "avg_stress_before_mpa": savg0,
            "avg_stress_after_mpa": savg1,
            "avg_stress_change_pct": _change_pct(savg0, savg1),
            "material_before_g": float(src.volume_mm3) * g,
            "material_after_g": float(self.surface.volume_mm3) * g,
            "critical_stress_mpa": float(self.after.critical_stress_mpa),
            "passed": bool(self.passed),
        }

    def to_json(self):
        """JSON-ready dict: verdict, Table 1 row, corrections, iterations, both analyses."""
        return {
            "passed": bool(self.passed),
            "message": self.message,
            "table": self.table_row(),
            "corrections": self.corrections,
            "iterations": self.iterations,
            "before": self.before.to_json(),
            "after": self.after.to_json(),
            "timings_s": self.timings_s,
        }


def _still_weak_message(result):
    state = CorrectionState(None, result)
    bad = state.overstressed_cases()
    if not bad:
        return ""
    c = bad[0]
    ratio, _ = state.overstress(c)
    layer = getattr(c, "failed_criterion", None) == "layer_tension"
    value = c.max_layer_tension_mpa if layer else c.max_von_mises_mpa
    allowed = value / ratio
    what = "layer tension" if layer else "von Mises"
    more = f" (and {len(bad) - 1} more case(s))" if len(bad) > 1 else ""
    return (f"load case {c.id} ({c.kind}) is still too weak: {what} {value:.3f} MPa > "
            f"allowed {allowed:.3f} MPa (+{100 * (ratio - 1):.0f} %){more}")


def correct(surface, options=None, methods=("thicken",), max_iterations=5,
            max_added_volume_frac=0.5, progress=None, method_params=None, eval_cases=1,
            analyze=None, lone_by_full_analysis=True):
    """Correct ``surface`` until every load case is below σc (paper §4). See module doc.

    ``methods``: correction kinds to use (names from ``corrections.available()``);
    ``method_params``: optional {kind: {param: value}} passed to the kind (e.g. weight wψ);
    ``eval_cases``: how many of the worst failing load cases score each candidate (the others
    are checked when the chosen candidate is re-analysed). ``analyze(surface, options)``
    replaces :func:`analysis.analyze` (e.g. to reuse an analysis of the input already made: the
    demo does). ``lone_by_full_analysis``: a lone candidate is judged by its full analysis
    (False: evaluated first like any other; ``bench/correct.py``'s peer). With
    ``options.scale`` ≠ 1 the
    surface is scaled first and the corrected surface is returned in scaled mm.
    Returns a :class:`CorrectionResult`.
    """
    from stressrelief.core import analysis

    # a lone candidate whose judged grip is not among its full analysis' is evaluated on the
    # same mesh: on the pinned base factor of that analysis instead of a factorization of its
    # own (plane and human at 250 mm: 15-17 s of 1-thread CPU each)
    with analysis.keeping_factors():
        return _correct(surface, options, methods, max_iterations, max_added_volume_frac,
                        progress, method_params, eval_cases, analyze, lone_by_full_analysis)


def _correct(surface, options, methods, max_iterations, max_added_volume_frac, progress,
             method_params, eval_cases, analyze, lone_by_full_analysis):
    import dataclasses

    from stressrelief.core import analysis

    t0 = time.perf_counter()
    if options is None:
        options = analysis.AnalysisOptions()
    if float(options.scale) != 1.0:
        surface = analysis.scaled_surface(surface, options.scale)
        options = dataclasses.replace(options, scale=1.0)
    if getattr(options, "grip_site_spacing_mm", None) is None:
        # every re-analysis places its grip sites on the input's grid: a local correction then
        # leaves the sites, hence the grips, of the parts it did not touch where they were
        from stressrelief.core import loads as loads_mod

        options = dataclasses.replace(options, grip_site_spacing_mm=loads_mod.grip_site_spacing_mm(
            surface.area_mm2, options.site_budget))

    run_analysis = analyze or analysis.analyze

    def analyze(s):
        return run_analysis(s, options)
    method_params = method_params or {}
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    plugins = [corrections.get(m, **method_params.get(m, {})) for m in methods]
    density = _density_kg_m3(options)

    report(progress, "correct: analyse input", 0.0)
    clock = StageClock()
    with clock("analyse_input"):
        before = analyze(surface)
    clock.add("analyse_input", before.timings_s)
    timings = {"analyse_input": time.perf_counter() - t0, **clock.seconds}
    if before.printable:
        report(progress, "correct", 1.0)
        return CorrectionResult(surface, [], before, before, True,
                                "already printable: every load case is below σc, no correction",
                                surface, density, [], timings)

    current, result = surface, before
    limited = contact_limited_cases(before, plugins)
    if limited:
        # no enabled kind can help (see contact_pressure_mpa): say so instead of trying
        c, p = limited[0]
        k = halfspace_von_mises_factor(float(before.material.nu))
        message = (f"no correction can help: load case {c.id} squeezes with "
                   f"{c.force_n:.0f} N, a mean contact pressure of {p:.1f} MPa under the "
                   f"finger, which stresses even an infinitely thick part to {k * p:.1f} MPa "
                   f"> σc {before.critical_stress_mpa:.2f} MPa; " + _still_weak_message(before))
        timings["total"] = time.perf_counter() - t0
        report(progress, "correct", 1.0)
        return CorrectionResult(surface, [], before, before, False, message, surface, density,
                                [], timings)
    v_budget = max_added_volume_frac * float(surface.volume_mm3)
    added = 0.0
    applied, iterations, marks = [], [], []
    message = ""
    for it in range(int(max_iterations)):  # loop over correction iterations
        frac0 = (it + 1) / (max_iterations + 1)
        report(progress, "correct: propose", frac0)
        marks.append(dict(clock.seconds))
        state = CorrectionState(current, result, options, seed=getattr(options, "seed", 0))
        worst = state.worst_case
        failing = state.overstressed_cases() or [worst]
        with clock("propose"):  # medial axis and candidate construction
            proposals = [(pl, c) for pl in plugins for c in pl.propose(state)]
        # candidates are judged by the criterion that fails (von Mises or layer tension), as
        # σ/σ_allowed of the cases they are evaluated under
        judged = failing[:max(1, int(eval_cases))]
        ratio0 = max(overstress_ratio(c, result.critical_stress_mpa,
                                      result.layer_critical_stress_mpa) for c in judged)
        evaluated, log, full_of = [], [], {}
        # a lone candidate has nothing to be ranked against: its full analysis (which the loop
        # needs if it is applied) is made at once and judges it too (:func:`evaluation_within`)
        direct = lone_by_full_analysis and sum(
            1 for _, c in proposals if not c.info.get("dropped")
            and added + c.added_volume_mm3 <= v_budget) == 1
        for k, (pl, cand) in enumerate(proposals):  # loop over a handful of candidates
            report(progress, "correct: evaluate", frac0 + k / max(len(proposals), 1)
                   / (max_iterations + 1))
            if cand.info.get("dropped"):  # measured short of its target: not what it says
                log.append({**cand.summary(), "skipped": f"dropped: {cand.info['dropped']}"})
                continue
            if added + cand.added_volume_mm3 > v_budget:
                log.append({**cand.summary(), "skipped": "added volume over the limit"})
                continue
            with clock("apply"):
                new_surface = cand.apply(current)
            ev_timings, ev = {}, None
            try:
                # a TetGen crash skips this candidate only
                with tetmesh.tetgen_isolated(cand.mesh_surface_first):
                    if direct:
                        with clock("reanalyse"):
                            full_of[k] = analyze(new_surface)  # every case, re-derived for it
                        clock.add("reanalyse", full_of[k].timings_s)
                        ev = evaluation_within(full_of[k], judged,
                                               0.05 * float(options.finger_radius_mm))
                    if ev is None:  # a judged load source is not among the full analysis'
                        with clock("evaluate"):
                            ev = evaluate_cases(new_surface, options, judged, timings=ev_timings)
            except InputError as exc:  # e.g. TetGen left an inverted tet: try the others
                log.append({**cand.summary(), "skipped": f"not analysable: {exc}"})
                continue
            finally:
                clock.add("evaluate", ev_timings)
                # the kept factor served this candidate's evaluation only: freed before the
                # loop builds anything else on top of it
                analysis.release_kept_factors()
            cand.info["judged_by"] = "evaluation" if ev_timings else "full analysis"
            cand.evaluation = ev
            cand.stress_after_mpa = float(ev.max_von_mises_mpa)
            cand.info["overstress_before"] = float(ratio0)
            cand.info["overstress_after"] = float(ev.max_overstress)
            cand.effectiveness = pl.effectiveness(cand, ev, state)
            cand.visual_impact = pl.visual_impact(cand, ev, state)
            cand.cost = pl.cost(cand)
            evaluated.append((cand.cost, k, cand, new_surface, ev))
            log.append(cand.summary())
        iterations.append({"iteration": it + 1, "worst_case": worst.id,
                           "worst_stress_mpa": float(worst.max_von_mises_mpa),
                           "candidates": log})
        if not evaluated:
            message = ("no correction left to try within the limits; "
                       + _still_weak_message(result))
            break
        # only a candidate that lowers the failing stress is worth applying; one that brings
        # its cases below σ_allowed beats one that does not (γ weighs effectiveness against
        # visual impact and volume, not whether the correction is enough), then the lowest γ
        # (eq. 9); if its full re-analysis cannot be meshed, the next one
        lowering = sorted((e for e in evaluated if e[4].max_overstress < 0.999 * ratio0),
                          key=lambda e: (e[4].max_overstress > 1.0, e[0], e[1]))
        new_result = None
        for _, k, best, new_surface, _ev in lowering:  # usually the first one
            report(progress, "correct: re-analyse", frac0 + 1.0 / (max_iterations + 1))
            if k in full_of:  # analysed in full already (a lone candidate)
                new_result = full_of[k]
                break
            try:
                with tetmesh.tetgen_isolated(best.mesh_surface_first), clock("reanalyse"):
                    new_result = analyze(new_surface)  # every case, re-derived for it
                clock.add("reanalyse", new_result.timings_s)
                break
            except InputError as exc:
                best.info["rejected"] = f"re-analysis failed: {exc}"
        if new_result is None and lowering:
            message = (f"the {len(lowering)} candidate(s) that lower the stress could not be "
                       "re-analysed (meshing failed); " + _still_weak_message(result))
            break
        if new_result is None:
            lowest = min(e[4].max_overstress for e in evaluated)
            message = ("no correction lowers the stress (the best candidate changes "
                       f"σ/σ_allowed by {100 * (lowest / ratio0 - 1):+.0f} %); "
                       + _still_weak_message(result))
            break
        added += best.added_volume_mm3
        applied.append({**best.summary(), "iteration": it + 1,
                        "count": max(1, len(best.parts)),
                        "max_stress_before_mpa": float(result.max_von_mises_mpa),
                        "max_stress_after_mpa": float(new_result.max_von_mises_mpa)})
        current, result = new_surface, new_result
        if result.printable:
            break
    else:
        message = f"stopped after {max_iterations} iterations; " + _still_weak_message(result)
    if not applied and not message:
        message = _still_weak_message(result)
    passed = bool(result.printable)
    if passed:
        message = (f"passed: every load case is below σc {result.critical_stress_mpa:.3f} MPa "
                   f"after {len(applied)} correction(s)")
    elif added > 0 and added >= v_budget and "limit" not in message:
        message += f" (added volume {added:.0f} mm³ reached the limit)"
    marks.append(dict(clock.seconds))
    for step, m0, m1 in zip(iterations, marks, marks[1:]):  # per iteration: its stages
        step["timings_s"] = {k: round(v - m0.get(k, 0.0), 4) for k, v in m1.items()
                             if v - m0.get(k, 0.0) > 0.0}
    timings.update(clock.seconds)
    timings["total"] = time.perf_counter() - t0
    report(progress, "correct", 1.0)
    return CorrectionResult(current, applied, before, result, passed, message, surface, density,
                            iterations, timings)
