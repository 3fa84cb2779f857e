"""The Norton port: a slow provider (step H) seen by a fast consumer (step h = H / m).

Written by hand: this is the project's coupling scheme (DESIGN.md section 4). The port joins n DOFs of
the provider (selected by L) to n DOFs of the consumer. lambda is the force the consumer exerts on the
provider at the port; the provider exerts -lambda on the consumer.

Dynamic mode, two schemes. Both offer the consumer the provider as a damper Z = (gamma H L M~^-1 L^T)^-1
(N s/m) plus an equivalent force f_eq(theta), theta = (t - t_n) / H, over each coarse interval [t_n, t_n + H];
Z sits in the consumer's damping matrix (implicit, factored once). They differ in what crosses back.

"mean" (the region port's, REGION_SCHEME; docs/design.md, "The mean-force scheme"): the provider's
average-acceleration step is the trapezoidal rule, in which a load enters only through its mean over the
step, and its mean port velocity is affine in that mean: V = v_free + Z^-1 (Lambda - Lambda_held). So:

- provider: a free step with the last mean port force Lambda_held, mean free port velocity v_free (its port
  displacement change over H); F = Lambda_held - Z v_free; offers f_eq0 = F - s / 2, f_eq1 = F + s / 2
  with s = F - F_prev, the change since the interval before (zero after a reset);
- consumer: f_eq(theta) starts where the last interval's ended (the load its acceleration already holds),
  follows the line from f_eq0 to f_eq1 and has a bubble 6 theta (1 - theta) b that makes its mean over the
  consumer's steps exactly F; it returns Lambda = F + Z (u_port(t_n + H) - u_port(t_n)) / H, the mean of
  its port force over the interval;
- provider: corrects its free state so that its step's mean port load is Lambda. Its port displacement
  change is then H Z^-1 (Lambda - F) = the consumer's: the two sides' port displacements agree at every
  coarse point, with no drift to correct.

The port's energy balance over an interval is exactly -sum h |v_j - V|_Z^2 - sum h v_j . df_j (v_j the
consumer's step-mean port velocities, V their mean, df_j the profile's step means less F): dissipative
but for the last term, which the profile's shape makes and which is at most sum h |df_j|_{Z^-1}^2 / 4. The
consumer keeps the energy the port has dissipated so far (its reserve, at most ENERGY_CAP of its own
energy) and scales the profile's shape by the largest rho in [0, 1] whose worst case fits the reserve.
When none does (the bubble alone would not), the interval starts from a jump: the consumer sets its
acceleration to hold the line's start (one solve with its mass factor, no work done) and scales the line
alone to the reserve, down to a constant F. The coupled energy therefore never rises above an earlier
value by more than the reserve. (The identity is the trapezoidal rule's: exact for an average-
acceleration consumer; for one with a little numerical dissipation, as the fine unit's, the reserve is
still measured with it, and the guarantee is not proven.)

The region port's spring (docs/design.md, "The port's spring"): the provider also offers S = (L K*^-1 L^T)^-1,
its static stiffness at the port. The consumer then sees it as the spring S on its port displacement beside
the damper Z - H S / 2 (positive semidefinite: 2 Z / H is the Schur complement of K + 2 C / H + 4 M / H^2),
with the rest g = F - S u_port(t_n) as the profile's mean, and returns L = F + Z (u_port(t_n + H) -
u_port(t_n)) / H: the mean of what it felt plus the spring's end-point mean less its exact mean, which is
what the provider's trapezoid pairs with its end states. The damper alone hands back the exact mean, and the
provider's quasi-static response then comes out wrong by about H^2 lambda'' / 12 (an error in phase with a
slow press, 1.4-5 times the monolithic body's at H for m >= 5-20). The profile's line has the rest's change
since the interval before as its slope (docs/design.md, "The rest's trend"), not F's: F's change holds the
spring's, which the spring already follows. The energy identity holds with Z - H S / 2 in place of Z (both
sides count the spring's work alike), and so does the reserve, which pays for that line as for F's.

"end" (the tool port's, and the earlier region scheme; a Gravouil-Combescure-type coupling):

- provider: a free Newmark step with lambda_n held, giving v_free, and offers f_eq0 = lambda_n - Z v(t_n),
  f_eq1 = lambda_n - Z v_free; f_eq linear between them;
- consumer: at t_n + H returns lambda = f_eq1 + Z v_port;
- provider: corrects its free state by M~^-1 L^T (lambda - lambda_n), which is exactly the step it would
  have taken under lambda, so the port velocities agree at every coarse point.

Velocity continuity at coarse points leaves the port displacements of the two sides free to creep apart,
and the interface can make energy at large m (undamped, 2-3x after a pulse at m = 50-100;
results/benchmarks/coupling_large_m.md). The consumer closes the gap: knowing the provider's port
displacement u_P(t_n) (the port's ``u`` output), it adds to f_eq the bias g Z (u_c - u_P) / H, a velocity
target that closes the gap in about H / g. The bias reaches the provider through lambda, so action equals
reaction. The bias is an explicit spring between the two sides, so the gain is bounded: g = 1 made the
undamped paper body grow after about 3000 intervals at m = 3, while g = 0.3 and 0.5 stayed bounded over
10^4 intervals for m = 2..20 (tests/benchmarks/bench_coupling.py); DRIFT_GAIN = 0.3 keeps a margin.

Static comparison modes (Astley & Hayward 1998, and its exact version): the provider is quasi-static
and offers a static stiffness S instead of Z: one value per port DOF, S_ii = F_i / u_i with the rest of
the parent free (the paper's), or the full Schur complement (L K*^-1 L^T)^-1. Over each interval it
solves K* u = L^T lambda_n and offers the constant f_eq = lambda_n - S u_port; the consumer feels a
spring S plus -f_eq and returns lambda = f_eq + S u_port. With the full Schur complement f_eq is zero
and the consumer sees the exact static condensation of the parent.
"""

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.fe.solvers import factorize
from models.newmark import Newmark

MODES = ("dynamic", "static-diagonal", "static-schur")
SCHEMES = ("mean", "end")
REGION_SCHEME = "mean"  # the coarse-to-fine region port's scheme (the tool port keeps "end")
DRIFT_GAIN = 0.3  # the "end" scheme's drift correction
ENERGY_CAP = 0.01  # the "mean" consumer's reserve: at most this fraction of its own energy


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


def spring_from_flexibility(flexibility) -> np.ndarray:
    """S = (L K^-1 L^T)^-1 from the flexibility L K^-1 L^T, made exactly symmetric."""
    S = np.linalg.inv(np.asarray(flexibility, dtype=float))
    return 0.5 * (S + S.T)


def port_damper(Z, spring, H) -> np.ndarray:
    """The damper a consumer keeps beside the spring S: Z - H S / 2 (docs/design.md, "The port's spring").
    Positive semidefinite when S is the provider's static stiffness; a clear error when it is not (a spring
    stiffer than the provider's impedance allows), beyond rounding."""
    Z, S = np.asarray(Z, dtype=float), np.asarray(spring, dtype=float)
    if Z.shape != S.shape:
        raise ModelError(f"the port spring is {S.shape[0]} x {S.shape[1]}, its impedance {Z.shape[0]} x {Z.shape[1]}")
    if not (isinstance(H, (int, float)) and math.isfinite(H) and H > 0):
        raise ModelError(f"a port spring needs the provider's step H > 0, got {H!r}")
    damper = Z - 0.5 * H * S
    damper = 0.5 * (damper + damper.T)
    if Z.size:
        low, scale = np.linalg.eigvalsh(damper)[0], np.abs(np.linalg.eigvalsh(0.5 * (Z + Z.T))).max()
        if low < -1e-9 * scale:
            raise ModelError(f"the port spring is stiffer than the impedance allows at H = {H:g} s: Z - H S / 2 has "
                             f"the eigenvalue {low:.3g} N s/m (the spring must be the provider's static stiffness)")
    return damper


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
        scheme: the dynamic mode's "mean" or "end" scheme (module docstring); the static modes have one.
        response, gram: M~^-1 L^T on the stepper's free DOFs, (n_free, n), and L M~^-1 L^T, (n, n), when the
            caller has them (dynamic mode; both or neither).
        spring: the "mean" scheme's port spring S, the provider's static stiffness at the port (L K^-1 L^T)^-1
            (n, n), N/m: None computes it from a factor of K (one more factorization and n solves), an array
            gives it (a caller that has K's factor elsewhere, models.outside), False leaves it out (the
            scheme without it, as before issue 21; docs/design.md, "The port's spring"). Only for "mean".

    Attributes:
        matrix: Z (N s/m) in dynamic mode, S (N/m) in the static modes; (n, n).
        spring: the "mean" scheme's S (n, n), N/m, or None.
        force: the last port force on the provider (n,), N: lambda at the interval's end ("end"), the
            interval's mean Lambda ("mean"). Setting it re-anchors the port: the stepper's acceleration is
            taken to hold that force (as ``Newmark.initialize`` with it makes it) and the next equivalent
            force has no slope yet.
    """

    def __init__(self, stepper: Newmark, port_dofs=None, mode: str = "dynamic", interpolation=None, response=None,
                 gram=None, scheme: str = "end", spring=None):
        if mode not in MODES:
            raise ModelError(f"unknown coupling mode {mode!r}; known: {', '.join(MODES)}")
        if scheme not in SCHEMES:
            raise ModelError(f"unknown coupling scheme {scheme!r}; known: {', '.join(SCHEMES)}")
        if mode == "dynamic" and scheme == "mean" and (stepper.gamma, stepper.beta) != (0.5, 0.25):
            raise ModelError("the mean-force scheme needs the provider's average-acceleration step (the "
                             f"trapezoidal rule), not gamma = {stepper.gamma}, beta = {stepper.beta}")
        self.stepper = stepper
        self.mode = mode
        self.scheme = scheme if mode == "dynamic" else "end"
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
            flexibility = self._static_flexibility()
            self.matrix = np.diag(1.0 / np.diag(flexibility)) if mode == "static-diagonal" else \
                spring_from_flexibility(flexibility)
        self.spring = self._spring(spring) if mode == "dynamic" and self.scheme == "mean" else None
        if spring is not None and spring is not False and self.spring is None:
            raise ModelError("a port spring belongs to the dynamic mean-force scheme only")
        self.force = np.zeros(self.n)
        self._LT = self.L.T if isinstance(self.L, FactoredInterpolation) else self.L.T.tocsr()  # once, not per step
        self._columns = None  # "mean", pipelining: one step's accelerations from each unit correction (pipeline_matrices)
        self._spec = None  # "mean": the speculative step kept (speculate(keep=True)), for the next free step

    def _static_flexibility(self) -> np.ndarray:
        """L K^-1 L^T, (n, n), from a factor of K on the free DOFs (kept for the static modes' steps)."""
        stepper = self.stepper
        L_free = self.L[:, stepper.bc.free]
        self._static = factorize(stepper.bc.reduce(stepper.K), stepper.method)
        return L_free @ self._static.solve(L_free.T.toarray())

    def _spring(self, spring) -> np.ndarray | None:
        if spring is False:
            return None
        if spring is None:
            flexibility = self._static_flexibility()
            self._static = None  # the dynamic mode steps with M~'s factor: K's is not kept
            return spring_from_flexibility(flexibility)
        S = np.asarray(spring, dtype=float)
        if S.shape != (self.n, self.n) or not np.all(np.isfinite(S)):
            raise ModelError(f"the port spring must be a finite {self.n} x {self.n} matrix, got shape {S.shape}")
        return 0.5 * (S + S.T)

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
        self._end = self._force.copy()  # "mean": the port load the stepper's acceleration holds
        self._F_prev = None  # "mean": the last interval's F, for the slope

    def values(self, x) -> np.ndarray:
        """Port values L x of a DOF vector x."""
        return self.L @ x

    def port_state(self) -> np.ndarray:
        """The port quantity the equivalent force refers to: velocity (dynamic) or displacement (static)."""
        return self.values(self.stepper.v if self.mode == "dynamic" else self.stepper.u)

    def free_step(self, f_ext=None, state=None) -> tuple[np.ndarray, np.ndarray]:
        """Step over [t_n, t_n + H] with the last port force held; returns (f_eq0, f_eq1), N. ``state``: the
        port state at t_n (``port_state()``), when the caller has it."""
        if self.scheme == "mean":
            return self._mean_free_step(f_ext)
        f_eq0 = self.force - self.matrix @ (self.port_state() if state is None else state)
        f = self._port_load(self.force, f_ext)
        if self.mode == "dynamic":
            self.stepper.step(f)
        else:
            self._static_step(f)
            f_eq0 = self.force - self.matrix @ self.port_state()
        return f_eq0, self.force - self.matrix @ self.port_state()

    def saved(self) -> dict:
        """The port's own state (the force, and for "mean" the load the acceleration holds, the last F and
        the speculative step kept), copied, for ``restore``."""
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

    def _mean_free_step(self, f_ext=None) -> tuple[np.ndarray, np.ndarray]:
        """The "mean" scheme's free step: the held mean force Lambda as the step's mean port load (the
        end load 2 Lambda - the load the acceleration holds), F = Lambda - Z v_free, and the line
        (F - s / 2, F + s / 2) with s the change of F since the interval before."""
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

        With Delta the consumer's port force at the coarse point minus the one the provider holds, the
        next interval's f_eq1 ("end"; F for "mean") is ``speculate()``'s + B1 Delta, and the provider's
        port displacement at the coarse point its free one + D Delta. B1 = I - Z G, where column i of G
        is the port velocity ("end": at the step's end; "mean": its mean, the displacement change over H)
        of a free step taken from the correction state of a unit increment of port force i (Delta a =
        M~^-1 L^T e_i, twice that for "mean", Delta v = gamma H Delta a, Delta u = beta H^2 Delta a), with
        that increment held as the load ("end") or no load ("mean": its end load does not change, since
        the acceleration already holds the increment twice and the mean holds it once); D = beta H^2
        L M~^-1 L^T (twice that for "mean"). One solve with n right-hand sides, constant while Z and H are;
        the stepper's state is kept."""
        if self.mode != "dynamic":
            raise ModelError(f"pipelining needs the dynamic coupling, not {self.mode}")
        s, n = self.stepper, self.n
        scale = 2.0 if self.scheme == "mean" else 1.0
        # the n unit states stepped at once (Newmark.step_columns: one solve with n right-hand sides)
        A = np.zeros((s.n_dofs, n))
        A[s.bc.free] = self._response
        U, V = s.beta * s.dt**2 * A, s.gamma * s.dt * A
        if self.scheme == "mean":
            U1, _, self._columns = s.step_columns(U, V, A)  # of a unit change of the end load: for _kept_step
            G = scale * (self.values(U1) - self.values(U)) / s.dt
        else:
            loads = np.column_stack([self._port_load(e) for e in np.eye(n)]) if n else np.zeros((s.n_dofs, 0))
            G = self.values(s.step_columns(U, V, A, loads)[1])
        gram = self.values_of_response()
        return np.eye(n) - self.matrix @ G, scale * s.beta * s.dt**2 * gram

    def values_of_response(self) -> np.ndarray:
        """L M~^-1 L^T, (n, n)."""
        s = self.stepper
        if s.bc.fixed.size:
            full = np.zeros((s.n_dofs, self.n))
            full[s.bc.free] = self._response
            return self.L @ full
        return self.L @ self._response

    def speculate(self, f_ext=None, keep=False) -> np.ndarray:
        """The next interval's f_eq1 ("end"; F for "mean") as if the port force did not change: a free step
        from the current state (the free state of the interval just offered, not yet corrected) with the
        held force. The stepper's state is kept. ``f_ext``: the next interval's load on the provider.
        ``keep`` ("mean", after pipeline_matrices): the step is kept, and the next free step, after the
        correction, is formed from it without a solve (``_kept_step``): pipelining then costs one solve
        per interval, as the step alone does."""
        s = self.stepper
        saved = (s.u, s.v, s.a, s.steps, self._end)
        try:
            if self.scheme == "mean":
                F = self._mean_step(f_ext)
                if keep and f_ext is None and self._columns is not None:
                    self._spec = dict(base=saved[:3], state=(s.u, s.v, s.a), end=self._end)
                return F
            s.step(self._port_load(self.force, f_ext))
            return self.force - self.matrix @ self.values(s.v)
        finally:
            s.u, s.v, s.a, s.steps, self._end = saved

    def _correction(self, change) -> np.ndarray:
        """The acceleration change of every DOF from a change of the end load at the port: M~^-1 L^T change."""
        s = self.stepper
        if s.bc.fixed.size:
            da = np.zeros(s.n_dofs)
            da[s.bc.free] = self._response @ change
            return da
        return self._response @ change

    def _static_step(self, f):
        s = self.stepper
        s.u = s.bc.expand(self._static.solve(f[s.bc.free]))
        s.v = np.zeros(s.n_dofs)
        s.a = np.zeros(s.n_dofs)
        s.steps += 1

    def correct(self, port_force):
        """Take the consumer's port force (n,) for [t_n, t_n + H]: lambda at its end ("end"), its mean
        Lambda ("mean")."""
        port_force = np.array(port_force, dtype=float)  # a copy: callers pass views of their input buffers
        if port_force.shape != (self.n,):
            raise ModelError(f"port force must have {self.n} components, got shape {port_force.shape}")
        if not math.isfinite(port_force @ port_force) and not np.all(np.isfinite(port_force)):  # the product: cheaper
            raise ModelError(f"port force is not finite after {self.stepper.steps} provider steps: "
                             f"the {self.mode} coupling diverged")
        if self.mode == "dynamic":
            s = self.stepper
            # "mean": the step's mean port load becomes the new force, so its end load moves by twice the change
            change = port_force - self._force if self.scheme == "end" else 2.0 * (port_force - self._force)
            da = self._correction(change)
            spec = self._spec
            kept = spec is not None and "base" in spec and all(x is y for x, y in zip(spec["base"], (s.u, s.v, s.a)))
            s.u = s.u + s.beta * s.dt**2 * da
            s.v = s.v + s.gamma * s.dt * da
            s.a = s.a + da
            if self.scheme == "mean":
                self._end = self._end + change
            if kept:  # the speculative step's start, corrected: the next free step can be formed from it
                spec["corrected"], spec["change"], spec["da"] = (s.u, s.v, s.a), change, da
            else:
                self._spec = None
        self._force = port_force


class Pipeline:
    """What a consumer needs to form the provider's next equivalent itself, so that it does not wait at a
    coarse point (docs/design.md, "Pipelining a Norton port"): B1 and D of ``ProviderPort.
    pipeline_matrices`` (kept while Z and H are), the scheme, and per interval what the provider
    published during the one before: its equivalent forces, the speculative one, its free port
    displacement at the interval's end and the port force it holds."""

    def __init__(self, B1, D, scheme: str = "end"):
        if scheme not in SCHEMES:
            raise ModelError(f"unknown coupling scheme {scheme!r}; known: {', '.join(SCHEMES)}")
        self.B1, self.D, self.scheme = np.asarray(B1, dtype=float), np.asarray(D, dtype=float), scheme

    def next_interval(self, f_eq, f_spec, u_free, held, port_force) -> tuple:
        """(f_eq0, f_eq1, provider port displacement at its start) of the next interval, from this one's
        ``f_eq`` = (f_eq0, f_eq1), the provider's speculative ``f_spec`` (``ProviderPort.speculate``), its
        free port displacement ``u_free`` at this interval's end, the force it ``held`` over this
        interval and the consumer's new ``port_force``; affine in Delta = port_force - held.

        "end": f_eq0 is this interval's f_eq1 (the correction changes the port velocity by Z^-1 Delta,
        which cancels in lambda - Z v) and f_eq1 = f_spec + B1 Delta. "mean": F = f_spec + B1 Delta and the
        line through it with the slope F - F_this, F_this = (f_eq0 + f_eq1) / 2."""
        delta = np.asarray(port_force, dtype=float) - np.asarray(held, dtype=float)
        u = np.asarray(u_free, dtype=float) + self.D @ delta
        f_eq0, f_eq1 = (np.asarray(x, dtype=float) for x in f_eq)
        if self.scheme == "end":
            return f_eq1.copy(), np.asarray(f_spec, dtype=float) + self.B1 @ delta, u
        F = np.asarray(f_spec, dtype=float) + self.B1 @ delta
        slope = F - 0.5 * (f_eq0 + f_eq1)
        return F - 0.5 * slope, F + 0.5 * slope, u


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
    """Consumer side: builds the consumer's stepper with the port matrix inside, applies f_eq(theta).

    Args:
        M, C, K: the consumer's matrices (C may be None).
        h: consumer step, s.
        port_dofs: (n,) consumer DOFs of the port, in the provider's port order.
        matrix: the provider's Z (dynamic) or S (static), (n, n).
        mode: as the provider's.
        bc, method, rayleigh, precision: passed to Newmark (C = alpha M + beta K before the port's matrix
            joins it).
        drift_gain: g of the "end" scheme's drift correction; 0 switches it off (the "mean" scheme has none).
        parts: Newmark's, for the consumer's system (dynamic mode: the matrix joins C, not K or M).
        dissipation: the consumer's Newmark scheme (models.newmark.scheme); 0 is average acceleration.
        scheme: the dynamic mode's "mean" or "end" scheme, as the provider's (module docstring).
        energy_cap: the "mean" scheme's reserve, at most this fraction of the consumer's energy.
        spring, H: the "mean" scheme's port spring S (the provider's ``spring``) and the provider's step H:
            the consumer then sees the provider as that spring beside the damper Z - H S / 2 (docs/design.md,
            "The port's spring"); None (default): the damper Z alone.
        trend: beside a spring, the rest of the equivalent force g = F - S u_port(t_n) follows a line with
            its change since the interval before (True, the default), or stays flat over the interval
            (False: the scheme as the spring first had it; docs/design.md, "The rest's trend").

    The "mean" scheme's consumer keeps, per interval: the profile's values at its steps' ends (``nodes``,
    (m + 1, n), the first the load the acceleration holds), the running sums of their step means (plus,
    beside a spring, its force at the interval's start: the sums of the force F refers to), its port
    displacement at the interval's start, the port work so far, and across intervals its reserve.
    A unit that steps the stepper itself (not with ``step``) calls ``after_step`` after each step.
    """

    def __init__(self, M, C, K, h, port_dofs, matrix, mode="dynamic", bc=None, method=None, drift_gain=None,
                 rayleigh=None, precision="double", parts=None, dissipation=0.0, scheme="end",
                 energy_cap=ENERGY_CAP, spring=None, H=None, trend=True):
        if scheme not in SCHEMES:
            raise ModelError(f"unknown coupling scheme {scheme!r}; known: {', '.join(SCHEMES)}")
        self.mode = mode
        self.scheme = scheme if mode == "dynamic" else "end"
        default_gain = DRIFT_GAIN if self.scheme == "end" else 0.0
        self.drift_gain = (default_gain if drift_gain is None else float(drift_gain)) if mode == "dynamic" else 0.0
        self.matrix = np.asarray(matrix, dtype=float)
        self.h = float(h)
        self.energy_cap = float(energy_cap)
        n_dofs = M.shape[0]
        port = np.asarray(port_dofs, dtype=np.int64)
        if self.matrix.shape != (port.size, port.size):
            raise ModelError(f"port matrix must be {port.size} x {port.size}, got {self.matrix.shape}")
        if spring is not None and self.scheme != "mean":
            raise ModelError("a port spring belongs to the dynamic mean-force scheme only")
        self.spring = None if spring is None else np.asarray(spring, dtype=float)
        # the damper in the consumer's C: Z, or beside the spring Z - H S / 2
        self.damper = self.matrix if spring is None else port_damper(self.matrix, self.spring, H)
        self.H = None if spring is None else float(H)  # the provider's step the damper beside the spring is for
        self.trend = bool(trend)
        L = sp.csr_matrix((np.ones(port.size), (port, np.arange(port.size))), shape=(n_dofs, port.size))
        added = L @ sp.csr_matrix(self.damper) @ L.T
        C = sp.csr_matrix(C) if C is not None else sp.csr_matrix((n_dofs, n_dofs))
        self.own_K = sp.csr_matrix(K)
        if mode == "dynamic":
            C = C + added
        else:
            K = K + added
        self.stepper = Newmark(M, C, K, h, bc=bc, method=method, rayleigh=rayleigh, precision=precision,
                               parts=parts if mode == "dynamic" else None, dissipation=dissipation,
                               spring=None if spring is None else (port, self.spring))
        self.port = _check_port(self.stepper, port)
        self.f_eq0 = self.f_eq1 = np.zeros(port.size)
        self._Zinv = None  # "mean": the damper's inverse, for the budget, on first use
        self.jumps = 0  # "mean": intervals whose profile had to start with a jump (statistics)
        self.reset_interval()

    # --- the "mean" scheme's interval ----------------------------------------------------------------
    def reset_interval(self, f_end=None):
        """No interval open and no reserve; the port load the stepper's acceleration holds is ``f_end``
        (default zero: a new child, or one the caller initializes with ``load(0.0)``)."""
        n = self.port.size
        self.reserve = 0.0  # "mean": the energy the port has dissipated and not yet spent, J
        self.f_end = np.zeros(n) if f_end is None else np.array(f_end, dtype=float)
        self.nodes = None
        self._cum = None  # running sums of the profile's step means, (m + 1, n)
        self._u0 = None  # port displacement at the interval's start
        self.m = 1
        self._work, self._u_prev, self._lam_prev, self._steps = 0.0, None, None, 0
        self.mean_force = np.zeros(n)  # Lambda of the last closed interval
        self._rest = None  # beside a spring: the last interval's g = F - S u_port(t_n), for the trend

    def interval_state(self) -> "IntervalState":
        """Everything about the interval (and the f_eq of either scheme), to put back with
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
        """Receive the provider's equivalent forces for the coming coarse interval of length H.

        "end": ``provider_displacement``, the provider's port displacement at the interval's start, feeds
        the drift correction (skipped when not given). "mean": closes the interval before (its mean
        force, the reserve) and forms this one's profile; without H (no provider yet) the interval is
        one step.
        """
        if self.scheme == "mean":
            self._start_mean(np.asarray(f_eq0, dtype=float), np.asarray(f_eq1, dtype=float), H)
            return
        bias = 0.0
        if self.drift_gain and provider_displacement is not None:
            gap = self.stepper.u[self.port] - np.asarray(provider_displacement, dtype=float)
            bias = self.drift_gain * self.matrix @ gap / H
        self.f_eq0 = np.asarray(f_eq0, dtype=float) + bias
        self.f_eq1 = np.asarray(f_eq1, dtype=float) + bias

    def _start_mean(self, f_eq0, f_eq1, H):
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
            trend = rest - self._rest if self.trend and self._rest is not None else np.zeros_like(F)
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

    def _f_eq(self, theta: float) -> np.ndarray:
        if self.scheme == "end":
            return (1.0 - theta) * self.f_eq0 + theta * self.f_eq1
        if self.nodes is None:
            return self.f_end
        x = min(max(theta, 0.0), 1.0) * self.m
        k = int(round(x))
        if abs(x - k) < 1e-9:
            return self.nodes[k]
        k = int(math.floor(x))
        w = x - k
        return (1.0 - w) * self.nodes[k] + w * self.nodes[min(k + 1, self.m)]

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
        """"mean": count the step ending at fraction ``theta`` into the port's work (the stepper holds its
        end state)."""
        if self.scheme != "mean" or self.nodes is None:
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
        """The port's state the returned force refers to: velocity ("end" dynamic), displacement ("mean",
        and the static modes), of the stepper or of the state ``u``, ``v``."""
        if self.mode == "dynamic" and self.scheme == "end":
            return (self.stepper.v if v is None else v)[self.port]
        return (self.stepper.u if u is None else u)[self.port]

    def energy(self, u=None, v=None) -> tuple[float, float]:
        """(kinetic, strain) energy of the consumer's own body, without the port's spring, J (of the state
        ``u``, ``v`` when given)."""
        s = self.stepper
        u, v = s.u if u is None else u, s.v if v is None else v
        return 0.5 * v @ (s.M @ v), 0.5 * u @ (self.own_K @ u)

    def force_terms(self):
        """What ``port_force`` needs of the interval, to evaluate it later (after the next one started)."""
        if self.scheme == "end":
            return (self.f_eq0, self.f_eq1)
        return (self._cum, self._u0, self.m, self.mean_force)

    def port_force(self, theta: float = 1.0, state=None, f_eq=None) -> np.ndarray:
        """The consumer's port force, N. "end": lambda = f_eq(theta) + Z v_port at fraction ``theta``
        (1: the interval's end). "mean": the mean over the interval's steps up to ``theta`` (1: the whole
        interval, Lambda), F-profile mean + Z (u_port - u_port(t_n)) / (theta H); at theta 0 the last
        interval's. ``state``: the port velocity ("end") or displacement ("mean") (default the
        stepper's, ``port_state()``); ``f_eq``: ``force_terms()`` of the interval (default the current one's)."""
        terms = self.force_terms() if f_eq is None else f_eq
        state = self.port_state() if state is None else state
        if self.scheme == "end" or self.mode != "dynamic":
            f_eq0, f_eq1 = terms
            return (1.0 - theta) * f_eq0 + theta * f_eq1 + self.matrix @ state
        cum, u0, m, last = terms
        if cum is None:
            return last.copy()
        k = min(max(int(round(theta * m)), 0), m)
        if not k:
            return last.copy()
        return cum[k] / k + self.matrix @ (state - u0) / (k * self.h)
