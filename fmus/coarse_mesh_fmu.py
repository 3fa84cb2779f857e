"""CoarseMesh FMU: provider of the `region` port (thin facade over models.units.coarse)."""

import fmus

fmus.use_packages_beside(__file__)  # before anything else from models/ or fmus/

import numpy as np  # noqa: E402
from pythonfmu import DefaultExperiment, Fmi2Slave

from fmus.facade import (INPUT, OUTPUT, Integer, PortVariables, body_material, body_parameters, check_step, guarded,
                         read_config)
from models.bodyconfig import BodyConfig
from models.units.coarse import CoarseUnit


class CoarseMesh(Fmi2Slave):
    """The parent mesh without the active region, offering its Norton equivalent each step."""

    author = "norton-cosim"
    description = "Coarse parent mesh: provider of the region port"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = read_config(self.resources)
        self.config = BodyConfig.from_dict(config)
        w = self.width = config["width"]
        self.Z = np.zeros((w, w))
        self.f_eq0, self.f_eq1, self.u0, self.v0, self.f_in = (np.zeros(w) for _ in range(5))
        self.t0, self.H, self.port_version, self.n, self.energy = 0.0, 0.0, 0, 0, 0.0
        self.unit = None
        v = PortVariables(self)
        body_parameters(v, self, 0.01, "active child region")
        v.matrix("region.Z", self, "Z", w, w, OUTPUT, description="equivalent impedance, N s/m")
        v.vector("region.f_eq0", self, "f_eq0", w, OUTPUT, description="equivalent force at t0, N")
        v.vector("region.f_eq1", self, "f_eq1", w, OUTPUT, description="equivalent force at t0 + H, N")
        v.vector("region.u", self, "u0", w, OUTPUT, description="port displacement at t0, m")
        v.vector("region.v", self, "v0", w, OUTPUT, description="port velocity at t0, m/s")
        v.scalar("region.t0", self, "t0", OUTPUT)
        v.scalar("region.H", self, "H", OUTPUT)
        v.scalar("region.version", self, "port_version", OUTPUT, kind=Integer)
        v.scalar("region.n", self, "n", OUTPUT, kind=Integer, description="live port DOFs (the rest is padding)")
        v.vector("region.f", self, "f_in", w, INPUT, description="port force on the parent at t0 + H, N")
        v.scalar("energy", self, "energy", OUTPUT, description="kinetic + strain energy, J")
        self.ports = v

    def exit_initialization_mode(self):
        guarded(self, "initialization", self._build)

    def _build(self):
        material, damping = body_material(self)
        self.unit = CoarseUnit(self.config.layers(), material, damping, self.step_size, self.width,
                               region=self.region_index)
        self.unit.start(0.0)
        self._publish()

    def do_step(self, current_time, step_size):
        return guarded(self, f"step at t = {current_time:g} s", self._step, current_time, step_size)

    def _step(self, t, h):
        check_step(h, self.step_size)
        self.unit.step(self.f_in)
        self._publish()
        return True

    def _publish(self):
        u = self.unit
        self.Z[:] = u.padded(u.Z)
        self.f_eq0[:], self.f_eq1[:] = u.padded(u.f_eq0), u.padded(u.f_eq1)
        self.u0[:], self.v0[:] = u.padded(u.u0), u.padded(u.v0)
        self.t0, self.H, self.port_version, self.n = u.t0, u.H, u.version, u.n
        self.energy = u.energy()

    def _get_fmu_state(self):
        return {"unit": self.unit.state(), "f_in": self.f_in.copy()}

    def _set_fmu_state(self, state):
        self.unit.restore(state["unit"])
        self.f_in[:] = state["f_in"]
        self._publish()
