"""HapticDevice: consumer of the `tool` port (thin facade over models.units.device).

FMI-version free: fmus/build.py joins it with fmus/fmi3.py's base (the default) or fmus/fmi2.py's.
"""

import numpy as np

import ports

from fmus.facade import (CALCULATED, INPUT, OUTPUT, PARAMETER, STEP, TOOL_OUTPUTS, TUNABLE, Boolean, Initialization,
                         Integer, guarded)
from models.units.device import DeviceUnit, trajectory_from_csv

PRESETS = ("press", "press-and-slide", "release")
# who drives the tool: the preset or CSV (script), or operator.target (a tunable parameter), which
# `norton-cosim live` sets from the browser page's pointer (mouse) or a real device's datagrams (bridge)
OPERATORS = ("script", "mouse", "bridge")


class HapticDevice(Initialization):
    """Point-mass device with a scripted operator and unilateral contact against the body's Norton model."""

    description = "Haptic device: consumer of the tool port, scripted operator, unilateral contact"
    experiment = (0.0, 1.0, 2.5e-4)
    # a doStep of k steps takes them one by one inside (fixedInternalStepSize: fmus.build), so that a
    # deterministic master gives it one call per fine step instead of four (the arithmetic of a step is a
    # few microseconds, the call around it tens)
    steps_inside = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.step_size = 2.5e-4
        defaults = DeviceUnit(self.step_size)  # parameter start values: the unit's own defaults
        self.mass, self.damping = defaults.mass.copy(), defaults.damping.copy()
        self.kp, self.kd, self.f_max = defaults.kp, defaults.kd, defaults.f_max
        self.preset, self.trajectory_csv = defaults.preset, ""
        self.operator = "script"
        self.hand = np.array(defaults.start, dtype=float)  # operator.target: the hand, when not scripted
        self.start = np.array(defaults.start, dtype=float)
        self.depth, self.slide = defaults.depth, defaults.slide
        self.tool_in = np.zeros(26)  # the tool port's inputs, one array (PortVariables.fields)
        self.tool_in[20:23] = (0.0, 0.0, 1.0)  # the normal
        self.port_version = 0
        # position, force on the body, the f_eq it was solved against, velocity, rendered force
        self.outputs = self.start.tolist() + [0.0] * 12
        self.contact, self.saturated = False, False
        self.unit = None
        self._inputs_new = True  # the tool inputs changed since the unit last took them

        v = self.Ports(self)
        v.scalar("step", self, "step_size", PARAMETER, description="communication step, s", low=0.0)
        v.vector("mass", self, "mass", 3, PARAMETER, description="kg per axis")
        v.vector("damping", self, "damping", 3, PARAMETER, description="N s/m per axis")
        v.scalar("operator.kp", self, "kp", PARAMETER, description="operator PD stiffness, N/m")
        v.scalar("operator.kd", self, "kd", PARAMETER, description="operator PD damping, N s/m")
        v.text("operator", self, "operator", description="who drives the tool: script (operator.preset or "
               "operator.csv) | mouse | bridge (both follow operator.target)")
        v.vector("operator.target", self, "hand", 3, TUNABLE,
                 description="the operator's hand when operator is mouse or bridge, set between steps: where the PD "
                 "pulls the tool, m")
        v.text("operator.preset", self, "preset", description="press | press-and-slide | release")
        v.text("operator.csv", self, "trajectory_csv", description="CSV of time, x, y, z; a header names them (t or time, any order) with their units (t_ms, x_mm, z (cm); s and m without); overrides the preset",
               path=True)
        v.vector("operator.start", self, "start", 3, PARAMETER, description="start of the reference, m")
        v.scalar("operator.depth", self, "depth", PARAMETER, description="press depth below the start, m")
        v.scalar("operator.slide", self, "slide", PARAMETER, description="slide length along x, m")
        v.scalar("f_max", self, "f_max", PARAMETER, description="actuator saturation, N", low=0.0)
        self.tool = v.fields(self, "tool_in", TOOL_OUTPUTS[:8], INPUT)  # all the body's tool outputs but u
        v.scalar("tool.version", self, "port_version", INPUT, kind=Integer,
                 description="changes whenever tool.Z changes")
        v.fields(self, "outputs", [("tool.position", (3,), "tool tip, m"),  # in the order the body's units take them
                                   ("tool.f", (3,), "force on the body at the interval end, N"),
                                   ("tool.f_eq", (3,), "the body's equivalent force tool.f was solved against, N"),
                                   ("tool.velocity", (3,), "tool tip velocity, m/s"),
                                   ("rendered_force", (3,), "force on the operator, N")],
                 OUTPUT)
        v.scalar("contact", self, "contact", OUTPUT, kind=Boolean)
        v.scalar("saturated", self, "saturated", OUTPUT, kind=Boolean)
        v.vector(ports.PATH_BOX, self, "operator_box", 6, CALCULATED, description="the box of the operator's path: "
                 "lowest x, y, z, then highest, m (NaN: the hand is driven live)")
        v.problems_output(self.check_parameters)
        self.ports = v

    def check_parameters(self) -> list[str]:
        """What is wrong with the parameters as set: the device unit is cheap to make, so it is made."""
        from models.errors import ModelError

        try:
            self._make_unit()
        except ModelError as exc:
            return [str(exc)]
        return []

    @property
    def operator_box(self) -> np.ndarray:
        from models.errors import ModelError
        from models.units.device import path_box

        if self.operator != "script":
            return np.full(6, np.nan)
        try:
            return np.concatenate(path_box(self._make_unit().trajectory))
        except ModelError:  # parameter_problems says why
            return np.full(6, np.nan)

    def _build(self):
        self.unit = self._make_unit()
        self._publish()

    def _make_unit(self) -> DeviceUnit:
        from models.errors import ModelError

        if self.operator not in OPERATORS:
            raise ModelError(f"unknown operator {self.operator!r}; known: {', '.join(OPERATORS)}")
        if self.operator != "script":
            hand = self.hand  # (the parameter's array, written in place between steps)
            trajectory = lambda t: hand.tolist()  # noqa: E731
        else:
            trajectory = trajectory_from_csv(self.trajectory_csv) if self.trajectory_csv else None
        return DeviceUnit(self.step_size, mass=self.mass, damping=self.damping, kp=self.kp, kd=self.kd,
                          f_max=self.f_max, preset=self.preset, start=tuple(self.start), depth=self.depth,
                          slide=self.slide, trajectory=trajectory)

    def do_step(self, current_time, step_size):
        return self.step_result(guarded(self, STEP, self._step, current_time, step_size), current_time + step_size)

    def inputs_changed(self, vrs):
        self._inputs_new = True

    def _step(self, t, h):
        u = self.unit
        if self._inputs_new:  # the device steps 1 to 8 times on one set of the body's port data
            p = self.tool
            u.set_tool(Z=p[ports.tool(ports.Z)].copy(), f_eq0=p[ports.tool(ports.F_EQ0)].copy(),
                       f_eq1=p[ports.tool(ports.F_EQ1)].copy(),
                       x=p["tool.x"].copy(), normal=p["tool.normal"].copy(), v=p["tool.v"].copy(),
                       t0=float(p["tool.t0"][0]), H=float(p["tool.H"][0]), version=self.port_version)
            self._inputs_new = False
        n = max(1, round(h / self.step_size))  # the unit's own steps: h is k of them, or one of another size
        if n == 1 or abs(n * self.step_size - h) > 1e-9 * h:
            u.step(t, h)
        else:
            step = h / n
            for k in range(n):
                u.step(t + k * step, step)
        self._publish()
        return True

    def _publish(self):
        u = self.unit
        self.outputs = u.outputs()  # a new list of floats
        self.contact, self.saturated = u.contact, u.saturated

    def _get_fmu_state(self):
        return {"unit": self.unit.state(), "outputs": list(self.outputs), "flags": (self.contact, self.saturated)}

    def _set_fmu_state(self, state):
        self.unit.restore(state["unit"])
        self._inputs_new = True  # the inputs set since stay in force, as before the state was saved
        self.outputs = list(state["outputs"])
        self.contact, self.saturated = state["flags"]
