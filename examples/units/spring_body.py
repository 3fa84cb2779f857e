"""A visco-elastic body for norton-cosim's tool port, written from docs/ports.md alone (it imports nothing of
the project): pythonfmu3, FMI 3, the port's provider.

The body is a flat surface at height ``surface`` whose point under the tool is a mass ``m`` (kg) on a
spring ``k`` (N/m) and a damper ``c`` (N s/m) in each axis, stepped by Newmark's average acceleration at its
step H. Each step it offers its Norton equivalent for the next interval (docs/ports.md, "The quantities"):
seen from the port the point is the damper Z = m~ / (gamma H), m~ = m + gamma H c + beta H^2 k; a free step
with the last port force held gives f_eq0 = lambda_n - Z v(t0) and f_eq1 = lambda_n - Z v_free. At the
interval's end it takes the device's force lambda (tool.f, the force of the tool on the body) and corrects
the free step by (lambda - lambda_n) / m~ in acceleration, which is the step it would have taken under it.
Z never changes, so tool.version stays 1.

``fault`` breaks one rule on purpose, for the behavioural check's tests: "asymmetric" offers a Z that is not
symmetric, "version" lets Z change without a new version, "nan" offers NaN from 0.05 s on, "energy" turns
its damper around (it pushes along the point's velocity), "state" leaves its acceleration out of its saved
state.

Build:  python -m pythonfmu3 build -f examples/units/spring_body.py --handle-state
Check:  norton-cosim check SpringBody.fmu --port tool:provider --behaviour
"""

import math

from pythonfmu3 import Dimension, Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, Int64, String

GAMMA, BETA = 0.5, 0.25


class SpringBody(Fmi3Slave):
    description = "A point on a spring and a damper under the tool (an example written from docs/ports.md)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.m, self.k, self.c, self.surface, self.fault = 0.01, 20.0, 0.5, 0.04, "none"
        self.u, self.v, self.a = [0.0] * 3, [0.0] * 3, [0.0] * 3
        self.force = [0.0] * 3  # lambda_n, the port force held over the interval
        self.f_in, self.position = [0.0] * 3, [0.05, 0.04, 0.05]
        self.Z, self.f_eq0, self.f_eq1 = [0.0] * 9, [0.0] * 3, [0.0] * 3
        self.t0, self.H, self.port_version = 0.0, 0.0, 1
        self.x, self.normal, self.v0, self.u0 = [0.0] * 3, [0.0, 0.0, 1.0], [0.0] * 3, [0.0] * 3
        self._free = None  # (u, v, a) of the free step taken for the interval offered

        def vector(name, causality, shape, attr, description):
            setter = None if causality == Fmi3Causality.output else (lambda v, a=attr: setattr(self, a, list(v)))
            variability = Fmi3Variability.tunable if causality == Fmi3Causality.parameter else Fmi3Variability.continuous
            self.register_variable(Float64(name, causality=causality, dimensions=[Dimension(start=str(d)) for d in shape],
                                           getter=lambda a=attr: list(getattr(self, a)), setter=setter,
                                           variability=variability, description=description))

        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name, text in (("m", "the point's mass, kg"), ("k", "its spring, N/m"), ("c", "its damper, N s/m"),
                           ("surface", "height of the body's top, m")):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                           description=text))
        self.register_variable(String("fault", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                      description="none, or a rule broken on purpose: asymmetric, version, nan, energy, state"))
        vector("tool.Z", Fmi3Causality.output, (3, 3), "Z", "impedance at the contact point, N s/m")
        vector("tool.f_eq0", Fmi3Causality.output, (3,), "f_eq0", "equivalent force at t0, N")
        vector("tool.f_eq1", Fmi3Causality.output, (3,), "f_eq1", "equivalent force at t0 + H, N")
        for name, attr, text in (("tool.t0", "t0", "start of the interval, s"), ("tool.H", "H", "its length, s")):
            self.register_variable(Float64(name, causality=Fmi3Causality.output, description=text,
                                           getter=lambda a=attr: getattr(self, a)))
        self.register_variable(Int64("tool.version", causality=Fmi3Causality.output, variability=Fmi3Variability.discrete,
                                     getter=lambda: self.port_version))
        vector("tool.x", Fmi3Causality.output, (3,), "x", "contact point on the body, m")
        vector("tool.normal", Fmi3Causality.output, (3,), "normal", "outward normal there")
        vector("tool.v", Fmi3Causality.output, (3,), "v0", "the body's velocity there at t0, m/s")
        vector("tool.u", Fmi3Causality.output, (3,), "u0", "the body's displacement there at t0, m")
        vector("tool.f", Fmi3Causality.input, (3,), "f_in", "force of the tool on the body at the interval's end, N")
        vector("tool.position", Fmi3Causality.input, (3,), "position", "the tool tip, m")

    def _get_fmu_state(self):
        keep = ("time", "u", "v", "a", "force", "Z", "f_eq0", "f_eq1", "t0", "H", "port_version", "x", "v0", "u0",
                "_free")
        if self.fault == "state":
            keep = tuple(k for k in keep if k not in ("a", "_free"))
        return {k: getattr(self, k) for k in keep}

    def _set_fmu_state(self, state):
        for k, v in state.items():
            setattr(self, k, v)

    def _step(self, u, v, a, load, H):
        """One average-acceleration step of the point under ``load`` (3,) at its end."""
        c = -self.c if self.fault == "energy" else self.c  # (a damper that pushes: the body makes energy)
        m_eff = self.m + GAMMA * H * c + BETA * H * H * self.k
        out = []
        for i in range(3):
            u_p = u[i] + H * v[i] + (0.5 - BETA) * H * H * a[i]
            v_p = v[i] + (1 - GAMMA) * H * a[i]
            a_n = (load[i] - c * v_p - self.k * u_p) / m_eff
            out.append((u_p + BETA * H * H * a_n, v_p + GAMMA * H * a_n, a_n))
        return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out]

    def _offer(self, t, H):
        """The equivalent of [t, t + H]: a free step with the force held, from the state at t."""
        m_eff = self.m + GAMMA * H * self.c + BETA * H * H * self.k
        z = m_eff / (GAMMA * H)
        if self.fault == "version":
            z *= 1.0 + 0.1 * math.sin(50.0 * t)  # (changes, and the version does not)
        self.Z = [z, 0.0, 0.0, 0.0, z, 0.0, 0.0, 0.0, z]
        if self.fault == "asymmetric":
            self.Z[1] = 0.3 * z
        self.t0, self.H, self.u0, self.v0 = t, H, list(self.u), list(self.v)
        self.x = [self.position[0] + self.u[0], self.position[1] + self.u[1], self.surface + self.u[2]]
        self._free = self._step(self.u, self.v, self.a, self.force, H)
        self.f_eq0 = [f - z * v for f, v in zip(self.force, self.v)]
        self.f_eq1 = [f - z * v for f, v in zip(self.force, self._free[1])]
        if self.fault == "nan" and t >= 0.05:
            self.f_eq0 = [math.nan] * 3

    def enter_initialization_mode(self):
        pass

    def exit_initialization_mode(self):
        self._offer(0.0, 1e-3)  # the first interval's data, for a consumer's first step

    def do_step(self, current_time, step_size):
        H = step_size
        if self._free is None or abs(self.t0 - current_time) > 1e-12 or abs(self.H - H) > 1e-15:
            self._offer(current_time, H)
        m_eff = self.m + GAMMA * H * self.c + BETA * H * H * self.k
        u, v, a = self._free
        da = [(new - old) / m_eff for new, old in zip(self.f_in, self.force)]  # the correction
        self.u = [x + BETA * H * H * d for x, d in zip(u, da)]
        self.v = [x + GAMMA * H * d for x, d in zip(v, da)]
        self.a = [x + d for x, d in zip(a, da)]
        self.force = list(self.f_in)
        self.time = current_time + H
        self._offer(self.time, H)
        return True
