"""The paper's body: a soft-tissue block of 5 x 4 x 2 quadratic bricks with its bottom face fixed."""

from dataclasses import dataclass, field

import numpy as np

from models.fe import Dirichlet, Material, Mesh, RayleighDamping, box_mesh, mass, stiffness

SIZE = (0.10, 0.08, 0.04)  # m
DIVISIONS = (5, 4, 2)
SOFT_TISSUE = Material(E=5.0e3, nu=0.45, rho=1000.0)


@dataclass
class Body:
    """Mesh, matrices and the fixed bottom of a visco-elastic block.

    Attributes: mesh, K (N/m), M (kg), C (N s/m), bc (bottom face fixed).
    """

    mesh: Mesh
    material: Material = SOFT_TISSUE
    damping: RayleighDamping = field(default_factory=lambda: RayleighDamping(alpha=2.0, beta=1e-3))

    def __post_init__(self):
        self.K = stiffness(self.mesh, self.material)
        self.M = mass(self.mesh, self.material)
        self.C = self.damping.matrix(self.M, self.K)
        self.bc = Dirichlet.faces(self.mesh, self.mesh.face_set(lambda x: np.isclose(x[:, 2], x[:, 2].min())))

    def top_node_nearest(self, point) -> int:
        """Index of the node on the top face nearest ``point`` (3,), in m."""
        top = self.mesh.node_set(lambda x: np.isclose(x[:, 2], x[:, 2].max()))
        return int(top[np.argmin(np.linalg.norm(self.mesh.nodes[top] - np.asarray(point), axis=1))])


def paper_body(element="Hex20", divisions=DIVISIONS, size=SIZE, **kwargs) -> Body:
    """The block of Astley & Hayward (1998): 40 quadratic bricks by default."""
    return Body(box_mesh(element, *divisions, size=size), **kwargs)
