"""A position-controlled haptic device for norton-cosim's tool port, written from docs/ports.md alone (it
imports nothing of the project): pythonfmu3, FMI 3.

The tool tip starts at ``start`` and moves along -z at ``speed`` to ``depth`` below its start, then holds
(no operator spring: the tip's position is prescribed, as a stiff position-controlled device's is). Each
step it solves the force of the tool on the body against the body's Norton equivalent (docs/ports.md,
"The force law"): the body's point velocity is Z^-1 (lambda - f_eq(theta)), theta at the step's end; a
frictionless unilateral contact along the normal, lambda = -lambda_n n, lambda_n >= 0, makes the body's
normal velocity follow the tip's and closes a twentieth of the gap per step. The body's contact point it tracks
follows tool.x along the surface at each new interval and makes up a difference along the normal over the
interval's steps (the catch-up rule).

``fault`` breaks one rule on purpose, for the behavioural check's tests: "sign" publishes tool.f with the
wrong sign, "frozen" never updates tool.position, "nan" publishes NaN from 0.05 s on, "state" leaves the
tracked contact point out of its saved state, "f_eq" solves its force as if the body offered no equivalent
force, "Z" keeps the first Z it was given.

Build:  python -m pythonfmu3 build -f examples/units/press_device.py --handle-state
Check:  norton-cosim check PressDevice.fmu --port tool:consumer --behaviour
"""

import math

from pythonfmu3 import Dimension, Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, Int64, String

CATCH_UP = 2e-4  # m: a normal difference smaller than this is made up over the interval, a larger one at once
GAP_GAIN = 0.05  # the fraction of the gap closed per step in contact (0.2 chattered on the paper's body)


def solve3(A, b):
    """x with A x = b for a 3 x 3 A (rows), by Cramer's rule."""
    def det(M):
        return (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
                + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]))
    d = det(A)
    out = []
    for k in range(3):
        M = [[b[i] if j == k else A[i][j] for j in range(3)] for i in range(3)]
        out.append(det(M) / d)
    return out


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


class PressDevice(Fmi3Slave):
    description = "Position-controlled press on the tool port (an example written from docs/ports.md)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.start, self.speed, self.depth, self.fault = [0.05, 0.05, 0.043], 0.02, 0.006, "none"
        self.Z, self.f_eq0, self.f_eq1 = [0.0] * 9, [0.0] * 3, [0.0] * 3
        self.t0, self.H, self.port_version = 0.0, 0.0, 0
        self.x, self.normal = [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]
        self.f, self.f_eq, self.position = [0.0] * 3, [0.0] * 3, list(self.start)
        self._point, self._seen, self._catch = None, None, [0.0] * 3
        self._reported = list(self.start)
        self._first_Z = None

        def vector(name, causality, shape, attr, description, variability=None):
            setter = None if causality == Fmi3Causality.output else (lambda v, a=attr: setattr(self, a, list(v)))
            self.register_variable(Float64(name, causality=causality, dimensions=[Dimension(start=str(d)) for d in shape],
                                           getter=lambda a=attr: list(getattr(self, a)), setter=setter,
                                           variability=variability or (Fmi3Variability.tunable if causality ==
                                                                      Fmi3Causality.parameter else
                                                                      Fmi3Variability.continuous),
                                           description=description))

        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        vector("start", Fmi3Causality.parameter, (3,), "start", "tool tip at t = 0, m")
        self.register_variable(Float64("speed", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                       description="the tip's speed down, m/s"))
        self.register_variable(Float64("depth", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                       description="how far below its start the tip goes, m"))
        self.register_variable(String("fault", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                      description="none, or a rule broken on purpose: sign, frozen, nan, state, f_eq, Z"))
        vector("tool.Z", Fmi3Causality.input, (3, 3), "Z", "impedance at the contact point, N s/m")
        vector("tool.f_eq0", Fmi3Causality.input, (3,), "f_eq0", "equivalent force at t0, N")
        vector("tool.f_eq1", Fmi3Causality.input, (3,), "f_eq1", "equivalent force at t0 + H, N")
        for name, attr, text in (("tool.t0", "t0", "start of the interval, s"), ("tool.H", "H", "its length, s")):
            self.register_variable(Float64(name, causality=Fmi3Causality.input, description=text,
                                           getter=lambda a=attr: getattr(self, a),
                                           setter=lambda v, a=attr: setattr(self, a, v)))
        self.register_variable(Int64("tool.version", causality=Fmi3Causality.input, variability=Fmi3Variability.discrete,
                                     getter=lambda: self.port_version, setter=lambda v: setattr(self, "port_version", v)))
        vector("tool.x", Fmi3Causality.input, (3,), "x", "contact point on the body, m")
        vector("tool.normal", Fmi3Causality.input, (3,), "normal", "outward normal there")
        vector("tool.f", Fmi3Causality.output, (3,), "f", "force of the tool on the body, N")
        vector("tool.f_eq", Fmi3Causality.output, (3,), "f_eq", "the equivalent force tool.f was solved against, N")
        vector("tool.position", Fmi3Causality.output, (3,), "position", "tool tip, m")

    def _get_fmu_state(self):
        kept = ("time", "Z", "f_eq0", "f_eq1", "t0", "H", "port_version", "x", "normal", "f", "f_eq", "position",
                "_seen", "_catch") + (() if self.fault == "state" else ("_point",))
        return {k: (list(v) if isinstance(v, list) else v) for k, v in vars(self).items() if k in kept}

    def _set_fmu_state(self, state):
        for k, v in state.items():
            setattr(self, k, list(v) if isinstance(v, list) else v)

    def _tip(self, t):
        down = min(self.speed * t, self.depth)
        return [self.start[0], self.start[1], self.start[2] - down]

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        tip = self._tip(t)
        n = self.normal
        if self._seen != (self.port_version, self.t0) or self._point is None:  # a new interval: follow tool.x
            self._seen = (self.port_version, self.t0)
            if self._point is None:
                self._point = list(self.x)
                self._catch = [0.0] * 3
            else:
                diff = [a - b for a, b in zip(self.x, self._point)]
                along = dot(diff, n)
                if abs(along) < CATCH_UP:  # along the surface at once, along the normal over the interval
                    self._point = [p + d - along * c for p, d, c in zip(self._point, diff, n)]
                    steps = max(1, round(self.H / step_size)) if self.H > 0 else 1
                    self._catch = [along * c / steps for c in n]
                else:
                    self._point, self._catch = list(self.x), [0.0] * 3
        theta = 1.0 if self.H <= 0 else min(max((t - self.t0) / self.H, 0.0), 1.0)
        f_eq = [(1 - theta) * a + theta * b for a, b in zip(self.f_eq0, self.f_eq1)]
        if self.fault == "f_eq":  # (solves its force as if the body offered no equivalent force)
            f_eq = [0.0, 0.0, 0.0]
        if self.fault == "Z" and self._first_Z is None:  # (keeps the first Z it was given)
            self._first_Z = list(self.Z)
        Z = self._first_Z if self.fault == "Z" else self.Z
        Z = [Z[0:3], Z[3:6], Z[6:9]]
        lam = [0.0, 0.0, 0.0]
        if any(Z[i][i] > 0 for i in range(3)):
            Zi_n, Zi_f = solve3(Z, n), solve3(Z, f_eq)  # Z^-1 n, Z^-1 f_eq
            gap = dot([a - b for a, b in zip(tip, self._point)], n)  # < 0: the tip is inside the body
            if gap < 0:
                target = GAP_GAIN * gap / step_size  # the body's normal velocity that closes a part of it
                lam_n = -(target + dot(n, Zi_f)) / dot(n, Zi_n)
                if lam_n > 0:
                    lam = [-lam_n * c for c in n]
            v_body = solve3(Z, [a - b for a, b in zip(lam, f_eq)])
            self._point = [p + step_size * v + c for p, v, c in zip(self._point, v_body, self._catch)]
        self.f_eq = f_eq
        self.f = [-x for x in lam] if self.fault == "sign" else lam
        if self.fault != "frozen":
            self.position = tip
        if self.fault == "nan" and t >= 0.05:
            self.f = [math.nan] * 3
        self.time = t
        return True
