"""The provider's side of a Norton port: the free step, the equivalent it offers and the correction with the
consumer's force, one class per scheme (MeanProvider: the region port's; EndProvider: the tool port's), and
the pipelining data a mean-force provider gives an overlapped consumer (Pipeline). The method:
models/norton/__init__.py."""

import math

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.fe.solvers import factorize
from models.linalg import FactoredInterpolation, TransposedInterpolation, inverse, inverse3
from models.newmark import Newmark
from models.norton.parts import check_port, spring_from_flexibility


class ProviderPort:
    """What both schemes' provider sides share: the port on a Newmark body, its impedance, the force it
    holds and the correction a change of that force makes. A scheme's class adds the free step it offers
    from (``free_step``), what its correction changes and its pipelining data.

    Args:
        stepper: the provider's stepper, step H.
        port_dofs: (n,) indices of the port DOFs in the stepper's DOF vector, or
        interpolation: L itself, (n, n_dofs), when the port is a point between nodes (port velocity
            L v, port force entering as L^T lambda); its entries on fixed DOFs are ignored. Sparse, or a
            FactoredInterpolation (then ``response`` and ``gram`` must be given).
        response, gram: M~^-1 L^T on the stepper's free DOFs, (n_free, n), and L M~^-1 L^T, (n, n), when the
            caller has them (both or neither).

    Attributes:
        matrix: the impedance Z, N s/m, (n, n).
        spring: the port's spring S (MeanProvider), or None.
        force: the last port force on the provider (n,), N. Setting it re-anchors the port: the stepper's
            acceleration is taken to hold that force (as ``Newmark.initialize`` with it makes it).
    """

    scheme = ""
    mode = "dynamic"  # the reference package's static providers say otherwise
    spring = None

    def __init__(self, stepper: Newmark, port_dofs=None, interpolation=None, response=None, gram=None):
        self.stepper = stepper
        self._set_port(port_dofs, interpolation)
        if response is not None:
            self._response = np.asarray(response)  # M~^-1 L^T on the free DOFs, as the caller solved it
            self.matrix = self._impedance(gram)
        else:
            L_free = self.L[:, stepper.bc.free]
            self._response = stepper.factor.solve(L_free.T.toarray())
            self.matrix = self._impedance(L_free @ self._response)
        self.force = np.zeros(self.n)

    def _set_port(self, port_dofs, interpolation):
        stepper = self.stepper
        if interpolation is None:
            self.port = check_port(stepper, port_dofs)
            n = self.port.size
            self.L = sp.csr_matrix((np.ones(n), (np.arange(n), self.port)), shape=(n, stepper.n_dofs))
        else:
            self.port = None
            self.L = interpolation if isinstance(interpolation, FactoredInterpolation) else sp.csr_matrix(interpolation)
            if self.L.shape[1] != stepper.n_dofs or not self.L.shape[0]:
                raise ModelError(f"port interpolation must be (n, {stepper.n_dofs}), got {self.L.shape}")
        self._LT = self.L.T if isinstance(self.L, FactoredInterpolation) else self.L.T.tocsr()  # once, not per step

    def move(self, interpolation: FactoredInterpolation, response, gram):
        """The same port at another point of the same stepper (a sliding tool): L, M~^-1 L^T and
        L M~^-1 L^T replaced, the force kept; what the constructor checked still holds."""
        self.L, self._LT, self._response = interpolation, interpolation.T, response
        self.matrix = self._impedance(gram)

    def _impedance(self, gram) -> np.ndarray:
        """Z = (gamma H L M~^-1 L^T)^-1 from the gram L M~^-1 L^T, made exactly symmetric. A 3 x 3 (a
        sliding tool's, every step) on Python floats, as numpy would compute it entry by entry."""
        c, gram = self.stepper.gamma * self.stepper.dt, np.asarray(gram)
        if gram.shape == (3, 3):
            (a, b, d), (e, f, g), (h, i, j) = gram.tolist()
            rows = inverse3([[c * a, c * b, c * d], [c * e, c * f, c * g], [c * h, c * i, c * j]])
            if rows is not None:  # else numpy's error for a singular matrix, below
                (z00, z01, z02), (z10, z11, z12), (z20, z21, z22) = rows
                s01, s02, s12 = 0.5 * (z01 + z10), 0.5 * (z02 + z20), 0.5 * (z12 + z21)
                return np.array([[z00, s01, s02], [s01, z11, s12], [s02, s12, z22]])  # 0.5 (z + z) = z
        Z = inverse(c * gram)
        return 0.5 * (Z + Z.T)

    @property
    def n(self) -> int:
        return self.L.shape[0]

    @property
    def force(self) -> np.ndarray:
        return self._force

    @force.setter
    def force(self, value):
        self._force = np.array(value, dtype=float)

    def values(self, x) -> np.ndarray:
        """Port values L x of a DOF vector x."""
        return self.L @ x

    def port_state(self) -> np.ndarray:
        """The port quantity the equivalent force refers to: the velocity."""
        return self.values(self.stepper.v)

    def saved(self) -> dict:
        """The port's own state, copied, for ``restore``."""
        return dict(force=self._force.copy())

    def restore(self, saved: dict):
        """Back to ``saved``, the stepper's state already restored."""
        self._force = np.copy(saved["force"])

    def _port_load(self, force, f_ext=None) -> np.ndarray:
        """The stepper's load vector: ``f_ext`` plus L^T ``force``."""
        f = np.zeros(self.stepper.n_dofs) if f_ext is None else np.array(f_ext, dtype=float)
        if isinstance(self._LT, TransposedInterpolation):
            self._LT.add_to(f, force)
        else:
            f += self._LT @ force
        return f

    def values_of_response(self) -> np.ndarray:
        """L M~^-1 L^T, (n, n)."""
        s = self.stepper
        if s.bc.fixed.size:
            full = np.zeros((s.n_dofs, self.n))
            full[s.bc.free] = self._response
            return self.L @ full
        return self.L @ self._response

    def _correction(self, change) -> np.ndarray:
        """The acceleration change of every DOF from a change of the end load at the port: M~^-1 L^T change."""
        s = self.stepper
        if s.bc.fixed.size:
            da = np.zeros(s.n_dofs)
            da[s.bc.free] = self._response @ change
            return da
        return self._response @ change

    def _checked(self, port_force) -> np.ndarray:
        """The consumer's port force as a copy (callers pass views of their input buffers), checked."""
        port_force = np.array(port_force, dtype=float)
        if port_force.shape != (self.n,):
            raise ModelError(f"port force must have {self.n} components, got shape {port_force.shape}")
        if not math.isfinite(port_force @ port_force) and not np.all(np.isfinite(port_force)):  # the product: cheaper
            raise ModelError(f"port force is not finite after {self.stepper.steps} provider steps: "
                             f"the {self.mode} coupling diverged")
        return port_force

    def _move_by(self, da):
        """The stepper's state corrected by the acceleration change ``da`` (Newmark's predictors)."""
        s = self.stepper
        s.u = s.u + s.beta * s.dt**2 * da
        s.v = s.v + s.gamma * s.dt * da
        s.a = s.a + da

    def _unit_states(self):
        """(U, V, A): the n correction states of a unit change of the end load at each port DOF."""
        s = self.stepper
        A = np.zeros((s.n_dofs, self.n))
        A[s.bc.free] = self._response
        return s.beta * s.dt**2 * A, s.gamma * s.dt * A, A


class EndProvider(ProviderPort):
    """The "end" scheme's provider (the tool port's): a free step with lambda_n held, f_eq0 = lambda_n -
    Z v(t_n), f_eq1 = lambda_n - Z v_free; the correction is the step it would have taken under the
    consumer's lambda at the interval's end."""

    scheme = "end"

    def free_step(self, f_ext=None, state=None) -> tuple[np.ndarray, np.ndarray]:
        """Step over [t_n, t_n + H] with the last port force held; returns (f_eq0, f_eq1), N. ``state``: the
        port velocity at t_n (``port_state()``), when the caller has it."""
        f_eq0 = self.force - self.matrix @ (self.port_state() if state is None else state)
        self.stepper.step(self._port_load(self.force, f_ext))
        return f_eq0, self.force - self.matrix @ self.port_state()

    def correct(self, port_force):
        """Take the consumer's port force lambda (n,) at the interval's end."""
        port_force = self._checked(port_force)
        self._move_by(self._correction(port_force - self._force))
        self._force = port_force

    def speculate(self, f_ext=None) -> np.ndarray:
        """The next interval's f_eq1 as if the port force did not change: a free step from the current
        state with the held force. The stepper's state is kept."""
        s = self.stepper
        saved = (s.u, s.v, s.a, s.steps)
        try:
            s.step(self._port_load(self.force, f_ext))
            return self.force - self.matrix @ self.values(s.v)
        finally:
            s.u, s.v, s.a, s.steps = saved

    def pipeline_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(B1, D) as ``MeanProvider.pipeline_matrices``: G's columns are the port velocities at the end of a
        free step from each unit correction state, that increment held as the load; D = beta H^2 L M~^-1 L^T."""
        s, n = self.stepper, self.n
        U, V, A = self._unit_states()
        loads = np.column_stack([self._port_load(e) for e in np.eye(n)]) if n else np.zeros((s.n_dofs, 0))
        G = self.values(s.step_columns(U, V, A, loads)[1])
        return np.eye(n) - self.matrix @ G, s.beta * s.dt**2 * self.values_of_response()


class MeanProvider(ProviderPort):
    """The "mean" scheme's provider (the region port's): the step's mean port load is the force it holds,
    F = Lambda_held - Z v_free, offered as the line (F - s / 2, F + s / 2) with s the change of F since the
    interval before; the correction makes the step's mean port load the consumer's mean force. It also offers
    the port's spring S, its static stiffness at the port.

    ``spring``: None computes S from a factor of K (one more factorization and n solves); an array gives it
    (a caller that has K's factor elsewhere, models.outside). ``force`` here is the interval's mean Lambda;
    setting it also forgets the slope (the next line has none)."""

    scheme = "mean"

    def __init__(self, stepper: Newmark, port_dofs=None, interpolation=None, response=None, gram=None, spring=None):
        if (stepper.gamma, stepper.beta) != (0.5, 0.25):
            raise ModelError("the mean-force scheme needs the provider's average-acceleration step (the "
                             f"trapezoidal rule), not gamma = {stepper.gamma}, beta = {stepper.beta}")
        super().__init__(stepper, port_dofs, interpolation, response, gram)
        self.spring = self._spring(spring)
        self._columns = None  # pipelining: one step's accelerations from each unit correction (pipeline_matrices)
        self._spec = None  # the speculative step kept (speculate(keep=True)), for the next free step

    def _spring(self, spring) -> np.ndarray | None:
        if spring is None:
            stepper = self.stepper
            L_free = self.L[:, stepper.bc.free]
            statics = factorize(stepper.bc.reduce(stepper.K), stepper.method)  # not kept: steps use M~'s factor
            return spring_from_flexibility(L_free @ statics.solve(L_free.T.toarray()))
        S = np.asarray(spring, dtype=float)
        if S.shape != (self.n, self.n) or not np.all(np.isfinite(S)):
            raise ModelError(f"the port spring must be a finite {self.n} x {self.n} matrix, got shape {S.shape}")
        return 0.5 * (S + S.T)

    @ProviderPort.force.setter
    def force(self, value):
        self._force = np.array(value, dtype=float)
        self._end = self._force.copy()  # the port load the stepper's acceleration holds
        self._F_prev = None  # the last interval's F, for the slope

    def free_step(self, f_ext=None, state=None) -> tuple[np.ndarray, np.ndarray]:
        """The free step: the held mean force Lambda as the step's mean port load (the end load 2 Lambda -
        the load the acceleration holds), F = Lambda - Z v_free, and the line (F - s / 2, F + s / 2) with s
        the change of F since the interval before; returns that line's ends (f_eq0, f_eq1), N. ``state`` is
        not used (the "end" scheme's)."""
        F = self._kept_step() if f_ext is None else None
        if F is None:
            F = self._mean_step(f_ext)
        slope = np.zeros(self.n) if self._F_prev is None else F - self._F_prev
        self._F_prev = F
        return F - 0.5 * slope, F + 0.5 * slope

    def _mean_step(self, f_ext=None) -> np.ndarray:
        """One step holding the mean force; F = Lambda - Z (port displacement change) / H. Leaves in
        ``_end`` the end load the step used."""
        s = self.stepper
        before = self.values(s.u)
        self._end = 2.0 * self._force - self._end
        s.step(self._port_load(self._end, f_ext))
        return self._force - self.matrix @ ((self.values(s.u) - before) / s.dt)

    def _kept_step(self) -> np.ndarray | None:
        """The free step from the speculative one kept during the interval before, when the stepper is
        that step's start corrected by ``correct`` and nothing else: the step is linear in its start state
        and its end load does not depend on the correction, so it is the speculative step plus the kept
        columns' step (pipeline_matrices) times the correction, without a solve. F as ``_mean_step``'s;
        None when it does not apply (the step is then taken)."""
        spec, self._spec = self._spec, None
        s = self.stepper
        if spec is None or "corrected" not in spec or any(
                x is not y for x, y in zip(spec["corrected"], (s.u, s.v, s.a))):
            return None
        before = self.values(s.u)
        (u, v, a), change = spec["state"], spec["change"]
        # the kept columns' step from a correction da (= the response times the change, as ``correct`` made
        # it) is, by Newmark's predictors, u: (gamma + 1/2) dt^2 da + beta dt^2 a1, v: dt da + gamma dt a1,
        # a: a1 = the columns' accelerations times the change: one product of the parent's size, not three
        da = spec.get("da")
        if da is None:
            da = self._correction(change)
        a1 = self._columns @ change
        dt = s.dt
        s.u = u + (s.gamma + 0.5) * dt**2 * da + s.beta * dt**2 * a1
        s.v = v + dt * da + s.gamma * dt * a1
        s.a = a + a1
        s.steps += 1
        self._end = spec["end"]
        return self._force - self.matrix @ ((self.values(s.u) - before) / s.dt)

    def correct(self, port_force):
        """Take the consumer's mean port force Lambda (n,) over [t_n, t_n + H]: the step's mean port load
        becomes it, so its end load moves by twice the change."""
        port_force = self._checked(port_force)
        s = self.stepper
        change = 2.0 * (port_force - self._force)
        da = self._correction(change)
        spec = self._spec
        kept = spec is not None and "base" in spec and all(x is y for x, y in zip(spec["base"], (s.u, s.v, s.a)))
        self._move_by(da)
        self._end = self._end + change
        if kept:  # the speculative step's start, corrected: the next free step can be formed from it
            spec["corrected"], spec["change"], spec["da"] = (s.u, s.v, s.a), change, da
        else:
            self._spec = None
        self._force = port_force

    def saved(self) -> dict:
        """The port's own state (the force, the load the acceleration holds, the last F and the speculative
        step kept), copied, for ``restore``."""
        return dict(force=self._force.copy(), end=self._end.copy(),
                    F_prev=None if self._F_prev is None else self._F_prev.copy(), spec=self._saved_spec())

    def restore(self, saved: dict):
        """Back to ``saved``, the stepper's state already restored (a kept speculative step is tied to it)."""
        self._force, self._end = np.copy(saved["force"]), np.copy(saved["end"])
        self._F_prev = None if saved["F_prev"] is None else np.copy(saved["F_prev"])
        spec = saved.get("spec")
        self._spec = None
        if spec is not None:
            s = self.stepper
            self._spec = dict(state=tuple(np.copy(x) for x in spec["state"]), end=np.copy(spec["end"]),
                              **{spec["at"]: (s.u, s.v, s.a)})
            if spec["change"] is not None:
                self._spec["change"] = np.copy(spec["change"])
            if spec.get("da") is not None:
                self._spec["da"] = np.copy(spec["da"])

    def _saved_spec(self) -> dict | None:
        """The kept speculative step, copied, with which of its states the stepper is now in ("base": its
        start; "corrected": its start corrected), or None when it is in neither (the step no longer applies)."""
        spec, s = self._spec, self.stepper
        if spec is None:
            return None
        now = (s.u, s.v, s.a)
        at = next((k for k in ("corrected", "base") if k in spec and all(x is y for x, y in zip(spec[k], now))),
                  None)
        if at is None:
            return None
        return dict(state=tuple(np.copy(x) for x in spec["state"]), end=np.copy(spec["end"]), at=at,
                    change=np.copy(spec["change"]) if "change" in spec else None,
                    da=np.copy(spec["da"]) if "da" in spec else None)

    # --- pipelining (docs/design.md, "Pipelining a Norton port") --------------------------------------
    def pipeline_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(B1, D), n x n each, for a consumer that forms the next interval's equivalent itself.

        With Delta the consumer's port force at the coarse point minus the one the provider holds, the
        next interval's F is ``speculate()``'s + B1 Delta, and the provider's port displacement at the
        coarse point its free one + D Delta. B1 = I - Z G, where column i of G is the mean port velocity
        (the displacement change over H) of a free step taken from the correction state of a unit increment
        of port force i (Delta a = 2 M~^-1 L^T e_i, Delta v = gamma H Delta a, Delta u = beta H^2 Delta a),
        with no load (its end load does not change, since the acceleration already holds the increment
        twice and the mean holds it once); D = 2 beta H^2 L M~^-1 L^T. One solve with n right-hand sides,
        constant while Z and H are; the stepper's state is kept."""
        s, n = self.stepper, self.n
        U, V, A = self._unit_states()
        U1, _, self._columns = s.step_columns(U, V, A)  # of a unit change of the end load: for _kept_step
        G = 2.0 * (self.values(U1) - self.values(U)) / s.dt
        return np.eye(n) - self.matrix @ G, 2.0 * s.beta * s.dt**2 * self.values_of_response()

    def speculate(self, f_ext=None, keep=False) -> np.ndarray:
        """The next interval's F as if the port force did not change: a free step from the current state
        (the free state of the interval just offered, not yet corrected) with the held force. The
        stepper's state is kept. ``f_ext``: the next interval's load on the provider. ``keep`` (after
        pipeline_matrices): the step is kept, and the next free step, after the correction, is formed from
        it without a solve (``_kept_step``): pipelining then costs one solve per interval, as the step
        alone does."""
        s = self.stepper
        saved = (s.u, s.v, s.a, s.steps, self._end)
        try:
            F = self._mean_step(f_ext)
            if keep and f_ext is None and self._columns is not None:
                self._spec = dict(base=saved[:3], state=(s.u, s.v, s.a), end=self._end)
            return F
        finally:
            s.u, s.v, s.a, s.steps, self._end = saved


class Pipeline:
    """What a consumer needs to form a mean-force provider's next equivalent itself, so that it does not
    wait at a coarse point (docs/design.md, "Pipelining a Norton port"): B1 and D of ``MeanProvider.
    pipeline_matrices`` (kept while Z and H are), and per interval what the provider published during the
    one before: its equivalent forces, the speculative one, its free port displacement at the interval's
    end and the port force it holds."""

    def __init__(self, B1, D):
        self.B1, self.D = np.asarray(B1, dtype=float), np.asarray(D, dtype=float)

    def next_interval(self, f_eq, f_spec, u_free, held, port_force) -> tuple:
        """(f_eq0, f_eq1, provider port displacement at its start) of the next interval, from this one's
        ``f_eq`` = (f_eq0, f_eq1), the provider's speculative ``f_spec`` (``speculate``), its free port
        displacement ``u_free`` at this interval's end, the force it ``held`` over this interval and the
        consumer's new ``port_force``; affine in Delta = port_force - held: F = f_spec + B1 Delta and the
        line through it with the slope F - F_this, F_this = (f_eq0 + f_eq1) / 2."""
        delta, u = self._delta(held, port_force, u_free)
        f_eq0, f_eq1 = (np.asarray(x, dtype=float) for x in f_eq)
        F = np.asarray(f_spec, dtype=float) + self.B1 @ delta
        slope = F - 0.5 * (f_eq0 + f_eq1)
        return F - 0.5 * slope, F + 0.5 * slope, u

    def _delta(self, held, port_force, u_free):
        """(Delta, the provider's corrected port displacement u_free + D Delta)."""
        delta = np.asarray(port_force, dtype=float) - np.asarray(held, dtype=float)
        return delta, np.asarray(u_free, dtype=float) + self.D @ delta
