"""The paper's body as a multi-layer mesh: 40 Hex20 parent bricks, a 2 x 2 x 1 top region -> 32 Hex32."""

from functools import lru_cache

import numpy as np

from models.body import SOFT_TISSUE, paper_body
from models.coupled import CoupledBody
from models.fe import RayleighDamping
from models.multilayer import MultiLayerMesh
from models.regions import top_patches

DAMPED = RayleighDamping(alpha=2.0, beta=1e-3)
UNDAMPED = RayleighDamping(0.0, 0.0)
CENTRE_TOP = (0.04, 0.04, 0.04)  # m, the middle of the region's top face


@lru_cache(maxsize=None)
def layers(child_element="Hex32", subdivision=2) -> MultiLayerMesh:
    body = paper_body()
    fixed = body.mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
    regions = top_patches(body.mesh, origin_elements=[(1, 1), (3, 1)])
    return MultiLayerMesh(body.mesh, regions, child_element, subdivision, fixed)


@lru_cache(maxsize=None)
def coupled_body(damped=True, region=0) -> CoupledBody:
    return CoupledBody(layers(), region, SOFT_TISSUE, DAMPED if damped else UNDAMPED)
