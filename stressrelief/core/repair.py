# SPDX-License-Identifier: LGPL-2.1-or-later
"""Repair of an invalid triangle mesh into a surface that bounds one solid."""

import numpy as np

from .errors import InputError
from .ftetwild import ftetwild_tets, manifold_tet_set, tet_boundary_faces
from .intake import merge_vertices, validate
from .mesh_topology import compact, drop_degenerate


def repair(vertices, faces, progress=None, body=None):
    """Make any triangle soup valid: fTetWild envelope, then the boundary of its tet mesh.

    fTetWild (Hu et al. 2020) tetrahedralizes the inside (by generalized winding number) of the
    input within an envelope of 2e-3 × bbox diagonal, so holes, overlaps, self-intersections and
    non-manifold parts are resolved. Effort is bounded (see :func:`ftetwild_tets`). The surface
    returned is the boundary of that tet mesh, checked again by :func:`validate`.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError("The mesh has no triangles to repair; export the model again.",
                         defect="empty")
    vertices, faces = merge_vertices(vertices, faces)
    faces = drop_degenerate(faces)
    nodes, tets = ftetwild_tets(vertices, faces, progress=progress, stage="repair (fTetWild)")
    v, f = compact(nodes, tet_boundary_faces(manifold_tet_set(tets)))
    return validate(v, f, body=body)
