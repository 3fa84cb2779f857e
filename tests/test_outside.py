"""The parent less a region, solved from the whole parent's factor (models/outside.py), against its own
factor: the solve, the port's response, and a slide with a region switch run with either."""

import numpy as np
import pytest

from models.body import SOFT_TISSUE
from models.coupled import CoupledBody, node_dofs
from models.errors import ModelError
from models.fe import Dirichlet
from models.fe.solvers import factorize
from models.newmark import effective_matrix
from models.outside import OutsideFactor
from tests.layered import DAMPED, layers

H = 0.01


def _effective(M, K):
    return effective_matrix(M, DAMPED.matrix(M, K), K, H)


@pytest.mark.parametrize("region", [0, 1])
def test_the_outside_solve_from_the_whole_factor_is_the_outside_factors(region):
    body = CoupledBody(layers(), region, SOFT_TISSUE, DAMPED)
    parent = body.layers.parent
    from models.coupled import parent_matrices

    K, M = parent_matrices(parent, SOFT_TISSUE)
    whole_bc = Dirichlet(parent.n_dofs, node_dofs(body.layers.parent_fixed_nodes()))
    system = body.provider
    own = factorize(system.bc.reduce(_effective(system.M, system.K)), "splu-or-inverse")
    outside_free = node_dofs(body.region.outside_nodes)[system.bc.free]
    K_r, M_r = body.region_matrices
    derived = OutsideFactor(factorize(whole_bc.reduce(_effective(M, K)), "cholespy"), whole_bc.free, outside_free,
                            _effective(M_r, K_r))
    b = np.random.default_rng(region).normal(size=(outside_free.size, 2))
    x, x_own = derived.solve(b), own.solve(b)
    assert np.abs(x - x_own).max() <= 1e-11 * np.abs(x_own).max()
    port = np.searchsorted(system.bc.free, body.port_provider)
    unit = np.zeros((outside_free.size, port.size))
    unit[port, np.arange(port.size)] = 1.0
    columns = derived.columns(port)  # from W, no solve
    assert np.abs(columns - own.solve(unit)).max() <= 1e-11 * np.abs(columns).max()
    assert np.array_equal(port, derived.S)  # the region touches the outside on its port only
    # a matrix that is not the whole parent's less the region's is refused
    with pytest.raises(ModelError, match="does not split the whole parent"):
        OutsideFactor(derived, outside_free, outside_free[10:], _effective(M_r, K_r))


def test_the_coarse_unit_says_what_outside_may_be():
    from models.units.coarse import CoarseUnit

    with pytest.raises(ModelError, match="outside must be one of auto, own, whole, got 'both'"):
        CoarseUnit(layers(), SOFT_TISSUE, DAMPED, H, 135, outside="both")
    assert CoarseUnit(layers(), SOFT_TISSUE, DAMPED, H, 135).outside == "own"  # the paper's body: 891 DOFs


def test_a_slide_across_regions_runs_the_same_with_the_whole_parents_factors():
    """tests/test_region_switch.py's slide (press, slide, one switch), the coarse unit's regions on their
    own factors and on the whole parent's: the same rendered force and energy to rounding."""
    from tests.test_region_switch import slide

    coarse_own, own, _ = slide(outside="own")
    coarse_whole, whole, switches = slide(outside="whole")
    assert coarse_own.outside == "own" and coarse_whole.outside == "whole" and len(switches) == 1
    assert np.array_equal(own[:, 3], whole[:, 3])  # the same switch at the same time
    for col in (2, 4):  # rendered force, energy
        assert np.abs(own[:, col] - whole[:, col]).max() <= 1e-9 * np.abs(own[:, col]).max()
