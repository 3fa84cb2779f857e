"""Writing a system description back: the one writer of descriptions. What a run writes as run.toml
(what ran, runnable again), what a sweep runs for each point of its grid, what the live session runs are
all ``resolved_description``'s dict, changed where they differ."""

from pathlib import Path

from orchestrator.opening import start_values


def resolved_description(desc, system, stop: float, real_time: bool) -> dict:
    """The description exactly as it runs: command-line overrides applied, FMU and file paths absolute,
    every connection and record. ``norton-cosim run`` of it runs the same system again."""
    units = {}
    for u in desc.units.values():
        entry = {"fmu": str(u.fmu), "step": u.step}
        own = {k: v for k, v in start_values(desc, system, u.name).items() if k in u.parameters}
        if own:
            entry["parameters"] = own
        if u.active_when:
            entry["active_when"] = str(u.active_when)
        if u.overlap:
            entry["overlap"] = True
        units[u.name] = entry
    data = {"name": desc.name, "stop_time": stop, "start_time": desc.start_time, "base_tick": float(system.base_tick),
            "real_time": bool(real_time), "algorithm": desc.algorithm, "execution": desc.execution}
    for key in ("output_interval", "visual_interval"):
        if getattr(desc, key) is not None:
            data[key] = getattr(desc, key)
    if desc.body:
        data["body"] = dict(desc.body)
    data["units"] = units
    data["connections"] = [{c.kind: [".".join(c.source), ".".join(c.target)]}
                           | ({"active_when": str(c.condition)} if c.condition else {}) for c in desc.connections]
    record = {k: [".".join(e) for e in v] for k, v in (("signals", desc.record_signals), ("fields", desc.record_fields))
              if v}
    if record:
        data["record"] = record
    return data


def write_resolved(desc, system, folder: Path, stop: float, real_time: bool):
    """run.toml: what ran (resolved_description), with the base tick's counts per unit as a comment."""
    import tomli_w

    ticks = ", ".join(f"{u} {k}" for u, k in system.ticks.items())
    (folder / "run.toml").write_text(
        f"# What ran, as a description: `norton-cosim run {folder / 'run.toml'}` runs it again.\n"
        f"# {len(system.links)} links between the units; base ticks per step: {ticks}\n"
        + tomli_w.dumps(resolved_description(desc, system, stop, real_time)))
