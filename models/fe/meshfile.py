"""Hexahedral and tetrahedral meshes from and to files, through meshio (VTK node order on both sides)."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.errors import MeshError
from models.fe.elements import any_element
from models.fe.generate import elevate
from models.fe.mesh import Mesh

# meshio cell type for each of our element types that a file can hold as such.
MESHIO_TYPES = {"Hex8": "hexahedron", "Hex20": "hexahedron20", "Hex27": "hexahedron27", "Tet4": "tetra",
                "Tet10": "tetra10"}
VOLUME_TYPES = {"hexahedron", "hexahedron20", "hexahedron24", "hexahedron27", "tetra", "tetra10", "wedge", "wedge15",
                "pyramid", "pyramid13"}  # meshio's volume cells; ours are the MESHIO_TYPES


def read_mesh(path, element=None, file_format=None) -> Mesh:
    """Read the volume cells of a mesh file (hexahedra or tetrahedra) as a :class:`Mesh`.

    Args:
        path: any format meshio reads (.vtu, .msh, .inp, ...).
        element: the element type wanted; default the file's own. A type other than the file's is
            made from the cells' corners (straight-edged geometry), e.g. Hex32 from a Hex8 file.
        file_format: meshio's format name when the suffix is ambiguous (".msh" is "gmsh" or "ansys").
    """
    return read_mesh_sets(path, element, file_format).mesh


@dataclass(frozen=True)
class MeshSets:
    """A mesh and the named sets of its file, in the mesh's own numbering.

    ``cells``: name -> indices of the volume cells in the set (gmsh physical volumes, Abaqus element
    sets); ``nodes``: name -> indices of the corner nodes in the set or on its cells of any dimension
    (gmsh physical surfaces, Abaqus node and element sets). Midside nodes a type change adds are in no
    set: a set is known by its corners."""

    mesh: Mesh
    cells: dict
    nodes: dict

    def names(self) -> str:
        return ", ".join(sorted(set(self.cells) | set(self.nodes))) or "none"


def read_mesh_sets(path, element=None, file_format=None) -> MeshSets:
    """As :func:`read_mesh`, with the file's named cell and node sets."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    import meshio  # here, not at module level: an FMU needs only numpy and scipy on its host

    try:
        data = meshio.read(path, file_format=file_format)
    except (Exception, SystemExit) as exc:  # meshio raises many types, and exits on some files
        raise MeshError(f"{path}: cannot read as a mesh ({exc or type(exc).__name__})") from None
    types = {block.type for block in data.cells}
    volume = sorted(t for t in types if t in VOLUME_TYPES)
    if not volume:
        raise MeshError(f"{path}: no volume cells (found {', '.join(sorted(types)) or 'none'}): a body needs "
                        "hexahedra or tetrahedra")
    unsupported = [t for t in volume if t not in MESHIO_TYPES.values()]
    if unsupported or len(volume) > 1:
        raise MeshError(f"{path}: cells of {', '.join(volume)}" + (f" ({', '.join(unsupported)} not supported)"
                        if unsupported else "") + f"; a mesh is one type of {', '.join(MESHIO_TYPES.values())}")
    own = next(name for name, mtype in MESHIO_TYPES.items() if mtype == volume[0])
    # a file may hold several blocks of one type (gmsh: one per physical group): concatenated in order
    blocks = [k for k, block in enumerate(data.cells) if block.type == volume[0]]
    offsets = dict(zip(blocks, np.cumsum([0] + [len(data.cells[k].data) for k in blocks])))
    cells = np.concatenate([data.cells[k].data for k in blocks])
    target = any_element(element or own)
    base = "Tet4" if any_element(own).n_corners == 4 else "Hex8"
    if any_element(base).n_corners != target.n_corners:
        raise MeshError(f"{path}: a {target.name} mesh cannot be made from {own} cells")
    used, inverse = np.unique(cells, return_inverse=True)  # points no volume cell uses are dropped
    compact = inverse.reshape(cells.shape)
    try:
        if target.name == own:
            mesh = Mesh(data.points[used, :3], compact, own)
        else:
            mesh = elevate(data.points[used, :3], compact[:, :target.n_corners], target)
    except MeshError as exc:
        raise MeshError(f"{path}: {exc}") from None
    # file point -> mesh node, for the corners (a type change renumbers the nodes)
    node_of = np.full(len(data.points), -1, dtype=np.int64)
    n = target.n_corners
    node_of[cells[:, :n].ravel()] = mesh.cells[:, :n].ravel()
    cell_sets, node_sets = {}, {}
    for name, per_block in (data.cell_sets or {}).items():
        if name.startswith("gmsh:"):
            continue
        inside, points = [], [np.asarray(data.point_sets.get(name, []), dtype=np.int64)]
        for k, idx in enumerate(per_block):
            if idx is None or not len(idx):
                continue
            idx = np.asarray(idx, dtype=np.int64)
            points.append(data.cells[k].data[idx].ravel())
            if k in offsets:
                inside.append(offsets[k] + idx)
        if inside:
            cell_sets[name] = np.unique(np.concatenate(inside))
        nodes = node_of[np.concatenate(points)]
        node_sets[name] = np.unique(nodes[nodes >= 0])
    for name, idx in (data.point_sets or {}).items():
        if name not in node_sets:
            nodes = node_of[np.asarray(idx, dtype=np.int64)]
            node_sets[name] = np.unique(nodes[nodes >= 0])
    return MeshSets(mesh, cell_sets, node_sets)


def write_mesh(mesh: Mesh, path, point_data=None, file_format=None, cell_data=None):
    """Write ``mesh`` with optional point data (name -> (n_nodes, k) arrays) and cell data
    (name -> (n_elements,) arrays).

    Hex32 has no VTK cell type: it is written as Hex8 cells over its corners, with every node kept
    so point data stay complete.
    """
    import meshio

    mtype = MESHIO_TYPES.get(mesh.element.name)
    cells = mesh.cells if mtype else mesh.cells[:, :8]  # (Hex32)
    try:
        meshio.write(path, meshio.Mesh(mesh.nodes, [(mtype or "hexahedron", cells)], point_data=point_data or {},
                                       cell_data={k: [np.asarray(v)] for k, v in (cell_data or {}).items()}),
                     file_format=file_format)
    except KeyError as exc:  # meshio's way of saying the format has no such cell type
        raise MeshError(f"{path}: this file format cannot hold {mesh.element.name} cells ({exc})") from None
