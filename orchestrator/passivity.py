"""Passivity at the tool port, kept by the master whoever wrote the device (docs/design.md, "Passivity at
the tool port").

Written by hand: time-domain passivity (Hannaford and Ryu's observer and controller, in the two-port form
of the time-delay power network of Ryu, Artigas and Preusche) is a method, not a library, and here it
sits between the master's link and the body's unit.

On the wall clock a device solves its force against the body's Norton equivalent of an interval that may
have passed, so the channel between the device and the body can make energy: holding still against a
body that vibrates, a device a few intervals late pushes in phase with it. ``ToolPortPassivity`` wraps the
tool port's *provider* (the body's unit) and keeps two accounts from the port's own quantities, sampled
at the end of each of the provider's intervals (length H), never from a model of the device:

    E_device += H lambda . w         the device's power: its force lambda (tool.f) on its tip's velocity w,
                                     from the tips (tool.position) it handed over at the last two ends
    E_body   += H lambda' . v        the body's: the force lambda' it was given on its contact point's
                                     velocity v at the interval's end, v = Z^-1 (lambda' - f_eq1), from
                                     the equivalent (Z, f_eq1) the body itself offers for this interval
                                     (docs/ports.md, "The force law")

A body told which equivalent the device used (tool.f_eq) takes the force as a wave, lambda_P = lambda +
(f_eq1 - f_eq_used) / 2 (docs/ports.md, "Rules a consumer must follow"): its account and the damper are on the force it takes.

The channel is passive while E_body <= E_device. When the body has taken in more than the device gave
(the excess D = E_body - E_device > 0), the force given to the body gets a damper on the body's velocity
at the same instant: lambda' = lambda - beta v, that is lambda' = (Z + beta I)^-1 (Z lambda + beta f_eq1),
whose power beta |v|^2 is never negative; beta = D / (H max(|v0|^2, v_min^2)) with v0 the velocity
lambda alone would give, at most ``beta_max`` (a saturated controller is no longer a guarantee: it is
counted). With data on time the two accounts agree to the discretisation and the controller barely acts;
what it costs then is measured in docs/performance.md. The master wraps the tool port's providers only
when the device steps on the wall clock (execution "haptic-loop", or "concurrent" in real time):
deterministic runs are unchanged.
"""

import numpy as np

import ports

V_MIN = 1e-3  # m/s: below this speed the damper that takes an excess out is sized as if at this speed
BETA_MAX = 1e3  # N s/m: the largest damper it adds
SLACK = 1e-12  # J: an excess smaller than this is rounding, not the channel's
# of the energy that has crossed the port (either way): an excess within it is left alone. The device's tip
# and the body's point differ by how deep the tip is in, and energy stored there and given back (a few
# percent of what crosses on the shipped bodies) is not the channel's; 0.05 let a 5 ms late press device
# reach twice its force, 0.02 did not (docs/performance.md, "Passivity at the tool port")
RESERVE = 0.02
NAMES = tuple(ports.tool(q) for q in (ports.F, ports.POSITION, ports.Z, ports.F_EQ1))  # what it reads and moves
TOLD = ports.tool(ports.F_EQ)  # the equivalent the device says it solved against, when it says


class ToolPortPassivity:
    """The tool port's provider ``slave`` (its variables ``variables``: name -> Variable) behind the
    controller above; every other call goes straight through. ``report()`` says what it did."""

    def __init__(self, slave, variables: dict, name: str = "", beta_max: float = BETA_MAX, v_min: float = V_MIN):
        self.slave, self.name = slave, name
        self.f, self.x, self.Z, self.f_eq1 = (variables[n] for n in NAMES)
        self.told = variables.get(TOLD)  # (an optional input of the body)
        self._used = None  # the equivalent the device says it used for this interval's force
        self.beta_max, self.v_min = float(beta_max), float(v_min)
        self.e_device = self.e_body = self.dissipated = self.largest_excess = self.flow = 0.0
        self.intervals = self.active = self.saturated = 0
        self._excess = 0.0  # D before the interval being stepped
        self._force = self._tip = None  # the device's lambda and tip handed over for this interval
        self._given = None  # (lambda' the body takes, its velocity v, lambda taken without the damper)
        self._last = None  # (end time, tip) of the last interval accounted
        if hasattr(slave, "start_step"):  # a unit stepped in the background is guarded the same way
            self.start_step, self.finish_step = self._start_step, self._finish_step

    def __getattr__(self, name):
        if name in ("start_step", "finish_step"):  # (only as the unit has them: set in __init__)
            raise AttributeError(name)
        return getattr(self.slave, name)

    # --- the exchange ----------------------------------------------------------------------------------
    def _spans(self, vtype, refs) -> dict:
        """Where tool.f and tool.position sit among the values of a set of ``refs``."""
        if vtype != self.f.type:
            return {}
        spans, at = {}, 0
        sizes = {self.f.value_reference: self.f.size, self.x.value_reference: self.x.size}
        if self.told is not None:
            sizes[self.told.value_reference] = self.told.size
        for r in refs:
            n = sizes.get(r, 1)
            if r in sizes:
                spans[r] = slice(at, at + n)
            at += n
        return spans

    def setter(self, vtype, refs):
        from orchestrator.batches import prepared

        inner, spans = prepared(self.slave, "setter", vtype, refs), self._spans(vtype, refs)
        return inner if not spans else (lambda values: inner(self._through(values, spans)))

    def set_values(self, vtype, refs, values):
        spans = self._spans(vtype, refs)
        self.slave.set_values(vtype, refs, self._through(values, spans) if spans else values)

    def _through(self, values, spans) -> list:
        """The values with the body's force, lambda', in the place of the device's."""
        values = list(values)
        if self.x.value_reference in spans:
            self._tip = np.array(values[spans[self.x.value_reference]], dtype=float)
        if self.told is not None and self.told.value_reference in spans:
            self._used = np.array(values[spans[self.told.value_reference]], dtype=float)
        where = spans.get(self.f.value_reference)
        if where is not None:
            self._force = np.array(values[where], dtype=float)
            values[where] = self._damped(self._force).tolist()
        return values

    def _damped(self, force) -> np.ndarray:
        """lambda' for the device's ``force``, from the body's equivalent of this interval. A body told which
        equivalent the device used takes its force as a wave, lambda_P = lambda + (f_eq1 - f_eq_used) / 2
        (docs/ports.md, "Rules a consumer must follow"): the accounts and the damper are on the force it takes."""
        offered = np.array(self.slave.get_values(self.Z.type, [self.Z.value_reference, self.f_eq1.value_reference]),
                           dtype=float)  # (one read: both Float64)
        Z, f_eq = offered[:9].reshape(3, 3), offered[9:12]
        wave = np.zeros(3)
        if self._used is not None and np.any(force) and np.all(np.isfinite(self._used)):
            wave = 0.5 * (f_eq - self._used)
        taken = undamped = force + wave
        if self._excess > max(SLACK, RESERVE * self.flow) and np.trace(Z) > 0:
            v0 = np.linalg.solve(Z, taken - f_eq)
            beta = (self._excess - RESERVE * self.flow) / (self._step * max(float(v0 @ v0), self.v_min ** 2))
            self.saturated += beta > self.beta_max
            beta = min(beta, self.beta_max)
            taken = np.linalg.solve(Z + beta * np.eye(3), Z @ taken + beta * f_eq)
            self.active += 1
        # a provider not rendering the contact (the coarse mesh while a child region is active) offers no
        # equivalent (Z = 0): nothing crosses its port, and the interval is not accounted
        self._given = (taken, np.linalg.solve(Z, taken - f_eq), undamped) if np.trace(Z) > 0 else None
        return taken - wave

    # --- the step --------------------------------------------------------------------------------------
    _step = 1e-3  # H of the interval being stepped (set at each step; a first guess before the first)

    def do_step(self, t: float, h: float):
        self._step = h
        self.slave.do_step(t, h)
        self._account(t, h)

    def _start_step(self, t: float, h: float):
        self._step, self._pending = h, (t, h)
        self.slave.start_step(t, h)

    def _finish_step(self):
        self.slave.finish_step()
        self._account(*self._pending)

    def _account(self, t: float, h: float):
        """The interval just stepped into both accounts, when the device's force and tip came with it and
        the last interval accounted ended where it began (else this one starts the accounts afresh)."""
        fresh = self._force is not None and self._given is not None
        follows = self._last is not None and abs(self._last[0] - t) <= 1e-9 * max(1.0, abs(t))
        if fresh and follows and self._tip is not None:
            given, v, undamped = self._given
            w = (self._tip - self._last[1]) / h
            self.e_body += h * float(given @ v)
            self.flow += h * abs(float(given @ v))
            self.e_device += h * float(self._force @ w)
            self.dissipated += h * float((undamped - given) @ v)
            self.intervals += 1
        self._excess = self.e_body - self.e_device
        self.largest_excess = max(self.largest_excess, self._excess)
        self._last = (t + h, self._tip) if fresh and self._tip is not None else None
        self._force = self._given = None

    def report(self) -> dict:
        """What the controller did: the two accounts (J), the largest excess it met, the energy its damper
        took out, the energy that crossed the port either way (the reserve is a share of it), in how many
        intervals it acted and in how many it was saturated (beta at beta_max)."""
        return {"intervals": self.intervals, "active_intervals": self.active, "saturated_intervals": self.saturated,
                "device_work_J": self.e_device, "body_work_J": self.e_body, "largest_excess_J": self.largest_excess,
                "dissipated_J": self.dissipated, "crossed_J": self.flow, "reserve": RESERVE, "beta_max": self.beta_max}


def guard_tool_ports(system, slaves: dict, on_clock) -> dict:
    """``slaves`` with every provider of a tool port whose consumer is ``on_clock`` (names) behind a
    ToolPortPassivity: name -> the guard, for the run's report."""
    guards = {}
    for provider, consumer in system.port_pairs:
        variables = system.variables.get(provider, {})
        if consumer in on_clock and provider not in guards and all(n in variables for n in NAMES):
            guards[provider] = slaves[provider] = ToolPortPassivity(slaves[provider], variables, provider)
    return guards


def passivity_report(guards: dict) -> dict:
    """What each guard did (ToolPortPassivity.report), for timing.json; a warning on standard error for
    each that was saturated: there the port was not kept passive."""
    import sys

    reports = {u: g.report() for u, g in guards.items()}
    for u, r in reports.items():
        if r["saturated_intervals"]:
            print(f"warning: unit {u}: the passivity controller at its tool port needed more than its largest damper "
                  f"({r['beta_max']:g} N s/m) in {r['saturated_intervals']} of {r['intervals']} intervals: there the "
                  "device's late data may have put energy into the body", file=sys.stderr)
    return reports


class HandPassivity:
    """Passivity at the hand of a device across the UDP bridge (orchestrator/live/bridge.py): a one-port
    observer and controller on the force each reply asks the device to render, from that force and the
    hand's position and velocity the device reports, never from a model of the device or the body.

    The device renders a reply's force until the next datagram, so the hand's work on the simulation is
    known exactly once the next datagram says where the hand went: E += -F_prev . (x - x_prev), F the force
    on the hand. A round trip late, a stiff contact can push the hand in phase with its motion and give it
    energy. Before each reply its force F is checked against the account as the hand moves on at v for dt
    (the last interval): when E - dt F . v < 0, it gets a damper on the hand's velocity, F' = F - alpha v,
    alpha = -(E - dt F . v) / (dt max(|v|^2, v_min^2)), at most alpha_max. What the prediction misses
    the exact account catches at the next datagram. The reply's Norton model (Z, f_eq) is left as it is: a
    device that renders between datagrams from it keeps its own loop passive (docs/live.md)."""

    def __init__(self, alpha_max: float = 50.0, v_min: float = V_MIN, gap: float = 0.05):
        self.alpha_max, self.v_min, self.gap = float(alpha_max), float(v_min), float(gap)
        self.energy = 0.0  # J the hand has put into the simulation
        self.replies = self.damped = self.saturated = 0
        self.taken = 0.0  # J the damper took out, as predicted
        self._last = None  # (device time, hand position, force rendered since)
        self._simulated = None

    def force(self, t: float, position, velocity, force, simulated: float) -> np.ndarray:
        """The force to render from a datagram at device time ``t`` with the hand at ``position`` and
        ``velocity``, the simulation's ``force`` from its step at ``simulated`` s (its time going back:
        a new run, a new account)."""
        x, v, force = (np.asarray(a, dtype=float) for a in (position, velocity, force))
        self.replies += 1
        if self._simulated is not None and simulated < self._simulated:
            self.energy, self._last = 0.0, None
        self._simulated = simulated
        dt = 0.0 if self._last is None else t - self._last[0]
        if self._last is not None and 0.0 < dt <= self.gap:
            self.energy -= float(self._last[2] @ (x - self._last[1]))
        elif self._last is not None:  # a pause in the datagrams (or time going back): the hand was not
            self.energy, dt = max(self.energy, 0.0), 0.0  # rendered to meanwhile; a debt is forgiven
        if not np.all(np.isfinite(force)):
            self._last = (t, x, np.zeros(3))
            return force  # nothing to render yet
        predicted = self.energy - dt * float(force @ v)
        if dt > 0.0 and predicted < -SLACK:
            alpha = -predicted / (dt * max(float(v @ v), self.v_min ** 2))
            self.saturated += alpha > self.alpha_max
            alpha = min(alpha, self.alpha_max)
            force = force - alpha * v
            self.taken += alpha * float(v @ v) * dt
            self.damped += 1
        self._last = (t, x, force)
        return force

    def report(self) -> list:
        """[replies, damped, saturated, J taken out]: the bridge's shared row."""
        return [float(self.replies), float(self.damped), float(self.saturated), self.taken]
