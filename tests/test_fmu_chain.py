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
REGION = ("Z", "f_eq0", "f_eq1", "u")
TOOL_IN = ("f_eq0", "f_eq1", "x", "normal", "v")
DEVICE = dict(preset="press", start=(0.01, 0.01, 0.023), depth=0.005)


def names(prefix, key, n, matrix=False):
    if matrix:
        return [f"{prefix}.{key}[{i + 1},{j + 1}]" for i in range(n) for j in range(n)]
    return [f"{prefix}.{key}[{i + 1}]" for i in range(n)]


def move(src, dst, keys):
    dst.set(src.get(keys))


def fmi_chain(paths, width, intervals, child="FineMesh", child_parameters=None, watch=()):
    coarse = FmuSlave(paths["CoarseMesh"], "coarse", {"step": H})
    fine = FmuSlave(paths[child], "fine", {"step": h} | (child_parameters or {}))
    device = FmuSlave(paths["HapticDevice"], "device", {"step": h / SUB, "operator.start[1]": DEVICE["start"][0],
                                                        "operator.start[2]": DEVICE["start"][1],
                                                        "operator.start[3]": DEVICE["start"][2],
                                                        "operator.depth": DEVICE["depth"]})
    region_keys = [n for k in REGION for n in names("region", k, width, k == "Z")]
    region_keys += ["region.t0", "region.H", "region.version", "region.n"]
    tool_keys = names("tool", "Z", 3, True) + [n for k in TOOL_IN for n in names("tool", k, 3)]
    tool_keys += ["tool.t0", "tool.H", "tool.version"]
    log = []
    try:
        for s in (coarse, fine, device):
            s.setup()
        for n in range(intervals):
            move(coarse, fine, region_keys)
            for k in range(int(round(H / h))):
                t = n * H + k * h
                move(device, fine, names("tool", "position", 3))
                move(fine, device, tool_keys)
                for j in range(SUB):
                    device.do_step(t + j * h / SUB, h / SUB)
                move(device, fine, names("tool", "f", 3) + names("tool", "position", 3))
                fine.do_step(t, h)
            move(fine, coarse, names("region", "f", width))
            move(device, coarse, names("tool", "position", 3) + names("tool", "f", 3))  # picks the region
            coarse.do_step(n * H, H)
            log.append([device.get(names("tool", "f", 3)).values(), device.get(names("tool", "position", 3)).values()])
        watched = fine.get(list(watch))
    finally:
        for s in (coarse, fine, device):
            s.terminate()
    result = np.array([[list(a), list(b)] for a, b in log])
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


def test_fmus_in_a_multirate_loop_equal_the_units(tiny):
    config_dict = load_config_from_text(TINY)
    width = config_dict["width"]
    through_fmi = fmi_chain(tiny, width, 80)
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
                             watch=["cut.count", "field.removed[1]"])
    assert np.all(np.isfinite(log))
    assert watched["cut.count"] > 0


def test_fine_mesh_field_output_is_the_units_displacement(tiny):
    config = load_config_from_text(TINY)
    n = 3 * config["fine_nodes"]
    field_names = [f"field.u[{i + 1}]" for i in range(n)]
    _, watched = fmi_chain(tiny, config["width"], 80, watch=field_names)
    unit_chain(BodyConfig.from_dict(config), config["width"], 80)
    expected = unit_chain.last_fine.fine_displacement()
    through_fmi = np.array([watched[k] for k in field_names])[: expected.size]
    assert np.abs(expected).max() > 1e-4
    assert np.abs(through_fmi - expected).max() < 1e-9 * np.abs(expected).max()


def test_coarse_reports_the_resultant_port_force(tiny):
    coarse = FmuSlave(tiny["CoarseMesh"], "coarse")
    try:
        coarse.setup()
        coarse.set({"region.f[1]": 0.5, "region.f[4]": 0.25, "region.f[3]": -1.0})  # x, x, z of two port nodes
        coarse.do_step(0.0, 0.01)
        total = coarse.get([f"port_force_total[{i}]" for i in (1, 2, 3)])
    finally:
        coarse.terminate()
    assert list(total.values()) == pytest.approx([0.75, 0.0, -1.0])
