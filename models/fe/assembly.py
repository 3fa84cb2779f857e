"""Sparse assembly of stiffness K and consistent mass M (hexahedra and tetrahedra), and face loads
(hexahedra).

Element matrices are computed for all elements at once:

    K_e[a i, b j] = sum_q w_q det J (lambda G_ai G_bj + mu G_aj G_bi + mu delta_ij G_ak G_bk),
    M_e[a i, b j] = rho delta_ij sum_q w_q det J N_a N_b,

with G_ai = dN_a/dx_i at quadrature point q. DOFs are node-major: dof = 3 * node + component.
"""

import numpy as np
import scipy.sparse as sp

from models.errors import LoadError
from models.fe.elements import FACES
from models.fe.material import Material
from models.fe.mesh import FaceSet, Mesh
from models.fe.quadrature import gauss_legendre_quad


def _select(mesh: Mesh, elements):
    cells = mesh.cells if elements is None else mesh.cells[np.asarray(elements, dtype=np.int64)]
    return cells


def _geometry(mesh: Mesh, cells, quadrature_order):
    points, weights = mesh.element.quadrature(quadrature_order)
    N = mesh.element.shape(points)
    dN = mesh.element.shape_derivatives(points)
    J = np.einsum("qaj,eai->eqij", dN, mesh.nodes[cells])
    detj = np.linalg.det(J)
    G = np.einsum("qaj,eqji->eqai", dN, np.linalg.inv(J))
    return N, G, weights * detj


def _element_dofs(cells):
    return (3 * cells[:, :, None] + np.arange(3)).reshape(len(cells), -1)


def _scatter(cells, blocks, n_dofs):
    dofs = _element_dofs(cells)
    nd = dofs.shape[1]
    rows = np.repeat(dofs, nd, axis=1).ravel()
    cols = np.tile(dofs, (1, nd)).ravel()
    return sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(n_dofs, n_dofs))


def _stiffness(cells, G, wdet, material, n_dofs) -> sp.csr_matrix:
    ne, nq, na, _ = G.shape
    Gf = G.reshape(ne, nq, 3 * na)
    A = np.matmul((Gf * wdet[:, :, None]).transpose(0, 2, 1), Gf).reshape(ne, na, 3, na, 3)
    lam, mu = material.lame
    trace = np.einsum("eakbk->eab", A)
    Ke = A.swapaxes(2, 4) * mu  # (in place from here: each temporary is as large as K's blocks)
    Ke += lam * A
    for i in range(3):
        Ke[:, :, i, :, i] += mu * trace
    return _scatter(cells, Ke, n_dofs)


def _mass(cells, N, wdet, material, n_dofs) -> sp.csr_matrix:
    """The consistent mass from its scalar blocks: only the entries of equal components (a third of
    the element's DOF pairs; the others are zeros and are not stored)."""
    m = material.rho * np.matmul((wdet[:, :, None] * N[None]).transpose(0, 2, 1), N)  # (a BLAS product, not einsum)
    ne, na = m.shape[:2]
    rows = np.repeat(3 * cells, na, axis=1)  # (ne, na * na): node a of each pair
    cols = np.tile(3 * cells, (1, na))  # node b
    values = np.broadcast_to(m.reshape(ne, na * na, 1), (ne, na * na, 3)).ravel()
    component = np.arange(3)
    return sp.csr_matrix((values, ((rows[:, :, None] + component).ravel(), (cols[:, :, None] + component).ravel())),
                         shape=(n_dofs, n_dofs))


def stiffness(mesh: Mesh, material: Material, elements=None, quadrature_order=None) -> sp.csr_matrix:
    """Stiffness matrix K (n_dofs x n_dofs, N/m), over all elements or the given element indices."""
    cells = _select(mesh, elements)
    _, G, wdet = _geometry(mesh, cells, quadrature_order)
    return _stiffness(cells, G, wdet, material, mesh.n_dofs)


def mass(mesh: Mesh, material: Material, elements=None, quadrature_order=None) -> sp.csr_matrix:
    """Consistent mass matrix M (n_dofs x n_dofs, kg)."""
    cells = _select(mesh, elements)
    N, _, wdet = _geometry(mesh, cells, quadrature_order)
    return _mass(cells, N, wdet, material, mesh.n_dofs)


def stiffness_and_mass(mesh: Mesh, material: Material, elements=None, quadrature_order=None):
    """(K, M) as ``stiffness`` and ``mass`` give them, from one pass over the elements' geometry."""
    cells = _select(mesh, elements)
    N, G, wdet = _geometry(mesh, cells, quadrature_order)
    return _stiffness(cells, G, wdet, material, mesh.n_dofs), _mass(cells, N, wdet, material, mesh.n_dofs)


def face_traction(mesh: Mesh, faces: FaceSet, traction) -> np.ndarray:
    """Consistent nodal forces (n_dofs,) of a uniform traction vector (3,) in Pa on ``faces``."""
    traction = np.asarray(traction, dtype=float)
    if traction.shape != (3,) or not np.all(np.isfinite(traction)):
        raise LoadError(f"traction must be 3 finite numbers (Pa), got {traction!r}")
    if mesh.element.n_corners == 4:
        return _tet_face_traction(mesh, faces, traction)
    f = np.zeros(mesh.n_dofs)
    points2, weights2 = gauss_legendre_quad(mesh.element.quadrature_order)
    for face in np.unique(faces.faces):
        axis, side = FACES[face]
        tangents = [d for d in range(3) if d != axis]
        points = np.empty((len(points2), 3))
        points[:, tangents] = points2
        points[:, axis] = side
        cells = mesh.cells[faces.elements[faces.faces == face]]
        N = mesh.element.shape(points)
        J = np.einsum("qaj,eai->eqij", mesh.element.shape_derivatives(points), mesh.nodes[cells])
        area = np.linalg.norm(np.cross(J[..., tangents[0]], J[..., tangents[1]]), axis=-1)
        nodal = np.einsum("eq,q,qa->ea", area, weights2, N)  # (e, a) integral of N_a over the face
        np.add.at(f.reshape(-1, 3), cells.ravel(), nodal.ravel()[:, None] * traction)
    return f


def _tet_face_traction(mesh: Mesh, faces: FaceSet, traction) -> np.ndarray:
    """face_traction on a tetrahedral mesh: each triangle integrated in the reference coordinates of its
    element (the face's corners c0, c1, c2: xi = c0 + s (c1 - c0) + t (c2 - c0))."""
    from models.fe.elements import TET_CORNERS
    from models.fe.quadrature import collapsed_gauss_triangle

    f = np.zeros(mesh.n_dofs)
    st, weights2 = collapsed_gauss_triangle(mesh.element.quadrature_order)
    for face in np.unique(faces.faces):
        c = TET_CORNERS[list(mesh.element.face_corners[face])]
        points = c[0] + st[:, :1] * (c[1] - c[0]) + st[:, 1:] * (c[2] - c[0])
        cells = mesh.cells[faces.elements[faces.faces == face]]
        N = mesh.element.shape(points)
        J = np.einsum("qaj,eai->eqij", mesh.element.shape_derivatives(points), mesh.nodes[cells])
        ds, dt = J @ (c[1] - c[0]), J @ (c[2] - c[0])  # dx/ds, dx/dt: (e, q, 3)
        area = np.linalg.norm(np.cross(ds, dt), axis=-1)
        nodal = np.einsum("eq,q,qa->ea", area, weights2, N)
        np.add.at(f.reshape(-1, 3), cells.ravel(), nodal.ravel()[:, None] * traction)
    return f


def point_load(mesh: Mesh, node: int, force) -> np.ndarray:
    """Nodal force vector (n_dofs,) with ``force`` (3,) in N at ``node``."""
    force = np.asarray(force, dtype=float)
    if force.shape != (3,) or not np.all(np.isfinite(force)):
        raise LoadError(f"point load must be 3 finite numbers (N), got {force!r}")
    if not 0 <= int(node) < mesh.n_nodes:
        raise LoadError(f"point load on node {node}, but the mesh has nodes 0..{mesh.n_nodes - 1}")
    f = np.zeros(mesh.n_dofs)
    f[3 * int(node): 3 * int(node) + 3] = force
    return f
