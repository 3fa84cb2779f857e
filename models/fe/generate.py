"""Structured box meshes (bricks, or tetrahedra: each brick cut into six), and higher-order meshes made
from Hex8 or Tet4 geometry."""

import numpy as np

from models.errors import MeshError
from models.fe.elements import Hex8, Tet4, any_element
from models.fe.mesh import Mesh


def box_hex8(nx: int, ny: int, nz: int, size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)):
    """Corner nodes (n, 3) and Hex8 cells (nx*ny*nz, 8) of a box split into nx x ny x nz bricks."""
    counts = (nx, ny, nz)
    if any(int(n) != n or n < 1 for n in counts):
        raise MeshError(f"box divisions must be positive integers, got {counts}")
    if any(not np.isfinite(s) or s <= 0 for s in size):
        raise MeshError(f"box sizes must be positive, got {tuple(size)}")
    axes = [np.linspace(o, o + s, n + 1) for o, s, n in zip(origin, size, counts)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    nodes = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = (a.transpose(2, 1, 0).ravel() for a in (i, j, k))  # x fastest

    def nid(di, dj, dk):
        return (k + dk) * (ny + 1) * (nx + 1) + (j + dj) * (nx + 1) + (i + di)

    offsets = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
    cells = np.column_stack([nid(*o) for o in offsets])
    return nodes, cells


def elevate(nodes8: np.ndarray, cells8: np.ndarray, element) -> Mesh:
    """A mesh of ``element`` whose geometry is the trilinear map of each Hex8 cell (or the linear map
    of each Tet4 cell, for a tetrahedron).

    Nodes shared by neighbouring cells are merged: a node is identified by the corners it depends
    on and its weights on them, so no coordinate tolerance is involved.
    """
    element = any_element(element)
    base = Tet4 if element.n_corners == 4 else Hex8
    nodes8 = np.asarray(nodes8, dtype=float)
    cells8 = np.asarray(cells8, dtype=np.int64)
    if element is base:
        return Mesh(nodes8, cells8, base)
    weights = base.shape(element.nodes)  # (nn, corners)
    quantised = np.rint(weights * 1e9).astype(np.int64)
    support = [np.flatnonzero(row) for row in quantised]
    index: dict[tuple, int] = {}
    cells = np.empty((len(cells8), element.n_nodes), dtype=np.int64)
    coords = []
    for e, corners in enumerate(cells8):
        for a, cols in enumerate(support):
            key = tuple(sorted(zip(corners[cols].tolist(), quantised[a, cols].tolist())))
            n = index.get(key)
            if n is None:
                n = index[key] = len(coords)
                coords.append(weights[a] @ nodes8[corners])
            cells[e, a] = n
    return Mesh(np.array(coords), cells, element)


def box_mesh(element, nx: int, ny: int, nz: int, size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)) -> Mesh:
    """A structured box of nx x ny x nz bricks of type ``element`` ("Hex8", "Hex20", ...), or for a
    tetrahedron ("Tet4", "Tet10") of bricks each cut into six tetrahedra."""
    element = any_element(element)
    if element.n_corners == 4:
        return elevate(*box_tet4(nx, ny, nz, size, origin), element)
    return elevate(*box_hex8(nx, ny, nz, size, origin), element)


# A brick's six tetrahedra around its diagonal from corner 0 to corner 6 (Kuhn's): neighbouring bricks
# cut their shared faces along the same diagonal, so the tetrahedra meet face to face.
_KUHN = ((0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6))


def box_tet4(nx: int, ny: int, nz: int, size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)):
    """Corner nodes and Tet4 cells (6 nx ny nz, 4) of a box: each brick of box_hex8 cut into six,
    every tetrahedron positively oriented."""
    nodes, hexes = box_hex8(nx, ny, nz, size, origin)
    return nodes, positively_oriented(nodes, np.concatenate([hexes[:, list(t)] for t in _KUHN]))


def positively_oriented(nodes, cells) -> np.ndarray:
    """Tet4 ``cells`` with corners 1 and 2 swapped wherever a tetrahedron is negatively oriented."""
    cells = np.array(cells, dtype=np.int64)
    x = np.asarray(nodes, dtype=float)[cells]
    flip = np.einsum("ei,ei->e", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0]) < 0
    cells[flip, 1], cells[flip, 2] = cells[flip, 2].copy(), cells[flip, 1].copy()
    return cells
