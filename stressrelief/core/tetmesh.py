# SPDX-License-Identifier: LGPL-2.1-or-later
"""Quadratic (10-node) tetrahedral meshes of a closed surface: TetGen or fTetWild, then P2.

The stress analysis of paper §3.1 is a linear-elastic FEM on a tetrahedral mesh of the object;
we use 10-node tets, which resolve bending in thin parts (the paper's weak spots, §4) far
better than linear tets at the same node count.

Node order is VTK ``VTK_QUADRATIC_TETRA`` = CalculiX/Abaqus ``C3D10``: corners 0-3, then the
midpoints of edges 01, 12, 20, 03, 13, 23. Corners are positively oriented:
det[x1-x0, x2-x0, x3-x0] > 0. Coordinates in mm, volumes in mm³.

"Analysis resolution is not display resolution": :func:`tetrahedralize` meshes a simplified
analysis surface (:func:`simplify.simplify_for_analysis`) at a mesh size that lands near
100–300k quadratic dofs by default; :func:`sample_nodal` maps nodal results back to the
full-resolution input surface.
"""

import contextlib
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import mesh_io
from .cavities import cavity_points
from .errors import InputError
from .ftetwild import ftetwild_tets
from .mesh_topology import edge_table, manifold_pairs
from .progress import report
from .simplify import KEEP_FACES, simplify_for_analysis
from .surface import face_unit_normals
from .tet10 import TET10_EDGES, TET10_FACES, tet10_shape, tet_rule  # noqa: F401 (re-export)


def orient_positive(nodes, tets4):
    """Return ``tets4`` with corners 1 and 2 swapped where the signed volume is negative."""
    tets4 = np.array(tets4, dtype=np.int64, copy=True)
    x = nodes[tets4]
    vol6 = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    neg = vol6 < 0
    tets4[neg, 1], tets4[neg, 2] = tets4[neg, 2], tets4[neg, 1].copy()
    return tets4


def quadratic_from_linear(nodes, tets4):
    """Raise 4-node tets to 10-node tets by adding one node at the midpoint of every edge.

    Each edge gets exactly one midpoint node, shared by all tets on it (edges are keyed by their
    sorted corner pair). Returns ``(nodes10, tets10)``: ``nodes10[:len(nodes)]`` are the corners
    unchanged, the midpoints follow; tets are oriented positively.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    tets4 = orient_positive(nodes, tets4)
    n = len(nodes)
    e = np.sort(tets4[:, TET10_EDGES].reshape(-1, 2), axis=1)
    key = e[:, 0] * n + e[:, 1]
    ukey, inverse = np.unique(key, return_inverse=True)
    a, b = ukey // n, ukey % n
    mid = 0.5 * (nodes[a] + nodes[b])
    tets10 = np.hstack([tets4, n + inverse.reshape(-1, 6)])
    return np.vstack([nodes, mid]), tets10


def boundary_tri6(tets10):
    """Boundary faces of a tet10 mesh as outward tri6 rows (corners 0,1,2; midpoints 01,12,20).

    A face is on the boundary when no other tet shares its three corners.
    """
    tets10 = np.asarray(tets10, dtype=np.int64)
    faces = tets10[:, TET10_FACES].reshape(-1, 6)
    key = np.sort(faces[:, :3], axis=1)
    order = np.lexsort(key.T[::-1])
    ks = key[order]
    same_next = np.all(ks[1:] == ks[:-1], axis=1)
    dup = np.zeros(len(ks), dtype=bool)
    dup[1:] |= same_next
    dup[:-1] |= same_next
    return faces[order[~dup]]


def boundary_dofs(tets4):
    """Quadratic dofs on the boundary of a linear tet mesh: 3 x (its corner nodes + its edge
    midpoints). No tet10 mesh with this boundary has fewer dofs."""
    tets4 = np.asarray(tets4, dtype=np.int64)
    faces = np.sort(tets4[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3), axis=1)
    uniq, count = np.unique(faces, axis=0, return_counts=True)
    tri = uniq[count == 1]
    edges = np.unique(np.sort(tri[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1), axis=0)
    return 3 * (len(np.unique(tri)) + len(edges))


# --------------------------------------------------------------------------- quadrature, shape
#: the 4-point Gauss points of :func:`tet10.tet_rule` as ξ = (L1, L2, L3)
GAUSS4 = tet_rule("tet4")[0][:, 1:]
#: 5-point rule, degree 3 (exact for det J of a quadratic tet): centroid −4/5, others 9/20
DEG3_POINTS = np.array([[0.25, 0.25, 0.25], [1 / 6, 1 / 6, 1 / 6], [0.5, 1 / 6, 1 / 6],
                        [1 / 6, 0.5, 1 / 6], [1 / 6, 1 / 6, 0.5]])
DEG3_WEIGHTS = np.array([-0.8, 0.45, 0.45, 0.45, 0.45])
CORNERS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def tet10_shape_gradients(xi):
    """dN/dξ (10,3) of the C3D10 shape functions at reference point ξ = (L1, L2, L3)."""
    xi = np.asarray(xi, dtype=np.float64)
    return tet10_shape(np.concatenate([[1.0 - xi.sum()], xi])[None])[1][0]


def jacobian_determinants(nodes, tets10, points):
    """det J (M, P) of each tet10 at reference points (P,3); 6 × volume for a straight tet."""
    x = nodes[tets10]  # (M,10,3)
    out = np.empty((len(tets10), len(points)))
    for q, xi in enumerate(points):  # loop over quadrature points only
        J = np.einsum("mai,aj->mij", x, tet10_shape_gradients(xi))
        out[:, q] = np.linalg.det(J)
    return out


def check_jacobians(nodes, tets10):
    """Raise InputError if any tet10 has det J ≤ 0 at its 4 Gauss points or its 4 corners.

    Returns the minimum over elements of (min det J / mean det J), a shape measure in (0, 1].
    """
    det = jacobian_determinants(nodes, tets10, np.vstack([GAUSS4, CORNERS]))
    scale = np.abs(det).mean(axis=1)
    bad = np.count_nonzero(np.any(det <= 1e-12 * np.maximum(scale, 1e-300)[:, None], axis=1)
                           | (scale <= 0))
    if bad:
        raise InputError(f"Meshing produced {bad} inverted or zero-volume tetrahedra; try "
                         "--repair or a different --mesh-size.", defect="inverted_tets")
    return float((det.min(axis=1) / scale).min())


# --------------------------------------------------------------------------- quality
def tet_quality(nodes, tets4):
    """Per-tet minimum dihedral angle (deg) and radius-edge ratio (circumradius / shortest edge).

    The radius-edge ratio is TetGen's ``-q`` measure (≥ √6/4 ≈ 0.612 for a regular tet).
    """
    x = nodes[tets4[:, :4]]
    # outward face normals: face k is opposite corner k
    fidx = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    n = np.stack([np.cross(x[:, f[1]] - x[:, f[0]], x[:, f[2]] - x[:, f[0]]) for f in fidx],
                 axis=1)
    n /= np.linalg.norm(n, axis=2, keepdims=True) + 1e-300
    pairs = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    cosang = np.einsum("mpi,mpi->mp", n[:, pairs[:, 0]], n[:, pairs[:, 1]])
    dihedral = 180.0 - np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    a, b, c = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    num = (np.einsum("ij,ij->i", a, a)[:, None] * np.cross(b, c)
           + np.einsum("ij,ij->i", b, b)[:, None] * np.cross(c, a)
           + np.einsum("ij,ij->i", c, c)[:, None] * np.cross(a, b))
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    radius = np.linalg.norm(num, axis=1) / (2.0 * np.abs(vol6) + 1e-300)
    edges = x[:, TET10_EDGES[:, 1]] - x[:, TET10_EDGES[:, 0]]
    shortest = np.linalg.norm(edges, axis=2).min(axis=1)
    return dihedral.min(axis=1), radius / (shortest + 1e-300)


# --------------------------------------------------------------------------- the mesh
@dataclass
class TetMesh:
    """Quadratic tetrahedral mesh (C3D10 order, see module docstring), lengths in mm.

    ``surface`` is the analysis surface that was meshed (possibly simplified from the input).
    """

    nodes: np.ndarray
    tets: np.ndarray
    n_corners: int
    boundary: np.ndarray
    backend: str
    timings_s: dict = field(default_factory=dict)
    surface: object = None
    mesh_size_mm: float = None
    switches: str = ""  # the TetGen switches used ("" for fTetWild)
    cleanup: dict = None  # the input surface's silent intake clean-up (counts), if known
    #: every TetGen try of every sizing round (:func:`_tetgen_cascade`): variant, switches,
    #: outcome, Steiner points, seconds
    tetgen_tries: list = field(default_factory=list)

    def volume_mm3(self):
        """Volume in mm³: ∫ det J with a degree-3 rule (exact, also for snapped curved tets)."""
        det = jacobian_determinants(self.nodes, self.tets, DEG3_POINTS)
        return float((det @ DEG3_WEIGHTS).sum() / 6.0)

    def quality(self):
        """{"min_dihedral_deg", "max_radius_edge"} of the corner (linear) tets."""
        dihedral, ratio = tet_quality(self.nodes, self.tets[:, :4])
        return {"min_dihedral_deg": float(dihedral.min()), "max_radius_edge": float(ratio.max())}

    def summary(self):
        """JSON-ready dict: nodes, tets, order 2, volume, quality, backend, timings."""
        q = self.quality()
        return {"nodes": int(len(self.nodes)), "tets": int(len(self.tets)), "order": 2,
                "corner_nodes": int(self.n_corners), "dofs": int(3 * len(self.nodes)),
                "volume_mm3": self.volume_mm3(), "min_dihedral_deg": q["min_dihedral_deg"],
                "max_radius_edge": q["max_radius_edge"], "backend": self.backend,
                "mesh_size_mm": None if self.mesh_size_mm is None else float(self.mesh_size_mm),
                "boundary_faces": int(len(self.boundary)), "switches": self.switches,
                "cleanup": dict(self.cleanup or {}), "tetgen_tries": list(self.tetgen_tries),
                "timings_s": {k: float(v) for k, v in self.timings_s.items()}}


# --------------------------------------------------------------------------- sizing
#: measured (bench/tetra.py, TetGen "pq1.5/12Ma", the 8 shared models at 100 mm and their
#: default size): the median number of tets per max-volume bound a. The spread is large (2.9
#: spot - 16 plane, whose thin wings force tets far below the bound), so the first guess is
#: only a start: :func:`tetrahedralize` measures and re-meshes (see :data:`DOFS_BUDGET`).
TETS_PER_MAXVOL = 5.3
#: a P2 mesh has ≈ 1.45 nodes per tet (corners + one node per edge)
NODES_PER_TET10 = 1.45
#: the aim (geometric middle of the budget) and the accepted range of quadratic dofs when no
#: mesh size is given
DEFAULT_TARGET_DOFS = 170_000
DOFS_BUDGET = (100_000, 300_000)


def max_tet_volume(mesh_size_mm):
    """Volume (mm³) of a regular tet with edge ``mesh_size_mm``: h³ / (6√2)."""
    return float(mesh_size_mm) ** 3 / (6.0 * np.sqrt(2.0))


def default_mesh_size(surf, target_dofs=DEFAULT_TARGET_DOFS):
    """First guess of the mesh size (mm) that lands near ``target_dofs`` quadratic dofs.

    dofs ≈ 3 · NODES_PER_TET10 · tets, tets ≈ TETS_PER_MAXVOL · V / (h³/(6√2)) → solve for h.
    Capped at 1/4 of the smallest bbox extent so flat models still get several layers.
    :func:`tetrahedralize` corrects it from the measured count when it misses the budget.
    """
    volume = abs(surf.volume_mm3)
    tets = target_dofs / (3.0 * NODES_PER_TET10)
    h = (TETS_PER_MAXVOL * volume * 6.0 * np.sqrt(2.0) / tets) ** (1.0 / 3.0)
    ext = np.ptp(surf.vertices, axis=0)
    return float(min(h, 0.25 * ext.min()))


def quadratic_dofs(tets4):
    """3 × (corners + edges) of linear tets: the dofs of their 10-node mesh, without building it."""
    tets4 = np.asarray(tets4, dtype=np.int64)
    n = np.int64(tets4.max()) + 1
    e = np.sort(tets4[:, TET10_EDGES].reshape(-1, 2), axis=1)
    return 3 * int(len(np.unique(tets4)) + len(np.unique(e[:, 0] * n + e[:, 1])))


def next_mesh_size(sizes, dofs, target=DEFAULT_TARGET_DOFS):
    """Next mesh size towards ``target`` dofs from the (size, dofs) pairs measured so far.

    dofs ∝ h^-p: p = 3 when the volume bound drives the count, nearer 2 where the surface or
    thin walls do (the plane's wings). The first step assumes 3; later steps take p from the
    last two measurements (secant in log-log), clamped to [1.5, 4] against noise.
    """
    p = 3.0
    if len(sizes) >= 2 and sizes[-1] != sizes[-2] and dofs[-1] > 0 and dofs[-2] > 0:
        p = -np.log(dofs[-1] / dofs[-2]) / np.log(sizes[-1] / sizes[-2])
        p = float(np.clip(p, 1.5, 4.0)) if np.isfinite(p) else 3.0
    return float(sizes[-1] * (dofs[-1] / target) ** (1.0 / p))


# --------------------------------------------------------------------------- backends
@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level writes to fd 1 (the TetGen wrapper prints even with 'Q')."""
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


#: the tet volume must equal the surface volume to this relative tolerance (TetGen keeps the
#: boundary; see :func:`tetrahedralize`). 1e-6 is the bound the tests hold every mesh to; a
#: thickened weak figure merged with 5e-7 and was refused at 1e-7, and the M / Y fall-backs
#: then took 500 s instead of 4 s
VOLUME_RTOL = 1e-6


def tetgen_switches(mesh_size_mm, radius_edge=1.5, min_dihedral_deg=12.0, preserve_surface=False,
                    merge_coplanar=True, max_steiner=None):
    """TetGen switch string: p (PLC), q<ratio>/<dihedral> quality, a<max volume>, Q quiet.

    ``merge_coplanar=False`` adds M: TetGen then keeps every input triangle as its own facet
    instead of merging neighbours within 0.1° of coplanar. Merging lets TetGen re-triangulate a
    planar face, which is what keeps quality refinement bounded on CAD-like surfaces whose flat
    faces are fans of long slivers (measured on the weak figure as manifold3d makes it, 124
    triangles: 8.6k tets without M, 107k tets with a 0.015° min dihedral with M). On a
    decimated curved surface, though, merging moves the boundary by a little (relative volume
    change 3e-6 on the bunny), so :func:`tetrahedralize` retries with M when the volume check
    fails.
    ``preserve_surface`` adds Y (no Steiner points on the boundary). ``max_steiner`` adds
    S<n>: TetGen stops refining once it has added that many points (see
    :func:`steiner_budget`).
    """
    sw = f"pq{radius_edge:g}/{min_dihedral_deg:g}"
    if not merge_coplanar:
        sw += "M"
    if mesh_size_mm:
        sw += f"a{max_tet_volume(mesh_size_mm):.6g}"
    if preserve_surface:
        sw += "Y"
    if max_steiner:
        sw += f"S{int(max_steiner)}"
    return sw + "Q"


#: a surface whose triangles have a corner angle below this (deg) goes to Y first: TetGen 1.6
#: stops with an internal error (``split_subface``, ``locate_point_walk``) after 12-21 s on
#: the bunny's analysis surface (4 needle triangles, smallest angle 0.002°) unless Y forbids
#: splitting boundary triangles; the other 6 models have no angle below 1.2° and mesh with M
NEEDLE_ANGLE_DEG = 0.5
#: merging coplanar facets is tried first only when at least this fraction of the edges join
#: faces coplanar within 0.1° (CAD-like flat faces made of long slivers, see
#: :func:`tetgen_switches`). Decimated curved surfaces have 0.2-8 %, and on all 7 shared
#: models measured the merged try moved the boundary (volume off by 1e-5 - 5e-4 relative,
#: Steiner points up to 0.66 × mesh size off the surface) and was thrown away
COPLANAR_EDGE_FRACTION = 0.2


def coplanar_edge_fraction(surf):
    """Fraction of the surface's edges whose two faces are coplanar within 0.1°."""
    n = face_unit_normals(surf.vertices, surf.faces)
    he, face_of, _, inverse, counts = edge_table(surf.faces)
    i, j = manifold_pairs(he, face_of, inverse, counts)
    cos = np.einsum("ij,ij->i", n[face_of[i]], n[face_of[j]])
    return float(np.mean(cos > np.cos(np.radians(0.1)))) if len(cos) else 0.0


def smallest_triangle_angle(surf):
    """Smallest corner angle (deg) of the surface's triangles."""
    t = surf.vertices[surf.faces]
    smallest = 180.0
    for k in range(3):
        a, b = t[:, (k + 1) % 3] - t[:, k], t[:, (k + 2) % 3] - t[:, k]
        c = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
                                           + 1e-300)
        smallest = min(smallest, float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))).min()))
    return smallest


#: the three TetGen variants of :func:`_tetgen_cascade` (see :func:`tetgen_switches`)
VARIANTS = {"merged": dict(merge_coplanar=True), "M": dict(merge_coplanar=False),
            "MY": dict(merge_coplanar=False, preserve_surface=True)}
#: a Delaunay tet mesh has about this many tets per node (bench/tetra.py: 4.3-6.1 on the meshes
#: of the shared models and the weak figures)
TETS_PER_NODE = 5.0
#: one TetGen try may add this many times the points the surface and the size predict (the
#: input's vertices plus V / (h³/(6√2)) / TETS_PER_NODE): see :func:`steiner_budget`
STEINER_BUDGET_FACTOR = 10.0
#: the least budget of a try: a small input (a 6-vertex wedge, 3,000 mm³ at 5 mm: 467 by the
#: factor) needs more points than its size predicts, as its surface is refined too, and 20k
#: points cost TetGen well under a second, far from the runaways the budget is for (356k)
STEINER_BUDGET_MIN = 20000
#: a mesh that honours its max-volume constraint a has at least V / a tets (5-8x that in
#: practice); fewer than this fraction of V / a is a try that did not refine (MY on a coarse
#: surface adds no points at all: the wedge's 3 tets for V / a = 204)
MIN_TETS_OF_VOLUME_BOUND = 0.5
#: a try over its budget is retried with the budget times this, up to STEINER_BUDGET_ROUNDS
#: budgets in all (so a surface that needs many points still gets them, at a bounded waste)
STEINER_BUDGET_GROWTH = 8.0
STEINER_BUDGET_ROUNDS = 3
#: time budget of a try in a child process (:data:`TETGEN_IN_CHILD`): this many seconds plus one
#: per TETGEN_SLOW_POINTS_PER_S points of its Steiner budget (measured: a try cut off by its
#: Steiner budget ran at 3.7k points/s, its mesh improvement of the unfinished mesh included)
TETGEN_MIN_TIMEOUT_S = 20.0
TETGEN_SLOW_POINTS_PER_S = 1000.0


#: TetGen switch of no mesh improvement (optimization level 0, no flips, smoothing or point
#: insertion): the budget probe of :func:`_tetgen_cascade`
NO_IMPROVEMENT = "O0/0"


def steiner_budget(surf, mesh_size_mm):
    """Steiner points one TetGen try may add (switch S) on ``surf`` at ``mesh_size_mm``.

    The points a mesh of this size needs: the interior, V / (h³/(6√2)) max-volume tets at
    :data:`TETS_PER_NODE` tets per node, and the surface, whose own vertices measure its detail
    (a thin limb or fine facets refine the tets near them whatever h is). The budget is
    :data:`STEINER_BUDGET_FACTOR` times that. A variant that runs away (the quality refinement
    of a sliver fan without merged facets: 400k points and > 60 s on the weak figure, which
    meshes with 11k points in 0.7 s merged) stops at the budget and is abandoned.
    """
    interior = abs(surf.volume_mm3) / max_tet_volume(mesh_size_mm) / TETS_PER_NODE \
        if mesh_size_mm else 0.0
    return max(STEINER_BUDGET_MIN, int(STEINER_BUDGET_FACTOR * (len(surf.vertices) + interior)))


def cascade_order(surf, preserve_surface=False):
    """The order in which :func:`_tetgen_cascade` tries the TetGen variants on ``surf``.

    Best expected quality first, each variant where it can do what the others cannot, from two
    cheap surface measures:

    - "merged" is the only variant that re-triangulates the input's flat faces, which removes
      the slivers of CAD fans (the weak figure: min dihedral 1.9° merged, 0.02° keeping the
      surface); where few edges join coplanar faces (:func:`coplanar_edge_fraction` below
      :data:`COPLANAR_EDGE_FRACTION`) it can only merge nearly coplanar facets, which moves the
      boundary (the volume check then refuses it), so it goes last there;
    - "M" splits the boundary triangles that the quality bound needs split: good tets at the
      surface, but a needle triangle (a corner below :data:`NEEDLE_ANGLE_DEG`) makes every
      split encroach the next, and so do the long triangles of a flat fan that merged could
      not take (nearly coplanar facets): there it follows "MY" (family seed 1, merged refused:
      M ran over its budget in 13 s, 7.6 s of them TetGen's improvement of the cut-off mesh,
      where MY took 0.7 s);
    - "MY" keeps the surface as it is: its cost is bounded by the interior, its quality by the
      surface's worst triangle.

    With ``preserve_surface`` only "MY"; within :func:`tetgen_isolated` with
    ``surface_first`` (:data:`TETGEN_SURFACE_FIRST`), "MY" first on needles. Every try has a
    work budget (:func:`steiner_budget`), so a wrong order costs one budget, never a hang.
    """
    if preserve_surface:
        return ["MY"]
    needles = smallest_triangle_angle(surf) < NEEDLE_ANGLE_DEG
    if TETGEN_SURFACE_FIRST and needles:
        return ["MY", "merged", "M"]
    if coplanar_edge_fraction(surf) >= COPLANAR_EDGE_FRACTION:
        return ["merged", "MY", "M"]
    return ["MY", "M", "merged"] if needles else ["M", "MY", "merged"]


def _tetgen_cascade(surf, mesh_size_mm, radius_edge, min_dihedral_deg, preserve_surface,
                    tries=None):
    """TetGen with the first variant that works on this surface, within a work budget.

    Returns (nodes, tets4, switches). The variants are tried in :func:`cascade_order`; each try
    may add at most :func:`steiner_budget` points (switch S; in a child process also a time
    budget, :data:`TETGEN_MIN_TIMEOUT_S`), and a try that uses it all is abandoned for the
    next variant. A merged or M try is probed first without mesh improvement
    (:data:`NO_IMPROVEMENT`), and run in full only if the probe stays within the budget. A
    merged try must keep the volume (:data:`VOLUME_RTOL`). If every variant fails and none
    made a mesh at all, those that ran over their budget are tried again with the budget grown
    (:data:`STEINER_BUDGET_GROWTH`, :data:`STEINER_BUDGET_ROUNDS` budgets in all). ``tries``
    (a list) receives one dict per try: variant, switches, outcome ("ok", "over_budget",
    "failed", "moved_boundary", "under_refined": fewer tets than the size allows (see
    :data:`MIN_TETS_OF_VOLUME_BOUND`), "flat_tets": a tet that :func:`check_jacobians` would refuse;
    the tries after it run in a child process), Steiner points added, seconds.
    """
    from .tetgen_process import TetGenOverBudget

    vol = abs(surf.volume_mm3)
    holes = cavity_points(surf.vertices, surf.faces)  # TetGen leaves the cavities empty
    budget = steiner_budget(surf, mesh_size_mm)
    order = cascade_order(surf, preserve_surface)
    tries = [] if tries is None else tries
    last, isolate = None, None  # None: TETGEN_IN_CHILD decides
    meshed = None  # the first refusal of a mesh TetGen made (boundary moved, flat tet)
    for _ in range(STEINER_BUDGET_ROUNDS):
        over = []
        for name in order:
            kw = VARIANTS[name]
            sw = tetgen_switches(mesh_size_mm, radius_edge, min_dihedral_deg,
                                 preserve_surface=kw.get("preserve_surface", False),
                                 merge_coplanar=kw["merge_coplanar"], max_steiner=budget)
            row = {"variant": name, "switches": sw, "steiner_budget": budget}
            tries.append(row)
            t0 = time.perf_counter()
            timeout_s = TETGEN_MIN_TIMEOUT_S + budget / TETGEN_SLOW_POINTS_PER_S
            try:
                # the probe: the same refinement without TetGen's mesh improvement, which on a
                # mesh cut off at its budget costs 30x the refinement (family seed 10: 9.2 of
                # 9.5 s; 0.30 s without it). Only a probe within the budget is run in full. MY
                # adds no boundary points, so it is not probed
                probe = None if kw.get("preserve_surface") else _tetgen_tets(
                    surf.vertices, surf.faces, sw[:-1] + NO_IMPROVEMENT + "Q", holes,
                    in_child=isolate, timeout_s=timeout_s)[0]
                if probe is not None and len(probe) - len(surf.vertices) >= budget:
                    row.update(outcome="over_budget", seconds=time.perf_counter() - t0,
                               steiner=int(len(probe) - len(surf.vertices)), probe=True)
                    over.append(name)
                    last = InputError(f"TetGen needed more than {budget} Steiner points on "
                                      "this surface; try a larger --mesh-size or --repair.",
                                      defect="tetgen_failed")
                    continue
                nodes, tets4 = _tetgen_tets(surf.vertices, surf.faces, sw, holes,
                                            in_child=isolate, timeout_s=timeout_s)
            except TetGenOverBudget as err:
                row.update(outcome="over_budget", seconds=time.perf_counter() - t0)
                over.append(name)
                last = err
                continue
            except InputError as err:
                row.update(outcome="failed", seconds=time.perf_counter() - t0)
                last = err
                continue
            row.update(seconds=time.perf_counter() - t0,
                       steiner=int(len(nodes) - len(surf.vertices)))
            if row["steiner"] >= budget:
                row["outcome"] = "over_budget"
                over.append(name)
                last = InputError(f"TetGen needed more than {budget} Steiner points on this "
                                  "surface; try a larger --mesh-size or --repair.",
                                  defect="tetgen_failed")
                continue
            if kw["merge_coplanar"] and abs(_linear_volume(nodes, tets4) - vol) > VOLUME_RTOL * vol:
                row["outcome"] = "moved_boundary"
                last = meshed = meshed or InputError(
                    "TetGen moved the boundary of this surface; try --repair.",
                    defect="tetgen_failed")
                continue
            if mesh_size_mm and len(tets4) < MIN_TETS_OF_VOLUME_BOUND * vol / max_tet_volume(
                    mesh_size_mm):
                row["outcome"] = "under_refined"
                last = InputError("TetGen did not refine this surface to the mesh size; try "
                                  "--repair.", defect="tetgen_failed")
                continue
            flat = _flat_tets_error(nodes, tets4)
            if flat is not None:
                # a tet flat to round-off, which check_jacobians would refuse (family seeds 7,
                # from MY, and 15, from merged). The next tries run in a child: on seed 7 M
                # then kills TetGen with a segmentation fault
                row["outcome"], isolate = "flat_tets", True
                last = meshed = meshed or flat
                continue
            row["outcome"] = "ok"
            return nodes, tets4, sw
        if not over or meshed:
            # larger budgets only for a surface no variant could mesh at all: one that was
            # meshed (and refused for its boundary or a flat tet) lacks no points
            break
        order = over
        budget = int(budget * STEINER_BUDGET_GROWTH)
    raise meshed or last


def _tetgen_accepts(surf):
    """TetGen recovers this surface as a PLC (``pQ``, no refinement: 0.1-0.3 s at 20k faces).

    A decimation can leave faces that touch without crossing (measured: the weak figure at
    10 mm), which :func:`surface.validate` accepts on purpose (scans have them near holes)
    but TetGen rejects as self-intersections; such a candidate is not used.
    """
    try:
        _tetgen_tets(surf.vertices, surf.faces, "pQ", cavity_points(surf.vertices, surf.faces))
    except InputError:
        return False
    return True


def _flat_tets_error(nodes, tets4, suspect_rel=1e-10):
    """The InputError :func:`check_jacobians` raises on the straight 10-node mesh of these
    linear tets, or None: the check run on the tets whose 6 x volume is below ``suspect_rel``
    times their longest edge cubed (the others pass it), so the decision is the final check's."""
    p = nodes[tets4]
    vol6 = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    edges = p[:, TET10_EDGES[:, 1]] - p[:, TET10_EDGES[:, 0]]
    longest = np.sqrt(np.einsum("mei,mei->me", edges, edges).max(axis=1))
    suspect = np.flatnonzero(np.abs(vol6) <= suspect_rel * longest**3)
    if len(suspect) == 0:
        return None
    try:
        check_jacobians(*quadratic_from_linear(nodes, tets4[suspect]))
    except InputError as err:
        return err
    return None


def _linear_volume(nodes, tets4):
    p = nodes[tets4]
    return float(np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                           p[:, 3] - p[:, 0]).sum() / 6.0)


#: refinement runs of TetGen (switch q) go to a child process (:mod:`tetgen_process`) while
#: this is set (:func:`tetgen_isolated`): a segmentation fault there kills the child, not
#: FreeCAD or the correction loop. Off by default: the child costs 0.7 s per run (Python,
#: numpy and tetgen imports; median of 5, load average 18), which the input's own analysis
#: and the tests need not pay
TETGEN_IN_CHILD = False


#: while set (``tetgen_isolated(surface_first=True)``), :func:`_tetgen_cascade` tries Y (no
#: Steiner points on the boundary) first on a surface with needle triangles, whatever else it
#: is. Measured on a strut joined to the C-shape (docs/struts.md): every variant without Y ran
#: > 60-90 s (even without a quality bound), Y 0.1-0.3 s
TETGEN_SURFACE_FIRST = False


@contextlib.contextmanager
def tetgen_isolated(surface_first=False):
    """Within this block TetGen's refinement runs are made in a child process (see
    :data:`TETGEN_IN_CHILD`); the correction loop meshes its generated surfaces so.
    ``surface_first``: see :data:`TETGEN_SURFACE_FIRST`."""
    global TETGEN_IN_CHILD, TETGEN_SURFACE_FIRST
    before = TETGEN_IN_CHILD, TETGEN_SURFACE_FIRST
    TETGEN_IN_CHILD, TETGEN_SURFACE_FIRST = True, bool(surface_first)
    try:
        yield
    finally:
        TETGEN_IN_CHILD, TETGEN_SURFACE_FIRST = before


def _tetgen_tets(v, f, switches, holes=(), in_child=None, timeout_s=None):
    """TetGen's linear tets of the PLC (v, f); ``holes`` (K,3): a point inside each cavity.

    ``in_child`` (default: :data:`TETGEN_IN_CHILD` for switches with quality refinement q)
    runs it in a child process, where a crash is an :class:`InputError` and a run longer than
    ``timeout_s`` is killed (``tetgen_process.TetGenOverBudget``)."""
    from .. import _paths

    _paths.add_site_packages()
    import tetgen

    if in_child is None:
        in_child = TETGEN_IN_CHILD and "q" in switches
    try:
        if in_child:
            from .tetgen_process import tetgen_in_child

            out = tetgen_in_child(v, f, switches, holes, timeout_s=timeout_s)
        else:
            with _quiet_stdout():
                gen = tetgen.TetGen(np.ascontiguousarray(v, dtype=np.float64),
                                    np.ascontiguousarray(f, dtype=np.int32))
                for point in np.asarray(holes, dtype=np.float64).reshape(-1, 3):  # cavities
                    gen.add_hole(point)
                out = gen.tetrahedralize(switches=switches)
    except RuntimeError as err:
        raise InputError(f"TetGen failed on this surface ({err}); try --repair.",
                         defect="tetgen_failed") from err
    nodes, elems = np.asarray(out[0], dtype=np.float64), np.asarray(out[1], dtype=np.int64)
    if len(elems) == 0:
        raise InputError("TetGen produced no tetrahedra; try --repair.", defect="tetgen_failed")
    return nodes, elems[:, :4]


#: meshing rounds at most when no mesh size is given (the shared models use 1-4)
MAX_SIZING_ROUNDS = 7


def tetrahedralize(surface, mesh_size_mm=None, backend="tetgen", progress=None, snap=None,
                   simplify=True, radius_edge=1.5, min_dihedral_deg=12.0,
                   preserve_surface=False):
    """Mesh the inside of a closed :class:`surface.Surface` with 10-node tets.

    ``mesh_size_mm``: target tet edge (mm). None lands the mesh in :data:`DOFS_BUDGET`
    (100k-300k quadratic dofs): :func:`default_mesh_size` is the first guess; with TetGen the
    dofs are counted and, if outside the budget, the size is corrected (:func:`next_mesh_size`)
    and the surface meshed again, up to :data:`MAX_SIZING_ROUNDS` times (the mesh nearest the
    aim is kept). A surface simplified for a finer size is reused for a coarser one (it meets
    the tighter bounds), so growing the size costs TetGen runs only. When the count is over the
    budget and hardly follows the size (the surface's detail or thin walls drive it, not the
    volume bound: dragon, plane), TetGen switches to Y and the size is searched again. The
    tets per volume bound vary 6x between models, and no cheap surface measure predicted it,
    so measuring is the reliable way; fTetWild gets the first guess only (a second fTetWild
    run costs more than it saves).
    If the surface is much finer than the mesh size (``simplify``), the analysis surface is
    :func:`simplify.simplify_for_analysis` of it (bounded Hausdorff and thickness change), except
    for a surface of at most ``simplify.KEEP_FACES`` faces that is not CAD-like
    (:func:`coplanar_edge_fraction`), which is meshed as it is.
    ``backend``: "tetgen" (quality switches ``pq1.5/12``, max volume h³/(6√2), the variant
    chosen by :func:`_tetgen_cascade`) or "ftetwild" (bounded effort, in a child process, see
    :func:`surface.ftetwild_tets`).
    Linear tets are raised to C3D10 by :func:`quadratic_from_linear`; ``snap(points) -> points``
    (optional) moves boundary edge midpoints onto a curved exact surface (e.g. a Part shape).
    Every element is checked for positive det J at 4 Gauss points and 4 corners.
    """
    if backend not in ("tetgen", "ftetwild"):
        raise InputError(f"Unknown meshing backend '{backend}': use 'tetgen' or 'ftetwild'.",
                         defect="option")
    timings = {"simplify": 0.0, backend: 0.0}
    t0 = time.perf_counter()
    auto = mesh_size_mm is None and backend == "tetgen"
    if mesh_size_mm is None:
        mesh_size_mm = default_mesh_size(surface)
    mesh_size_mm = float(mesh_size_mm)
    if not np.isfinite(mesh_size_mm) or mesh_size_mm <= 0:
        raise InputError(f"--mesh-size must be a positive length in mm, not {mesh_size_mm}.",
                         defect="option")
    # flat models keep several layers: the size never grows past a quarter of the thinnest
    # extent
    cap = max(0.25 * float(np.ptp(surface.vertices, axis=0).min()), mesh_size_mm)
    first, keep_surface = mesh_size_mm, preserve_surface
    # a scan-like surface of few faces is meshed as it is (simplify.KEEP_FACES); a CAD-like one
    # (flat faces made of sliver fans) is still simplified: kept, its slivers go into the tets
    # (the weak figure: Y, and a corrected neck whose next thickening stopped at 165 vertices)
    keep_faces = (0 if coplanar_edge_fraction(surface) >= COPLANAR_EDGE_FRACTION
                  else KEEP_FACES)
    simplified = None  # (size, analysis surface): valid for this size and every larger one
    sizes, counts, best = [], [], None
    tries = []
    for _ in range(MAX_SIZING_ROUNDS if auto else 1):
        t1 = time.perf_counter()
        if not simplify:
            analysis = surface
        elif simplified is not None and simplified[0] <= mesh_size_mm:
            # a surface simplified for a finer mesh meets the bounds of a coarser one too
            analysis = simplified[1]
        else:
            report(progress, "simplify", 0.0)
            analysis = simplify_for_analysis(
                surface, mesh_size_mm, progress=progress,
                accept=_tetgen_accepts if backend == "tetgen" else None, keep_faces=keep_faces)
            simplified = (mesh_size_mm, analysis)
        t2 = time.perf_counter()
        timings["simplify"] += t2 - t1
        report(progress, "tetrahedralize", 0.0)
        sw = ""
        if backend == "tetgen":
            nodes, tets4, sw = _tetgen_cascade(analysis, mesh_size_mm, radius_edge,
                                               min_dihedral_deg, keep_surface, tries=tries)
        else:
            nodes, tets4 = ftetwild_tets(analysis.vertices, analysis.faces,
                                                     edge_length_mm=mesh_size_mm,
                                                     progress=progress, stage="tetrahedralize")
        timings[backend] += time.perf_counter() - t2
        if not auto:
            break
        dofs = quadratic_dofs(tets4)
        timings["sizing_rounds"] = timings.get("sizing_rounds", 0) + 1
        miss = abs(np.log(dofs / DEFAULT_TARGET_DOFS))
        if best is None or miss < best[0]:
            best = (miss, mesh_size_mm, analysis, nodes, tets4, sw)
        if DOFS_BUDGET[0] <= dofs <= DOFS_BUDGET[1]:
            break
        sizes.append(mesh_size_mm)
        counts.append(dofs)
        over = dofs > DOFS_BUDGET[1]
        if (over and not keep_surface and "Y" not in sw
                and boundary_dofs(tets4) > DOFS_BUDGET[1]):
            # the boundary M made is over the budget on its own: the volume bound leaves the
            # points M put on the surface, so a coarser size cannot bring the count in (the
            # dragon: its probe at 2x the size, 9 s of TetGen, gave the same count); Y, as below
            keep_surface, sizes, counts, mesh_size_mm = True, [], [], first
            continue
        if over and len(sizes) == 1:
            h = min(2.0 * mesh_size_mm, cap)  # probe how the count follows the size
        else:
            h = min(next_mesh_size(sizes, counts), cap)
        slope = (np.log(counts[-2] / counts[-1]) / np.log(sizes[-1] / sizes[-2])
                 if len(sizes) >= 2 and sizes[-1] != sizes[-2] else 3.0)
        stuck = over and (slope < 1.0 or np.isclose(h, mesh_size_mm))
        if stuck and not keep_surface:
            # over the budget and the count hardly follows the size (or the size is at the
            # cap): the surface's own detail or thin walls drive it, not the volume bound
            # (dragon: 1.09M dofs at 4, 6 and 9 mm; plane: 580k at 2.3 mm, 600k at 4.6 mm).
            # Y, no Steiner points on the boundary, removes that refinement; sized anew.
            keep_surface, sizes, counts, h = True, [], [], first
        elif np.isclose(h, mesh_size_mm):
            break
        mesh_size_mm = h
    if auto:
        _, mesh_size_mm, analysis, nodes, tets4, sw = best
    t1 = time.perf_counter()
    # drop nodes no tet uses (TetGen keeps unused input points in rare cases)
    used, inv = np.unique(tets4, return_inverse=True)
    nodes, tets4 = nodes[used], inv.reshape(tets4.shape)
    timings[backend] += time.perf_counter() - t1
    report(progress, "tetrahedralize", 0.8)
    t2 = time.perf_counter()
    nodes10, tets10 = quadratic_from_linear(nodes, tets4)
    boundary = boundary_tri6(tets10)
    if snap is not None:
        _snap_boundary_midpoints(nodes10, tets10, boundary, snap)
    timings["quadratic"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    check_jacobians(nodes10, tets10)
    timings["check"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    report(progress, "tetrahedralize", 1.0)
    return TetMesh(nodes=nodes10, tets=tets10, n_corners=len(nodes), boundary=boundary,
                   backend=backend, timings_s=timings, surface=analysis,
                   mesh_size_mm=mesh_size_mm, switches=sw,
                   cleanup=getattr(surface, "cleanup", None), tetgen_tries=tries)


def _snap_boundary_midpoints(nodes10, tets10, boundary, snap, max_rounds=10):
    """Move boundary edge midpoints to ``snap(points)``, in place, never inverting an element.

    Elements whose det J would become ≤ 0 (at Gauss points or corners) get their boundary
    midpoints put back on the straight edge; repeated until no element is bad (a few rounds).
    """
    mids = np.unique(boundary[:, 3:])
    straight = nodes10[mids].copy()
    nodes10[mids] = np.asarray(snap(straight), dtype=np.float64).reshape(-1, 3)
    where = np.full(len(nodes10), -1)
    where[mids] = np.arange(len(mids))
    pts = np.vstack([GAUSS4, CORNERS])
    for _ in range(max_rounds):
        det = jacobian_determinants(nodes10, tets10, pts)
        scale = np.abs(det).mean(axis=1)
        bad = np.any(det <= 1e-3 * scale[:, None], axis=1)
        if not bad.any():
            return
        revert = where[tets10[bad, 4:]].ravel()
        revert = np.unique(revert[revert >= 0])
        nodes10[mids[revert]] = straight[revert]


# --------------------------------------------------------------------------- results → surface
def sample_nodal(tetmesh, nodal_values, points, k=8):
    """Interpolate nodal values (N,) or (N,c) to ``points`` (P,3) mm via the nearest boundary face.

    Used to map analysis results (e.g. von Mises, MPa) back to the full-resolution display
    surface. For each point the closest of the ``k`` boundary faces with the nearest centroids
    is found (exact point–triangle distance), and the value is the tri6 (quadratic) shape
    function interpolation at the closest point's barycentric coordinates.
    """
    import trimesh
    from scipy.spatial import cKDTree

    values = np.asarray(nodal_values, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    bnd = tetmesh.boundary
    tri = tetmesh.nodes[bnd[:, :3]]  # (F,3,3)
    k = int(min(k, len(bnd)))
    _, cand = cKDTree(tri.mean(axis=1)).query(pts, k=k)
    cand = cand.reshape(len(pts), k)
    flat_pts = np.repeat(pts, k, axis=0)
    closest = trimesh.triangles.closest_point(tri[cand.ravel()], flat_pts)
    d = np.linalg.norm(closest - flat_pts, axis=1).reshape(len(pts), k)
    best = np.argmin(d, axis=1)
    face = cand[np.arange(len(pts)), best]
    cp = closest.reshape(len(pts), k, 3)[np.arange(len(pts)), best]
    bary = trimesh.triangles.points_to_barycentric(tri[face], cp)
    bary = np.clip(bary, 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    l0, l1, l2 = bary.T
    # tri6 shape functions: corners L(2L−1), edges 01, 12, 20: 4 Li Lj
    n6 = np.column_stack([l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1),
                          4 * l0 * l1, 4 * l1 * l2, 4 * l2 * l0])
    v6 = values[bnd[face]]  # (P,6) or (P,6,c)
    if v6.ndim == 2:
        return np.einsum("pa,pa->p", n6, v6)
    return np.einsum("pa,pac->pc", n6, v6)


# --------------------------------------------------------------------------- files
def write(path, tetmesh, point_data=None, cell_data=None):
    """Write ``tetmesh`` by extension: .vtu (VTK XML), .msh (Gmsh 2.2 ASCII), .inp (CalculiX)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".vtu":
        mesh_io.write_vtu(path, tetmesh.nodes, tetmesh.tets, point_data, cell_data)
    elif ext == ".msh":
        mesh_io.write_msh(path, tetmesh.nodes, tetmesh.tets, point_data)
    elif ext == ".inp":
        mesh_io.write_inp_mesh(path, tetmesh.nodes, tetmesh.tets)
    else:
        raise InputError(f"Unknown mesh output type '{ext or path}': use .vtu, .msh or .inp.",
                         defect="format")
    return path
