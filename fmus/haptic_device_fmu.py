"""HapticDevice FMU: consumer of the `tool` port (thin facade over models.units.device)."""

import fmus

fmus.use_packages_beside(__file__)  # before anything else from models/ or fmus/

import numpy as np  # noqa: E402
from pythonfmu import DefaultExperiment, Fmi2Slave

from fmus.facade import INPUT, OUTPUT, PARAMETER, Boolean, Initialization, Integer, PortVariables, guarded
from models.units.device import DeviceUnit, trajectory_from_csv

PRESETS = ("press", "press-and-slide", "release")


class HapticDevice(Initialization, Fmi2Slave):
    """Point-mass device with a scripted operator and unilateral contact against the body's Norton model."""

    author = "norton-cosim"
    description = "Haptic device: consumer of the tool port, scripted operator, unilateral contact"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=2.5e-4)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.step_size = 2.5e-4
        defaults = DeviceUnit(self.step_size)  # parameter start values: the unit's own defaults
        self.mass, self.damping = defaults.mass.copy(), defaults.damping.copy()
        self.kp, self.kd, self.f_max = defaults.kp, defaults.kd, defaults.f_max
        self.preset, self.trajectory_csv = defaults.preset, ""
        self.start = np.array(defaults.start, dtype=float)
        self.depth, self.slide = defaults.depth, defaults.slide
        self.Z = np.zeros((3, 3))
        self.f_eq0, self.f_eq1 = np.zeros(3), np.zeros(3)
        self.x_in, self.normal, self.v_in = np.full(3, 0.0), np.array([0.0, 0.0, 1.0]), np.zeros(3)
        self.t0, self.H, self.port_version = 0.0, 0.0, 0
        self.force, self.position, self.velocity = np.zeros(3), self.start.copy(), np.zeros(3)
        self.rendered = np.zeros(3)
        self.contact, self.saturated = False, False
        self.unit = None
        self._inputs_new = True  # the tool inputs changed since the unit last took them

        v = PortVariables(self)
        v.scalar("step", self, "step_size", PARAMETER, description="communication step, s")
        v.vector("mass", self, "mass", 3, PARAMETER, description="kg per axis")
        v.vector("damping", self, "damping", 3, PARAMETER, description="N s/m per axis")
        v.scalar("operator.kp", self, "kp", PARAMETER, description="operator PD stiffness, N/m")
        v.scalar("operator.kd", self, "kd", PARAMETER, description="operator PD damping, N s/m")
        v.text("operator.preset", self, "preset", description="press | press-and-slide | release")
        v.text("operator.csv", self, "trajectory_csv", description="CSV of time,x,y,z; overrides the preset")
        v.vector("operator.start", self, "start", 3, PARAMETER, description="start of the reference, m")
        v.scalar("operator.depth", self, "depth", PARAMETER, description="press depth below the start, m")
        v.scalar("operator.slide", self, "slide", PARAMETER, description="slide length along x, m")
        v.scalar("f_max", self, "f_max", PARAMETER, description="actuator saturation, N")
        v.matrix("tool.Z", self, "Z", 3, 3, INPUT)
        v.vector("tool.f_eq0", self, "f_eq0", 3, INPUT)
        v.vector("tool.f_eq1", self, "f_eq1", 3, INPUT)
        v.scalar("tool.t0", self, "t0", INPUT)
        v.scalar("tool.H", self, "H", INPUT)
        v.scalar("tool.version", self, "port_version", INPUT, kind=Integer)
        v.vector("tool.x", self, "x_in", 3, INPUT, description="contact point on the body, m")
        v.vector("tool.normal", self, "normal", 3, INPUT)
        v.vector("tool.v", self, "v_in", 3, INPUT, description="body velocity at the contact point, m/s")
        v.vector("tool.f", self, "force", 3, OUTPUT, description="force on the body at the interval end, N")
        v.vector("tool.position", self, "position", 3, OUTPUT)
        v.vector("tool.velocity", self, "velocity", 3, OUTPUT)
        v.vector("rendered_force", self, "rendered", 3, OUTPUT, description="force on the operator, N")
        v.scalar("contact", self, "contact", OUTPUT, kind=Boolean)
        v.scalar("saturated", self, "saturated", OUTPUT, kind=Boolean)
        self.ports = v

    def _build(self):
        trajectory = trajectory_from_csv(self.trajectory_csv) if self.trajectory_csv else None
        self.unit = DeviceUnit(self.step_size, mass=self.mass, damping=self.damping, kp=self.kp, kd=self.kd,
                               f_max=self.f_max, preset=self.preset, start=tuple(self.start), depth=self.depth,
                               slide=self.slide, trajectory=trajectory)
        self._publish()

    def do_step(self, current_time, step_size):
        return guarded(self, f"step at t = {current_time:g} s", self._step, current_time, step_size)

    def inputs_changed(self, vrs):
        self._inputs_new = True

    def _step(self, t, h):
        u = self.unit
        if self._inputs_new:  # the device steps 1 to 8 times on one set of the body's port data
            u.set_tool(Z=self.Z.copy(), f_eq0=self.f_eq0.copy(), f_eq1=self.f_eq1.copy(), x=self.x_in.copy(),
                       normal=self.normal.copy(), v=self.v_in.copy(), t0=self.t0, H=self.H, version=self.port_version)
            self._inputs_new = False
        u.step(t, h)
        self._publish()
        return True

    def _publish(self):
        u = self.unit
        self.force[:], self.position[:], self.velocity[:] = u.force, u.x, u.v
        self.rendered[:] = u.rendered_force
        self.contact, self.saturated = bool(u.contact), bool(u.saturated)

    def _get_fmu_state(self):
        return {"unit": self.unit.state(), "outputs": [np.copy(a) for a in (self.force, self.position,
                                                                          self.velocity, self.rendered)],
                "flags": (self.contact, self.saturated)}

    def _set_fmu_state(self, state):
        self.unit.restore(state["unit"])
        self._inputs_new = True  # the inputs set since stay in force, as before the state was saved
        for a, b in zip((self.force, self.position, self.velocity, self.rendered), state["outputs"]):
            a[:] = b
        self.contact, self.saturated = state["flags"]
