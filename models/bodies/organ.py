"""An organ-like sample body: three ellipsoidal lobes fused into one smooth solid, cut flat at z = 0
where it rests (the physical surface "fixed"), meshed into tetrahedra by gmsh.

Made at build time from this script (a build configuration says ``mesh = "organ.py"``), so no mesh
data is kept in the repository: ``make(path, size=...)`` writes a gmsh .msh file. The physical groups
are "organ" (the volume) and "fixed" (the flat base). About 11 x 9 x 3 cm, the paper's block's scale.

Run as a script to write the file and print its size: ``python -m models.bodies.organ organ.msh``.
"""

import argparse
from pathlib import Path

# (centre x, y; semi-axes a, b, c) of each lobe, m; every lobe is centred on z = 0 and cut there
LOBES = ((0.045, 0.045, 0.045, 0.035, 0.030),
         (0.088, 0.042, 0.033, 0.028, 0.024),
         (0.066, 0.073, 0.030, 0.022, 0.020))


def make(path, size: float = 0.01, order: int = 2) -> Path:
    """Mesh the organ with gmsh into ``path`` (.msh): tetrahedra of edge about ``size`` (m) and
    ``order`` 1 (Tet4) or 2 (Tet10, curved to the lobes). gmsh is imported here: only a build needs it."""
    import gmsh

    path = Path(path)
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)  # the same mesh on every run
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        gmsh.model.add("organ")
        occ = gmsh.model.occ
        lobes = []
        for x, y, a, b, c in LOBES:
            tag = occ.addSphere(x, y, 0.0, 1.0)
            occ.dilate([(3, tag)], x, y, 0.0, a, b, c)
            lobes.append((3, tag))
        fused, _ = occ.fuse(lobes[:1], lobes[1:])
        below = occ.addBox(-1.0, -1.0, -1.0, 2.0, 2.0, 1.0)
        body, _ = occ.cut(fused, [(3, below)])
        occ.synchronize()
        volumes = [tag for dim, tag in body if dim == 3]
        faces = gmsh.model.getBoundary([(3, v) for v in volumes], oriented=False)
        base = [tag for _, tag in faces if abs(occ.getCenterOfMass(2, tag)[2]) < 1e-9]
        gmsh.model.addPhysicalGroup(3, volumes, name="organ")
        gmsh.model.addPhysicalGroup(2, base, name="fixed")
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.MeshSizeMin", size / 3)
        gmsh.option.setNumber("Mesh.ElementOrder", order)
        gmsh.option.setNumber("Mesh.HighOrderOptimize", 2)  # curved Tet10 with positive Jacobians everywhere
        gmsh.option.setNumber("Mesh.Binary", 0)
        gmsh.model.mesh.generate(3)
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the .msh file to write")
    parser.add_argument("--size", type=float, default=0.01, help="element edge length, m (default 0.01)")
    parser.add_argument("--order", type=int, default=2, choices=(1, 2), help="1: Tet4, 2: Tet10 (default)")
    args = parser.parse_args(argv)
    from models.fe import read_mesh

    mesh = read_mesh(make(args.out, args.size, args.order))
    print(f"{args.out}: {mesh.n_elements} {mesh.element.name} cells, {mesh.n_nodes} nodes, {mesh.n_dofs} DOFs")


if __name__ == "__main__":
    main()
