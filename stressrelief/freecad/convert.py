# SPDX-License-Identifier: LGPL-2.1-or-later
"""Thin conversions between FreeCAD objects and the numpy arrays the core works on.

No numerics here: Part shapes are tessellated by OpenCASCADE (MeshPart), meshes cross over as
arrays, tet meshes become ``Fem.FemMesh`` objects the FEM workbench can show. All lengths mm.
Measured routes and their timings are in shared/notes/freecad-0.20.md, section 2.
"""

import os

import numpy as np

from stressrelief.core.errors import InputError

#: C3D10 / VTK node order -> SMESH order used by ``FemMesh.addVolume`` (FreeCAD's own .inp
#: reader gives the same element node lists).
C3D10_TO_SMESH = [1, 0, 2, 3, 4, 6, 5, 8, 7, 9]
#: tessellation: linear deflection = this fraction of the mesh size, never below MIN_DEFLECTION
DEFLECTION_PER_MESH_SIZE = 0.05
MIN_DEFLECTION_MM = 0.01
ANGULAR_DEFLECTION_RAD = 0.3
#: when no mesh size is given, the deflection assumes this many mesh cells along the bbox diagonal
DEFAULT_CELLS_PER_DIAGONAL = 25

SHAPE_EXTENSIONS = (".step", ".stp", ".iges", ".igs", ".brep", ".brp")


def linear_deflection_mm(shape_diagonal_mm, mesh_size_mm=None):
    """Chordal deflection (mm) for tessellating a shape meshed at ``mesh_size_mm`` (fallback
    tessellation, see :func:`shape_to_arrays`).

    A fraction of the mesh size keeps curved faces far more accurate than the tets that will
    fill them, without flooding TetGen with tiny triangles.
    """
    size = mesh_size_mm if mesh_size_mm else shape_diagonal_mm / DEFAULT_CELLS_PER_DIAGONAL
    return max(MIN_DEFLECTION_MM, DEFLECTION_PER_MESH_SIZE * float(size))


def mesh_to_arrays(mesh):
    """``Mesh.Mesh`` -> ``(vertices (N,3) float64 mm, faces (M,3) int64)``.

    ``Topology`` is the fastest route measured (0.1 s for 100k triangles). FreeCAD stores the
    points as float32, so coordinates carry ~1e-7 relative noise.
    """
    points, facets = mesh.Topology
    vertices = np.array([(p.x, p.y, p.z) for p in points], dtype=np.float64).reshape(-1, 3)
    faces = np.array(facets, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def arrays_to_mesh(vertices, faces):
    """``(vertices, faces)`` -> ``Mesh.Mesh`` through an in-memory binary PLY.

    The fastest route (0.03 s for 100k triangles) and it avoids ``addFacets``, which segfaults
    on points given as lists or tuples.
    """
    import io

    import Mesh

    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.asarray(faces, dtype=np.int64)
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    rows = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"] = 3
    rows["i"] = f
    data = header.encode("ascii") + v.tobytes() + rows.tobytes()
    mesh = Mesh.Mesh()
    mesh.read(Stream=io.BytesIO(data), Format="PLY")
    return mesh


def arrays_to_solid(vertices, faces, tolerance_mm=0.01):
    """``(vertices, faces)`` of a valid surface -> faceted ``Part.Solid``, cavities kept.

    One Part shell per surface shell (:func:`core.cavities.shells`), so an inner shell is a
    void of the solid (``Part.makeSolid`` of the shells), not a second solid.
    """
    import Part

    from stressrelief.core import cavities

    faces = np.asarray(faces, dtype=np.int64)
    label, n = cavities.shells(faces, len(vertices))
    shells = []
    for k in range(n):  # loop over the (few) shells
        mesh = arrays_to_mesh(vertices, faces[label == k])
        shape = Part.Shape()
        shape.makeShapeFromMesh(mesh.Topology, tolerance_mm)
        shells.append(Part.Shell(shape.Faces))
    return Part.makeSolid(Part.Compound(shells)) if n > 1 else Part.Solid(shells[0])


def shape_to_arrays(shape, mesh_size_mm=None, label="shape"):
    """Tessellate a Part shape's solids -> ``(vertices, faces)`` in the shape's coordinates.

    Raises InputError when the shape holds no closed solid. A closed shell (e.g. from IGES) is
    turned into a solid first.
    """
    import MeshPart
    import Part

    if shape is None or shape.isNull():
        raise InputError(f"{label} has no geometry: select or give a solid")
    solids = list(shape.Solids)
    if not solids:
        solids = [Part.Solid(s) for s in shape.Shells if s.isClosed()]
    if not solids:
        raise InputError(f"{label} is not a solid (no closed volume): use a Part solid or a closed "
                         "mesh, or close it first (Part > Create shape / Part > Convert to solid)",
                         defect="not_solid")
    target = solids[0] if len(solids) == 1 else Part.Compound(solids)
    diagonal = target.BoundBox.DiagonalLength
    mesh = _even_mesh(target, mesh_size_mm or diagonal / DEFAULT_CELLS_PER_DIAGONAL)
    if mesh is None:
        mesh = MeshPart.meshFromShape(
            Shape=target, LinearDeflection=linear_deflection_mm(diagonal, mesh_size_mm),
            AngularDeflection=ANGULAR_DEFLECTION_RAD, Relative=False)
    return mesh_to_arrays(mesh)


#: an even tessellation is used only if its volume is this close to the exact solid's
EVEN_MESH_VOLUME_TOL = 0.05


def _even_mesh(shape, edge_mm):
    """Mefisto tessellation with triangle edges <= ``edge_mm``, or None if it is not a clean
    closed solid.

    OpenCASCADE's deflection tessellation fans long slivers across planar faces; TetGen's
    quality refinement (radius-edge bound) then explodes on them (measured: 29k tets in 8 s
    without, 375k tets in 175 s with its coplanar-merge switch M off), while even triangles of
    about the mesh size mesh in under a second. Curved faces are made exact again afterwards by
    snapping the P2 midpoints (stressrelief.freecad.snapping). Mefisto fails on some faces; the
    deflection tessellation is the fallback.
    """
    import MeshPart

    try:
        mesh = MeshPart.meshFromShape(Shape=shape, MaxLength=float(edge_mm))
    except Exception:  # Mefisto raises on faces it cannot mesh: use the fallback
        return None
    exact = abs(shape.Volume)
    if (mesh.CountFacets == 0 or not mesh.isSolid() or mesh.hasNonManifolds()
            or abs(abs(mesh.Volume) - exact) > EVEN_MESH_VOLUME_TOL * exact):
        return None
    return mesh


def _is_identity(placement):
    import FreeCAD

    return placement.isSame(FreeCAD.Placement(), 1e-12) if hasattr(placement, "isSame") else (
        placement.Base.Length < 1e-12 and abs(placement.Rotation.Angle) < 1e-12)


def object_kind(obj):
    """``"mesh"``, ``"part"`` or None: how Stress Relief can read a document object."""
    if obj is None:
        return None
    if obj.isDerivedFrom("Mesh::Feature"):
        return "mesh"
    shape = getattr(obj, "Shape", None)
    if shape is not None and hasattr(shape, "isNull") and not shape.isNull():
        return "part"
    return None


def object_to_arrays(obj, mesh_size_mm=None):
    """A Part or Mesh document object -> ``(vertices, faces)`` in global coordinates (mm).

    Part: the shape with ``getGlobalPlacement()`` (``Part.getShape(transform=True)`` ignores an
    enclosing App::Part). Mesh: ``obj.Mesh`` already has the feature's own Placement applied, so
    only the enclosing containers' placement is added.
    """
    kind = object_kind(obj)
    label = f"'{obj.Label}'" if obj is not None else "nothing"
    if kind is None:
        raise InputError(f"{label} is neither a Part solid nor a Mesh: select one of those",
                         defect="wrong_type")
    glob = obj.getGlobalPlacement()
    if kind == "mesh":
        vertices, faces = mesh_to_arrays(obj.Mesh)
        container = glob.multiply(obj.Placement.inverse())
        if not _is_identity(container):
            vertices = _apply_placement(container, vertices)
        if len(faces) == 0:
            raise InputError(f"{label} is an empty mesh: select a mesh with triangles",
                             defect="empty")
        return vertices, faces
    return shape_to_arrays(global_shape(obj), mesh_size_mm, label=label)


def global_shape(obj):
    """The object's shape in global coordinates (container placements included), or None."""
    if object_kind(obj) != "part":
        return None
    shape = obj.Shape.copy()
    shape.Placement = obj.getGlobalPlacement()
    return shape


def _apply_placement(placement, vertices):
    m = placement.toMatrix()
    a = np.array([[m.A11, m.A12, m.A13], [m.A21, m.A22, m.A23], [m.A31, m.A32, m.A33]])
    t = np.array([m.A14, m.A24, m.A34])
    return vertices @ a.T + t


def read_shape(path):
    """STEP/IGES/BREP file -> Part shape; unreadable files raise InputError."""
    import Part

    name = os.path.basename(path)
    try:
        shape = Part.read(path)
    except Exception as exc:  # OCC raises Part.OCCError / RuntimeError on any bad file
        raise InputError(f"cannot read {name} as {os.path.splitext(name)[1][1:].upper()}: "
                         f"{exc or 'unreadable file'}", defect="unreadable") from exc
    return shape


def read_shape_file(path, mesh_size_mm=None):
    """STEP/IGES/BREP file -> ``(vertices, faces)``; solid-less files raise InputError."""
    return shape_to_arrays(read_shape(path), mesh_size_mm, label=os.path.basename(path))


def find_document_object(doc, name=None):
    """The object of a document to work on: ``name`` (Name or Label), else the only top-level
    Part solid or Mesh. InputError lists the candidates when the choice is ambiguous."""
    objs = doc.Objects
    if name:
        hits = [o for o in objs if o.Name == name] or [o for o in objs if o.Label == name]
        if not hits:
            raise InputError(f"no object named '{name}' in {doc.Name}: candidates are "
                             f"{_names(_candidates(objs)) or 'none'}", defect="no_object")
        return hits[0]
    cands = _candidates(objs)
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise InputError(f"document {doc.Name} has no Part solid or Mesh object", defect="empty")
    raise InputError(f"document {doc.Name} has {len(cands)} candidate objects ({_names(cands)}): "
                     "pick one with --object NAME", defect="ambiguous")


def _candidates(objs):
    def usable(o):
        kind = object_kind(o)
        if kind == "mesh":
            return True
        return kind == "part" and len(o.Shape.Solids) > 0 and not o.isDerivedFrom("App::Part")
    usable_objs = [o for o in objs if usable(o)]
    ids = {o.Name for o in usable_objs}
    # objects consumed by another usable object (Cut/Fusion inputs) are not the user's result
    return [o for o in usable_objs if not any(p.Name in ids for p in o.InList)]


def _names(objs):
    return ", ".join(f"{o.Name} ('{o.Label}')" if o.Label != o.Name else o.Name for o in objs)


def read_fcstd_file(path, object_name=None, mesh_size_mm=None):
    """FreeCAD document -> ``(vertices, faces, global shape or None)`` of ``object_name`` (or
    its only solid/mesh); the document is closed again."""
    import FreeCAD

    try:
        doc = FreeCAD.openDocument(os.path.abspath(path), True)
    except TypeError:  # older signature without the hidden flag
        doc = FreeCAD.openDocument(os.path.abspath(path))
    except Exception as exc:  # a corrupt zip or XML raises various FreeCAD errors
        raise InputError(f"cannot open {os.path.basename(path)} as a FreeCAD document: {exc}",
                         defect="unreadable") from exc
    try:
        obj = find_document_object(doc, object_name)
        vertices, faces = object_to_arrays(obj, mesh_size_mm)
        return vertices, faces, global_shape(obj)
    finally:
        FreeCAD.closeDocument(doc.Name)


def femmesh_from_arrays(nodes, tets10):
    """10-node tets (C3D10 order, 0-based) -> ``Fem.FemMesh`` (1-based ids, SMESH order).

    One ``addNode``/``addVolume`` call per entity: FemMesh has no bulk API, and this loop is
    faster than writing and reading an .inp file (0.7 s against 1.9 s for 73k tets).
    """
    import Fem

    fm = Fem.FemMesh()
    for i, (x, y, z) in enumerate(np.asarray(nodes, dtype=np.float64).tolist(), start=1):
        fm.addNode(x, y, z, i)
    elements = (np.asarray(tets10, dtype=np.int64)[:, C3D10_TO_SMESH] + 1).tolist()
    for i, row in enumerate(elements, start=1):
        fm.addVolume(row, i)
    return fm


def add_femmesh_object(doc, tetmesh, name="TetMesh", label=None):
    """Add a ``Fem::FemMeshObject`` holding ``tetmesh`` (a core TetMesh) to ``doc``."""
    obj = doc.addObject("Fem::FemMeshObject", name)
    if label:
        obj.Label = label
    obj.FemMesh = femmesh_from_arrays(tetmesh.nodes, tetmesh.tets)
    return obj
