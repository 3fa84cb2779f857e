"""Touching the body where no child region is: the whole coarse mesh renders the contact (no FMI).

    tool over region k: device --tool-- fine k --region-- coarse (the parent without region k)
    tool over none:     device --tool-- coarse (the whole parent, active region -1, at its own step)

The references: the monolithic body (both regions refined, one system) pressed at the same place, and
the same whole parent stepped at the device's own step (what stepping the contact at the coarse rate
costs). The point is that the force comes from the place the tool touches (before, the nearest
child's surface 2.4 cm away rendered it).
"""

import numpy as np
import pytest

from models.body import SOFT_TISSUE
from models.bodyconfig import BodyConfig
from models.units.coarse import WHOLE, CoarseUnit
from models.units.device import DeviceUnit
from models.units.fine import FineUnit
from tests.chains import TOOL_KEYS, coarse_interval, hand_region_data
from tests.layered import DAMPED

H_DEVICE = 2.5e-4
OUTSIDE = (0.01, 0.01, 0.043)  # x = y = 1 cm: over neither region (x 2-6 and 4-8 cm, y 2-6 cm)


def press_whole(H, start=OUTSIDE, seconds=2.0, region=WHOLE, preset="press", **device):
    """The coarse unit alone under the device; rows of (rendered force (3,), contact point (3,))."""
    coarse = CoarseUnit(BodyConfig().layers(), SOFT_TISSUE, DAMPED, H, 135, region=region).prepare()
    coarse.start()
    device = DeviceUnit(H_DEVICE, preset=preset, start=start, **device)
    m, t, log = int(round(H / H_DEVICE)), 0.0, []
    for _ in range(int(round(seconds / H))):
        port = coarse.tool_outputs(device.x)
        device.set_tool(**{k: port[k] for k in TOOL_KEYS})
        for _ in range(m):
            device.step(t)
            t += H_DEVICE
            log.append(np.concatenate([device.rendered_force, port["x"]]))
        coarse.step(np.zeros(135), device.x, None, device.force)
    return coarse, np.array(log)


@pytest.fixture(scope="module")
def presses():
    return {H: press_whole(H)[1] for H in (0.01, H_DEVICE)}


def test_a_press_outside_the_regions_is_rendered_by_the_place_it_touches(presses):
    log = presses[0.01]
    force, point = log[:, :3], log[:, 3:]
    assert force[:, 2].max() > 0.03  # N: it pushes back
    touching = force[:, 2] > 1e-3
    assert np.allclose(point[touching, :2], OUTSIDE[:2], atol=1e-3)  # m: under the tool (deformed), not 2.4 cm away


def test_the_coarse_rate_renders_the_press_as_the_whole_body_at_the_device_rate(presses):
    coarse, fine = presses[0.01][:, :3], presses[H_DEVICE][:, :3]
    peak = np.abs(fine).max()
    rms = np.sqrt(np.mean(np.sum((coarse - fine) ** 2, axis=1)) / np.mean(np.sum(fine ** 2, axis=1)))
    assert rms < 0.03
    hold = slice(int(1.2 / H_DEVICE), None)  # pressed and held: no contact onset in it
    assert np.abs(coarse[hold] - fine[hold]).max() < 0.02 * peak


def out_and_back(**fine):
    """Press in region 0 (x 3.5 cm), slide to x = 0.5 cm (over no region), hold, and back. Rows of
    (tool x, rendered force z, active region), one per device step in WHOLE, per fine step in a region."""
    layers = BodyConfig().layers()
    coarse = CoarseUnit(layers, SOFT_TISSUE, DAMPED, 0.01, 135, region=0).prepare()
    fines = [FineUnit(layers, SOFT_TISSUE, DAMPED, 1e-3, r, 135, **fine).prepare() for r in range(2)]

    def ramp(s):
        return 0.5 * (1 - np.cos(np.pi * min(max(s, 0.0), 1.0)))

    def path(t):  # press 1 s, slide out along x over 1 s, hold 0.5 s, slide back over 1 s
        return [0.035 - 0.03 * ramp(t - 1.0) + 0.03 * ramp(t - 2.5), 0.04, 0.043 - 0.005 * ramp(t)]

    device = DeviceUnit(H_DEVICE, trajectory=path)
    coarse.start()
    log, active = [], coarse.active
    for n in range(350):
        if coarse.active == WHOLE:
            port = coarse.tool_outputs(device.x)
            device.set_tool(**{k: port[k] for k in TOOL_KEYS})
            for j in range(40):
                device.step(n * 0.01 + j * H_DEVICE)
                log.append((device.x[0], device.rendered_force[2], WHOLE))
            coarse.step(np.zeros(135), device.x, None, device.force)
        else:
            fine = fines[coarse.active]
            if coarse.active != active:
                hand_region_data(coarse, fine)
                fine.take_over(*coarse.hand_over(), device.force, device.x)
            region = coarse.active
            coarse_interval(coarse, fine, n, 1e-3, device=device,
                            on_step=lambda t: log.append((device.x[0], device.rendered_force[2], region)))
        active = coarse.active
    return np.array(log)


@pytest.fixture(scope="module")
def round_trip():
    return out_and_back()


def test_the_press_outside_is_the_monolithic_bodys_pressed_at_the_same_place(presses):
    """The monolithic reference (both regions refined, one system, stepped at the device's step),
    pressed at x = y = 1 cm on its parent surface: the coarse unit's rendering within 3% RMS, and
    within 2% of the peak while held (measured: 1.5% and 1.6%)."""
    from reference.body import ReferenceBody, covering

    body = ReferenceBody(covering(BodyConfig()).layers(), SOFT_TISSUE, DAMPED, H_DEVICE, surface="outside")
    device = DeviceUnit(H_DEVICE, preset="press", start=OUTSIDE)
    reference = []
    for k in range(len(presses[0.01])):
        t = k * H_DEVICE
        port = body.tool_outputs(device.x, t)
        device.set_tool(**{key: port[key] for key in TOOL_KEYS})
        device.step(t)
        body.step(t, device.x, device.force)
        reference.append(device.rendered_force.copy())
    reference, ours = np.array(reference), presses[0.01][:, :3]
    peak = np.abs(reference).max()
    assert peak > 0.03  # N: pressed
    rms = np.sqrt(np.mean(np.sum((ours - reference) ** 2, axis=1)) / np.mean(np.sum(reference ** 2, axis=1)))
    assert rms < 0.03
    hold = slice(int(1.2 / H_DEVICE), None)
    assert np.abs(ours[hold] - reference[hold]).max() < 0.02 * peak


def test_leaving_the_regions_hands_the_body_to_the_coarse_mesh_and_back(round_trip):
    log = round_trip
    regions, force = log[:, 2], log[:, 1]
    assert regions[0] == 0 and regions[-1] == 0
    switches = np.flatnonzero(np.diff(regions))
    assert len(switches) == 2 and regions[switches[0] + 1] == WHOLE
    out = np.flatnonzero(regions == WHOLE)
    # left region 0 (x >= 2 cm) as the tool left it; entered again 0.4 cm inside it (the hysteresis)
    assert 0.0195 < log[out[0], 0] < 0.0201 and 0.0239 < log[out[-1], 0] < 0.0245
    assert log[out, 0].min() < 0.0051
    k = switches[0]  # leaving: the coarse mesh takes over from the child without a jump
    assert np.abs(np.diff(force[k - 5: k + 40])).max() < 0.005  # N on a 40 mN press, over the first interval
    assert force[out].mean() > 0.03  # N: it kept pressing


def test_a_slide_over_the_coarse_mesh_at_its_step_is_the_whole_body_at_the_device_step():
    """A 1.2 cm slide at y = 1 cm, over no region: the coarse unit's 10 ms step renders the force of
    the whole parent stepped at the device's 0.25 ms (measured: 44-61 mN both, within 0.5 mN)."""
    slide = dict(preset="press-and-slide", start=(0.004, 0.01, 0.043), slide=0.012, seconds=3.0)
    coarse, fine = (press_whole(H, **slide)[1][:, 2] for H in (0.01, H_DEVICE))
    sliding = slice(int(1.2 / H_DEVICE), None)
    assert np.ptp(fine[sliding]) > 0.01  # N: the force changes along the slide
    assert np.abs(coarse[sliding] - fine[sliding]).max() < 0.02 * fine.max()


def test_sliding_over_the_coarse_mesh_renders_a_smooth_force(round_trip):
    """At the coarse unit's 10 ms step a sliding tool's contact point moves each interval; the device
    makes up the small difference between where it tracked the point and where the next interval
    puts it over that interval (models.units.device.CATCH_UP_DISTANCE) instead of at once."""
    regions, force = round_trip[:, 2], round_trip[:, 1]
    out = np.flatnonzero(regions == WHOLE)
    assert np.abs(np.diff(force[out])).max() < 0.005  # N, between device steps of 0.25 ms


def test_without_catching_up_the_slide_over_the_coarse_mesh_spikes(monkeypatch):
    """The same slide with the device taking each interval's point at once: a spike at each interval's
    start (measured: to 71 mN on a 46 mN slide, jumps of up to 100 mN on this path)."""
    import models.units.device as device

    monkeypatch.setattr(device, "CATCH_UP_DISTANCE", 0.0)
    log = out_and_back()
    out = np.flatnonzero(log[:, 2] == WHOLE)
    assert np.abs(np.diff(log[out, 1])).max() > 0.02


def test_the_force_settles_after_coming_back_into_a_region(round_trip):
    """Coming back from the coarse mesh, the child starts from the hand-over under the coarse mesh's
    (stiffer) force. With average-acceleration Newmark that start rang at period 2h to the end of the
    run (27-51 mN, 24 mN from one fine step to the next): the scheme maps the child's heavily damped
    high modes to an amplification near -1. The child's slightly dissipative scheme
    (models.units.fine.CHILD_DISSIPATION) lets it die out: from 50 fine steps after the switch on, no
    step changes the force by more than the slide itself does before leaving (1.3 mN)."""
    regions, force = round_trip[:, 2], round_trip[:, 1]
    back = np.flatnonzero(np.diff(regions))[1]
    assert np.abs(np.diff(force[back + 50:])).max() < 0.002


def test_without_dissipation_the_child_rings_after_coming_back():
    """The same round trip with the child on average acceleration: the ring the dissipation removes."""
    log = out_and_back(dissipation=0.0)
    back = np.flatnonzero(np.diff(log[:, 2]))[1]
    assert np.abs(np.diff(log[back + 50:, 1])).max() > 0.01  # N from one fine step to the next
