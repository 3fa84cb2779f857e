"""The consumer's side of a Norton port: what every consumer shares (ConsumerPort: its stepper with the
port's damper inside, the load it steps under), the mean-force scheme's consumer (MeanConsumer: the profile
it steps against, the force it returns, its reserve) and the state of its interval (IntervalState). The
"end" scheme's consumer is a comparison variant (reference/schemes.py). The method: models/norton/__init__.py."""

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.linalg import inverse
from models.newmark import Newmark
from models.norton.parts import ENERGY_CAP, check_port, port_damper


@dataclass
class IntervalState:
    """A ConsumerPort's interval, as ``interval_state`` takes it and ``set_interval_state`` puts it back."""

    f_eq0: object
    f_eq1: object
    f_end: object
    nodes: object
    cum: object
    u0: object
    m: object
    work: object
    u_prev: object
    lam_prev: object
    steps: object
    mean_force: object
    reserve: object
    jumps: object
    rest: object


class ConsumerPort:
    """What every consumer side shares: its stepper, with the port's matrix joined to the consumer's, and
    the load it steps under, f_ext - L^T f_eq(theta). A scheme's class adds the equivalent f_eq(theta) it
    forms from what the provider offers (``start_interval``) and the force it returns (``port_force``).

    Args:
        M, C, K: the consumer's matrices (C may be None).
        h: consumer step, s.
        port_dofs: (n,) consumer DOFs of the port, in the provider's port order.
        matrix: the provider's Z, (n, n).
        bc, method, rayleigh, precision: passed to Newmark (C = alpha M + beta K before the port's matrix
            joins it).
        parts: Newmark's, for the consumer's system (the port's matrix joins C, not K or M).
        dissipation: the consumer's Newmark scheme (models.newmark.scheme); 0 is average acceleration.
    """

    scheme = ""
    mode = "dynamic"  # the reference package's static consumers say otherwise

    def __init__(self, M, C, K, h, port_dofs, matrix, bc=None, method=None, rayleigh=None, precision="double",
                 parts=None, dissipation=0.0):
        self.matrix = np.asarray(matrix, dtype=float)
        self.h = float(h)
        n_dofs = M.shape[0]
        port = np.asarray(port_dofs, dtype=np.int64)
        if self.matrix.shape != (port.size, port.size):
            raise ModelError(f"port matrix must be {port.size} x {port.size}, got {self.matrix.shape}")
        self.damper = self._damper()
        L = sp.csr_matrix((np.ones(port.size), (port, np.arange(port.size))), shape=(n_dofs, port.size))
        added = L @ sp.csr_matrix(self.damper) @ L.T
        C = sp.csr_matrix(C) if C is not None else sp.csr_matrix((n_dofs, n_dofs))
        self.own_K = sp.csr_matrix(K)
        self.stepper = self._stepper(M, C, K, added, port, bc=bc, method=method, rayleigh=rayleigh,
                                     precision=precision, parts=parts, dissipation=dissipation)
        self.port = check_port(self.stepper, port)
        self.f_eq0 = self.f_eq1 = np.zeros(port.size)
        self.reset_interval()

    def _damper(self) -> np.ndarray:
        """The matrix the port adds to the consumer's C: Z."""
        return self.matrix

    def _stepper(self, M, C, K, added, port, **options) -> Newmark:
        """The consumer's stepper, the port's damper in C."""
        return Newmark(M, C + added, K, self.h, **options)

    def reset_interval(self, f_end=None):
        """No interval open (a scheme's class forgets what it kept of the last)."""

    def load(self, theta: float, f_ext=None) -> np.ndarray:
        """The consumer's load vector for a step ending at fraction ``theta``: f_ext - L^T f_eq(theta)."""
        f_eq = self._f_eq(theta)
        if f_ext is None:  # the port's DOFs are distinct: a scatter, no read
            f = np.zeros(self.stepper.n_dofs)
            f[self.port] = -f_eq
            return f
        f = np.array(f_ext, dtype=float)
        f[self.port] -= f_eq
        return f

    def step(self, theta: float, f_ext=None, u_fixed=None) -> np.ndarray:
        """One consumer step ending at fraction ``theta`` of the coarse interval."""
        u = self.stepper.step(self.load(theta, f_ext), u_fixed)
        self.after_step(theta)
        return u

    def after_step(self, theta: float):
        """What a scheme counts after each step (a unit that steps the stepper itself calls it)."""

    def energy(self, u=None, v=None) -> tuple[float, float]:
        """(kinetic, strain) energy of the consumer's own body, without the port's spring, J (of the state
        ``u``, ``v`` when given)."""
        s = self.stepper
        u, v = s.u if u is None else u, s.v if v is None else v
        return 0.5 * v @ (s.M @ v), 0.5 * u @ (self.own_K @ u)


class MeanConsumer(ConsumerPort):
    """The mean-force scheme's consumer (the region port's, models/norton/__init__.py): it steps against
    a profile whose mean over its steps is the provider's F, returns the mean of its port force over the
    interval and keeps the energy the port dissipated as the reserve that bounds the profile's shape.

    Args (besides ConsumerPort's):
        energy_cap: the reserve, at most this fraction of the consumer's energy.
        spring, H: the port spring S (the provider's ``spring``) and the provider's step H: the consumer
            then sees the provider as that spring beside the damper Z - H S / 2 (docs/design.md, "The port's
            spring"); None (default, a provider that offers no spring): the damper Z alone.

    Per interval it keeps: the profile's values at its steps' ends (``nodes``, (m + 1, n), the first the
    load the acceleration holds), the running sums of their step means (plus, beside a spring, its force
    at the interval's start: the sums of the force F refers to), its port displacement at the interval's
    start, the port work so far, and across intervals its reserve. A unit that steps the stepper itself
    (not with ``step``) calls ``after_step`` after each step.
    """

    scheme = "mean"

    def __init__(self, M, C, K, h, port_dofs, matrix, bc=None, method=None, rayleigh=None, precision="double",
                 parts=None, dissipation=0.0, energy_cap=ENERGY_CAP, spring=None, H=None):
        self.energy_cap = float(energy_cap)
        self.spring = None if spring is None else np.asarray(spring, dtype=float)
        self.H = H  # as given, for the damper (port_damper checks it); a float beside a spring, below
        self._Zinv = None  # the damper's inverse, for the budget, on first use
        self.jumps = 0  # intervals whose profile had to start with a jump (statistics)
        super().__init__(M, C, K, h, port_dofs, matrix, bc=bc, method=method, rayleigh=rayleigh,
                         precision=precision, parts=parts, dissipation=dissipation)
        self.H = None if spring is None else float(H)  # the provider's step the damper beside the spring is for

    def _damper(self) -> np.ndarray:
        """Z, or beside the spring Z - H S / 2."""
        return self.matrix if self.spring is None else port_damper(self.matrix, self.spring, self.H)

    def _stepper(self, M, C, K, added, port, **options) -> Newmark:
        return Newmark(M, C + added, K, self.h, spring=None if self.spring is None else (port, self.spring), **options)

    def reset_interval(self, f_end=None):
        """No interval open and no reserve; the port load the stepper's acceleration holds is ``f_end``
        (default zero: a new child, or one the caller initializes with ``load(0.0)``)."""
        n = self.port.size
        self.reserve = 0.0  # the energy the port has dissipated and not yet spent, J
        self.f_end = np.zeros(n) if f_end is None else np.array(f_end, dtype=float)
        self.nodes = None
        self._cum = None  # running sums of the profile's step means, (m + 1, n)
        self._u0 = None  # port displacement at the interval's start
        self.m = 1
        self._work, self._u_prev, self._lam_prev, self._steps = 0.0, None, None, 0
        self.mean_force = np.zeros(n)  # Lambda of the last closed interval
        self._rest = None  # beside a spring: the last interval's g = F - S u_port(t_n), for the trend

    def interval_state(self) -> "IntervalState":
        """Everything about the interval (and the offered f_eq), to put back with
        ``set_interval_state`` (arrays are replaced, never changed in place, so no copy is needed)."""
        return IntervalState(f_eq0=self.f_eq0, f_eq1=self.f_eq1, f_end=self.f_end, nodes=self.nodes, cum=self._cum,
                             u0=self._u0, m=self.m, work=self._work, u_prev=self._u_prev, lam_prev=self._lam_prev,
                             steps=self._steps, mean_force=self.mean_force, reserve=self.reserve, jumps=self.jumps,
                             rest=self._rest)

    def set_interval_state(self, state: "IntervalState"):
        self.f_eq0, self.f_eq1, self.f_end, self.nodes, self._cum = state.f_eq0, state.f_eq1, state.f_end, state.nodes, \
            state.cum
        self._u0, self.m, self._work = state.u0, state.m, state.work
        self._u_prev, self._lam_prev, self._steps = state.u_prev, state.lam_prev, state.steps
        self.mean_force, self.reserve, self.jumps = state.mean_force, state.reserve, state.jumps
        self._rest = state.rest

    def _close_interval(self):
        """The interval's mean force and the port's energy balance into the reserve."""
        if self.nodes is None or not self._steps:
            return
        u = self.stepper.u[self.port]
        self.mean_force = self._mean(self._steps, u)
        balance = self._work - (u - self._u0) @ self.mean_force  # >= 0: dissipated by the port
        self.reserve = min(self.reserve + balance, self.energy_cap * sum(self.energy()))

    def _mean(self, k, u) -> np.ndarray:
        """Mean port force over the interval's first k steps, the displacement ``u`` at their end."""
        return self._cum[k] / k + self.matrix @ (u - self._u0) / (k * self.h)

    def _profile(self, F, slope, m):
        """(nodes, jump): the profile's values at the m step ends, the first the load held at the start;
        ``jump`` when that is not the load the acceleration holds (the caller moves it there)."""
        theta = np.arange(m + 1) / m
        line = (theta[:, None] - 0.5) * slope
        if m > 1:
            bubble = 6.0 * theta * (1.0 - theta)
            weight = (m * m - 1.0) / m  # sum of the bubble over the inner nodes
            # nodes(rho) = F + rho (theta - 1/2) slope + bubble b(rho), the first f_end, mean exactly F
            b0, b1 = 0.5 * (F - self.f_end) / weight, -0.25 * slope / weight
            base = F + bubble[:, None] * b0
            base[0] = self.f_end
            shape = line + bubble[:, None] * b1
            shape[0] = 0.0
            A = 0.5 * (base[1:] + base[:-1]) - F  # the step means' deviation, rho = 0 ...
            C = 0.5 * (shape[1:] + shape[:-1])  # ... and per unit rho
            rho = self._largest_rho(A, C)
            if rho is not None:
                return base + rho * shape, False
        # the line itself, from a jump: its worst case is rho^2 that of rho = 1
        C = 0.5 * (line[1:] + line[:-1])
        rho = self._largest_rho(np.zeros_like(C), C) or 0.0  # None: constant
        return F + rho * line, True

    def _largest_rho(self, A, C):
        """The largest rho in [0, 1] with h sum_j |A_j + rho C_j|^2_{Z^-1} / 4 within the reserve, or None
        (always None while Z is not positive definite: no provider yet, its Z still zero). Z here is the
        damper in the consumer (beside a spring, Z - H S / 2): only it dissipates what the shape can make."""
        if self._Zinv is None:
            try:
                np.linalg.cholesky(self.damper)
                self._Zinv = inverse(self.damper)
            except np.linalg.LinAlgError:
                self._Zinv = False
        if self._Zinv is False:
            return None
        ZA, ZC = A @ self._Zinv, C @ self._Zinv
        q = 0.25 * self.h
        a, b, c = q * np.sum(ZA * A), q * np.sum(ZA * C), q * np.sum(ZC * C)
        budget = max(self.reserve, 0.0)
        if a + 2 * b + c <= budget:
            return 1.0
        if c <= 0.0:
            return 0.0 if a <= budget else None
        disc = b * b - c * (a - budget)
        if disc < 0.0:
            return None
        high = (-b + math.sqrt(disc)) / c
        low = (-b - math.sqrt(disc)) / c
        if high < 0.0:
            return None
        return min(high, 1.0) if max(low, 0.0) <= min(high, 1.0) else None

    def _hold(self, load):
        """Make the stepper's acceleration hold ``load`` on the port instead of ``f_end`` (one solve with
        its mass factor): a step-free change of the force that the next step then holds throughout."""
        s = self.stepper
        r = np.zeros(s.n_dofs)
        r[self.port] = self.f_end - load  # the port's load is -f_eq
        a = s.a.copy()  # replaced, not changed: a caller may keep the old one to undo a step
        a[s.bc.free] += s.mass_factorization().solve(r[s.bc.free])
        s.a = a
        self.f_end = np.array(load, dtype=float)

    def start_interval(self, f_eq0, f_eq1, H=None, provider_displacement=None):
        """Receive the provider's equivalent forces for the coming coarse interval of length H: close the
        interval before (its mean force, the reserve) and form this one's profile; without H (no provider
        yet) the interval is one step. ``provider_displacement`` is not used (the "end" scheme's drift
        correction takes it)."""
        f_eq0, f_eq1 = np.asarray(f_eq0, dtype=float), np.asarray(f_eq1, dtype=float)
        self._close_interval()
        m = 1 if not H else int(round(H / self.h))
        if H and (m < 1 or abs(m * self.h - H) > 1e-9 * H):
            raise ModelError(f"the interval H = {H} s is not a whole number of consumer steps h = {self.h} s")
        F = 0.5 * (f_eq0 + f_eq1)
        s = self.stepper
        held = np.zeros_like(F)  # the spring's force at the interval's start, S u_port(t_n)
        if self.spring is None:
            nodes, jump = self._profile(F, f_eq1 - f_eq0, m)
        else:  # the spring follows the port: the profile is the rest, F less its force at the start ...
            held = self.spring @ s.u[self.port]
            rest = F - held
            # ... on the line of the rest's change since the interval before (not F's: the spring has that)
            trend = self._trend(rest)
            self._rest = rest
            nodes, jump = self._profile(rest, trend, m)
        if jump:
            self.jumps += 1
            if not np.array_equal(nodes[0], self.f_end):
                self._hold(nodes[0])
        self.f_eq0, self.f_eq1 = f_eq0, f_eq1
        self.nodes, self.m = nodes, m
        cum = np.zeros_like(nodes)
        np.cumsum(0.5 * (nodes[1:] + nodes[:-1]) + held, axis=0, out=cum[1:])  # of the force F refers to
        self._cum = cum
        self._u0 = self._u_prev = s.u[self.port].copy()
        self._lam_prev = self._received(nodes[0], s.u[self.port], s.v[self.port])
        self._work, self._steps = 0.0, 0

    def _trend(self, rest) -> np.ndarray:
        """The rest's slope over the coming interval: its change since the interval before (none after a
        reset)."""
        return rest - self._rest if self._rest is not None else np.zeros_like(rest)

    def _f_eq(self, theta: float) -> np.ndarray:
        if self.nodes is None:
            return self.f_end
        x = min(max(theta, 0.0), 1.0) * self.m
        k = int(round(x))
        if abs(x - k) < 1e-9:
            return self.nodes[k]
        k = int(math.floor(x))
        w = x - k
        return (1.0 - w) * self.nodes[k] + w * self.nodes[min(k + 1, self.m)]

    def after_step(self, theta: float):
        """Count the step ending at fraction ``theta`` into the port's work (the stepper holds its end
        state)."""
        if self.nodes is None:
            return
        s = self.stepper
        u, f_eq = s.u[self.port], self._f_eq(theta)
        lam = self._received(f_eq, u, s.v[self.port])
        self._work += (u - self._u_prev) @ (lam + self._lam_prev) * 0.5
        self._u_prev, self._lam_prev = u, lam
        self._steps = min(max(int(round(theta * self.m)), 1), self.m)
        self.f_end = f_eq

    def _received(self, f_eq, u, v) -> np.ndarray:
        """The force the consumer exerts on the port, f_eq + damper v (+ S u beside a spring)."""
        lam = f_eq + self.damper @ v
        return lam if self.spring is None else lam + self.spring @ u

    def port_state(self, u=None, v=None) -> np.ndarray:
        """The port's state the returned force refers to: its displacement, of the stepper or of ``u``."""
        return (self.stepper.u if u is None else u)[self.port]

    def force_terms(self):
        """What ``port_force`` needs of the interval, to evaluate it later (after the next one started)."""
        return (self._cum, self._u0, self.m, self.mean_force)

    def port_force(self, theta: float = 1.0, state=None, f_eq=None) -> np.ndarray:
        """The consumer's port force, N: its mean over the interval's steps up to ``theta`` (1: the whole
        interval, Lambda), F-profile mean + Z (u_port - u_port(t_n)) / (theta H); at theta 0 the last
        interval's. ``state``: the port displacement (default the stepper's, ``port_state()``); ``f_eq``:
        ``force_terms()`` of the interval (default the current one's)."""
        terms = self.force_terms() if f_eq is None else f_eq
        state = self.port_state() if state is None else state
        cum, u0, m, last = terms
        if cum is None:
            return last.copy()
        k = min(max(int(round(theta * m)), 0), m)
        if not k:
            return last.copy()
        return cum[k] / k + self.matrix @ (state - u0) / (k * self.h)
