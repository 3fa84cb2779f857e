"""Cantilever against beam theory: static tip deflection (Timoshenko), first frequency (Euler-Bernoulli).

nu = 0, so the clamped face does not restrain Poisson contraction, which beam theory ignores.
"""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from models.fe import solve_static
from tests.beams import Cantilever

COARSE, FINE = (5, 1, 1), (10, 2, 2)


def tip_error(element, divisions):
    beam = Cantilever(element, divisions)
    u = solve_static(beam.K, beam.tip_load([0.0, 0.0, -1.0]), beam.bc)
    return abs(-beam.tip_deflection(u) / beam.timoshenko_tip_deflection(1.0) - 1)


def first_frequency(element, divisions, slenderness=20):
    beam = Cantilever(element, divisions, slenderness=slenderness)
    K, M = beam.bc.reduce(beam.K), beam.bc.reduce(beam.M)
    (w2,) = spla.eigsh(K, k=1, M=M, sigma=0.0, return_eigenvectors=False)
    return np.sqrt(w2) / (2 * np.pi), beam.euler_bernoulli_first_frequency()


@pytest.mark.parametrize("element", ["Hex20", "Hex27", "Hex32"])
def test_tip_deflection_within_one_percent_of_timoshenko_and_converges(element):
    coarse, fine = tip_error(element, COARSE), tip_error(element, FINE)
    assert fine < 0.01
    assert fine < coarse


def test_hex8_locks_in_bending():
    # Guard that the comparison can fail: trilinear bricks are far too stiff in bending.
    assert tip_error("Hex8", COARSE) > 0.2


@pytest.mark.parametrize("element", ["Hex20", "Hex27", "Hex32"])
def test_first_bending_frequency_within_two_percent_of_euler_bernoulli(element):
    f, f_eb = first_frequency(element, (10, 1, 1))
    assert abs(f / f_eb - 1) < 0.02


def test_first_frequency_converges_from_above_under_refinement():
    freqs = [first_frequency("Hex20", (n, 1, 1))[0] for n in (2, 4, 8)]
    assert freqs[0] > freqs[1] > freqs[2]
    assert freqs[1] - freqs[2] < 0.5 * (freqs[0] - freqs[1])
