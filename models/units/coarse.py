"""The coarse mesh unit: provider of the `region` port for the active child region."""

import numpy as np

from models.coupled import CoupledBody
from models.errors import ModelError
from models.norton import ProviderPort


class CoarseUnit:
    """The parent without the active region, offering its Norton equivalent at step H.

    Args:
        layers: the multi-layer body; material, damping: as for CoupledBody.
        H: communication step, s.
        width: port width (the largest region's port DOF count); outputs are zero-padded to it.
        region: index of the active child region.

    After ``start()`` the outputs hold for [t0, t0 + H]; ``step(port_force)`` takes the child's port
    force at t0 + H, corrects, and prepares the next interval.
    """

    def __init__(self, layers, material, damping, H: float, width: int, region: int = 0, method=None):
        self.body = CoupledBody(layers, region, material, damping)
        n = self.body.port_provider.size
        if n > width:
            raise ModelError(f"region {region} has {n} port DOFs, more than the port width {width}")
        self.width, self.n, self.H = width, n, H
        self.port = ProviderPort(self.body.provider.stepper(H, method), self.body.port_provider)
        self.version = 1
        self.t0 = 0.0
        self.f_eq0 = self.f_eq1 = self.u0 = self.v0 = np.zeros(n)

    def start(self, t0: float = 0.0):
        """Free step over the first interval."""
        self.t0 = t0
        self._predict()

    def _predict(self):
        s = self.port.stepper
        self.u0 = s.u[self.port.port].copy()
        self.v0 = s.v[self.port.port].copy()
        self.f_eq0, self.f_eq1 = self.port.free_step()

    def step(self, port_force):
        """Take lambda at t0 + H (width,), correct, and predict the next interval."""
        port_force = np.asarray(port_force, dtype=float)
        self.port.correct(port_force[: self.n])
        self.t0 += self.H
        self._predict()

    def padded(self, x) -> np.ndarray:
        out = np.zeros(self.width if np.ndim(x) == 1 else (self.width, self.width))
        if np.ndim(x) == 1:
            out[: self.n] = x
        else:
            out[: self.n, : self.n] = x
        return out

    @property
    def Z(self) -> np.ndarray:
        return self.port.matrix

    def energy(self) -> float:
        return sum(self.port.stepper.energy())

    def state(self) -> dict:
        """Everything that evolves, for save and restore."""
        s = self.port.stepper
        return {k: np.copy(v) for k, v in dict(u=s.u, v=s.v, a=s.a, force=self.port.force, f_eq0=self.f_eq0,
                                                f_eq1=self.f_eq1, u0=self.u0, v0=self.v0).items()} | \
            {"steps": s.steps, "t0": self.t0, "version": self.version}

    def restore(self, state: dict):
        s = self.port.stepper
        s.u, s.v, s.a = (np.copy(state[k]) for k in ("u", "v", "a"))
        s.steps = state["steps"]
        self.port.force = np.copy(state["force"])
        self.f_eq0, self.f_eq1, self.u0, self.v0 = (np.copy(state[k]) for k in ("f_eq0", "f_eq1", "u0", "v0"))
        self.t0, self.version = state["t0"], state["version"]
