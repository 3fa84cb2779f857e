"""The organ-like sample (models/bodies/organ.toml) measured: mesh, set-up, per-step costs, real time.

Run:  .venv/bin/python tests/benchmarks/bench_organ.py [--out results/benchmarks/organ.md]

In one sitting, BLAS on one thread (threadpoolctl here, the environment in the runs' processes):
- making the body: gmsh's mesh (models/bodies/organ.py), the build configuration as the build reads
  it (mesh, named sets, the automatic regions), the multi-layer mesh of every region;
- the parent's assembly (K and M) and the factorization of its stiffness by SuperLU and cholespy;
- building the FMUs for it (norton-cosim build --config, no validation);
- models/systems/organ.toml run through its FMUs, sequential and concurrent (workers), each a fresh
  `norton-cosim run` process: set-up, stepping loop, real-time factor, time per step of each unit.
Not a test: the figures depend on the machine and its load.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[2]
CLI = str(Path(sys.executable).parent / "norton-cosim")
CONFIG = ROOT / "models" / "bodies" / "organ.toml"
SYSTEM = ROOT / "models" / "systems" / "organ.toml"


def timed(f, *args, **kw):
    t = time.perf_counter()
    out = f(*args, **kw)
    return out, time.perf_counter() - t


def env():
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def body_figures() -> dict:
    from fmus.build import load_config
    from models.bodies.organ import make
    from models.bodyconfig import BodyConfig
    from models.body import SOFT_TISSUE
    from models.fe import Dirichlet, factorize, mass, read_mesh, stiffness

    with tempfile.TemporaryDirectory() as folder:
        path, t_mesh = timed(make, Path(folder) / "organ.msh", 0.01)
        mesh = read_mesh(path)
    config, t_config = timed(load_config, CONFIG)
    body = BodyConfig.from_dict(config)
    layers, t_layers = timed(body.layers)
    (K, t_K), (_, t_M) = timed(stiffness, mesh, SOFT_TISSUE), timed(mass, mesh, SOFT_TISSUE)
    held = layers.parent_fixed_nodes()
    bc = Dirichlet(mesh.n_dofs, 3 * held[:, None] + np.arange(3))
    Kff = bc.reduce(K).tocsc()
    factor = {m: min(timed(factorize, Kff, m)[1] for _ in range(3)) for m in ("splu-colamd", "cholespy")}
    fine = [r.mesh for r in layers.regions]
    return dict(cells=mesh.n_elements, nodes=mesh.n_nodes, dofs=mesh.n_dofs, regions=len(layers.regions),
                fine_cells=[min(m.n_elements for m in fine), int(np.median([m.n_elements for m in fine])),
                            max(m.n_elements for m in fine)],
                fine_dofs_max=max(m.n_dofs for m in fine), width=config["width"], t_mesh=t_mesh,
                t_config=t_config, t_layers=t_layers, t_K=t_K, t_M=t_M, factor=factor)


def run(system: Path, out: Path, concurrent: bool) -> dict:
    cmd = [CLI, "run", str(system), "--out", str(out)] + (["--concurrent"] if concurrent else [])
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env(), capture_output=True, text=True)
    wall = time.perf_counter() - t
    timing = json.loads((out / "timing.json").read_text())
    from orchestrator.recorders import read_signals

    header, data = read_signals(out / "signals.csv")
    regions = sorted({int(r) for r in data[:, header.index("coarse.active_region")]})
    return dict(wall=wall, regions=regions, **timing)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "organ.md")
    args = parser.parse_args()
    with threadpool_limits(1):
        figures = body_figures()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        fmus = folder / "fmus"
        t = time.perf_counter()
        subprocess.run([CLI, "build", "--config", str(CONFIG), "--out", str(fmus), "--no-validate"], check=True,
                       env=env(), capture_output=True)
        t_build = time.perf_counter() - t
        system = folder / "organ.toml"
        system.write_text(SYSTEM.read_text().replace("../../fmus/build/organ/", f"{fmus}/"))
        runs = {kind: run(system, folder / kind, kind == "concurrent") for kind in ("sequential", "concurrent")}
    write(args.out, figures, t_build, runs)
    print(args.out.read_text())


def write(path: Path, f: dict, t_build: float, runs: dict):
    lines = [
        "# The organ-like sample: set-up, per-step costs, real time",
        "",
        f"Measured {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC on {platform.node()} ({os.cpu_count()} cores, Python "
        f"{platform.python_version()}), BLAS on one thread, by `.venv/bin/python tests/benchmarks/bench_organ.py`.",
        "One sitting; the machine is shared and drifts by up to 3x, so compare within this file only.",
        "",
        f"Body (models/bodies/organ.toml): {f['cells']} Tet10 cells, {f['nodes']} nodes, {f['dofs']} parent DOFs; "
        f"{f['regions']} child regions picked automatically, {f['fine_cells'][0]} / {f['fine_cells'][1]} / "
        f"{f['fine_cells'][2]} fine Tet10 cells (min / median / max), up to {f['fine_dofs_max']} fine DOFs, "
        f"port width {f['width']}.",
        "",
        "| making the body | s |",
        "|---|---|",
        f"| gmsh mesh (models/bodies/organ.py, size 0.01) | {f['t_mesh']:.2f} |",
        f"| build configuration (load_config: mesh, sets, regions, port sizes) | {f['t_config']:.2f} |",
        f"| multi-layer mesh (kept by the configuration, which made every region's fine mesh for the port sizes) | "
        f"{f['t_layers']:.2f} |",
        f"| parent stiffness / mass assembly | {f['t_K']:.3f} / {f['t_M']:.3f} |",
        f"| parent stiffness factorization: SuperLU (COLAMD) / cholespy | {f['factor']['splu-colamd']:.3f} / "
        f"{f['factor']['cholespy']:.3f} |",
        f"| the four FMUs (`norton-cosim build --config ... --no-validate`) | {t_build:.1f} |",
        "",
        "models/systems/organ.toml (3 s: press 7 mm over 1 s, slide 3 cm over 2 s; coarse 100 Hz, fine "
        "1 kHz, device 4 kHz; prepare = \"on_switch\": each region's matrices at its first switch, inside "
        "the loop), each a fresh `norton-cosim run` process:",
        "",
        "| execution | open s | set-up s | loop s | loop real-time factor | coarse ms/step | fine ms/step | device ms/step | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, r in runs.items():
        per = {u: 1e3 * (v["step_seconds"] + v.get("exchange_seconds", 0.0)) / max(1, v["steps"])
               for u, v in r["units"].items()}
        lines.append(f"| {kind} | {r['open_seconds']:.1f} | {r['setup_seconds']:.1f} | {r['loop_seconds']:.1f} | "
                     f"{r['loop_real_time_factor']:.2f} | {per.get('coarse', float('nan')):.2f} | "
                     f"{per.get('fine', float('nan')):.2f} | {per.get('device', float('nan')):.3f} | {r['wall']:.1f} |")
    for kind, r in runs.items():
        lines.append("")
        lines.append(f"{kind}: active regions over the run {r['regions']} (-1: none; each met first inside the loop).")
    lines += ["", "Per step: the unit's FMI step and the exchanges into and out of it, over the run "
              "(timing.json: step_seconds + exchange_seconds over steps); the fine unit's free step runs when "
              "the device first reads its tool port, so it is counted under exchange.", ""]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    main()
