"""The Norton port: a slow provider (step H) seen by a fast consumer (step h = H / m).

Written by hand: this is the project's coupling scheme (DESIGN.md section 4). The port joins n DOFs of
the provider (selected by L) to n DOFs of the consumer. lambda is the force the consumer exerts on the
provider at the port; the provider exerts -lambda on the consumer.

Dynamic mode (the default), per coarse interval [t_n, t_n + H]:

- provider: Z = (gamma H L M~^-1 L^T)^-1 (N s/m). It takes a free Newmark step with lambda_n held,
  giving v_free, and offers f_eq0 = lambda_n - Z v(t_n), f_eq1 = lambda_n - Z v_free;
- consumer: at each substep, force on its port -(f_eq(theta) + Z v_port), f_eq linear in
  theta = (t - t_n) / H; Z sits in its damping matrix (implicit, factored once); at t_n + H it
  returns lambda = f_eq1 + Z v_port;
- provider: corrects its free state by M~^-1 L^T (lambda - lambda_n), which is exactly the step it
  would have taken under lambda, so the port velocities agree at every coarse point.

Velocity continuity at coarse points leaves the port displacements of the two sides free to creep
apart (trapezoidal rule over H on one side, over h on the other). Measured on the paper's body, the
gap does not grow without bound but locks in: after an undamped pulse at m = 10 it stays at 2% of the
peak response once the motion has died out. The consumer therefore closes it: knowing the provider's
port displacement u_P(t_n) (the port's ``u`` output), it adds to f_eq the bias g Z (u_c - u_P) / H,
a velocity target that closes the gap in about H / g. The bias reaches the provider through lambda,
so action equals reaction. At m = 1 the gap is zero and the scheme stays exact. The bias is an explicit
spring between the two sides, so the gain is bounded: g = 1 made the undamped paper body grow after
about 3000 intervals at m = 3, while g = 0.3 and 0.5 stayed bounded over 10^4 intervals for m = 2..20
(tests/benchmarks/bench_coupling.py); DRIFT_GAIN = 0.3 keeps a margin.

Static comparison modes (Astley & Hayward 1998, and its exact version): the provider is quasi-static
and offers a static stiffness S instead of Z: one value per port DOF, S_ii = F_i / u_i with the rest of
the parent free (the paper's), or the full Schur complement (L K*^-1 L^T)^-1. Over each interval it
solves K* u = L^T lambda_n and offers the constant f_eq = lambda_n - S u_port; the consumer feels a
spring S plus -f_eq and returns lambda = f_eq + S u_port. With the full Schur complement f_eq is zero
and the consumer sees the exact static condensation of the parent.
"""

import math

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.fe.solvers import factorize
from models.newmark import Newmark

MODES = ("dynamic", "static-diagonal", "static-schur")
DRIFT_GAIN = 0.3


def inverse(A) -> np.ndarray:
    """A^-1 of a square matrix; a 3 x 3 (a tool port's Z, every step) by its cofactors, which costs a
    tenth of numpy's general inverse at that size."""
    A = np.asarray(A, dtype=float)
    if A.shape != (3, 3):
        return np.linalg.inv(A)
    rows = inverse3(A.tolist())
    return np.linalg.inv(A) if rows is None else np.array(rows)  # numpy's error for a singular matrix


def inverse3(rows) -> list | None:
    """The inverse of a 3 x 3 matrix given as rows of Python floats, as rows, by its cofactors; None when
    it is singular or not finite."""
    (a, b, c), (d, e, f), (g, h, i) = rows
    co = (e * i - f * h, f * g - d * i, d * h - e * g)
    det = a * co[0] + b * co[1] + c * co[2]
    if not det or not math.isfinite(det):
        return None
    return [[co[0] / det, (c * h - b * i) / det, (b * f - c * e) / det],
            [co[1] / det, (a * i - c * g) / det, (c * d - a * f) / det],
            [co[2] / det, (b * g - a * h) / det, (a * e - b * d) / det]]


class FactoredInterpolation:
    """L = S^T P for a small dense S (k, n) and a sparse P (k, n_dofs): a point on a face is a few
    weights (S) on its nodes' rows (P), which change every step while the face's rows do not. P is kept
    as its nonzero columns, dense, and L = S^T P on those columns is formed per point (once per
    step for a sliding tool, which applies it five times): a sparse product's own overhead was most
    of that cost."""

    def __init__(self, S, P):
        P = sp.csr_matrix(P)
        self.S = S
        self.columns = np.unique(P.indices)
        self.block = P[:, self.columns].toarray()  # (k, len(columns))
        self.shape = (S.shape[1], P.shape[1])

    def with_weights(self, S) -> "FactoredInterpolation":
        """The same rows P under other weights S (a copy sharing P)."""
        other = object.__new__(FactoredInterpolation)
        other.__dict__.update(self.__dict__, S=S, shape=(S.shape[1], self.shape[1]), _L=None)
        return other

    @property
    def dense(self) -> np.ndarray:
        """L on its nonzero columns, (k, len(columns)): S^T P, formed on first use."""
        if getattr(self, "_L", None) is None:
            self._L = self.S.T @ self.block
        return self._L

    def __matmul__(self, x):
        return self.dense @ x[self.columns]

    @property
    def T(self):
        return _Transposed(self)


class _Transposed:
    def __init__(self, factored):
        self.f = factored

    def __matmul__(self, y):
        out = np.zeros(self.f.shape[1])
        self.add_to(out, y)
        return out

    def add_to(self, out, y):
        """out += L^T y, in place (on L's columns only)."""
        out[self.f.columns] += y @ self.f.dense


def _check_port(stepper: Newmark, port_dofs) -> np.ndarray:
    port = np.asarray(port_dofs, dtype=np.int64)
    if port.ndim != 1 or not port.size:
        raise ModelError("a port needs at least one DOF")
    if len(np.unique(port)) != port.size:
        raise ModelError("a port lists a DOF twice")
    if np.isin(port, stepper.bc.fixed).any():
        raise ModelError(f"port DOF {port[np.isin(port, stepper.bc.fixed)][0]} is fixed; ports join free DOFs")
    return port


class ProviderPort:
    """Provider side of a Norton port on a Newmark body.

    Args:
        stepper: the provider's stepper, step H.
        port_dofs: (n,) indices of the port DOFs in the stepper's DOF vector, or
        interpolation: L itself, (n, n_dofs), when the port is a point between nodes (port velocity
            L v, port force entering as L^T lambda); its entries on fixed DOFs are ignored. Sparse, or a
            FactoredInterpolation (then ``response`` and ``gram`` must be given).
        mode: "dynamic" (impedance Z), "static-diagonal" or "static-schur" (stiffness S).
        response, gram: M~^-1 L^T on the stepper's free DOFs, (n_free, n), and L M~^-1 L^T, (n, n), when the
            caller has them (dynamic mode; both or neither).

    Attributes:
        matrix: Z (N s/m) in dynamic mode, S (N/m) in the static modes; (n, n).
        force: lambda, the last port force on the provider (n,), N.
    """

    def __init__(self, stepper: Newmark, port_dofs=None, mode: str = "dynamic", interpolation=None, response=None,
                 gram=None):
        if mode not in MODES:
            raise ModelError(f"unknown coupling mode {mode!r}; known: {', '.join(MODES)}")
        self.stepper = stepper
        self.mode = mode
        if interpolation is None:
            self.port = _check_port(stepper, port_dofs)
            n = self.port.size
            self.L = sp.csr_matrix((np.ones(n), (np.arange(n), self.port)), shape=(n, stepper.n_dofs))
        else:
            self.port = None
            self.L = interpolation if isinstance(interpolation, FactoredInterpolation) else sp.csr_matrix(interpolation)
            if self.L.shape[1] != stepper.n_dofs or not self.L.shape[0]:
                raise ModelError(f"port interpolation must be (n, {stepper.n_dofs}), got {self.L.shape}")
        if mode == "dynamic" and response is not None:
            self._response = np.asarray(response)  # M~^-1 L^T on the free DOFs, as the caller solved it
            self.matrix = self._impedance(gram)
        elif mode == "dynamic":
            L_free = self.L[:, stepper.bc.free]
            self._response = stepper._factor.solve(L_free.T.toarray())
            self.matrix = self._impedance(L_free @ self._response)
        else:
            L_free = self.L[:, stepper.bc.free]
            self._static = factorize(stepper.bc.reduce(stepper.K), stepper.method)
            flexibility = L_free @ self._static.solve(L_free.T.toarray())
            S = np.diag(1.0 / np.diag(flexibility)) if mode == "static-diagonal" else np.linalg.inv(flexibility)
            self.matrix = 0.5 * (S + S.T)
        self.force = np.zeros(self.n)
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

    def values(self, x) -> np.ndarray:
        """Port values L x of a DOF vector x."""
        return self.L @ x

    def port_state(self) -> np.ndarray:
        """The port quantity the equivalent force refers to: velocity (dynamic) or displacement (static)."""
        return self.values(self.stepper.v if self.mode == "dynamic" else self.stepper.u)

    def free_step(self, f_ext=None, state=None) -> tuple[np.ndarray, np.ndarray]:
        """Step over [t_n, t_n + H] with the last port force held; returns (f_eq0, f_eq1), N. ``state``: the
        port state at t_n (``port_state()``), when the caller has it."""
        f_eq0 = self.force - self.matrix @ (self.port_state() if state is None else state)
        f = self._port_load(self.force, f_ext)
        if self.mode == "dynamic":
            self.stepper.step(f)
        else:
            self._static_step(f)
            f_eq0 = self.force - self.matrix @ self.port_state()
        return f_eq0, self.force - self.matrix @ self.port_state()

    def _port_load(self, force, f_ext=None) -> np.ndarray:
        """The stepper's load vector: ``f_ext`` plus L^T ``force``."""
        f = np.zeros(self.stepper.n_dofs) if f_ext is None else np.array(f_ext, dtype=float)
        if isinstance(self._LT, _Transposed):
            self._LT.add_to(f, force)
        else:
            f += self._LT @ force
        return f

    # --- pipelining (docs/design.md, "Pipelining a Norton port") --------------------------------------
    def pipeline_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(B1, D), n x n each, for a consumer that forms the next interval's equivalent itself.

        With Delta the consumer's port force at t_(k+1) minus the one the provider holds, the next
        interval's f_eq1 is ``speculate()``'s f_eq1 + B1 Delta, and the provider's port displacement at
        t_(k+1) its free one + D Delta. B1 = I - Z G, where column i of G is the port velocity of a free
        step taken from the correction state of a unit increment of port force i (Delta a = M~^-1 L^T
        e_i, Delta v = gamma H Delta a, Delta u = beta H^2 Delta a), that increment held as the load;
        D = beta H^2 L M~^-1 L^T. n solves, constant while Z and H are; the stepper's state is kept."""
        if self.mode != "dynamic":
            raise ModelError(f"pipelining needs the dynamic coupling, not {self.mode}")
        s, n = self.stepper, self.n
        saved = (s.u, s.v, s.a, s.steps)
        free = s.bc.free
        G = np.empty((n, n))
        try:
            for i in range(n):
                e = np.zeros(n)
                e[i] = 1.0
                da = np.zeros(s.n_dofs)
                da[free] = self._response[:, i]
                s.u, s.v, s.a = s.beta * s.dt**2 * da, s.gamma * s.dt * da, da
                s.step(self._port_load(e))
                G[:, i] = self.values(s.v)
        finally:
            s.u, s.v, s.a, s.steps = saved
        gram = self.values_of_response()
        return np.eye(n) - self.matrix @ G, s.beta * s.dt**2 * gram

    def values_of_response(self) -> np.ndarray:
        """L M~^-1 L^T, (n, n)."""
        s = self.stepper
        if s.bc.fixed.size:
            full = np.zeros((s.n_dofs, self.n))
            full[s.bc.free] = self._response
            return self.L @ full
        return self.L @ self._response

    def speculate(self, f_ext=None) -> np.ndarray:
        """The next interval's f_eq1 as if the port force did not change: a free step from the current
        state (the free state of the interval just offered, not yet corrected) with the held force,
        whose port velocity v gives force - Z v. The stepper's state is kept. ``f_ext``: the next
        interval's load on the provider."""
        s = self.stepper
        saved = (s.u, s.v, s.a, s.steps)
        try:
            s.step(self._port_load(self.force, f_ext))
            return self.force - self.matrix @ self.values(s.v)
        finally:
            s.u, s.v, s.a, s.steps = saved

    def _static_step(self, f):
        s = self.stepper
        s.u = s.bc.expand(self._static.solve(f[s.bc.free]))
        s.v = np.zeros(s.n_dofs)
        s.a = np.zeros(s.n_dofs)
        s.steps += 1

    def correct(self, port_force):
        """Take the consumer's port force lambda (n,) at t_n + H."""
        port_force = np.array(port_force, dtype=float)  # a copy: callers pass views of their input buffers
        if port_force.shape != (self.n,):
            raise ModelError(f"port force must have {self.n} components, got shape {port_force.shape}")
        if not math.isfinite(port_force @ port_force) and not np.all(np.isfinite(port_force)):  # the product: cheaper
            raise ModelError(f"port force is not finite after {self.stepper.steps} provider steps: "
                             f"the {self.mode} coupling diverged")
        if self.mode == "dynamic":
            s = self.stepper
            if s.bc.fixed.size:
                da = np.zeros(s.n_dofs)
                da[s.bc.free] = self._response @ (port_force - self.force)
            else:
                da = self._response @ (port_force - self.force)
            s.u = s.u + s.beta * s.dt**2 * da
            s.v = s.v + s.gamma * s.dt * da
            s.a = s.a + da
        self.force = port_force


class Pipeline:
    """What a consumer needs to form the provider's next equivalent itself, so that it does not wait at a
    coarse point (docs/design.md, "Pipelining a Norton port"): B1 and D of ``ProviderPort.
    pipeline_matrices`` (kept while Z and H are), and per interval what the provider published during
    the one before: its f_eq1 (the next one's f_eq0), the speculative f_eq1, its free port displacement
    at the interval's end and the port force it holds."""

    def __init__(self, B1, D):
        self.B1, self.D = np.asarray(B1, dtype=float), np.asarray(D, dtype=float)

    def next_interval(self, f_eq1, f_eq1_spec, u_free, held, port_force) -> tuple:
        """(f_eq0, f_eq1, provider port displacement at its start) of the next interval, from this one's
        ``f_eq1``, the provider's speculative ``f_eq1_spec``, its free port displacement ``u_free`` at
        this interval's end, the force it ``held`` over this interval and the consumer's new
        ``port_force``: f_eq0 does not depend on the new force, f_eq1 and the displacement are affine in
        it (Delta = port_force - held)."""
        delta = np.asarray(port_force, dtype=float) - np.asarray(held, dtype=float)
        return (np.array(f_eq1, dtype=float), np.asarray(f_eq1_spec, dtype=float) + self.B1 @ delta,
                np.asarray(u_free, dtype=float) + self.D @ delta)


class ConsumerPort:
    """Consumer side: builds the consumer's stepper with the port matrix inside, applies f_eq(theta).

    Args:
        M, C, K: the consumer's matrices (C may be None).
        h: consumer step, s.
        port_dofs: (n,) consumer DOFs of the port, in the provider's port order.
        matrix: the provider's Z (dynamic) or S (static), (n, n).
        mode: as the provider's.
        bc, method, rayleigh, precision: passed to Newmark (C = alpha M + beta K before the port's matrix
            joins it).
        parts: Newmark's, for the consumer's system (dynamic mode: the matrix joins C, not K or M).
        drift_gain: g of the drift correction (dynamic mode only); 0 switches it off.
        dissipation: the consumer's Newmark scheme (models.newmark.scheme); 0 is average acceleration.
    """

    def __init__(self, M, C, K, h, port_dofs, matrix, mode="dynamic", bc=None, method=None, drift_gain=None,
                 rayleigh=None, precision="double", parts=None, dissipation=0.0):
        self.mode = mode
        self.drift_gain = (DRIFT_GAIN if drift_gain is None else float(drift_gain)) if mode == "dynamic" else 0.0
        self.matrix = np.asarray(matrix, dtype=float)
        n_dofs = M.shape[0]
        port = np.asarray(port_dofs, dtype=np.int64)
        if self.matrix.shape != (port.size, port.size):
            raise ModelError(f"port matrix must be {port.size} x {port.size}, got {self.matrix.shape}")
        L = sp.csr_matrix((np.ones(port.size), (port, np.arange(port.size))), shape=(n_dofs, port.size))
        added = L @ sp.csr_matrix(self.matrix) @ L.T
        C = sp.csr_matrix(C) if C is not None else sp.csr_matrix((n_dofs, n_dofs))
        self.own_K = sp.csr_matrix(K)
        if mode == "dynamic":
            C = C + added
        else:
            K = K + added
        self.stepper = Newmark(M, C, K, h, bc=bc, method=method, rayleigh=rayleigh, precision=precision,
                               parts=parts if mode == "dynamic" else None, dissipation=dissipation)
        self.port = _check_port(self.stepper, port)
        self.f_eq0 = self.f_eq1 = np.zeros(port.size)

    def start_interval(self, f_eq0, f_eq1, H=None, provider_displacement=None):
        """Receive the provider's equivalent forces for the coming coarse interval of length H.

        ``provider_displacement``: the provider's port displacement at the interval's start, for the
        drift correction (skipped when not given).
        """
        bias = 0.0
        if self.drift_gain and provider_displacement is not None:
            gap = self.stepper.u[self.port] - np.asarray(provider_displacement, dtype=float)
            bias = self.drift_gain * self.matrix @ gap / H
        self.f_eq0 = np.asarray(f_eq0, dtype=float) + bias
        self.f_eq1 = np.asarray(f_eq1, dtype=float) + bias

    def load(self, theta: float, f_ext=None) -> np.ndarray:
        """The consumer's load vector for a step ending at fraction ``theta``: f_ext - L^T f_eq(theta)."""
        f_eq = (1.0 - theta) * self.f_eq0 + theta * self.f_eq1
        if f_ext is None:  # the port's DOFs are distinct: a scatter, no read
            f = np.zeros(self.stepper.n_dofs)
            f[self.port] = -f_eq
            return f
        f = np.array(f_ext, dtype=float)
        f[self.port] -= f_eq
        return f

    def step(self, theta: float, f_ext=None, u_fixed=None) -> np.ndarray:
        """One consumer step ending at fraction ``theta`` of the coarse interval."""
        return self.stepper.step(self.load(theta, f_ext), u_fixed)

    def port_state(self, u=None, v=None) -> np.ndarray:
        """The port's velocity (dynamic) or displacement (static) of the stepper, or of the state ``u``, ``v``."""
        if self.mode == "dynamic":
            return (self.stepper.v if v is None else v)[self.port]
        return (self.stepper.u if u is None else u)[self.port]

    def energy(self, u=None, v=None) -> tuple[float, float]:
        """(kinetic, strain) energy of the consumer's own body, without the port's spring, J (of the state
        ``u``, ``v`` when given)."""
        s = self.stepper
        u, v = s.u if u is None else u, s.v if v is None else v
        return 0.5 * v @ (s.M @ v), 0.5 * u @ (self.own_K @ u)

    def port_force(self, theta: float = 1.0, state=None, f_eq=None) -> np.ndarray:
        """lambda = f_eq(theta) + matrix @ (port velocity or displacement), N; theta = 1 at the interval's end.
        ``state``: that port velocity or displacement (default the stepper's, ``port_state()``); ``f_eq``:
        (f_eq0, f_eq1) of the interval (default the current one's)."""
        f_eq0, f_eq1 = (self.f_eq0, self.f_eq1) if f_eq is None else f_eq
        return (1.0 - theta) * f_eq0 + theta * f_eq1 + self.matrix @ (self.port_state() if state is None else state)
