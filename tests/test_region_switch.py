"""Switching the active child region as the tool slides, against a monolithic reference (no FMI).

    region 0 (x 2..6 cm) and region 1 (x 4..8 cm) overlap over x 4..6 cm; the tool presses at
    x = 3.5 cm and slides 3 cm along x, so the active child changes once, in the overlap.

The reference is the body refined over both regions and solved as one system at the fine step
(reference.body), with the same device. The same switch runs on the paper's Hex20 block and
on that block cut into Tet10 (each brick into six; regions of the tetrahedra whose centroids lie in
the bricks' regions, Tet10 children split 2 x 2 x 2 into eight).
"""

import functools

import numpy as np
import pytest

from models.body import SOFT_TISSUE
from models.bodyconfig import BodyConfig
from models.fe import box_mesh
from models.units.coarse import CoarseUnit
from models.units.device import DeviceUnit
from models.units.fine import FineUnit
from reference.body import ReferenceBody, covering
from orchestrator.fmi import FmuSlave
from tests.chains import TOOL_KEYS, coarse_interval, hand_region_data
from tests.layered import DAMPED

H_FINE, M, INTERVALS = 1e-3, 10, 300
PRESS_AND_SLIDE = dict(preset="press-and-slide")


def slide(intervals=INTERVALS, config=BodyConfig(), outside="auto", **device):
    """Co-simulation with the units: log rows (t, tool x, rendered force z, active region, energy)."""
    layers = config.layers()
    width = config.port_width(layers)
    coarse = CoarseUnit(layers, SOFT_TISSUE, DAMPED, M * H_FINE, width, outside=outside)
    fines = [FineUnit(layers, SOFT_TISSUE, DAMPED, H_FINE, r, width) for r in range(len(layers.regions))]
    device = DeviceUnit(H_FINE, **(PRESS_AND_SLIDE | device))
    coarse.start()
    log, switches, active = [], [], coarse.active
    for n in range(intervals):
        fine = fines[coarse.active]
        if coarse.active != active:
            old = fines[active]
            before = old.contact_point_for(device.x).L @ old.fine_displacement()
            hand_region_data(coarse, fine)
            handed = coarse.hand_over()
            fine.take_over(*handed, device.force, device.x)
            after = fine.contact_point_for(device.x).L @ fine.fine_displacement()
            switches.append(dict(handed=handed, started=fine.release(), fine=fine, before=before, after=after))
            active = coarse.active

        def record(t, fine=fine):
            log.append((t, device.x[0], device.rendered_force[2], coarse.active, coarse.energy() + fine.energy()))

        coarse_interval(coarse, fine, n, H_FINE, device=device, on_step=record)
    return coarse, np.array(log), switches


def reference(steps, config=BodyConfig(), **device):
    """The monolithic body under the same device: log rows as ``slide``'s (region -1)."""
    body = ReferenceBody(covering(config).layers(), SOFT_TISSUE, DAMPED, H_FINE)
    device = DeviceUnit(H_FINE, **(PRESS_AND_SLIDE | device))
    log = []
    for k in range(steps):
        t = k * H_FINE
        port = body.tool_outputs(device.x, t)
        device.set_tool(**{key: port[key] for key in TOOL_KEYS})
        device.step(t)
        body.step(t, device.x, device.force)
        log.append((t + H_FINE, device.x[0], device.rendered_force[2], -1, body.energy()))
    return np.array(log)


def tet_block() -> BodyConfig:
    """The paper's block as Tet10 (box_mesh: six per brick), bottom fixed, the bricks' two regions."""
    mesh = box_mesh("Tet10", 5, 4, 2, size=(0.10, 0.08, 0.04))
    return BodyConfig(element="Tet10", child_element="Tet10", nodes=tuple(map(tuple, mesh.nodes.tolist())),
                      cells=tuple(map(tuple, mesh.cells.tolist())), fixed_box=((-1, -1, -1e-9), (1, 1, 1e-9)),
                      region_boxes=(((0.02, 0.02, 0.02), (0.06, 0.06, 0.04)), ((0.04, 0.02, 0.02), (0.08, 0.06, 0.04))))


@functools.cache
def _runs(body: str) -> dict:
    config = BodyConfig() if body == "hex20" else tet_block()
    coarse, log, switches = slide(config=config)
    return dict(coarse=coarse, log=log, switches=switches, ref=reference(len(log), config=config))


@pytest.fixture(scope="module", params=["hex20", "tet10"])
def runs(request):
    return _runs(request.param)


def test_sliding_tool_switches_once_in_the_middle_of_the_overlap(runs):
    coarse, log, switches = runs["coarse"], runs["log"], runs["switches"]
    assert coarse.switches == 1 and coarse.active == 1 and len(switches) == 1
    switch = np.flatnonzero(np.diff(log[:, 3]))[0]
    # deeper in region 1 than in region 0 by the hysteresis (0.1 of 4 cm): 2 x - 10 cm > 0.4 cm
    assert 0.052 < log[switch, 1] < 0.0526


def test_new_child_starts_on_the_parent_and_keeps_the_dent_under_the_tool(runs):
    s, = runs["switches"]
    fine = s["fine"]
    shared = np.isin(fine.parent_nodes, fine.body.region.shared_nodes)
    handed_u = s["handed"][0].reshape(-1, 3)[shared]
    started_u = s["started"][0].reshape(-1, 3)[shared]
    assert np.abs(started_u - handed_u).max() <= 1e-12 + 1e-9 * np.abs(handed_u).max()  # on the parent there
    # under the tool, the new child's static rebuild lands on the old child's dynamic dent
    assert s["before"][2] < -5e-4  # m: the body was indented
    assert abs(s["after"][2] - s["before"][2]) < 0.02 * abs(s["before"][2])


def test_rendered_force_has_no_jump_beyond_the_monolithic_reference_at_the_switch(runs):
    log, ref = runs["log"], runs["ref"]
    switch = np.flatnonzero(np.diff(log[:, 3]))[0]
    window = slice(switch - 2, switch + 300)  # the switch and the 0.3 s after it
    jump = np.abs(np.diff(log[window, 2])).max()
    ref_jump = np.abs(np.diff(ref[window, 2])).max()
    level = ref[window, 2].mean()
    assert level > 0.02  # N: pressing
    assert jump <= ref_jump + 0.05 * level
    # and it follows the reference all along the slide
    pressing = ref[:, 2] > 0.005
    assert np.abs(log[pressing, 2] - ref[pressing, 2]).max() < 0.05 * ref[:, 2].max()


def test_energy_stays_bounded_by_the_reference(runs):
    log, ref = runs["log"], runs["ref"]
    assert np.all(np.isfinite(log[:, 4]))
    assert log[:, 4].max() < 1.2 * ref[:, 4].max()


def test_coarse_fmu_switches_and_publishes_a_hand_over(tiny):
    coarse = FmuSlave(tiny["CoarseMesh"], "coarse")
    try:
        coarse.setup()
        assert coarse.get(["active_region", "handover.version"]) == {"active_region": 0, "handover.version": 0}
        coarse.set({"tool.position": [0.03, 0.03, 0.03]})  # over region 1
        coarse.do_step(0.0, 0.01)
        assert coarse.get(["active_region", "handover.version"]) == {"active_region": 1, "handover.version": 1}
        coarse.do_step(0.01, 0.01)  # staying there: no further switch
        assert coarse.get(["handover.version"])["handover.version"] == 1
    finally:
        coarse.terminate()


def test_the_force_dips_over_fine_element_edges_in_the_monolithic_body_too():
    """The dips of about a third during the slide (docs/slide.png) are the point contact on the
    discretised surface (softer over the fine elements' edges at x = 4, 5 and 6 cm), not the coupling:
    the monolithic body has them where the co-simulation has them."""
    ref, log = _runs("hex20")["ref"], _runs("hex20")["log"]  # (the bricks' edges)
    for edge in (0.04, 0.05, 0.06):
        near = np.abs(ref[:, 1] - edge) < 5e-4
        between = np.abs(ref[:, 1] - (edge + 0.005)) < 1e-3 if edge < 0.06 else np.abs(ref[:, 1] - 0.0645) < 5e-4
        assert ref[near, 2].min() < 0.75 * ref[between, 2].max()  # the reference dips by a quarter or more
        ours = np.abs(log[:, 1] - edge) < 5e-4
        assert abs(log[ours, 2].min() - ref[near, 2].min()) < 1e-3  # N: and the co-simulation with it
