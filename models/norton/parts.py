"""What both sides of a Norton port share: the schemes' constants, the port's spring and damper, the port
DOFs' check."""

import math

import numpy as np

from models.errors import ModelError
from models.newmark import Newmark

ENERGY_CAP = 0.01  # the "mean" consumer's reserve: at most this fraction of its own energy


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


def check_port(stepper: Newmark, port_dofs) -> np.ndarray:
    port = np.asarray(port_dofs, dtype=np.int64)
    if port.ndim != 1 or not port.size:
        raise ModelError("a port needs at least one DOF")
    if len(np.unique(port)) != port.size:
        raise ModelError("a port lists a DOF twice")
    if np.isin(port, stepper.bc.fixed).any():
        raise ModelError(f"port DOF {port[np.isin(port, stepper.bc.fixed)][0]} is fixed; ports join free DOFs")
    return port
