"""Average-acceleration Newmark time stepping with a prefactored effective matrix.

With gamma = 1/2, beta = 1/4 the scheme is unconditionally stable and, for linear undamped
systems, conserves E = 1/2 v^T M v + 1/2 u^T K u exactly. Each step solves, for the new
acceleration a on the free DOFs,

    M~ a = f - C v* - K u*,   M~ = M + gamma dt C + beta dt^2 K,
    u* = u + dt v + (1/2 - beta) dt^2 a_old,   v* = v + (1 - gamma) dt a_old,

then u = u* + beta dt^2 a, v = v* + gamma dt a. M~ is factored once, at construction.

With Rayleigh damping plus a small remainder, C = alpha_r M + beta_r K + R (R: a port's impedance on a
few DOFs), M follows from M~, C and K, and the residual needs one product with K instead of one with
C and one with K (written by hand; it is algebra on the scheme above):

    C v* + K u* = alpha' M~ v* + K w + (1 - alpha' gamma dt) R v*,
    alpha' = alpha_r / (1 + gamma dt alpha_r),  w = u* + (beta_r - alpha' (gamma dt beta_r + beta dt^2)) v*,

so a = M~^-1 (f - K w - (1 - alpha' gamma dt) R v*) - alpha' v*. On the child region the products
with C and K are each about a third of a step (memory-bound), so this saves about a fifth of it.

A spring on a few DOFs (a region port's, models.norton: the parent's static stiffness S at the port)
joins K as a dense block: M~ gets beta dt^2 S there, and the residual - S u* (- S (u* - alpha' beta dt^2 v*)
in the Rayleigh form, since alpha' M~ v* holds alpha' beta dt^2 S v*), so K's product, which the steppers
of one system share, stays the body's own.
"""

import math

import numpy as np
import scipy.sparse as sp

from models.errors import LoadError, ModelError
from models.fe.dirichlet import Dirichlet
from models.fe.solvers import factorize, symmetric_product

GAMMA, BETA = 0.5, 0.25


def scheme(dissipation: float = 0.0) -> tuple[float, float]:
    """(gamma, beta) of Newmark's family: average acceleration for ``dissipation`` 0, else gamma =
    1/2 + d, beta = (1 + d)^2 / 4, which damps the highest frequencies (amplification -(1 - d)/(1 + d)
    as omega dt grows, instead of -1) at the cost of first order in time. Average acceleration maps a
    body's heavily damped high modes to an amplification near -1: once excited (a hand-over, a cut)
    they alternate sign every step and hardly decay."""
    d = float(dissipation)
    if not 0.0 <= d < 0.5:
        raise ModelError(f"numerical dissipation must lie in [0, 0.5), got {dissipation}")
    return (GAMMA, BETA) if d == 0 else (0.5 + d, (1.0 + d) ** 2 / 4)


def effective_matrix(M, C, K, dt: float, gamma: float = GAMMA, beta: float = BETA) -> sp.csr_matrix:
    """M~ = M + gamma dt C + beta dt^2 K."""
    return (M + gamma * dt * C + beta * dt**2 * K).tocsr()


class Newmark:
    """Newmark stepper for M a + C v + K u = f.

    Args:
        M, C, K: (n, n) sparse mass (kg), damping (N s/m) and stiffness (N/m); C may be None.
        dt: step in s.
        bc: fixed DOFs; their displacement is prescribed per step (default zero).
        method: factorization name (see models.fe.solvers).
        rayleigh: (alpha_r, beta_r) when C = alpha_r M + beta_r K + R with R on few entries (a port's
            impedance): each step then takes the product with K only (see above).
        precision: "double" or "single" for the products each step repeats where they are dense
            (models.fe.solvers.PRECISIONS).
        parts: a dict shared by the steppers of one system (the same M, K and bc), which keeps what
            they build alike whatever their damping: K's product and M's factor (``k_product``,
            ``mass_factor``). A child region gets a stepper for each parent impedance it is handed;
            with its system's parts built beforehand, a switch into the region builds only the factor
            with that impedance and the damping's remainder.
        dissipation: d of ``scheme``; 0 (default) is average acceleration.
        factor: M~'s factorization on the free DOFs when the caller has it (models.outside: a parent less
            a region's elements, from the whole parent's factor); else it is factored here.
        spring: (dofs, S), a stiffness S (k x k, dense, symmetric) on the free DOFs ``dofs`` added to K (a
            region port's spring); K's product and the energy stay those of K alone.
    """

    def __init__(self, M, C, K, dt: float, bc: Dirichlet | None = None, method: str | None = None,
                 rayleigh=None, precision: str = "double", parts: dict | None = None, dissipation: float = 0.0,
                 factor=None, spring=None):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ModelError(f"time step must be a positive number of seconds, got {dt!r}")
        self.M = sp.csr_matrix(M)
        self.K = sp.csr_matrix(K)
        self.C = sp.csr_matrix(C) if C is not None else sp.csr_matrix(self.M.shape)
        n = self.M.shape[0]
        if self.K.shape != (n, n) or self.C.shape != (n, n):
            raise ModelError(f"M, C, K must have one shape, got {self.M.shape}, {self.C.shape}, {self.K.shape}")
        self.dt = float(dt)
        self.method = method
        self.gamma, self.beta = scheme(dissipation)  # the scheme, read by ports built on this stepper
        self.bc = bc or Dirichlet(n)
        self._spring = None if spring is None else self._spring_block(*spring)
        effective = effective_matrix(self.M, self.C, self.K, self.dt, self.gamma, self.beta)
        if self._spring is not None:
            dofs, S = self._spring
            rows, cols = np.repeat(dofs, dofs.size), np.tile(dofs, dofs.size)
            effective = (effective + sp.csr_matrix((self.beta * self.dt**2 * S.ravel(), (rows, cols)),
                                                   shape=effective.shape)).tocsr()
        self.effective = effective
        self.precision = precision
        n_free = self.bc.free.size
        if factor is not None and tuple(factor.shape) != (n_free, n_free):
            raise ModelError(f"the given factor is {factor.shape[0]} x {factor.shape[1]}, not the {n_free} free DOFs")
        self._factor = factorize(self.bc.reduce(effective), method, precision) if factor is None else factor
        self._effective_fc = effective[self.bc.free][:, self.bc.fixed]
        self._parts = {} if parts is None else parts
        self._K = k_product(self._parts, self.K, precision)  # x -> K x, every step
        self._M = None  # x -> M x, for the energy, made on first use
        self._mass_factor = None  # M's factor on the free DOFs, for initialize, made on first use
        self._rayleigh = self._rayleigh_form(rayleigh)
        self._C = symmetric_product(self.C, precision) if self._rayleigh is None else None  # x -> C x, if used
        self.u = np.zeros(n)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.steps = 0

    def _spring_block(self, dofs, S):
        dofs, S = np.asarray(dofs, dtype=np.int64), np.asarray(S, dtype=float)
        if dofs.ndim != 1 or S.shape != (dofs.size, dofs.size):
            raise ModelError(f"a spring block must be k x k on k DOFs, got {S.shape} on {dofs.shape}")
        if np.unique(dofs).size != dofs.size or np.isin(dofs, self.bc.fixed).any():
            raise ModelError("a spring block's DOFs must be distinct and free")
        return dofs, 0.5 * (S + S.T)

    def _spring_force(self, u, v=None, alpha=0.0):
        """S (u - alpha beta dt^2 v) on the spring's DOFs, (k,) or (k, columns), or None without a spring."""
        if self._spring is None:
            return None
        dofs, S = self._spring
        x = u[dofs] if v is None or not alpha else u[dofs] - alpha * self.beta * self.dt**2 * v[dofs]
        return S @ x

    def _rayleigh_form(self, rayleigh):
        """(alpha', coefficient of v* in w, (1 - alpha' gamma dt) R as (DOFs, dense block) or None), or
        None when C is not Rayleigh plus a remainder on few entries."""
        if rayleigh is None:
            return None
        alpha_r, beta_r = (float(x) for x in rayleigh)
        R = (self.C - alpha_r * self.M - beta_r * self.K).tocsr()
        scale = max(abs(self.C).max(), 1e-300) if self.C.nnz else 1.0
        R.data[np.abs(R.data) <= 1e-13 * scale] = 0.0  # the rounding of the subtraction
        R.eliminate_zeros()
        if R.nnz > 0.25 * max(self.K.nnz, 1):
            return None  # not worth it: the remainder is most of C
        gdt = self.gamma * self.dt
        alpha = alpha_r / (1.0 + gdt * alpha_r)
        w_coefficient = beta_r - alpha * (gdt * beta_r + self.beta * self.dt**2)
        block = None
        if R.nnz:
            dofs = np.unique(np.concatenate([R.indices, np.repeat(np.arange(R.shape[0]), np.diff(R.indptr))]))
            block = (dofs, (1.0 - alpha * gdt) * R[dofs][:, dofs].toarray())
        return alpha, w_coefficient, block

    @property
    def n_dofs(self) -> int:
        return self.M.shape[0]

    @property
    def time(self) -> float:
        return self.steps * self.dt

    def prepare(self) -> "Newmark":
        """Factor M now, for ``initialize`` (kept: a parent initializes its port's stepper at every region
        switch, and its first switch into a region then factors nothing)."""
        if self._mass_factor is None:
            self._mass_factor = mass_factor(self._parts, self.M, self.bc, self.method)
        return self

    @property
    def factor(self):
        """The effective matrix's factor on the free DOFs (``solve``), as the steps use it."""
        return self._factor

    def mass_factorization(self):
        """M's factor on the free DOFs (made now if it was not)."""
        return self.prepare()._mass_factor

    def initialize(self, u0=None, v0=None, f0=None):
        """Set u, v and the consistent acceleration M a = f0 - C v - K u (free DOFs)."""
        self.u = self._vector(u0, "initial displacement")
        self.v = self._vector(v0, "initial velocity")
        r = self._vector(f0, "initial load") - self.C @ self.v - self.K @ self.u
        if self._spring is not None:
            r[self._spring[0]] -= self._spring_force(self.u)
        free = self.bc.free
        self.prepare()
        self.a = np.zeros(self.n_dofs)
        self.a[free] = self._mass_factor.solve(r[free])
        self.steps = 0

    def step(self, f=None, u_fixed=None) -> np.ndarray:
        """Advance one step under load ``f`` (n,) at the step's end; returns the new displacement.

        ``u_fixed`` gives the fixed DOFs' displacement at the step's end (default zero).
        """
        f = self._vector(f, "load")
        u_pred, v_pred = self._predictors(self.u, self.v, self.a)
        target = self.bc.fixed_values(0.0 if u_fixed is None else u_fixed) if self.bc.fixed.size else None
        return self._advance(u_pred, v_pred, self._acceleration(u_pred, v_pred, f, target, self._K, self._C))

    def step_columns(self, U, V, A, F=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``step`` for k states at once, each a column of U, V, A (n, k) under the loads F (n, k; default
        none), the fixed DOFs held at zero: one solve with k right-hand sides instead of k solves (a
        pipelined port's B1 needs a step from each of its n unit states). Returns the new (U, V, A); the
        stepper's own state is untouched."""
        U, V, A = (np.asarray(x, dtype=float) for x in (U, V, A))
        F = np.zeros_like(U) if F is None else np.asarray(F, dtype=float)
        product = getattr(self._K, "__self__", None)  # a sparse matrix's own product takes the k columns
        K = (lambda X: product @ X) if product is not None else (
            lambda X: np.column_stack([self._K(x) for x in X.T]) if X.shape[1] else np.zeros_like(X))
        u_pred, v_pred = self._predictors(U, V, A)
        a = self._acceleration(u_pred, v_pred, F, 0.0, K, lambda X: self.C @ X)
        return u_pred + self.beta * self.dt**2 * a, v_pred + self.gamma * self.dt * a, a

    def _predictors(self, u, v, a):
        dt = self.dt
        return u + dt * v + (0.5 - self.beta) * dt**2 * a, v + (1 - self.gamma) * dt * a

    def _acceleration(self, u_pred, v_pred, f, target, K, C) -> np.ndarray:
        """The acceleration at the step's end from the predictors, under the load ``f``, the fixed DOFs
        reaching ``target`` (unused when none are fixed). ``K``, ``C``: x -> K x, C x for the shape given
        (one state, or states as columns: step and step_columns share this)."""
        fixed, free = self.bc.fixed, self.bc.free
        if self._rayleigh is not None and not fixed.size:  # every DOF free (a child region): no indexing
            r, alpha = self._rayleigh_residual(u_pred, v_pred, f, K)
            a = self._factor.solve(r)
            a -= alpha * v_pred
            return a
        a = np.zeros_like(u_pred)
        if fixed.size:
            a[fixed] = (target - u_pred[fixed]) / (self.beta * self.dt**2)
        if self._rayleigh is None:
            r = f - C(v_pred) - K(u_pred)
            if self._spring is not None:
                r[self._spring[0]] -= self._spring_force(u_pred)
            rhs = r[free] - (self._effective_fc @ a[fixed] if fixed.size else 0.0)
            a[free] = self._factor.solve(rhs)
        else:
            r, alpha = self._rayleigh_residual(u_pred, v_pred, f, K)
            rhs = r[free] - (self._effective_fc @ (a[fixed] + alpha * v_pred[fixed]) if fixed.size else 0.0)
            a[free] = self._factor.solve(rhs) - alpha * v_pred[free]
        return a

    def _rayleigh_residual(self, u_pred, v_pred, f, K):
        """(f - K w - (1 - alpha' gamma dt) R v* - the spring's share, alpha'): the Rayleigh form's
        right-hand side (module docstring), with every DOF's rows."""
        alpha, w_coefficient, block = self._rayleigh
        r = f - K(u_pred + w_coefficient * v_pred)
        if block is not None:
            dofs, R = block
            r[dofs] -= R @ v_pred[dofs]
        if self._spring is not None:
            r[self._spring[0]] -= self._spring_force(u_pred, v_pred, alpha)
        return r, alpha

    def _advance(self, u_pred, v_pred, a):
        self.u = u_pred + self.beta * self.dt**2 * a
        self.v = v_pred + self.gamma * self.dt * a
        self.a = a
        self.steps += 1
        return self.u

    def energy(self) -> tuple[float, float]:
        """(kinetic, strain) energy in J."""
        if self._M is None:
            self._M = symmetric_product(self.M)
            self._K_energy = self._K if self.precision == "double" else symmetric_product(self.K)
        return 0.5 * self.v @ self._M(self.v), 0.5 * self.u @ self._K_energy(self.u)

    def _vector(self, x, what) -> np.ndarray:
        if x is None:
            return np.zeros(self.n_dofs)
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_dofs,):
            raise LoadError(f"{what} must have shape ({self.n_dofs},), got {x.shape}")
        if not math.isfinite(x @ x) and not np.all(np.isfinite(x)):  # the product: a check per step at 1/5 the cost
            raise LoadError(f"{what} contains NaN or Inf (first at DOF {np.flatnonzero(~np.isfinite(x))[0]})")
        return x


def k_product(parts: dict, K, precision="double"):
    """x -> K x in ``precision``, kept in ``parts`` (Newmark's argument: one dict per system)."""
    key = ("K product", precision)
    if key not in parts:
        parts[key] = symmetric_product(K, precision)
    return parts[key]


def mass_factor(parts: dict, M, bc: Dirichlet, method=None):
    """M's factor on the free DOFs of ``bc``, kept in ``parts`` (one dict per system)."""
    key = ("mass factor", method)
    if key not in parts:
        parts[key] = factorize(bc.reduce(M), method)
    return parts[key]
