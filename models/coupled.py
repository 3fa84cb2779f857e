"""Parent and child as systems (no FMI); the monolithic reference and the two-level driver built on them
are in reference/harness.py.

DOF numbering (3 per node, node-major):
- provider (parent complement): the parent's outside nodes, ``region.outside_nodes`` order;
- consumer (child): its interior fine nodes, then the shared parent nodes;
- monolithic reference: the outside nodes, then the interior fine nodes.
Fine interface nodes are eliminated through u = T u_shared; fine nodes on fixed parent faces are zero.
"""

from dataclasses import dataclass, field
from functools import cached_property
import weakref

import numpy as np
import scipy.sparse as sp

from models.errors import LoadError, ModelError
from models.fe import Dirichlet, Material, RayleighDamping, mass, stiffness
from models.fe.assembly import stiffness_and_mass
from models.multilayer import ChildRegion, MultiLayerMesh
from models.newmark import Newmark


def node_dofs(nodes) -> np.ndarray:
    """The x, y and z DOF indices of each of ``nodes``, one after the other (3 n,)."""
    return (3 * np.asarray(nodes, dtype=np.int64)[:, None] + np.arange(3)).ravel()


def _expand(Q_nodes: sp.spmatrix) -> sp.csr_matrix:
    return sp.kron(Q_nodes, sp.eye(3), format="csr")


@dataclass
class System:
    """M, C, K (sparse, same shape), fixed DOFs, and named DOF groups of one assembled system."""

    M: sp.csr_matrix
    C: sp.csr_matrix
    K: sp.csr_matrix
    bc: Dirichlet
    groups: dict = field(default_factory=dict)
    rayleigh: tuple | None = None  # (alpha, beta) when C = alpha M + beta K
    # what its steppers build alike whatever their damping (models.newmark.Newmark's ``parts``)
    stepper_parts: dict = field(default_factory=dict, repr=False, compare=False)

    def stepper(self, dt, method=None) -> Newmark:
        return Newmark(self.M, self.C, self.K, dt, bc=self.bc, method=method, rayleigh=self.rayleigh)


_PARENT_MATRICES = weakref.WeakKeyDictionary()  # parent mesh -> {material: (K, M)}


def parent_matrices(parent, material):
    """(K, M) of every element of ``parent``, assembled on first need and kept while the mesh lives."""
    per_material = _PARENT_MATRICES.setdefault(parent, {})
    if material not in per_material:
        per_material[material] = stiffness_and_mass(parent, material)
    return per_material[material]


class CoupledBody:
    """Parent + one active child region of a multi-layer mesh, as matrices.

    Args:
        layers: the multi-layer mesh (its fixed faces are fixed here too).
        region: index of the active child region.
        material, damping: shared by parent and child.
    """

    def __init__(self, layers: MultiLayerMesh, region: int, material: Material, damping=RayleighDamping()):
        if not 0 <= region < len(layers.regions):
            raise ModelError(f"no child region {region}; there are {len(layers.regions)}")
        self.layers = layers
        self.region: ChildRegion = layers.regions[region]
        self.material = material
        self.damping = damping
        self._rayleigh = (damping.alpha, damping.beta)  # the systems' C = alpha M + beta K
        r = self.region
        self.n_outside = r.outside_nodes.size
        self.n_interior = r.interior_nodes.size
        self.n_shared = r.shared_nodes.size
        fixed_parent = layers.parent_fixed_nodes()
        self._shared_in_outside = np.searchsorted(r.outside_nodes, r.shared_nodes)
        self._interior_pos = {int(n): i for i, n in enumerate(r.interior_nodes)}

        self.fixed_outside = np.flatnonzero(np.isin(r.outside_nodes, fixed_parent))
        self._fixed_parent = fixed_parent
        # port: shared DOFs that are not fixed, in (node, component) order
        keep = ~np.isin(r.shared_nodes, fixed_parent)
        components = np.tile(np.arange(3), keep.sum())
        self.port_provider = (3 * np.repeat(self._shared_in_outside[keep], 3) + components)
        self.port_consumer = (3 * np.repeat(self.n_interior + np.flatnonzero(keep), 3) + components)

    @cached_property
    def provider(self) -> System:
        """The parent without the region (K*, M*, C*) on its outside nodes; fixed faces fixed."""
        r, parent = self.region, self.layers.parent
        odofs = node_dofs(r.outside_nodes)
        # the whole parent's matrices (assembled once per mesh and material) less the region's elements:
        # one small assembly per region instead of the parent's (measured on the organ sample, 66 regions
        # of a 1,096-cell Tet10 parent: 0.33 s per region before)
        K_all, M_all = parent_matrices(parent, self.material)
        K_region, M_region = self.region_matrices
        Kp = (K_all - K_region)[odofs][:, odofs]
        Mp = (M_all - M_region)[odofs][:, odofs]
        return System(Mp, self.damping.matrix(Mp, Kp), Kp,
                      Dirichlet(3 * self.n_outside, node_dofs(self.fixed_outside)), rayleigh=self._rayleigh)

    @cached_property
    def region_matrices(self):
        """(K, M) of the region's parent elements alone, on every parent DOF."""
        parent, elements = self.layers.parent, self.region.elements
        return stiffness(parent, self.material, elements=elements), mass(parent, self.material, elements=elements)

    @cached_property
    def fine_matrices(self):
        """(M, K) of the whole fine mesh, before the trace elimination."""
        mesh = self.region.mesh
        return mass(mesh, self.material), stiffness(mesh, self.material)

    @cached_property
    def consumer_prolongation(self) -> sp.csr_matrix:
        """Fine DOFs from the consumer's [interior | shared] DOFs."""
        return self._fine_prolongation(interior_offset=0,
                                       shared_columns=self.n_interior + np.arange(self.n_shared),
                                       n_columns=self.n_interior + self.n_shared)

    @cached_property
    def consumer(self) -> System:
        """The child on [interior fine nodes | shared nodes]; fixed shared nodes stay fixed."""
        return self.consumer_without(())

    def consumer_without(self, removed_elements) -> System:
        """The child with some fine elements cut away; interior nodes no element uses any more are fixed."""
        mesh = self.region.mesh
        removed = np.asarray(removed_elements, dtype=np.int64)
        if removed.size:
            keep = np.setdiff1d(np.arange(mesh.n_elements), removed)
            Mf, Kf = mass(mesh, self.material, elements=keep), stiffness(mesh, self.material, elements=keep)
        else:
            keep = np.arange(mesh.n_elements)
            Mf, Kf = self.fine_matrices
        Q = self.consumer_prolongation
        Kc, Mc = (Q.T @ Kf @ Q).tocsr(), (Q.T @ Mf @ Q).tocsr()
        fixed_shared = np.flatnonzero(np.isin(self.region.shared_nodes, self._fixed_parent))
        orphans = np.flatnonzero(~np.isin(self.region.interior_nodes, np.unique(mesh.cells[keep])))
        fixed = np.concatenate([node_dofs(orphans), node_dofs(self.n_interior + fixed_shared)])
        return System(Mc, self.damping.matrix(Mc, Kc).tocsr(), Kc, Dirichlet(Kc.shape[0], fixed), rayleigh=self._rayleigh)

    @cached_property
    def monolithic_prolongation(self) -> sp.csr_matrix:
        return self._fine_prolongation(interior_offset=self.n_outside, shared_columns=self._shared_in_outside,
                                       n_columns=self.n_outside + self.n_interior)

    @cached_property
    def monolithic(self) -> System:
        """Parent outside the region and the child's fine mesh as one system: the reference."""
        Mf, Kf = self.fine_matrices
        Q = self.monolithic_prolongation
        Kp, Mp = self.provider.K, self.provider.M
        pad = sp.csr_matrix((3 * self.n_interior, 3 * self.n_interior))
        Km = sp.csr_matrix(Q.T @ Kf @ Q + sp.block_diag((Kp, pad)))
        Mm = sp.csr_matrix(Q.T @ Mf @ Q + sp.block_diag((Mp, pad)))
        return System(Mm, self.damping.matrix(Mm, Km).tocsr(), Km,
                      Dirichlet(Km.shape[0], node_dofs(self.fixed_outside)), rayleigh=self._rayleigh)

    def _fine_prolongation(self, interior_offset, shared_columns, n_columns) -> sp.csr_matrix:
        """Fine DOFs from a system's DOFs: interior nodes copied, interface nodes through T."""
        r = self.region
        rows = [r.interior_nodes]
        cols = [interior_offset + np.arange(self.n_interior)]
        vals = [np.ones(self.n_interior)]
        T = r.trace.tocoo()
        rows.append(r.interface_nodes[T.row])
        cols.append(np.asarray(shared_columns)[T.col])
        vals.append(T.data)
        Q = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(r.mesh.n_nodes, n_columns))
        return _expand(Q)

    # --- locating the load point -------------------------------------------------------------
    def surface_node_nearest(self, point) -> int:
        """Fine node on the child's free surface (an interior node) nearest ``point`` (3,)."""
        r = self.region
        boundary = r.mesh.face_nodes(r.mesh.boundary_faces())
        candidates = np.intersect1d(boundary, r.interior_nodes)
        if not candidates.size:
            raise LoadError("the child region has no free surface to load")
        d = np.linalg.norm(r.mesh.nodes[candidates] - np.asarray(point, dtype=float), axis=1)
        return int(candidates[np.argmin(d)])

    def consumer_dof(self, fine_node: int, component: int) -> int:
        return 3 * self._interior_pos[int(fine_node)] + component

    def monolithic_dof(self, fine_node: int, component: int) -> int:
        return 3 * (self.n_outside + self._interior_pos[int(fine_node)]) + component
