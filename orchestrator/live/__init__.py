"""`norton-cosim live`: a system run on the wall clock, touched from a browser page or a device bridge.

The session runs the system with the device on the wall clock in a worker (the haptic loop; with
``sequential``, in the master's process in sequential real time), the master in the main thread, the web
server in a thread, the UDP bridge in a process of its own. Each run (the first, and a new one after the page's
reset or swap) is a run folder like a batch run's, with operator.csv (the hand's path) and replay.toml
(the same run again from that path, without the clock) beside it.
"""

import sys
import tempfile
from pathlib import Path

from orchestrator.errors import Interrupted, ScenarioError

OPERATORS = ("mouse", "bridge", "script")
SWAPS = {"FineMesh.fmu": "Cutting.fmu", "Cutting.fmu": "FineMesh.fmu"}  # what the page's swap exchanges


def variant(desc, system, stop: float, operator: str, swapped: bool, folder: Path, device: str,
            sequential: bool = False) -> Path:
    """The description as the live session runs it: the device on the wall clock (the haptic loop), or
    stepped by the master (``sequential``); ``operator`` on the device (its hand starting at
    operator.start), every fine unit's FMU exchanged for the cutting unit's (or back) when ``swapped``,
    paths absolute. Written into ``folder``; returns its path."""
    import tomli_w

    from orchestrator.writing import resolved_description

    data = resolved_description(desc, system, stop, True)
    data["execution"] = "sequential" if sequential else "haptic-loop"
    parameters = data["units"][device].setdefault("parameters", {})
    parameters["operator"] = operator
    if operator != "script":
        start = parameters.get("operator.start", system.variables[device]["operator.start"].start)
        parameters["operator.target"] = [float(x) for x in (start if isinstance(start, (list, tuple)) else
                                                            str(start).split())]
    if swapped:
        for unit in data["units"].values():
            fmu = Path(unit["fmu"])
            if fmu.name in SWAPS and (fmu.parent / SWAPS[fmu.name]).is_file():
                unit["fmu"] = str(fmu.parent / SWAPS[fmu.name])
    path = folder / ("swapped.toml" if swapped else "live.toml")
    path.write_text(tomli_w.dumps(data))
    return path


def can_swap(desc) -> bool:
    return any(u.fmu.name in SWAPS and (u.fmu.parent / SWAPS[u.fmu.name]).is_file() for u in desc.units.values())


def live(path, port: int = 8765, results=Path("results"), operator: str | None = None, stop_time: float = 600.0,
         udp_port: int | None = None, fps: float = 30.0, say=print, sequential: bool = False) -> list[Path]:
    """Run ``path`` live until its stop time, the page's stop or Ctrl-C (Interrupted). Returns the run
    folders, one per run of the session (a reset or a swap starts another). The device steps on the wall
    clock (the haptic loop) unless ``sequential``."""
    from orchestrator.live.link import Hub, LiveLink, device_unit
    from orchestrator.live.server import Server
    from orchestrator.opening import check_system
    from orchestrator.run import run_system

    operator = operator or ("bridge" if udp_port is not None else "mouse")
    if operator not in OPERATORS:
        raise ScenarioError(f"--operator: {operator!r} is none of {', '.join(OPERATORS)}")
    desc, system = check_system(path)
    device = device_unit(system)
    if device is None or "operator" not in system.variables[device]:
        raise ScenarioError([f"{desc.path}: no unit has the parameters operator and operator.target: "
                             "a live run drives a device unit (HapticDevice, built by this version)"])
    if "tool.position" not in system.variables[device]:  # FMI 2: tool.position[1], ...
        raise ScenarioError([f"{desc.path}: unit {device}: a live run reads the FMI 3 build's array ports; this "
                             "FMU is an FMI 2 build (build it without --fmi 2)"])
    hub = Hub(can_swap=can_swap(desc))
    server = Server(hub, port, fps).start()
    bridge = None
    folders, swapped = [], False
    try:
        if operator == "bridge":
            from orchestrator.live.bridge import Bridge

            bridge = Bridge(8766 if udp_port is None else udp_port)
        with tempfile.TemporaryDirectory(prefix="norton-live-") as work:
            say(f"live: open http://127.0.0.1:{server.port}/ (Ctrl-C stops; results in {results}/)"
                + (f"; device bridge on udp://127.0.0.1:{bridge.port}" if bridge else ""), flush=True)
            current = variant(desc, system, stop_time, operator, swapped, Path(work), device, sequential)
            while True:
                links = []

                def attach(d, s, slaves, pacer, folder):
                    links.append(LiveLink(hub, d, s, slaves, pacer, folder, fps, bridge=bridge))
                    return links

                try:
                    folder = run_system(current, results, progress=False, real_time=True, attach=attach)
                except Interrupted:
                    if links:
                        folders.append(links[0].folder)
                    raise
                folders.append(folder)
                ended = links[0].ended_by if links else None
                dropped = links[0].pacer.dropped if links and links[0].pacer is not None else 0.0
                say(f"live: run in {folder}" + (f" ({ended})" if ended else "")
                    + (f"; the body fell behind the clock by {dropped:.2f} s in all, dropped, not caught up"
                       if dropped > 0.05 else ""), flush=True)
                if ended == "swap" and hub.can_swap:
                    swapped = not swapped
                    current = variant(desc, system, stop_time, operator, swapped, Path(work), device, sequential)
                elif ended == "swap":
                    say(f"live: no {' or '.join(SWAPS)} beside this description's FMUs to swap with: the run starts "
                        "again as it was", flush=True)
                if ended not in ("reset", "swap"):
                    return folders
    finally:
        server.stop()
        if bridge is not None:
            say(_hand_guard_line(bridge.guard_report()), flush=True)
            bridge.stop()


def _hand_guard_line(report: dict) -> str:
    """The session's last word on the bridge's passivity controller (orchestrator.passivity.HandPassivity)."""
    line = (f"live: the bridge's passivity controller damped {report['damped']} of {report['replies']} replies, "
            f"taking {report['taken_J'] * 1e3:.3g} mJ from the force rendered to the hand")
    if report["saturated"]:
        line += (f"; in {report['saturated']} it needed more than its largest damper: there the hand may have been "
                 "given energy")
    return line


def main_live(args) -> int:
    """The CLI's `live` (orchestrator/cli.py)."""
    try:
        live(args.system, port=args.port, results=Path(args.results), operator=args.operator,
             stop_time=args.stop_time, udp_port=args.udp_port, fps=args.fps, sequential=args.sequential)
    except Interrupted as exc:
        print(f"live: {exc}", file=sys.stderr)
        return 130
    return 0
