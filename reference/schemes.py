"""The Norton port's comparison variants, beside the production schemes of models/norton (the method:
models/norton/__init__.py):

- EndConsumer: the "end" scheme's consumer, with its drift correction (the region port's earlier scheme;
  on the tool port the haptic device is the consumer);
- StaticProvider, StaticConsumer: the quasi-static modes, the paper's diagonal stiffness (Astley & Hayward
  1998) and the exact Schur complement;
- DamperOnlyProvider: the mean-force scheme without the port's spring;
- FlatRestConsumer: beside the spring, the rest of the equivalent force held flat over each interval;
- EndPipeline: pipelining the "end" scheme.

``provider_for``, ``consumer_for`` and ``pipeline_for`` choose among them and the production classes once,
from a mode and a scheme (reference.harness.TwoLevel).
"""

from functools import partial

import numpy as np

from models.errors import ModelError
from models.fe.solvers import factorize
from models.newmark import Newmark
from models.norton import ConsumerPort, EndProvider, MeanConsumer, MeanProvider, Pipeline, ProviderPort, \
    spring_from_flexibility

MODES = ("dynamic", "static-diagonal", "static-schur")
SCHEMES = ("mean", "end")
DRIFT_GAIN = 0.3  # the "end" consumer's drift correction


class EndConsumer(ConsumerPort):
    """The "end" scheme's consumer: f_eq linear from f_eq0 to f_eq1 over the interval, lambda = f_eq1 + Z
    v_port returned at its end; the bias g Z (u_c - u_P) / H closes the gap between the two sides' port
    displacements (``drift_gain`` g, DRIFT_GAIN by default; 0 switches it off)."""

    scheme = "end"
    jumps = 0  # its force never starts an interval with a jump (MeanConsumer's statistics)

    def __init__(self, M, C, K, h, port_dofs, matrix, drift_gain=None, **options):
        self.drift_gain = DRIFT_GAIN if drift_gain is None else float(drift_gain)
        super().__init__(M, C, K, h, port_dofs, matrix, **options)

    def start_interval(self, f_eq0, f_eq1, H=None, provider_displacement=None):
        """Receive the provider's equivalent forces for the coming interval of length H;
        ``provider_displacement``, the provider's port displacement at its start, feeds the drift
        correction (skipped when not given)."""
        bias = 0.0
        if self.drift_gain and provider_displacement is not None:
            gap = self.stepper.u[self.port] - np.asarray(provider_displacement, dtype=float)
            bias = self.drift_gain * self.matrix @ gap / H
        self.f_eq0 = np.asarray(f_eq0, dtype=float) + bias
        self.f_eq1 = np.asarray(f_eq1, dtype=float) + bias

    def _f_eq(self, theta: float) -> np.ndarray:
        return (1.0 - theta) * self.f_eq0 + theta * self.f_eq1

    def port_state(self, u=None, v=None) -> np.ndarray:
        """The port velocity the returned force refers to."""
        return (self.stepper.v if v is None else v)[self.port]

    def force_terms(self):
        return (self.f_eq0, self.f_eq1)

    def port_force(self, theta: float = 1.0, state=None, f_eq=None) -> np.ndarray:
        """lambda = f_eq(theta) + matrix state at fraction ``theta`` (1: the interval's end)."""
        f_eq0, f_eq1 = self.force_terms() if f_eq is None else f_eq
        state = self.port_state() if state is None else state
        return (1.0 - theta) * f_eq0 + theta * f_eq1 + self.matrix @ state


class StaticConsumer(EndConsumer):
    """The static modes' consumer: the provider's stiffness S joins the consumer's K (not its C), with no
    drift correction; it feels the spring S plus -f_eq and returns lambda = f_eq + S u_port."""

    def __init__(self, M, C, K, h, port_dofs, matrix, mode, **options):
        if mode not in MODES[1:]:
            raise ModelError(f"unknown static mode {mode!r}; known: {', '.join(MODES[1:])}")
        self.mode = mode
        super().__init__(M, C, K, h, port_dofs, matrix, drift_gain=0.0, **options)

    def _stepper(self, M, C, K, added, port, parts=None, **options) -> Newmark:
        return Newmark(M, C, K + added, self.h, **options)

    def port_state(self, u=None, v=None) -> np.ndarray:
        """The port displacement the returned force refers to."""
        return (self.stepper.u if u is None else u)[self.port]


class StaticProvider(ProviderPort):
    """The static modes' provider: quasi-static, offering a stiffness S instead of Z (``matrix``): one value
    per port DOF, S_ii = F_i / u_i with the rest of the parent free ("static-diagonal", the paper's), or the
    full Schur complement (L K*^-1 L^T)^-1 ("static-schur"). Over each interval it solves K* u = L^T
    lambda_n and offers the constant f_eq = lambda_n - S u_port."""

    scheme = "static"

    def __init__(self, stepper: Newmark, port_dofs, mode: str):
        if mode not in MODES[1:]:
            raise ModelError(f"unknown coupling mode {mode!r}; known: {', '.join(MODES)}")
        self.stepper, self.mode = stepper, mode
        self._set_port(port_dofs, None)
        L_free = self.L[:, stepper.bc.free]
        self._static = factorize(stepper.bc.reduce(stepper.K), stepper.method)
        flexibility = L_free @ self._static.solve(L_free.T.toarray())
        self.matrix = np.diag(1.0 / np.diag(flexibility)) if mode == "static-diagonal" else \
            spring_from_flexibility(flexibility)
        self.force = np.zeros(self.n)

    def port_state(self) -> np.ndarray:
        """The port displacement the equivalent force refers to."""
        return self.values(self.stepper.u)

    def free_step(self, f_ext=None, state=None) -> tuple[np.ndarray, np.ndarray]:
        """The static solution under the held force; (f_eq, f_eq), N."""
        s = self.stepper
        f = self._port_load(self.force, f_ext)
        s.u = s.bc.expand(self._static.solve(f[s.bc.free]))
        s.v = np.zeros(s.n_dofs)
        s.a = np.zeros(s.n_dofs)
        s.steps += 1
        f_eq = self.force - self.matrix @ self.port_state()
        return f_eq, self.force - self.matrix @ self.port_state()

    def correct(self, port_force):
        self._force = self._checked(port_force)

    def pipeline_matrices(self):
        raise ModelError(f"pipelining needs the dynamic coupling, not {self.mode}")


class DamperOnlyProvider(MeanProvider):
    """The mean-force scheme's provider without the port's spring: the consumer sees the damper Z alone."""

    def _spring(self, spring):
        return None


class FlatRestConsumer(MeanConsumer):
    """Beside the spring, the rest of the equivalent force held flat over each interval (no trend; the
    scheme as the spring first had it, docs/design.md, "The rest's trend")."""

    def _trend(self, rest) -> np.ndarray:
        return np.zeros_like(rest)


class EndPipeline(Pipeline):
    """Pipelining the "end" scheme: f_eq0 is this interval's f_eq1 (the correction changes the port velocity
    by Z^-1 Delta, which cancels in lambda - Z v) and f_eq1 = f_spec + B1 Delta."""

    def next_interval(self, f_eq, f_spec, u_free, held, port_force) -> tuple:
        delta, u = self._delta(held, port_force, u_free)
        return np.asarray(f_eq[1], dtype=float).copy(), np.asarray(f_spec, dtype=float) + self.B1 @ delta, u


def provider_for(mode: str = "dynamic", scheme: str = "mean", spring: bool = True):
    """The provider class (a callable taking the stepper and the port DOFs) for a mode, a dynamic scheme,
    and for "mean" whether it offers its spring."""
    if mode not in MODES:
        raise ModelError(f"unknown coupling mode {mode!r}; known: {', '.join(MODES)}")
    if scheme not in SCHEMES:
        raise ModelError(f"unknown coupling scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    if mode != "dynamic":
        return partial(StaticProvider, mode=mode)
    if scheme == "end":
        return EndProvider
    return MeanProvider if spring else DamperOnlyProvider


def consumer_for(provider, trend: bool, M, C, K, h, port_dofs, drift_gain=None, **options) -> ConsumerPort:
    """The consumer that pairs with ``provider``, on the consumer's matrices; ``trend`` (mean scheme): the
    rest follows its trend (MeanConsumer) or stays flat (FlatRestConsumer)."""
    if provider.mode != "dynamic":
        return StaticConsumer(M, C, K, h, port_dofs, provider.matrix, provider.mode, **options)
    if provider.scheme == "end":
        return EndConsumer(M, C, K, h, port_dofs, provider.matrix, drift_gain=drift_gain, **options)
    cls = MeanConsumer if trend else FlatRestConsumer
    spring = provider.spring
    return cls(M, C, K, h, port_dofs, provider.matrix, spring=spring,
               H=provider.stepper.dt if spring is not None else None, **options)


def pipeline_for(provider) -> Pipeline:
    """The pipelining data of ``provider``'s scheme (its B1 and D: one solve of n columns)."""
    B1, D = provider.pipeline_matrices()
    return EndPipeline(B1, D) if provider.scheme == "end" else Pipeline(B1, D)
