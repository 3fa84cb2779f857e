"""A provider's body reduced to a small basis: its lowest modes and its static response to the port's loads.

Written by hand: the reduction is standard structural dynamics (a Ritz basis of vibration modes and the
static modes of the loaded DOFs, as in mode-acceleration and component-mode synthesis), but no library
builds it for a Newmark stepper whose only loads are a Norton port's. The method (docs/design.md, "A
coarse step whose cost does not grow with the parent"):

- the basis B = [Phi, Psi]: Phi the ``modes`` lowest vibration modes, K Phi = M Phi W^2, and Psi = K^-1 L^T
  the static response to a unit force on each port DOF. The port's forces are the provider's only loads,
  so every static state the provider can reach lies in the basis: statics are exact, and with them the
  port's spring S;
- B is made M-orthonormal and K-orthogonal (two small eigenproblems), so the reduced system is M_r = I,
  K_r = diag(w^2) and, with Rayleigh damping, C_r = alpha I + beta K_r: r = modes + n uncoupled
  oscillators, stepped by the same Newmark recurrence in O(r) and read at the port through L_r = L T
  (n x r);
- the physical state is T q, formed only where it is read (a switch, the field of a figure); a physical
  state goes into the basis by the M-orthogonal projection q = T^T M u.

Building T costs one factorization of K (or a solve through the whole parent's, models.outside), the
Lanczos iterations of the modes and n solves; ``cached`` keeps it on disk, keyed by the matrices and
everything else it depends on, so a second start reads it.
"""

import hashlib
import os
from pathlib import Path

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from models.errors import ModelError
from models.fe import Dirichlet
from models.newmark import Newmark

REDUCTIONS = ("none", "modal")
DEFAULT_MODES = 40  # vibration modes kept beside the port's static modes
BASIS_VERSION = 2  # bumped whenever what a basis holds or how it is built changes: old cache files are ignored
CACHE_ENV = "NORTON_COSIM_CACHE"  # the cache's folder (default ~/.cache/norton-cosim); "off" keeps nothing


class ReducedSystem:
    """A system (M, K, bc, Rayleigh damping) reduced to its basis T for a port on ``port_dofs``.

    Attributes:
        T: (n_dofs, r) basis on the system's DOFs (zero on its fixed ones), M-orthonormal.
        stiffness: (r,) the reduced K's diagonal, w^2 (1/s^2), M_r being the identity.
        L: (n, r) the port's rows of T: the port's values L_r q.
        frequencies: (modes,) the vibration modes' frequencies kept, Hz.
    """

    def __init__(self, T, stiffness, port_dofs, rayleigh, frequencies, M):
        self.T = np.asarray(T, dtype=float)
        self.stiffness = np.asarray(stiffness, dtype=float)
        self.port_dofs = np.asarray(port_dofs, dtype=np.int64)
        self.L = self.T[self.port_dofs]
        self.rayleigh = (float(rayleigh[0]), float(rayleigh[1]))
        self.frequencies = np.asarray(frequencies, dtype=float)
        self._M = sp.csr_matrix(M)
        self._T32 = None  # T in single precision, for ``shown``, made on first use

    @property
    def size(self) -> int:
        return self.T.shape[1]

    def stepper(self, dt: float, method=None) -> Newmark:
        """The reduced system's Newmark stepper: r uncoupled oscillators under the port's load L_r^T lambda."""
        r = self.size
        alpha, beta = self.rayleigh
        M = sp.identity(r, format="csr")
        K = sp.diags(self.stiffness, format="csr")
        C = sp.diags(alpha + beta * self.stiffness, format="csr")
        return Newmark(M, C, K, dt, bc=Dirichlet(r), method=method, rayleigh=self.rayleigh)

    def physical(self, q) -> np.ndarray:
        """T q: the state of every DOF of the system."""
        return self.T @ q

    def shown(self, q) -> np.ndarray:
        """T q in single precision (7 digits, half the bytes of T to read), for a field that is only shown or
        recorded: on a body of 100k DOFs forming it is most of a coarse step's cost."""
        if self._T32 is None:
            self._T32 = self.T.astype(np.float32)
        return (self._T32 @ np.asarray(q, dtype=np.float32)).astype(float)

    def project(self, u) -> np.ndarray:
        """q = T^T M u, the basis's part of the physical state ``u`` (exact for a u in the basis)."""
        return self.T.T @ (self._M @ np.asarray(u, dtype=float))


def build(system, port_dofs, solve, modes: int = DEFAULT_MODES) -> ReducedSystem:
    """The ReducedSystem of ``system`` (M, K, bc, rayleigh) for the port ``port_dofs``; ``solve(b)`` solves
    with K on the free DOFs (b (n_free,) or (n_free, k))."""
    if system.rayleigh is None:
        raise ModelError("a modal reduction needs Rayleigh damping (C = alpha M + beta K)")
    bc = system.bc
    free = bc.free
    K = sp.csr_matrix(system.K)[free][:, free]
    M = sp.csr_matrix(system.M)[free][:, free]
    n_free = free.size
    port = np.searchsorted(free, port_dofs)
    if not np.array_equal(free[port], port_dofs):
        raise ModelError("a port DOF of the reduced system is fixed")
    modes = int(min(max(modes, 0), n_free - port.size - 1))
    blocks = []
    frequencies = np.zeros(0)
    if modes > 0:
        # shift-invert about 0 with K's solve: the lowest modes converge first
        operator = spla.LinearOperator((n_free, n_free), matvec=lambda x: solve(np.asarray(x).ravel()), dtype=float)
        try:
            w2, Phi = spla.eigsh(K, k=modes, M=M, sigma=0.0, which="LM", OPinv=operator)
        except spla.ArpackNoConvergence as exc:
            raise ModelError(f"the outside's {modes} lowest modes did not converge ({exc}): ask for fewer modes, "
                             'or reduction = "none"') from None
        order = np.argsort(w2)
        w2, Phi = w2[order], Phi[:, order]
        frequencies = np.sqrt(np.maximum(w2, 0.0)) / (2.0 * np.pi)
        blocks.append(Phi)
    E = np.zeros((n_free, port.size))
    E[port, np.arange(port.size)] = 1.0
    blocks.append(np.asarray(solve(E)).reshape(n_free, port.size))  # Psi = K^-1 L^T
    B = np.hstack(blocks)
    # M-orthonormal: B^T M B = V diag(g) V^T; the directions of g at rounding are dependent (Psi holds Phi's)
    G = B.T @ (M @ B)
    g, V = la.eigh(0.5 * (G + G.T))
    keep = g > 1e-12 * g.max()
    T = B @ (V[:, keep] / np.sqrt(g[keep]))
    G = T.T @ (M @ T)  # near the identity, to the rounding the dependent directions brought: once more
    T = la.solve_triangular(la.cholesky(0.5 * (G + G.T), lower=True), T.T, lower=True).T
    # and K-orthogonal: the reduced system's own modes
    Kr = T.T @ (K @ T)
    w2_r, Q = la.eigh(0.5 * (Kr + Kr.T))
    T = T @ Q
    full = np.zeros((bc.n_dofs, T.shape[1]))
    full[free] = T
    return ReducedSystem(full, np.maximum(w2_r, 0.0), port_dofs, system.rayleigh, frequencies, system.M)


def cache_folder() -> Path | None:
    """Where bases are kept (CACHE_ENV, default ~/.cache/norton-cosim), or None when caching is off."""
    where = os.environ.get(CACHE_ENV, "")
    if where.lower() == "off":
        return None
    return Path(where) if where else Path.home() / ".cache" / "norton-cosim"


def key(system, port_dofs, modes: int) -> str:
    """A digest of everything a basis depends on: the matrices (so the mesh, the material and the region),
    the fixed DOFs, the damping, the port, the number of modes and BASIS_VERSION."""
    h = hashlib.sha256()
    for A in (system.M, system.K):
        A = sp.csr_matrix(A)
        for part in (A.indptr, A.indices, A.data):
            h.update(np.ascontiguousarray(part).tobytes())
    h.update(np.asarray(system.bc.fixed, dtype=np.int64).tobytes())
    h.update(np.asarray(port_dofs, dtype=np.int64).tobytes())
    h.update(repr((tuple(float(x) for x in system.rayleigh or ()), int(modes), BASIS_VERSION)).encode())
    return h.hexdigest()[:32]


def cached(system, port_dofs, make_solve, modes: int = DEFAULT_MODES, folder: Path | None = None):
    """(ReducedSystem, whether it came from the cache): read from ``folder`` (default cache_folder()) when a
    basis of the same key is there, else built with the solve ``make_solve()`` returns (so that K is
    factored only when the basis is built) and written there. A file that cannot be read is built anew."""
    folder = cache_folder() if folder is None else Path(folder)
    name = f"basis-{key(system, port_dofs, modes)}.npz"
    if folder is not None and (folder / name).exists():
        try:
            with np.load(folder / name) as data:
                return ReducedSystem(data["T"], data["stiffness"], port_dofs, system.rayleigh, data["frequencies"],
                                     system.M), True
        except (OSError, ValueError, KeyError):
            pass  # a partial or foreign file: build it again
    reduced = build(system, port_dofs, make_solve(), modes)
    if folder is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            partial = folder / f".{name}.{os.getpid()}.partial"
            with open(partial, "wb") as out:
                np.savez(out, T=reduced.T, stiffness=reduced.stiffness, frequencies=reduced.frequencies)
            os.replace(partial, folder / name)  # whole or not at all, for a reader in another process
        except OSError:
            pass  # a cache that cannot be written costs the next start its time, nothing else
    return reduced, False
