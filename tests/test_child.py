"""One child for many regions (models.units.child.RegionChild), without an FMU: which unit serves, when a
hand-over is taken, the pipelining data formed once per port version, save and restore."""

import numpy as np

from models.body import SOFT_TISSUE
from models.units.child import FOLLOW, RegionChild
from models.units.fine import FineUnit
from tests.layered import CENTRE_TOP, DAMPED, layers

WIDTH = 135


def following(prepare="on_switch"):
    made = []

    def make(region):
        made.append(region)
        return FineUnit(layers(), SOFT_TISSUE, DAMPED, 1e-3, region, WIDTH)
    return RegionChild(make, 2, FOLLOW, prepare), made


def test_a_follower_serves_the_parents_region_from_its_hand_over_on_and_makes_each_unit_once():
    child, made = following()
    assert child.serving == 0 and made == [0]  # on_switch: the start region's unit only
    assert child.follow(1, handover_version=0)  # before any step: the parent's start region as it is
    assert child.serving == 1 and made == [0, 1]
    child.stepped = True
    assert not child.follow(0, handover_version=0)  # the hand-over for region 0 has not come yet
    assert child.follow(0, handover_version=1) and child.serving == 0 and made == [0, 1]  # kept, not made again
    assert not child.follow(-1, handover_version=2) and child.serving == 0  # no region active: serves on
    fixed = RegionChild(lambda r: FineUnit(layers(), SOFT_TISSUE, DAMPED, 1e-3, r, WIDTH), 2, 1, "on_switch")
    assert not fixed.follow(0, handover_version=5) and fixed.serving == 1  # a child of one region never follows


def test_a_hand_over_is_taken_once_per_version_and_only_for_the_region_served():
    child, _ = following()
    k = 3 * child.unit.parent_nodes.size
    u, v = np.zeros(WIDTH * 3), np.zeros(WIDTH * 3)
    assert k <= u.size
    tool = np.array(CENTRE_TOP) + [0.0, 0.0, 0.002]
    assert not child.take_over(1, 1, u, v, np.zeros(3), tool)  # meant for region 1, region 0 served
    assert child.take_over(0, 1, u, v, np.zeros(3), tool) and child.taken_version == 1
    assert not child.take_over(0, 1, u, v, np.zeros(3), tool)  # the same version again: nothing


def test_the_parents_pipelining_data_make_one_pipeline_per_port_version():
    child, _ = following()
    n, w = child.unit.n, WIDTH
    Z = np.eye(w)
    data = (np.zeros(w), np.zeros(w), np.zeros(w), np.eye(w), np.zeros((w, w)))
    child.push_region(Z, np.zeros(w), np.zeros(w), np.zeros(w), 0.0, 0.01, 1, np.zeros((w, w)), data)
    first = child.unit._pipeline_in["pipeline"]
    assert first.B1.shape == (n, n) and child.unit._pipeline_in["version"] == 1
    child.push_region(Z, np.zeros(w), np.zeros(w), np.zeros(w), 0.01, 0.01, 1, np.zeros((w, w)), data)
    assert child.unit._pipeline_in["pipeline"] is first  # the same version: formed once
    child.push_region(Z, np.zeros(w), np.zeros(w), np.zeros(w), 0.02, 0.01, 2, np.zeros((w, w)), data)
    assert child.unit._pipeline_in["pipeline"] is not first
    child.push_region(Z, np.zeros(w), np.zeros(w), np.zeros(w), 0.03, 0.01, 2, np.zeros((w, w)), None)
    assert child.unit.region_in["t0"] == 0.03  # without pipelining data: the region data alone


def test_save_and_restore_bring_back_the_region_served_and_the_hand_over_taken():
    child, _ = following()
    child.follow(1, 0)
    child.taken_version = 3
    saved = child.state()
    child.stepped = True
    child.follow(0, 4)
    child.taken_version = 4
    child.restore(saved)
    assert child.serving == 1 and child.unit is child.units[1] and child.taken_version == 3 and child.stepped
