"""Test harnesses on a CoupledBody, without FMI: the monolithic reference (parent outside the region and
the child in one system) and the two-level driver (parent and child coupled through a Norton port, any
scheme or mode), with the loads they apply. The tests and benchmarks compare the co-simulation with them."""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from models.coupled import CoupledBody, System
from models.errors import LoadError, ModelError
from models.fe import Dirichlet
from models.newmark import Newmark
from reference.schemes import StaticProvider, consumer_for, pipeline_for, provider_for


def _with_fixed(system: System, extra_dofs) -> Dirichlet:
    extra = np.atleast_1d(np.asarray(extra_dofs, dtype=np.int64))
    return Dirichlet(system.bc.n_dofs, np.concatenate([system.bc.fixed, extra]))


def _residual(stepper: Newmark, dof: int) -> float:
    """(M a + C v + K u) at ``dof``: the force needed there, N."""
    return float(sum((A[[dof]] @ x)[0] for A, x in ((stepper.M, stepper.a), (stepper.C, stepper.v),
                                                      (stepper.K, stepper.u))))


@dataclass
class Load:
    """What is done to the child's surface node ``node`` along ``component``.

    Either a prescribed displacement ``displacement(t)`` (m) or a force ``force(t)`` (N).
    """

    node: int
    component: int = 2
    displacement: object = None
    force: object = None

    def __post_init__(self):
        if (self.displacement is None) == (self.force is None):
            raise LoadError("a load is either a prescribed displacement or a force, not both or neither")


def smooth_indentation(depth: float, frequency: float = 1.0):
    """Indentation u(t) = -depth (1 - cos 2 pi f t) / 2, m."""
    return lambda t: -depth * 0.5 * (1.0 - np.cos(2.0 * np.pi * frequency * t))


def half_sine_pulse(amplitude: float, duration: float):
    """Force pulse amplitude * sin(pi t / duration) for t < duration, then zero, N."""
    return lambda t: amplitude * np.sin(np.pi * t / duration) if t < duration else 0.0


class Record(dict):
    """Time series of a run, one array per key (time, load_u, load_f, energy, port_u_provider, ...)."""

    def finish(self):
        for k in list(self):
            self[k] = np.asarray(self[k])
        return self


class Monolithic:
    """The reference: parent outside the region plus the child's fine mesh, one system, one step."""

    def __init__(self, body: CoupledBody, dt: float, load: Load, method=None):
        self.body = body
        self.load = load
        self.dof = body.monolithic_dof(load.node, load.component)
        sys_ = body.monolithic
        bc = _with_fixed(sys_, self.dof) if load.displacement is not None else sys_.bc
        self.system = System(sys_.M, sys_.C, sys_.K, bc, rayleigh=sys_.rayleigh)
        self.stepper = self.system.stepper(dt, method)
        self._fixed_pos = np.searchsorted(bc.fixed, self.dof)

    def step(self):
        s, load = self.stepper, self.load
        t = s.time + s.dt
        f = np.zeros(s.n_dofs)
        u_fixed = None
        if load.displacement is not None:
            u_fixed = np.zeros(s.bc.fixed.size)
            u_fixed[self._fixed_pos] = load.displacement(t)
        else:
            f[self.dof] = load.force(t)
        s.step(f, u_fixed)
        self._f = f

    def load_force(self) -> float:
        """Force the load exerts on the body at the load DOF, N (the reaction for an indentation)."""
        s = self.stepper
        if self.load.force is not None:
            return float(self._f[self.dof])
        return _residual(s, self.dof)

    def energy(self) -> float:
        return sum(self.stepper.energy())

    def port_displacement(self) -> np.ndarray:
        return self.stepper.u[self.body.port_provider]

    def run(self, n_steps: int, every: int = 1) -> Record:
        rec = Record(time=[], load_u=[], load_f=[], energy=[])
        for i in range(1, n_steps + 1):
            self.step()
            if i % every == 0:
                rec["time"].append(self.stepper.time)
                rec["load_u"].append(self.stepper.u[self.dof])
                rec["load_f"].append(self.load_force())
                rec["energy"].append(self.energy())
        return rec.finish()


class TwoLevel:
    """Parent (provider, step H = m h) and child (consumer, step h) coupled through a Norton port.

    Args:
        body: the coupled body.
        h: child step, s; m: steps of the child per parent step.
        load: applied to the child.
        mode: "dynamic" (default), "static-diagonal" (the paper's) or "static-schur".
        drift_gain: the "end" scheme's interface drift correction (reference.schemes.EndConsumer); 0 switches
            it off.
        scheme: the dynamic coupling's "mean" (the default, the region port's) or "end" scheme.
        spring: the mean scheme's port spring (the parent's static stiffness at the port; docs/design.md,
            "The port's spring"); False: the damper alone (reference.schemes.DamperOnlyProvider).
        trend: beside the spring, the rest of the equivalent force follows the line of its change since the
            interval before (docs/design.md, "The rest's trend"); False: flat, as the spring first had it.
        pipelined: the consumer forms each interval's equivalent itself from what the provider
            published during the interval before (models.norton.Pipeline), as it will when the two run
            concurrently; the provider still steps and corrects, and ``pipeline_mismatch`` is the largest
            difference between what the consumer formed and what the provider's own steps give.
    """

    def __init__(self, body: CoupledBody, h: float, m: int, load: Load, mode="dynamic", method=None,
                 drift_gain: float | None = None, pipelined: bool = False, scheme: str = "mean",
                 spring: bool = True, trend: bool = True):
        if int(m) != m or m < 1:
            raise ModelError(f"the rate ratio m must be a positive integer, got {m!r}")
        self.body, self.h, self.m, self.load = body, h, int(m), load
        self.provider = provider_for(mode, scheme, spring)(body.provider.stepper(self.m * h, method),
                                                            body.port_provider)
        self.dof = body.consumer_dof(load.node, load.component)
        csys = body.consumer
        bc = _with_fixed(csys, self.dof) if load.displacement is not None else csys.bc
        self.consumer = consumer_for(self.provider, trend, csys.M, csys.C, csys.K, h, body.port_consumer, bc=bc,
                                     method=method, rayleigh=csys.rayleigh, drift_gain=drift_gain)
        self._fixed_pos = np.searchsorted(bc.fixed, self.dof)
        self.intervals = 0
        self.pipeline = pipeline_for(self.provider) if pipelined else None
        self.pipeline_mismatch = 0.0
        self._next = None  # pipelined: (f_eq0, f_eq1, provider port displacement) the consumer formed

    @property
    def time(self) -> float:
        return self.intervals * self.m * self.h

    def interval(self):
        """One coarse interval: provider free step, m consumer steps, port force back, correction."""
        P = self.provider
        if self._next is None:  # sequential, or the first pipelined interval
            u_port = P.stepper.u[P.port]  # before the free step: u(t_n)
            f_eq0, f_eq1 = P.free_step()
        else:  # the consumer formed this interval's data; the provider's own free step must agree with it
            u_start = P.stepper.u[P.port].copy()
            steps = P.free_step()
            f_eq0, f_eq1, u_port = self._next
            self.pipeline_mismatch = max(self.pipeline_mismatch, *(
                float(np.abs(a - b).max()) for a, b in zip(self._next, (*steps, u_start))))
        if self.pipeline is not None:  # what the provider publishes while the consumer steps
            held, u_free, f_spec = P.force.copy(), P.stepper.u[P.port].copy(), P.speculate()
        self.consumer.start_interval(f_eq0, f_eq1, self.m * self.h, u_port)
        t0 = self.time
        s = self.consumer.stepper
        for k in range(1, self.m + 1):
            f = np.zeros(s.n_dofs)
            u_fixed = None
            t = t0 + k * self.h
            if self.load.displacement is not None:
                u_fixed = np.zeros(s.bc.fixed.size)
                u_fixed[self._fixed_pos] = self.load.displacement(t)
            else:
                f[self.dof] = self.load.force(t)
            self._f = f
            self.consumer.step(k / self.m, f, u_fixed)
        port_force = self.consumer.port_force()
        P.correct(port_force)
        if self.pipeline is not None:
            self._next = self.pipeline.next_interval((f_eq0, f_eq1), f_spec, u_free, held, port_force)
        self.intervals += 1

    def load_force(self) -> float:
        s = self.consumer.stepper
        if self.load.force is not None:
            return float(self._f[self.dof])
        return _residual(s, self.dof)  # not a port DOF, so the port matrix does not enter this row

    def energy(self) -> float:
        """Total (kinetic + strain) energy of parent and child, J, at a coarse point."""
        return sum(self.provider.stepper.energy()) + sum(self.consumer.energy())

    def port_displacements(self) -> tuple[np.ndarray, np.ndarray]:
        """(provider side, consumer side) displacements of the port DOFs, m."""
        return (self.provider.stepper.u[self.body.port_provider],
                self.consumer.stepper.u[self.body.port_consumer])

    def run(self, n_intervals: int) -> Record:
        rec = Record(time=[], load_u=[], load_f=[], energy=[], drift=[])
        for _ in range(n_intervals):
            self.interval()
            up, uc = self.port_displacements()
            rec["time"].append(self.time)
            rec["load_u"].append(self.consumer.stepper.u[self.dof])
            rec["load_f"].append(self.load_force())
            rec["energy"].append(self.energy())
            rec["drift"].append(np.abs(up - uc).max())
        return rec.finish()


def static_solutions(body: CoupledBody, node: int, component: int = 2, force=None, displacement=None):
    """Static response to a force or a prescribed displacement at a child surface node, two ways.

    Returns (coupled, monolithic), both in the monolithic DOF numbering: the coupled one solves the
    child against the parent's static Schur complement at the port, then the parent under the port
    force; the monolithic one solves the joined system.
    """
    from models.fe import solve_static

    if (force is None) == (displacement is None):
        raise LoadError("give either a force or a displacement")
    psys, csys, msys = body.provider, body.consumer, body.monolithic
    provider = StaticProvider(psys.stepper(1.0), body.port_provider, "static-schur")
    S = provider.matrix
    n_c = csys.K.shape[0]
    L = sp.csr_matrix((np.ones(body.port_consumer.size), (body.port_consumer, np.arange(body.port_consumer.size))),
                      shape=(n_c, body.port_consumer.size))
    Kc = csys.K + L @ sp.csr_matrix(S) @ L.T
    dof_c, dof_m = body.consumer_dof(node, component), body.monolithic_dof(node, component)

    def solve(K, system, dof):
        f = np.zeros(K.shape[0])
        if force is not None:
            f[dof] = force
            return solve_static(K, f, system.bc)
        bc = _with_fixed(system, dof)
        u_fixed = np.zeros(bc.fixed.size)
        u_fixed[np.searchsorted(bc.fixed, dof)] = displacement
        return solve_static(K, f, bc, u_fixed=u_fixed)

    u_c = solve(Kc, csys, dof_c)
    port_force = S @ u_c[body.port_consumer]
    f_p = np.zeros(psys.K.shape[0])
    f_p[body.port_provider] = port_force
    u_p = solve_static(psys.K, f_p, psys.bc)
    coupled = np.concatenate([u_p, u_c[: 3 * body.n_interior]])
    return coupled, solve(msys.K, msys, dof_m)
