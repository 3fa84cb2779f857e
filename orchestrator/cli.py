"""The norton-cosim command line: parses arguments and calls library functions, nothing else."""

import argparse
import json
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path


def _version() -> str:
    try:
        return version("norton-cosim")
    except PackageNotFoundError:
        return "unknown"


def _port(text: str):
    name, sep, role = text.partition(":")
    if not sep or role not in ("provider", "consumer") or not name:
        raise argparse.ArgumentTypeError(f"expected NAME:provider or NAME:consumer, got {text!r}")
    return name, role


def cmd_build(args) -> int:
    from fmus.build import build_all, load_config
    from orchestrator.conformance import check_fmu

    config = load_config(args.config)
    paths = build_all(config, args.out, fmi=args.fmi)
    failed = False
    for path in paths:
        if args.no_validate:
            print(f"built {path}")
            continue
        problems = check_fmu(path)
        failed |= bool(problems)
        print(f"built {path}: " + ("conforms" if not problems else f"{len(problems)} problems"))
        for p in problems:
            print(f"  {p}")
    return 1 if failed else 0


def cmd_check(args) -> int:
    from orchestrator.conformance import check_fmu
    from orchestrator.errors import ScenarioError

    if args.behaviour and (not args.port or len(args.port) != 1):
        raise ScenarioError(["--behaviour needs the one port to run the unit on: --port NAME:ROLE (tool:consumer)"])
    status = 0
    for fmu in args.fmu:
        ports = dict(args.port) if args.port else None
        problems = check_fmu(fmu, ports, validate_model=not args.ports_only)
        if problems:
            status = 1
            print(f"{fmu}: {len(problems)} problem{'s' if len(problems) > 1 else ''}")
            for p in problems:
                print(f"  {p}")
        else:
            print(f"{fmu}: conforms")
        if args.behaviour and not problems:
            status = max(status, _behaviour(fmu, *args.port[0], args))
    return status


def _parameters(items) -> dict:
    """NAME=VALUE pairs as a dict, each VALUE read as TOML, a bare word (sign, nan) as a string."""
    import re
    import tomllib

    from orchestrator.errors import ScenarioError

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ScenarioError([f"--parameter {item!r}: expected NAME=VALUE"])
        word = re.fullmatch(r"[A-Za-z_][\w.-]*", value.strip()) and value.strip() not in ("true", "false")
        try:
            out[name.strip()] = value.strip() if word else tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[name.strip()] = value
    return out


def _behaviour(fmu, port, role, args) -> int:
    from fmus.build import DEFAULT_OUT
    from orchestrator.behaviour import FAIL, against, check_behaviour

    findings = check_behaviour(fmu, port, role, args.partners or DEFAULT_OUT, args.seconds,
                               _parameters(args.parameter))
    failed = [f for f in findings if f.status == FAIL]
    partner = against(fmu, port, role)
    print(f"{fmu}: behaviour on {port} as {role}, {args.seconds:g} s against {partner}: "
          f"{len(failed)} rule{'s' if len(failed) != 1 else ''} broken")
    for f in findings:
        print(f"  {f.line()}")
    return 1 if failed else 0


def cmd_run(args) -> int:
    from orchestrator.opening import check_units, consistency_warnings, stale_warnings
    from orchestrator.run import run_system

    if args.check_only:
        desc, system = check_units(args.file)
        for line in stale_warnings(desc) + consistency_warnings(desc, system):
            print(f"warning: {line}", file=sys.stderr)
        print(f"{args.file}: {len(desc.units)} units, {len(system.links)} links, base tick {float(system.base_tick):g} s: "
              "ready to run")
        return 0
    folder = run_system(args.file, stop_time=args.stop_time, out=args.out, real_time=args.real_time or None,
                        execution="concurrent" if args.concurrent else "haptic-loop" if args.haptic_loop else None)
    print(timing_summary(json.loads((folder / "timing.json").read_text())))
    print(f"results in {folder}")
    return 0


def timing_summary(timing: dict) -> str:
    """How fast a run went (timing.json): one line, and for a real-time run a second with the deadlines
    each unit missed and the worst lag behind the wall clock, and one per unit on the wall clock."""
    loop = timing.get("loop_real_time_factor")
    opened = timing.get("open_seconds")
    text = (f"simulated {timing['simulated_seconds']:g} s in {timing['wall_seconds']:.2f} s: set-up "
            f"{timing['setup_seconds']:.2f} s, stepping loop " + ("-" if loop is None else f"{loop:.2f}x real time")
            + ("" if opened is None else f" (before them, {opened:.2f} s to open the description and its FMUs)"))
    paced = timing.get("real_time")
    if paced:
        misses = paced["deadline_misses"]
        per_unit = ", ".join(f"{u} {n:,} of {timing['units'][u]['steps']:,}" for u, n in misses.items())
        lag = paced["worst_lag_seconds"] * 1e3
        if any(misses.values()):
            text += f"\nreal time NOT kept: deadlines missed by {per_unit} steps; worst lag {lag:.1f} ms"
        else:
            text += f"\nreal time kept: no deadline missed; worst lag {lag:.2f} ms"
        for u, loop in (paced.get("on_the_clock") or {}).items():
            if loop:
                late, age = loop["lateness"], loop["input_age"]
                text += (f"\n{u} on the wall clock: {loop['steps']:,} steps, lateness p50 / p99.9 / max "
                         f"{late['p50'] * 1e3:.2f} / {late['p99.9'] * 1e3:.2f} / {late['max'] * 1e3:.2f} ms; its data's age "
                         f"p50 / max {age['p50'] * 1e3:.2f} / {age['max'] * 1e3:.2f} ms")
    return text


def cmd_live(args) -> int:
    from orchestrator.live import main_live

    return main_live(args)


def cmd_sweep(args) -> int:
    from orchestrator.sweep import sweep

    folder = sweep(args.file, args.grid, out=args.out, workers=args.workers, scheduler=args.scheduler,
                   metric=args.metric)
    print(f"results in {folder}")
    return 0


def cmd_export(args) -> int:
    from orchestrator.exchange import write_osp, write_ssp

    if not (args.osp or args.ssp):
        from orchestrator.errors import ScenarioError

        raise ScenarioError("export: give --osp DIR and/or --ssp FILE")
    for out in ([write_osp(args.file, args.osp)] if args.osp else []) + ([write_ssp(args.file, args.ssp)] if args.ssp else []):
        print(f"wrote {out}")
    return 0


def cmd_import(args) -> int:
    from orchestrator.exchange import read_ssp

    print(f"wrote {read_ssp(args.archive, args.out)}")
    return 0


def cmd_plot(args) -> int:
    from orchestrator.plot import replot

    for out in replot(args.result):
        print(f"wrote {out}")
    return 0


def cmd_describe(args) -> int:
    from orchestrator.describe import reference

    text = reference(args.fmu, units_doc=args.units_doc) + "\n"
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="norton-cosim",
        description="Multi-rate finite-element haptics as an FMI co-simulation (Norton-equivalent coupling).",
        epilog="`make demo` runs the default co-simulation (models/systems/palpation.toml).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command")
    r = sub.add_parser("run", help="run a system description")
    r.add_argument("file", type=Path)
    r.add_argument("--stop-time", type=float, help="override the description's stop time, s")
    r.add_argument("--out", type=Path, help="results folder (default: results/<system>-<timestamp>)")
    r.add_argument("--real-time", action="store_true", help="pace to the wall clock and count missed deadlines")
    r.add_argument("--concurrent", action="store_true",
                   help="each unit in a worker process of its own (execution = \"concurrent\")")
    r.add_argument("--haptic-loop", action="store_true",
                   help="the fastest unit (the device) in a process of its own on the wall clock, never waiting; "
                        "the others in this one, kept to the clock (execution = \"haptic-loop\")")
    r.add_argument("--check-only", action="store_true",
                   help="check the description against its FMUs and stop (nothing is run or written)")
    r.set_defaults(func=cmd_run)
    lv = sub.add_parser("live", help="run a system on the wall clock and touch it from a browser page "
                        "(or drive it from a device through the UDP bridge)")
    lv.add_argument("system", type=Path)
    lv.add_argument("--port", type=int, default=8765, help="the page's port on 127.0.0.1 (0: any free one)")
    lv.add_argument("--operator", choices=("mouse", "bridge", "script"),
                    help="who drives the device: the page's pointer (default), a device through the bridge "
                         "(the default with --udp-port), or the description's script (the page watches)")
    lv.add_argument("--udp-port", type=int, help="the device bridge's UDP port on 127.0.0.1 (default 8766 "
                    "with --operator bridge)")
    lv.add_argument("--stop-time", type=float, default=600.0, help="simulated seconds per run (default 600)")
    lv.add_argument("--results", type=Path, default=Path("results"), help="where the run folders go")
    lv.add_argument("--fps", type=float, default=30.0, help="page updates per second (default 30)")
    lv.add_argument("--sequential", action="store_true", help="step the device with the master (it waits for the "
                    "body; replay.toml gives the run again exactly) instead of on the wall clock (the haptic loop)")
    lv.set_defaults(func=cmd_live)
    w = sub.add_parser("sweep", help="run a description for every combination of a parameter grid")
    w.add_argument("file", type=Path)
    w.add_argument("--grid", action="append", required=True, metavar="NAMES=VALUES",
                   help="'unit.param[,unit.param...]=v1,v2,...' (repeat to multiply grids)")
    w.add_argument("--workers", type=int, help="local processes (default: one per core)")
    w.add_argument("--scheduler", help="address of a Dask distributed scheduler to run on instead")
    w.add_argument("--metric", help="summary figure's y axis, e.g. 'peak:device.rendered_force[3]'")
    w.add_argument("--out", type=Path, help="sweep folder (default: results/<system>-sweep-<timestamp>)")
    w.set_defaults(func=cmd_sweep)
    e = sub.add_parser("export", help="write a description as an OSP system structure and/or an SSP archive")
    e.add_argument("file", type=Path)
    e.add_argument("--osp", type=Path, metavar="DIR", help="folder for OspSystemStructure.xml (libcosim)")
    e.add_argument("--ssp", type=Path, metavar="FILE", help="SSP archive to write (.ssp)")
    e.set_defaults(func=cmd_export)
    i = sub.add_parser("import", help="unpack an SSP archive written by export and write a description")
    i.add_argument("archive", type=Path)
    i.add_argument("--out", type=Path, required=True, help="folder for the FMUs and <system>.toml")
    i.set_defaults(func=cmd_import)
    p = sub.add_parser("plot", help="draw a run's figures again from its results folder, or a sweep's summary")
    p.add_argument("result", type=Path)
    p.set_defaults(func=cmd_plot)
    b = sub.add_parser("build", help="build the FMUs (CoarseMesh, FineMesh, HapticDevice, Cutting)")
    b.add_argument("--config", type=Path, help="build configuration (TOML); default: the paper's body")
    b.add_argument("--fmi", type=int, choices=(3, 2), default=3,
                   help="FMI version: 3 (default; one array variable per port quantity) or 2 (scalars, for "
                   "FMI 2-only tools such as libcosim)")
    b.add_argument("--out", type=Path, help="where to write the FMUs (default: fmus/build, and fmus/build/fmi2 "
                   "for --fmi 2)")
    b.add_argument("--no-validate", action="store_true", help="skip fmpy validation and the port check")
    b.set_defaults(func=cmd_build)
    d = sub.add_parser("describe", help="every parameter, input and output of FMUs, as a Markdown reference")
    d.add_argument("fmu", nargs="+", type=Path)
    d.add_argument("--out", type=Path, help="write to this file instead of printing")
    d.add_argument("--units-doc", action="store_true",
                   help="under docs/units.md's heading (our default build's units: `make units-doc`)")
    d.set_defaults(func=cmd_describe)
    _check_parser(sub)
    return parser


def _check_parser(sub):
    """``norton-cosim check``'s arguments."""
    c = sub.add_parser("check", help="check FMUs: fmpy validation plus the Norton port rules")
    c.add_argument("fmu", nargs="+", type=Path)
    c.add_argument("--port", action="append", type=_port, metavar="NAME:ROLE",
                   help="port to check, role provider or consumer (default: the ports the FMU appears to offer)")
    c.add_argument("--ports-only", action="store_true", help="skip fmpy's validation (slow on wide ports)")
    c.add_argument("--behaviour", action="store_true",
                   help="also run the unit briefly against reference partners on its --port and report the port "
                   "rules its behaviour breaks (a consumer of the tool port so far)")
    c.add_argument("--partners", type=Path, help="folder of the default build's FMUs the unit runs against "
                   "(default: where `norton-cosim build` writes them)")
    c.add_argument("--seconds", type=float, default=1.0, help="simulated seconds of the behavioural run (default 1)")
    c.add_argument("--parameter", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the unit for the behavioural run (VALUE as in TOML; repeatable)")
    c.set_defaults(func=cmd_check)


def main(argv=None) -> int:
    from orchestrator.errors import CosimError, Interrupted

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except Interrupted as exc:
        print(f"stopped: {exc}", file=sys.stderr)
        return 130
    except Exception as exc:
        # models/ is imported only by the commands that use it (build): pythonfmu FMUs run in this
        # interpreter and import the models/ they carry, unless the host has imported its own first
        models_error = getattr(sys.modules.get("models.errors"), "ModelError", ())
        if isinstance(exc, (CosimError, models_error)):
            print(f"error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
