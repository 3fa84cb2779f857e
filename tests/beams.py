"""A clamped cantilever of square section, and its beam-theory values (shared by several tests)."""

import numpy as np

from models.fe import Dirichlet, Material, box_mesh, face_traction, mass, stiffness

LENGTH = 1.0


class Cantilever:
    """Box [0, L] x [0, h] x [0, h], face x = 0 clamped, tip load on face x = L."""

    def __init__(self, element, divisions, slenderness=10, material=Material(E=1.0e7, nu=0.0, rho=1000.0)):
        self.h = LENGTH / slenderness
        self.material = material
        self.mesh = box_mesh(element, *divisions, size=(LENGTH, self.h, self.h))
        self.K = stiffness(self.mesh, material)
        self.M = mass(self.mesh, material)
        self.bc = Dirichlet.faces(self.mesh, self.mesh.face_set(lambda x: np.isclose(x[:, 0], 0.0)))
        self.tip_nodes = self.mesh.node_set(lambda x: np.isclose(x[:, 0], LENGTH))

    def tip_load(self, force):
        """Nodal forces of a total force (3,) spread uniformly over the tip face."""
        tip = self.mesh.face_set(lambda x: np.isclose(x[:, 0], LENGTH))
        return face_traction(self.mesh, tip, np.asarray(force, dtype=float) / self.h**2)

    def tip_deflection(self, u):
        return u[3 * self.tip_nodes + 2].mean()

    @property
    def second_moment(self):
        return self.h**4 / 12

    def timoshenko_tip_deflection(self, load):
        E, nu = self.material.E, self.material.nu
        kappa = 10 * (1 + nu) / (12 + 11 * nu)  # rectangular section (Cowper)
        G = self.material.shear_modulus
        return load * LENGTH**3 / (3 * E * self.second_moment) + load * LENGTH / (kappa * G * self.h**2)

    def euler_bernoulli_first_frequency(self):
        beta_l = 1.8751040687119611
        E, rho = self.material.E, self.material.rho
        return beta_l**2 / (2 * np.pi * LENGTH**2) * np.sqrt(E * self.second_moment / (rho * self.h**2))
