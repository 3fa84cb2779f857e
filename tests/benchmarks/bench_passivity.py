"""What the tool port's passivity controller (orchestrator/passivity.py) does, with data late and on time.

Run:  .venv/bin/python tests/benchmarks/bench_passivity.py [--out results/benchmarks/passivity.md]

The press device written from docs/ports.md alone (examples/units/press_device.py: position-controlled, not
telling the body which equivalent it used) presses the tiny body 3 mm and holds for 1 s, its inputs held
back by a delay in simulated time (tests/test_passivity.py's runs), with and without the guard, on the
undamped body and on the damped one, not telling the body which equivalent it used and telling it; and
the shipped device on palpation.toml, on time and late, with and without the guard (the FMUs of `make
fmus`). Per run: the body's largest energy while the tip holds, the largest
force, the held force's mean and spread, the force against the prompt run without the guard (RMS of the
difference over RMS of the force), and what the guard did. Deterministic: the figures do not depend on the
machine (they are not timings).
"""

import argparse
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

CASES = [("on time", 0.0, 0.0), ("1 ms late", 0.001, 0.0), ("5 ms late", 0.005, 0.0), ("20 ms late", 0.02, 0.0),
         ("100 ms late", 0.1, 0.0), ("5 ms late, jitter 10 ms", 0.005, 0.01)]


def build(folder: Path) -> tuple[Path, dict]:
    from pythonfmu3.builder import FmuBuilder

    from fmus.build import build_all, load_config
    from tests.test_fmus import TINY

    (folder / "body.toml").write_text(TINY)
    build_all(load_config(folder / "body.toml"), folder / "tiny", names=["CoarseMesh", "FineMesh"], progress=lambda *_: None)
    FmuBuilder.build_FMU(ROOT / "examples" / "units" / "press_device.py", dest=folder, canGetAndSetFMUState=True)
    return folder / "PressDevice.fmu", {"CoarseMesh": folder / "tiny" / "CoarseMesh.fmu"}


def shipped_device_rows(folder: Path) -> list[str]:
    """palpation.toml on the default build's FMUs (fmus/build, `make fmus`), the device's inputs 0, 1 and 5
    ms late, with and without the guard."""
    from orchestrator.opening import open_system
    from orchestrator.passivity import guard_tool_ports
    from tests.test_realtime_loop import DelayedInputs, recorded_run

    text = (ROOT / "models" / "systems" / "palpation.toml").read_text().replace("../../fmus/build/",
                                                                                 f"{ROOT / 'fmus' / 'build'}/")
    path = folder / "palpation.toml"
    path.write_text(text)

    def run(delay, guarded, out):
        desc, system, slaves = open_system(path)
        if delay:
            slaves["device"] = DelayedInputs(slaves["device"], delay)
        guards = guard_tool_ports(system, slaves, {"device"}) if guarded else {}
        header, data = recorded_run(desc, system, slaves, out)
        return data[:, header.index("device.rendered_force[3]")], {u: g.report() for u, g in guards.items()}

    rows, base = [], None
    for delay in (0.0, 0.001, 0.005):
        for guarded in (False, True):
            f, reports = run(delay, guarded, folder / f"palpation_{delay}_{guarded}")
            base = f if base is None else base
            rms = np.sqrt(np.mean((f - base) ** 2)) / np.sqrt(np.mean(base ** 2))
            did = "; ".join(f"{r['active_intervals']} of {r['intervals']} intervals, {1e6 * r['dissipated_J']:.2f} uJ out"
                            for u, r in sorted(reports.items()) if r["intervals"]) or "-"
            rows.append(f"| {'on time' if not delay else f'{1e3 * delay:g} ms late'} | {'yes' if guarded else 'no'} | "
                        f"{100 * rms:.2f}% | {did} |")
            print(rows[-1], flush=True)
    return rows


def main():
    import tomllib

    import tomli_w

    from tests.test_passivity import late_run, press_system

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "passivity.md")
    args = parser.parse_args()
    started = datetime.now(timezone.utc)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        press, tiny = build(folder)
        for body, tells in (("undamped", False), ("damped", False), ("undamped", True)):
            body = f"{body}, telling f_eq" if tells else body
            (folder / body).mkdir()
            path = press_system(press, tiny, folder / body)
            if body.startswith("damped"):
                text = tomllib.loads(path.read_text())
                text.pop("body")
                path.write_text(tomli_w.dumps(text))
            reference = None
            for name, delay, jitter in CASES:
                for guarded in (False, True):
                    t, e, f, reports = late_run(path, folder / body / f"{delay}_{jitter}_{guarded}", delay, jitter, guarded,
                                                tells)
                    if reference is None:
                        reference = f
                    held = t >= 0.4
                    rms = np.sqrt(np.mean((f - reference) ** 2)) / np.sqrt(np.mean(reference ** 2))
                    g = reports.get("fine0")
                    did = "-" if g is None else (f"{g['active_intervals']} of {g['intervals']} intervals, "
                                                 f"{1e6 * g['dissipated_J']:.2f} uJ out, saturated {g['saturated_intervals']}")
                    rows.append(f"| {body} | {name} | {'yes' if guarded else 'no'} | {1e6 * e[held].max():.2f} | "
                                f"{1e3 * f.max():.1f} | {1e3 * f[held].mean():.1f} / {1e3 * f[held].std():.2f} | "
                                f"{100 * rms:.1f}% | {did} |")
                    print(rows[-1], flush=True)
        shipped = shipped_device_rows(folder)
    lines = ["# Passivity at the tool port: the guard with data late and on time", "",
             f"Run {started:%Y-%m-%d %H:%M} UTC by `.venv/bin/python tests/benchmarks/bench_passivity.py`; deterministic "
             "(delays in simulated time), so the figures do not depend on the machine. The press device "
             "(examples/units/press_device.py, not telling the body which equivalent it used) presses the tiny "
             "body 3 mm in 0.3 s and holds to 1 s; held: from 0.4 s on. RMS: the force against the first row of "
             "its body (on time, no guard).", "",
             "| body | device's inputs | guard | body's largest energy held (uJ) | largest force (mN) | "
             "held force mean / spread (mN) | force RMS against on time, no guard | what the guard did |",
             "|---|---|---|---:|---:|---:|---:|---|", *rows, "",
             "The shipped device (HapticDevice: operator spring, the late-data rules, telling f_eq) on "
             "models/systems/palpation.toml (the paper's body, damped), its inputs held back, with and without the "
             "guard; RMS: the rendered force against the prompt run without the guard.", "",
             "| device's inputs | guard | rendered force RMS against on time, no guard | what the guard did (fine0; fine1) |",
             "|---|---|---:|---|", *shipped, ""]
    args.out.write_text("\n".join(lines))
    print(args.out.read_text())


if __name__ == "__main__":
    main()
