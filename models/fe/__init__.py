"""Finite-element core: hexahedral and tetrahedral elements, quadrature, meshes, materials, assembly, solvers."""

from models.fe.assembly import face_traction, mass, point_load, stiffness
from models.fe.dirichlet import Dirichlet, solve_static
from models.fe.elements import (ELEMENTS, TET_ELEMENTS, Hex8, Hex20, Hex27, Hex32, HexElement, Tet4, Tet10, TetElement,
                                any_element, element_by_name)
from models.fe.generate import box_hex8, box_mesh, box_tet4, elevate
from models.fe.material import Material, RayleighDamping
from models.fe.mesh import FaceSet, Mesh
from models.fe.meshfile import MeshSets, read_mesh, read_mesh_sets, write_mesh  # meshio is imported when a file is read or written
from models.fe.quadrature import collapsed_gauss_tet, gauss_legendre_hex, gauss_legendre_quad
from models.fe.solvers import factorize

__all__ = [
    "ELEMENTS", "TET_ELEMENTS", "Dirichlet", "FaceSet", "Hex8", "Hex20", "Hex27", "Hex32", "HexElement", "Material",
    "Mesh", "RayleighDamping", "Tet4", "Tet10", "TetElement", "any_element", "box_hex8", "box_mesh", "box_tet4",
    "collapsed_gauss_tet", "elevate", "element_by_name", "face_traction", "factorize", "gauss_legendre_hex",
    "gauss_legendre_quad", "mass", "MeshSets", "point_load", "read_mesh", "read_mesh_sets", "solve_static", "stiffness",
    "write_mesh",
]
