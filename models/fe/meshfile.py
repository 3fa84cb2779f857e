"""Hexahedral and tetrahedral meshes from and to files, through meshio (VTK node order on both sides)."""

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
    """Read the hexahedra of a mesh file.

    Args:
        path: any format meshio reads (.vtu, .msh, .inp, ...).
        element: the element type wanted; default the file's own. A type other than the file's is
            made from the cells' corners (straight-edged geometry), e.g. Hex32 from a Hex8 file.
        file_format: meshio's format name when the suffix is ambiguous (".msh" is "gmsh" or "ansys").
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    import meshio  # here, not at module level: an FMU needs only numpy and scipy on its host

    try:
        data = meshio.read(path, file_format=file_format)
    except (Exception, SystemExit) as exc:  # meshio raises many types, and exits on some files
        raise MeshError(f"{path}: cannot read as a mesh ({exc or type(exc).__name__})") from None
    by_type = {}
    for block in data.cells:  # a file may hold several blocks of one type (gmsh: one per physical group)
        by_type.setdefault(block.type, []).append(block.data)
    by_type = {t: np.concatenate(blocks) for t, blocks in by_type.items()}
    volume = sorted(t for t in by_type if t in VOLUME_TYPES)
    if not volume:
        raise MeshError(f"{path}: no volume cells (found {', '.join(by_type) or 'none'}): a body needs hexahedra "
                        "or tetrahedra")
    unsupported = [t for t in volume if t not in MESHIO_TYPES.values()]
    if unsupported or len(volume) > 1:
        raise MeshError(f"{path}: cells of {', '.join(volume)}" + (f" ({', '.join(unsupported)} not supported)"
                        if unsupported else "") + f"; a mesh is one type of {', '.join(MESHIO_TYPES.values())}")
    own = next(name for name, mtype in MESHIO_TYPES.items() if mtype == volume[0])
    cells = by_type[volume[0]]
    target = any_element(element or own)
    base = "Tet4" if any_element(own).n_corners == 4 else "Hex8"
    if any_element(base).n_corners != target.n_corners:
        raise MeshError(f"{path}: a {target.name} mesh cannot be made from {own} cells")
    try:
        if target.name == own:
            return _compact(data.points[:, :3], cells, own)
        corners = cells[:, :target.n_corners]
        return elevate(*_compact(data.points[:, :3], corners, base, as_mesh=False), target)
    except MeshError as exc:
        raise MeshError(f"{path}: {exc}") from None


def _compact(points, cells, element, as_mesh=True):
    # Drop points no volume cell uses (files often carry lower-dimensional cells too).
    used, inverse = np.unique(cells, return_inverse=True)
    nodes, cells = points[used], inverse.reshape(cells.shape)
    return Mesh(nodes, cells, element) if as_mesh else (nodes, cells)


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
