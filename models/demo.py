"""Finite-element demo: the paper's soft-tissue block pressed at the top by smooth 1 Hz presses.

    python -m models.demo --out results/fe-demo

Writes the load-point response (CSV), the deformed body at peak load (VTU, opens in ParaView) and a
figure with both. It exercises the FE core alone; the co-simulation demo replaces it later.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from models.body import paper_body
from models.errors import ModelError
from models.fe import point_load, write_mesh
from models.newmark import Newmark


def run(out: Path, duration=2.0, dt=1e-3, peak_force=0.2, element="Hex20"):
    """Simulate and write results into ``out``; returns (times (n,), load-point z displacement (n,))."""
    body = paper_body(element)
    node = body.top_node_nearest((0.05, 0.04, 0.04))
    stepper = Newmark(body.M, body.C, body.K, dt=dt, bc=body.bc)
    unit = point_load(body.mesh, node, [0.0, 0.0, -1.0])
    n = int(round(duration / dt))
    times = dt * np.arange(1, n + 1)
    force = peak_force * 0.5 * (1 - np.cos(2 * np.pi * times))  # one smooth press, 1 Hz
    uz = np.empty(n)
    peak_u = None
    for i in tqdm(range(n), desc="FE demo", unit="step", disable=None):
        uz[i] = stepper.step(force[i] * unit)[3 * node + 2]
        if peak_u is None or abs(uz[i]) >= abs(uz[:i]).max(initial=0):
            peak_u = stepper.u.copy()
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / "load_point.csv", np.column_stack([times, force, uz]), delimiter=",",
               header="time_s,force_N,uz_m", comments="")
    write_mesh(body.mesh, out / "deformed.vtu", point_data={"displacement": peak_u.reshape(-1, 3)})
    figure(body, node, times, force, uz, peak_u, out / "fe_demo.png")
    return times, uz


def figure(body, node, times, force, uz, u, path, exaggeration=5.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from models.fe.elements import FACE_CORNERS

    fig = plt.figure(figsize=(11, 4.2))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(times, -uz * 1e3, label="load-point indentation (mm)")
    ax.plot(times, force * 10, "--", label="applied force (N x 10)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right")
    ax.set_title(f"{body.mesh.element.name} block, E = {body.material.E:g} Pa, Newmark dt = {times[0]:g} s")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    disp = u.reshape(-1, 3)
    faces = body.mesh.boundary_faces()
    corners = body.mesh.cells[faces.elements[:, None], np.array(FACE_CORNERS)[faces.faces]]
    xyz = (body.mesh.nodes + exaggeration * disp)[corners] * 100
    magnitude = np.linalg.norm(disp, axis=1) * 1e3
    colour = np.array([magnitude[body.mesh.cells[e, body.mesh.element.face_nodes(f)]].max()
                       for e, f in zip(faces.elements, faces.faces)])
    cmap = plt.get_cmap("viridis")
    polys = Poly3DCollection(xyz, facecolors=cmap(colour / max(colour.max(), 1e-30)), edgecolor="k",
                             linewidths=0.3)
    ax3.add_collection3d(polys)
    p = (body.mesh.nodes[node] + exaggeration * disp[node]) * 100
    ax3.scatter(*p, color="red", s=30)
    lo, hi = body.mesh.nodes.min(0) * 100, body.mesh.nodes.max(0) * 100
    ax3.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]), xlabel="x (cm)", ylabel="y (cm)",
            zlabel="z (cm)", title=f"deformed at peak load (x{exaggeration:g}), |u| up to {magnitude.max():.2f} mm")
    ax3.set_box_aspect(hi - lo)
    fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, colour.max())), ax=ax3, shrink=0.6,
                 pad=0.12, label="max |u| on face (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description="FE demo: the paper's block under a smooth press.")
    parser.add_argument("--out", type=Path, default=Path("results/fe-demo"), help="output folder")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time, s")
    parser.add_argument("--dt", type=float, default=1e-3, help="Newmark step, s")
    parser.add_argument("--force", type=float, default=0.2, help="peak force, N")
    args = parser.parse_args(argv)
    try:
        run(args.out, args.duration, args.dt, args.force)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}/fe_demo.png, load_point.csv, deformed.vtu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
