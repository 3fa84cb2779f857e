"""The haptic device unit: consumer of the `tool` port, with a scripted operator and unilateral contact.

The device is a point mass per axis with damping, pushed by the operator's PD pull towards a reference
trajectory, stepped by implicit (backward) Euler: with the trapezoidal rule, a velocity-level contact
constraint leaves an undamped period-2 ringing in the contact force (seen while sliding). At every device step it solves the contact with the body from the body's Norton model at
the contact point: the body's point velocity is v_b = Z^-1 (lambda - f_eq(theta)), lambda the force on
the body. Contact is frictionless along the body's outward normal n: lambda = -lambda_n n with
lambda_n >= 0. When the free motion would close the gap within the step, or the tool was pressing already,
lambda_n makes the normal velocities of tool and body agree at the step's end, less a term that removes a
fraction GAP_GAIN of the gap per step (a velocity-level constraint: the Norton model is a damper, so a
position-level one chatters at device substeps); a pull (lambda_n < 0) releases the contact. The actuator cannot exceed f_max: beyond it
lambda_n is clipped and the tool sinks in (reported as saturated).
"""

import math
from dataclasses import dataclass, field

import numpy as np

import ports

from models.errors import ModelError
from models.linalg import inverse, inverse3

SURFACE_Z = 0.04  # m, top of the paper's block
GAP_GAIN = 0.2
LATE_BLEND = 0.2  # how far late port data move the contact point along the normal (_late_point)
CATCH_UP_DISTANCE = 2e-4  # m: a new contact point this close to the tracked one along the normal is caught up with


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _floats(x) -> list:
    """A 3-vector as a list of Python floats."""
    return np.asarray(x, dtype=float).reshape(3).tolist()


def _vector_property(name: str, doc: str):
    """A (3,) array view of the list the step keeps in ``_<name>`` (a new array per read)."""
    return property(lambda self: np.array(getattr(self, "_" + name)),
                    lambda self, value: setattr(self, "_" + name, _floats(value)), doc=doc)


def _preset(name: str, start, depth: float, slide: float):
    x, y, z = (float(c) for c in start)  # floats: the device asks for the reference every step

    def ramp(s):  # 0 -> 1 smoothly for s in [0, 1]
        return 0.5 * (1 - math.cos(math.pi * min(max(s, 0.0), 1.0)))

    def press(t):  # smooth descent over 1 s to `depth` below the start, then hold
        return [x, y, z - depth * ramp(t)]

    def press_and_slide(t):  # press for 1 s, then slide `slide` along x over 2 s
        return [x + slide * ramp((t - 1.0) / 2.0), y, z - depth * ramp(t)]

    def release(t):  # press for 1 s, hold 0.5 s, come back up over 1 s
        return [x, y, z - depth * ramp(t) + depth * ramp(t - 1.5)]

    presets = {"press": press, "press-and-slide": press_and_slide, "release": release}
    if name not in presets:
        raise ModelError(f"unknown operator preset {name!r}; known: {', '.join(presets)}")
    return presets[name]


# What a CSV's header may name, and the units a column's name may end in (t_ms, x_mm, "z (cm)"): each is
# converted to s and m as read. Without a header the columns are time, x, y, z in s and m.
AXES = {"time": "time", "t": "time", "x": "x", "y": "y", "z": "z"}
TIME_UNITS, LENGTH_UNITS = {"s": 1.0, "ms": 1e-3}, {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
# No haptic device's hand moves farther than this from where it starts: a path that does is written in
# another unit (5 for 5 mm moved the tool 5 m through a 4 cm body, silently)
WORKSPACE = 1.0  # m


def trajectory_from_csv(path):
    """Reference x(t) (3,) interpolated from a CSV of time, x, y, z: by its header's names (``time`` or
    ``t``, ``x``, ``y``, ``z``, in any order, each with an optional unit, ``_ms`` / ``_mm`` / ``_cm`` or in
    brackets, converted to s and m), or without a header in that order in s and m. Refused: another
    number of columns, names it does not know, time not increasing, a path beyond WORKSPACE."""
    try:
        with open(path) as f:
            first = f.readline()
        header = _header(first, path)
        data = np.loadtxt(path, delimiter=",", ndmin=2, skiprows=1 if header else 0)
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: cannot read a trajectory of time,x,y,z ({exc})") from None
    if data.shape[1] != 4:
        raise ModelError(f"{path}: a trajectory has 4 columns (time, x, y, z), this one {data.shape[1]}")
    if header:
        order = [next(i for i, (axis, _) in enumerate(header) if axis == want) for want in ("time", "x", "y", "z")]
        data = data[:, order] * np.array([header[i][1] for i in order])
    if len(data) < 2 or np.any(np.diff(data[:, 0]) <= 0) or not np.all(np.isfinite(data)):
        raise ModelError(f"{path}: a trajectory needs >= 2 rows of time,x,y,z with increasing time")
    check_workspace(data[:, 1:], f"{path}: the path")
    path = lambda t: np.array([np.interp(t, data[:, 0], data[:, k]) for k in (1, 2, 3)])  # noqa: E731
    path.times = data[:, 0]  # where it turns (path_box)
    return path


def path_box(trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) x, y, z of the operator's reference path, m: at a CSV's rows, or a preset's at
    every 50 ms of its 3 s."""
    times = getattr(trajectory, "times", None)
    times = np.linspace(0.0, 3.0, 61) if times is None else times
    points = np.array([np.asarray(trajectory(t), dtype=float) for t in times]).reshape(-1, 3)
    return points.min(axis=0), points.max(axis=0)


def _header(line: str, path) -> list | None:
    """[(axis, scale to s or m)] of a header line, or None for a line of numbers."""
    cells = [c.strip() for c in line.strip().split(",")]
    try:
        [float(c) for c in cells]
        return None
    except ValueError:
        pass
    out = []
    for cell in cells:
        name, unit = cell.lower(), None
        if "(" in name and name.endswith(")"):
            name, unit = name[:-1].split("(", 1)
        elif "_" in name:
            name, unit = name.rsplit("_", 1)
        name, unit = name.strip(), None if unit is None else unit.strip()
        axis = AXES.get(name)
        units = TIME_UNITS if axis == "time" else LENGTH_UNITS
        if axis is None or (unit is not None and unit not in units):
            raise ModelError(f"{path}: column {cell!r}: a trajectory's columns are time (or t), x, y, z, with a unit "
                             f"among {', '.join(TIME_UNITS)} for time and {', '.join(LENGTH_UNITS)} for x, y, z")
        out.append((axis, units[unit] if unit else 1.0))
    if sorted(a for a, _ in out) != ["time", "x", "y", "z"]:
        raise ModelError(f"{path}: the header names {', '.join(c for c in cells)}: a trajectory's columns are "
                         "time, x, y and z, each once")
    return out


def check_workspace(points, what: str):
    """Refuse a path (rows of x, y, z in m) that moves farther than WORKSPACE from its start."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    reach = float(np.linalg.norm(points - points[0], axis=1).max()) if len(points) else 0.0
    if reach > WORKSPACE:
        raise ModelError(f"{what} moves {reach:g} m from its start, beyond any haptic device's reach ({WORKSPACE:g} m): "
                         "positions are in m (5 mm is 0.005)")


@dataclass
class DeviceUnit:
    """Haptic device with scripted operator. Units: kg, N s/m, N/m, N, m, s.

    ``trajectory(t)`` gives the operator's reference position (3 floats). The state (x, v, a, the
    body's contact point x_body, v_body, and the force on the body) reads as (3,) arrays; the step keeps
    it as lists of Python floats.
    """

    h: float
    mass: np.ndarray = field(default_factory=lambda: np.full(3, 0.05))
    damping: np.ndarray = field(default_factory=lambda: np.full(3, 0.5))
    kp: float = 50.0
    kd: float = 2.0
    f_max: float = 3.3
    preset: str = "press"
    start: tuple = (0.035, 0.04, SURFACE_Z + 0.003)
    depth: float = 0.005
    slide: float = 0.03
    trajectory: object = None

    def __post_init__(self):
        self.mass = np.broadcast_to(np.asarray(self.mass, dtype=float), (3,)).copy()
        self.damping = np.broadcast_to(np.asarray(self.damping, dtype=float), (3,)).copy()
        if np.any(self.mass <= 0) or np.any(self.damping < 0) or self.f_max <= 0 or self.h <= 0:
            raise ModelError("device mass and step must be positive, damping non-negative, f_max positive")
        if self.trajectory is None:
            self.trajectory = _preset(self.preset, self.start, self.depth, self.slide)
            # a preset's path from its depth and slide, checked as a CSV's: the farthest it goes is at its end
            check_workspace([self.trajectory(t) for t in (0.0, 1.0, 1.5, 2.5, 3.0)],
                            f"operator.preset {self.preset!r} (operator.depth {self.depth:g}, operator.slide {self.slide:g})")
        self._x = _floats(self.trajectory(0.0))
        self._v, self._a, self._v_body, self._force = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
        self._x_body = [math.nan] * 3
        self._f_eq = [0.0] * 3  # f_eq(theta) of the last step: the equivalent its force was solved against
        self._damping = self.damping.tolist()  # fixed when the unit is made, as the mass (_step_terms)
        self.contact = False
        self._touching = False
        self.saturated = False
        self.port = dict(Z=np.zeros((3, 3)), f_eq0=np.zeros(3), f_eq1=np.zeros(3), x=np.full(3, np.nan),
                         normal=np.array([0.0, 0.0, 1.0]), v=np.zeros(3), t0=0.0, H=0.0, version=0)
        self._based_t0 = None
        self._catch_up = None  # (per-step offset, steps left) bringing the tracked point to the new one
        self._body = None
        self._port_lists = None
        self._per_step = None
        self.time = 0.0

    x = _vector_property("x", "device position, m")
    v = _vector_property("v", "device velocity, m/s")
    a = _vector_property("a", "device acceleration, m/s^2")
    x_body = _vector_property("x_body", "the body's contact point as the device tracks it, m (NaN: none yet)")
    v_body = _vector_property("v_body", "the body's velocity there, m/s")
    force = _vector_property("force", "lambda: the force of the tool on the body, N")

    def set_tool(self, **port):
        self.port.update({k: np.asarray(v, dtype=float) if k not in ("t0", "H", "version") else v
                          for k, v in port.items()})
        self._body = self._port_lists = None  # what the step derives from the port, redone on first use

    def _port(self) -> tuple:
        """(f_eq0, f_eq1, x, v) of the port as lists of floats, once per port data."""
        if self._port_lists is None:
            p = self.port
            self._port_lists = (p[ports.F_EQ0].tolist(), p[ports.F_EQ1].tolist(), p[ports.X].tolist(), p[ports.V].tolist())
        return self._port_lists

    def _rebase(self, port_x, port_v, H, h):
        """Take the body's contact point of a new interval. Pressing on, a difference from where the
        device tracked it (along the normal less than CATCH_UP_DISTANCE; along the surface, any: the
        point follows the tool) is made up over the interval, a step at a time, instead of at once: a
        sliding tool's point moves each interval, and a jump of the point (a hundredth of a mm) shocked
        the contact into a force spike that the next interval's point then repeated (on the coarse mesh
        at 10 ms: spikes to 71 mN on a 46 mN slide)."""
        b = self._x_body
        offset = [px - bx for px, bx in zip(port_x, b)]
        steps = int(round(H / h)) if H > 0 else 0
        normal = self.port["normal"].tolist()
        if (self._touching and steps > 1 and all(map(math.isfinite, b))
                and abs(_dot(offset, normal)) < CATCH_UP_DISTANCE * math.sqrt(_dot(normal, normal))):
            self._catch_up = ([o / steps for o in offset], steps)
            self._v_body = list(port_v)
        else:
            self._x_body, self._v_body, self._catch_up = list(port_x), list(port_v), None

    def _late_point(self, port_x) -> list:
        """The contact point to take from port data that came after their interval began (a provider late
        on the wall clock): the port's point along the surface, but along the normal only LATE_BLEND of the
        way from the device's own point to the port's, which is as old as the data. Taken at once, that
        old position closed a delayed feedback loop through the contact (GAP_GAIN): 1 to 5 fine intervals
        late, the undamped body's energy grew 580 to 10,000 times while the tool held still
        (tests/test_realtime_loop.py)."""
        n = self.port["normal"].tolist()
        along = (1.0 - LATE_BLEND) * _dot([b - q for b, q in zip(self._x_body, port_x)], n) / _dot(n, n)
        return [q + along * ni for q, ni in zip(port_x, n)]

    def _step_terms(self, h, body) -> tuple:
        """(effective masses, slope of the normal velocity per unit lambda_n) for step h and the body model,
        kept while both stay (mass and damping are fixed when the unit is made)."""
        cached = self._per_step
        if cached is None or cached[0] != h or cached[1] is not body:
            m_eff = [m + h * d for m, d in zip(self.mass.tolist(), self.damping.tolist())]
            slope = h * sum(ni * ni / m for ni, m in zip(body[0], m_eff)) + body[2] if body else None
            cached = self._per_step = (h, body, m_eff, slope)
        return cached[2], cached[3]

    def _body_model(self):
        """(unit normal, mobility Z^-1, n . Z^-1 n) of the body at the contact point, as Python floats,
        or () without a body."""
        if self._body is None:
            p = self.port
            Z = p["Z"].tolist()
            if p["version"] > 0 and any(map(any, Z)):
                n = p["normal"].tolist()
                norm = math.sqrt(_dot(n, n))
                n = [ni / norm for ni in n]
                mobility = inverse3(Z)
                if mobility is None:
                    mobility = inverse(p["Z"]).tolist()  # numpy's error for a singular Z
                self._body = (n, mobility, _dot(n, [_dot(row, n) for row in mobility]))
            else:
                self._body = ()
        return self._body

    def step(self, t: float, h: float | None = None):
        """Advance [t, t + h] (h defaults to the unit's step).

        The 3-vectors are Python floats here, written out per axis: at this size numpy's cost per call
        is many times the arithmetic, and so is a list comprehension's (a function call each in Python
        3.11), while the device steps up to eight times per fine step."""
        p, h = self.port, self.h if h is None else h
        t_end = t + h
        f_eq0, f_eq1, port_x, port_v = self._port()
        if p["t0"] != self._based_t0 and all(map(math.isfinite, port_x)):
            if t > p["t0"] + 1e-9 and all(map(math.isfinite, self._x_body)):
                port_x = self._late_point(port_x)
            self._rebase(port_x, port_v, p["H"], h)
            self._based_t0 = p["t0"]
        if self._catch_up:
            (k0, k1, k2), n = self._catch_up
            b0, b1, b2 = self._x_body
            self._x_body = [b0 + k0, b1 + k1, b2 + k2]
            self._catch_up = None if n <= 1 else ((k0, k1, k2), n - 1)
        theta = 1.0 if p["H"] <= 0 else min(max((t_end - p["t0"]) / p["H"], 0.0), 1.0)
        s = 1 - theta
        e0, e1, e2 = (s * f_eq0[0] + theta * f_eq1[0], s * f_eq0[1] + theta * f_eq1[1],
                      s * f_eq0[2] + theta * f_eq1[2])  # f_eq(theta)
        x0, x1, x2 = self._x
        v0, v1, v2 = self._v
        d0, d1, d2 = self._damping
        body = self._body_model()
        (m0, m1, m2), slope = self._step_terms(h, body)
        # backward Euler: v_new = v + h a_new, x_new = x + h v_new; the operator's PD force is taken
        # at the predicted position x + h v (its stiffness enters explicitly)
        target = self.trajectory(t_end)
        r0, r1, r2 = target if type(target) is list else _floats(target)
        kp, kd = self.kp, self.kd
        a0 = (kp * (r0 - x0) - kd * v0 - d0 * v0) / m0  # free acceleration
        a1 = (kp * (r1 - x1) - kd * v1 - d1 * v1) / m1
        a2 = (kp * (r2 - x2) - kd * v2 - d2 * v2) / m2
        l0 = l1 = l2 = 0.0  # lambda, the force on the body
        self._touching, self.contact, self.saturated = self.contact, False, False
        b0, b1, b2 = self._x_body
        if body and math.isfinite(b0) and math.isfinite(b1) and math.isfinite(b2):
            (n0, n1, n2), ((z00, z01, z02), (z10, z11, z12), (z20, z21, z22)), _ = body  # normal, mobility
            w0, w1, w2 = v0 + h * a0, v1 + h * a1, v2 + h * a2  # the tool's velocity at the end, free
            c0 = -(z00 * e0 + z01 * e1 + z02 * e2)  # the body's, free
            c1 = -(z10 * e0 + z11 * e1 + z12 * e2)
            c2 = -(z20 * e0 + z21 * e1 + z22 * e2)
            gap = (x0 - b0) * n0 + (x1 - b1) * n1 + (x2 - b2) * n2
            approach = n0 * (w0 - c0) + n1 * (w1 - c1) + n2 * (w2 - c2)  # normal velocity at the end, free
            lam_n = (-GAP_GAIN * gap / h - approach) / slope  # slope: its growth per unit lambda_n
            touching = gap + h * approach < 0 or self._touching
            if touching and lam_n > 0:  # it would penetrate (or stays pressed): push back
                self.contact = True
                if lam_n > self.f_max:
                    lam_n, self.saturated = self.f_max, True
                l0, l1, l2 = -lam_n * n0, -lam_n * n1, -lam_n * n2
            q0, q1, q2 = l0 - e0, l1 - e1, l2 - e2
            u0 = z00 * q0 + z01 * q1 + z02 * q2  # the body's new velocity there
            u1 = z10 * q0 + z11 * q1 + z12 * q2
            u2 = z20 * q0 + z21 * q1 + z22 * q2
            g0, g1, g2 = self._v_body
            # trapezoidal, as the body's own Newmark step moves the contact node
            self._x_body = [b0 + 0.5 * h * (g0 + u0), b1 + 0.5 * h * (g1 + u1), b2 + 0.5 * h * (g2 + u2)]
            self._v_body = [u0, u1, u2]
        a0, a1, a2 = a0 - l0 / m0, a1 - l1 / m1, a2 - l2 / m2  # the device feels -lambda
        v0, v1, v2 = v0 + h * a0, v1 + h * a1, v2 + h * a2
        self._x = [x0 + h * v0, x1 + h * v1, x2 + h * v2]
        self._v, self._a, self._force = [v0, v1, v2], [a0, a1, a2], [l0, l1, l2]
        self._f_eq = [e0, e1, e2]
        self.time = t_end

    def outputs(self) -> list:
        """position, force on the body, the equivalent force it was solved against, velocity, rendered force
        (5 x 3 floats), as the FMU publishes them."""
        return self._x + self._force + self._f_eq + self._v + [-f for f in self._force]

    @property
    def rendered_force(self) -> np.ndarray:
        """Force the device renders to the operator's hand (the contact reaction), N."""
        return -self.force

    def state(self) -> dict:
        keys = ("x", "v", "a", "x_body", "v_body", "force")
        out = {k: getattr(self, k) for k in keys}  # new arrays
        out.update(contact=self.contact, saturated=self.saturated, time=self.time, based=self._based_t0,
                   catch_up=self._catch_up,
                   port={k: np.copy(v) for k, v in self.port.items()})
        return out

    def restore(self, state: dict):
        for k in ("x", "v", "a", "x_body", "v_body", "force"):
            setattr(self, k, np.copy(state[k]))
        self.contact, self.saturated, self.time = state["contact"], state["saturated"], state["time"]
        self._based_t0, self._catch_up = state["based"], state["catch_up"]
        self.port = {k: np.copy(v) for k, v in state["port"].items()}
        self._body = self._port_lists = None
