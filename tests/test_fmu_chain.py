"""Coarse, fine and device FMUs stepped by a hand-written multi-rate loop equal the units without FMI.

    CoarseMesh (H = 10 ms) --region-- FineMesh (h = 1 ms) --tool-- HapticDevice (h / 4)

The loop is the order the master will use: slower outputs first, fast-first stepping.
"""

import numpy as np
import pytest

from fmus.build import load_config
from models.bodyconfig import BodyConfig
from models.fe import Material, RayleighDamping
from models.units.coarse import CoarseUnit
from models.units.device import DeviceUnit
from models.units.fine import FineUnit
from orchestrator.fmi import FmuSlave
from tests.chains import coarse_interval
from tests.test_fmus import TINY

H, h, SUB = 0.01, 1e-3, 4
REGION = ("Z", "S", "f_eq0", "f_eq1", "u")
TOOL_IN = ("f_eq0", "f_eq1", "x", "normal", "v")
DEVICE = dict(preset="press", start=(0.01, 0.01, 0.023), depth=0.005)


def names(slave, prefix, key):
    """The variables of quantity ``prefix.key`` in ``slave``: one FMI 3 array, or FMI 2's entries in order."""
    from orchestrator.system import expand

    return expand(slave.variables, f"{prefix}.{key}")


def flat(values: dict) -> list:
    """A get's values in order, an array's entries in its place."""
    return [x for v in values.values() for x in (v if isinstance(v, list) else [v])]


def move(src, dst, keys):
    dst.set(src.get(keys))


def fmi_chain(paths, width, intervals, child="FineMesh", child_parameters=None, watch=()):
    coarse = FmuSlave(paths["CoarseMesh"], "coarse", {"step": H})
    fine = FmuSlave(paths[child], "fine", {"step": h} | (child_parameters or {}))
    device = FmuSlave(paths["HapticDevice"], "device", {"step": h / SUB, "operator.start": list(DEVICE["start"]),
                                                        "operator.depth": DEVICE["depth"]})
    region_keys = [n for k in REGION for n in names(coarse, "region", k)]
    region_keys += ["region.t0", "region.H", "region.version", "region.n"]
    tool_keys = [n for k in ("Z",) + TOOL_IN for n in names(fine, "tool", k)]
    tool_keys += ["tool.t0", "tool.H", "tool.version"]
    position, force = names(device, "tool", "position"), names(device, "tool", "f")
    log = []
    try:
        for s in (coarse, fine, device):
            s.setup()
        for n in range(intervals):
            move(coarse, fine, region_keys)
            for k in range(int(round(H / h))):
                t = n * H + k * h
                move(device, fine, position)
                move(fine, device, tool_keys)
                for j in range(SUB):
                    device.do_step(t + j * h / SUB, h / SUB)
                move(device, fine, force + position)
                fine.do_step(t, h)
            move(fine, coarse, names(fine, "region", "f"))
            move(device, coarse, position + force)  # picks the region
            coarse.do_step(n * H, H)
            log.append([flat(device.get(force)), flat(device.get(position))])
        watched = fine.get(list(watch))
    finally:
        for s in (coarse, fine, device):
            s.terminate()
    result = np.array(log)
    return (result, watched) if watch else result


def unit_chain(config: BodyConfig, width, intervals, coarse_step=H, with_start=False, trajectory=None):
    """The same loop without FMI; rows of (device force, device position) per coarse interval.
    ``trajectory``: a CSV of time,x,y,z for the operator instead of DEVICE's press."""
    from models.units.device import trajectory_from_csv

    layers = config.layers()
    material, damping = Material(5e3, 0.45, 1000.0), RayleighDamping(2.0, 1e-3)
    coarse = CoarseUnit(layers, material, damping, coarse_step, width)
    fine = FineUnit(layers, material, damping, h, 0, width)
    device = DeviceUnit(h / SUB, **DEVICE) if trajectory is None else \
        DeviceUnit(h / SUB, trajectory=trajectory_from_csv(trajectory))
    coarse.start()
    log = [[device.force.copy(), device.x.copy()]] if with_start else []
    for n in range(intervals):
        coarse_interval(coarse, fine, n, h, device=device)
        log.append([device.force.copy(), device.x.copy()])
    unit_chain.last_fine = fine
    return np.array(log)


@pytest.mark.parametrize("build", ["tiny", "tiny2"])
def test_fmus_in_a_multirate_loop_equal_the_units(build, request):
    # both builds, FMI 3 (arrays) and FMI 2 (scalars), are the same units
    config_dict = load_config_from_text(TINY)
    width = config_dict["width"]
    through_fmi = fmi_chain(request.getfixturevalue(build), width, 80)
    plain = unit_chain(BodyConfig.from_dict(config_dict), width, 80)
    assert np.abs(plain[:, 0]).max() > 1e-3  # N: the tool pressed the body
    assert np.abs(through_fmi - plain).max() < 1e-9 * np.abs(plain).max()


def load_config_from_text(text):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "body.toml"
        path.write_text(text)
        return load_config(path)


def test_cutting_unit_swapped_in_runs_and_cuts(tiny):
    width = load_config_from_text(TINY)["width"]
    log, watched = fmi_chain(tiny, width, 100, child="Cutting", child_parameters={"cut_force": 0.005},
                             watch=["cut.count", "field.removed"])
    assert np.all(np.isfinite(log))
    assert watched["cut.count"] > 0


def test_fine_mesh_field_output_is_the_units_displacement(tiny):
    config = load_config_from_text(TINY)
    n = 3 * config["fine_nodes"]
    _, watched = fmi_chain(tiny, config["width"], 80, watch=["field.u"])
    unit_chain(BodyConfig.from_dict(config), config["width"], 80)
    expected = unit_chain.last_fine.fine_displacement()
    assert len(watched["field.u"]) == n
    through_fmi = np.array(watched["field.u"])[: expected.size]
    assert np.abs(expected).max() > 1e-4
    assert np.abs(through_fmi - expected).max() < 1e-9 * np.abs(expected).max()


def test_coarse_reports_the_resultant_port_force(tiny):
    coarse = FmuSlave(tiny["CoarseMesh"], "coarse")
    try:
        coarse.setup()
        f = [0.0] * len(coarse.get(["region.f"])["region.f"])
        f[0], f[3], f[2] = 0.5, 0.25, -1.0  # x, x, z of two port nodes
        coarse.set({"region.f": f})
        coarse.do_step(0.0, 0.01)
        total = coarse.get(["port_force_total"])["port_force_total"]
    finally:
        coarse.terminate()
    assert total == pytest.approx([0.75, 0.0, -1.0])
