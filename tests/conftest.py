import numpy as np
import pytest

from models.fe import ELEMENTS

ELEMENT_NAMES = list(ELEMENTS)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)
