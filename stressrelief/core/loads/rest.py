# SPDX-License-Identifier: LGPL-2.1-or-later
"""Permanent loads (paper §3.1, after Fu et al. 2008): the faces of the convex hull the object
can rest on, and the floor nodes that hold it in a rest load case.

Units: mm, mm², m/s².
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from stressrelief.core.cavities import outer_shell
from stressrelief.core.loads.geometry import G_MS2, _unit, mass_properties
from stressrelief.core.triangle_mesh import face_areas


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
    _, com = mass_properties(vertices, faces)  # net of any cavity
    vertices = outer_shell(vertices, np.asarray(faces, dtype=np.int64))[0]  # what meets a floor
    hull = ConvexHull(vertices)
    normals = hull.equations[:, :3]
    simp = hull.simplices
    tri = vertices[simp]
    size = float(np.ptp(vertices, axis=0).max())
    n_tri = len(simp)
    area = face_areas(vertices, simp)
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
