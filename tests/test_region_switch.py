"""Switching the active child region as the tool slides: coarse hand-over and release, without FMI.

    region 0 (x 2..6 cm) | region 1 (x 6..10 cm): the tool presses in region 0 and slides into region 1.
"""

import numpy as np

from models.body import SOFT_TISSUE
from models.bodyconfig import BodyConfig
from models.units.coarse import CoarseUnit
from models.units.device import DeviceUnit
from models.units.fine import FineUnit
from orchestrator.fmi import FmuSlave
from tests.chains import coarse_interval, hand_region_data
from tests.layered import DAMPED
from tests.test_fmus import tiny  # noqa: F401 (session fixture)

H_FINE, M = 1e-3, 10


def slide(intervals=300):
    layers = BodyConfig().layers()
    coarse = CoarseUnit(layers, SOFT_TISSUE, DAMPED, M * H_FINE, 135)
    fines = [FineUnit(layers, SOFT_TISSUE, DAMPED, H_FINE, r, 135) for r in range(2)]
    device = DeviceUnit(H_FINE, preset="press-and-slide", slide=0.04)
    coarse.start()
    log, takeovers, active = [], [], coarse.active
    for n in range(intervals):
        fine = fines[coarse.active]
        if coarse.active != active:
            hand_region_data(coarse, fine)
            handed = coarse.hand_over()
            fine.take_over(*handed)
            takeovers.append((handed, fine.release()))
            active = coarse.active

        def record(t, fine=fine):
            log.append((t, device.x[0], device.rendered_force[2], coarse.active, coarse.energy() + fine.energy()))

        coarse_interval(coarse, fine, n, H_FINE, device=device, on_step=record)
    return coarse, np.array(log), takeovers


def test_sliding_tool_switches_region_once_and_the_child_starts_from_the_parent():
    coarse, log, takeovers = slide()
    assert coarse.switches == 1 and coarse.active == 1
    switch = np.flatnonzero(np.diff(log[:, 3]))[0]
    assert 0.06 < log[switch, 1] < 0.066  # switched just past the border, by the hysteresis margin
    (handed, released), = takeovers
    # right after the hand-over the child sits exactly where the parent was, node for node
    for parent_side, child_side in zip(handed, released):
        assert np.abs(child_side - parent_side).max() <= 1e-12 + 1e-9 * np.abs(parent_side).max()
    assert np.abs(handed[0]).max() > 1e-4  # m: the body was indented when the switch happened


def test_switch_keeps_contact_energy_and_force_bounded():
    _, log, _ = slide()
    switch = np.flatnonzero(np.diff(log[:, 3]))[0]
    force, energy = log[:, 2], log[:, 4]
    assert np.all(np.isfinite(energy)) and energy.max() < 10 * energy[switch]
    assert force[switch - 5: switch + 20].min() > 0  # the tool stays in contact across the switch
    # Measured, not good enough yet: the new child starts from the parent's coarse picture of the
    # indentation, so the force drops by about half its value at the switch (0.022 of 0.041 N in one
    # run; step-to-step ringing while sliding reaches 0.020 N). Bound it so a worse hand-over fails.
    jump = np.abs(np.diff(force[switch - 2: switch + 3])).max()
    assert jump < 0.6 * force[switch - 20: switch].mean()


def test_coarse_fmu_switches_and_publishes_a_hand_over(tiny):  # noqa: F811
    coarse = FmuSlave(tiny["CoarseMesh"], "coarse")
    try:
        coarse.setup()
        assert coarse.get(["active_region", "handover.version"]) == {"active_region": 0, "handover.version": 0}
        coarse.set({"tool_position[1]": 0.03, "tool_position[2]": 0.03, "tool_position[3]": 0.03})  # over region 1
        coarse.do_step(0.0, 0.01)
        assert coarse.get(["active_region", "handover.version"]) == {"active_region": 1, "handover.version": 1}
        coarse.do_step(0.01, 0.01)  # staying there: no further switch
        assert coarse.get(["handover.version"])["handover.version"] == 1
    finally:
        coarse.terminate()
