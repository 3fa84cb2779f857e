"""The units the FMUs wrap, run by a hand-written loop (no FMI): coarse + fine + device."""

import numpy as np
import pytest

from models.body import SOFT_TISSUE
from reference.harness import Load, TwoLevel, half_sine_pulse
from models.errors import ModelError
from models.units.coarse import CoarseUnit
from models.units.device import DeviceUnit, trajectory_from_csv
from models.units.fine import FineUnit
from tests.chains import coarse_interval, hand_region_data
from tests.layered import CENTRE_TOP, DAMPED, coupled_body, layers

H_FINE, M = 1e-3, 10
WIDTH = 135


def started_chain(**fine_options):
    """(coarse, fine) on the paper's body, region 0, the coarse unit started."""
    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, M * H_FINE, WIDTH)
    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH, **fine_options)
    coarse.start()
    return coarse, fine


def run_chain(n_intervals, device=None, tool_force=None, position=None, precision="double", **fine_options):
    """coarse -> fine -> device, fast-first, the way the master will; returns the units and a log."""
    coarse, fine = started_chain(precision=precision, **fine_options)
    log = []
    for n in range(n_intervals):
        coarse_interval(coarse, fine, n, H_FINE, device=device, tool_force=tool_force, position=position)
        log.append((coarse.t0, fine.consumer.stepper.u.copy(), None if device is None else device.force.copy()))
    return coarse, fine, log


def centre_press():
    """The child region's surface node nearest the top centre, and a half-sine press there (N, along z)."""
    body = coupled_body()
    pulse = half_sine_pulse(0.05, 0.05)
    return body.region.mesh.nodes[body.surface_node_nearest(CENTRE_TOP)], lambda t: np.array([0.0, 0.0, pulse(t)])


def hand_over_again(coarse, fine, n, press, where):
    """The same port handed over again at interval n, as on a return to the region: a new version."""
    coarse.version += 1
    hand_region_data(coarse, fine)
    fine.take_over(*coarse.hand_over(), press(n * M * H_FINE), where)


def test_a_child_keeps_its_factor_when_the_parent_hands_it_the_same_port_again():
    # A region that becomes active again gets its parent's port as before, with a new version: the child
    # keeps its consumer (factor and state) instead of factoring the same matrix anew; it computes what
    # a rebuilt one would. A changed impedance still rebuilds it.
    where, press = centre_press()
    chains = []
    for rebuild in (False, True):
        coarse, fine = started_chain()
        if rebuild:
            fine._reusable = lambda csys: False  # the behaviour before: every new version factors again
        chains.append((coarse, fine))
    built, forces = [], [[], []]
    for n in range(12):
        for (coarse, fine), out in zip(chains, forces):
            if n in (4, 8):
                hand_over_again(coarse, fine, n, press, where)
            coarse_interval(coarse, fine, n, H_FINE, tool_force=press, position=where)
            out.append(fine.region_force().copy())
        built.append(tuple(id(fine.consumer) for _, fine in chains))
    kept, rebuilt = zip(*built)
    assert len(set(kept)) == 1 and len(set(rebuilt)) == 3
    scale = np.abs(forces[1]).max()
    assert scale > 1e-4 and np.abs(np.array(forces[0]) - np.array(forces[1])).max() <= 1e-12 * scale
    coarse, fine = chains[0]
    coarse.port.matrix = coarse.port.matrix * 1.01  # another impedance: a new factor
    coarse.version += 1
    coarse_interval(coarse, fine, 12, H_FINE, tool_force=press, position=where)
    assert id(fine.consumer) != kept[0] and np.array_equal(fine.consumer.matrix[:4, :4], coarse.Z[:4, :4])


def test_a_childs_steppers_share_the_stiffness_product_and_mass_factor_built_before_the_run():
    # prepare() builds them; the consumer for each impedance the parent hands the child reuses them, so
    # a switch into the region builds only the factor with that impedance. Stepping is the same as with
    # a consumer that built its own (the reference chain clears the parts before the new impedance).
    where, press = centre_press()
    runs = []
    for shared in (True, False):
        coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, M * H_FINE, WIDTH)
        fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH).prepare()
        parts = fine.consumer_system().stepper_parts
        assert sorted(key for key, _ in parts) == ["K product", "mass factor"]
        built, steppers, forces = dict(parts), [], []
        coarse.start()
        for n in range(8):
            if n == 4:  # another impedance from the parent: a new consumer, started from the parent's state
                coarse.port.matrix = coarse.port.matrix * 1.01
                coarse.version += 1
                if not shared:
                    parts.clear()
                hand_region_data(coarse, fine)
                fine.take_over(*coarse.hand_over(), press(n * M * H_FINE), where)
            coarse_interval(coarse, fine, n, H_FINE, tool_force=press, position=where)
            forces.append(fine.region_force().copy())
            steppers.append(fine.consumer.stepper)
        runs.append((built, steppers, np.array(forces)))
    (built, steppers, forces), (own_built, own_steppers, own_forces) = runs
    assert steppers[0] is not steppers[-1] and own_steppers[0] is not own_steppers[-1]
    assert all(s._K is built[("K product", "double")] for s in (steppers[0], steppers[-1]))
    assert steppers[-1]._mass_factor is built[("mass factor", None)]  # the take-over initialized it
    assert own_steppers[-1]._K is not own_built[("K product", "double")]  # (the check can tell)
    assert np.abs(forces).max() > 1e-4 and np.array_equal(forces, own_forces)


def test_after_prepare_a_first_switch_factors_only_the_childs_matrix_with_the_parents_impedance(monkeypatch):
    # Both units build before the run what a switch would otherwise factor mid-run: the parent's port
    # steppers their mass factors, the child its steppers' mass factor (and stiffness product).
    import models.newmark

    factored, factorize = [], models.newmark.factorize
    monkeypatch.setattr(models.newmark, "factorize", lambda A, *a, **k: factored.append(A.shape) or factorize(A, *a, **k))
    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, M * H_FINE, WIDTH).prepare()
    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 1, WIDTH).prepare()
    where, _ = centre_press()
    coarse.start()
    factored.clear()
    lo, hi = coarse.boxes[1]
    over = np.array([*(lo + hi) / 2, where[2]])  # the tool over the middle of region 1
    release = np.zeros(3 * coarse.region_node_count(0))
    coarse.step(np.zeros(WIDTH), over, (release, release), np.zeros(3))
    assert coarse.active == 1 and factored == []  # its port stepper initialized without factoring
    hand_region_data(coarse, fine)
    fine.take_over(*coarse.hand_over(), np.zeros(3), over)
    n = fine.consumer.stepper.n_dofs
    assert factored == [(n, n)]  # the child: its effective matrix with the parent's impedance, alone


def test_a_parent_switching_back_and_forth_relaxes_as_it_did_the_first_time():
    # What a switch solves for the released nodes is kept per pair of regions; a parent that keeps it
    # ends every switch, there and back again, in the state of one that solves afresh each time.
    class Forgetful(dict):
        def __contains__(self, key):
            return False

    body = coupled_body()
    where = body.region.mesh.nodes[body.surface_node_nearest(CENTRE_TOP)]
    # pressed for a while, so that the parent's field is not zero
    units = [run_chain(5, tool_force=lambda t: np.array([0.0, 0.0, 0.05]), position=where)[0] for _ in range(2)]
    units[1]._relaxations = Forgetful()
    rng = np.random.default_rng(5)
    for region in (1, 0, 1, 0):
        n = 3 * units[0].region_node_count(units[0].active)
        release = (1e-4 * rng.standard_normal(n), 1e-3 * rng.standard_normal(n))
        for unit in units:
            unit.switch(region, release)
        kept, fresh = units
        assert kept.active == region and np.abs(kept.full_u).max() > 0
        assert np.array_equal(kept.full_u, fresh.full_u) and np.array_equal(kept.full_v, fresh.full_v)
        assert np.array_equal(kept.port.force, fresh.port.force)
    assert len(units[0]._relaxations) == 2


def press_twice(feed):
    """The centre press over 30 intervals, the parent handing the same port over again at interval 20,
    run twice: taking the parent's region data at each interval, and with ``feed(n, coarse, fine,
    published)`` giving the child its data (``published``: per interval so far, what the parent published
    after it: its region data and pipelining data). Both must give the same port forces and states to
    rounding, and the second run's child must have formed all but two intervals' equivalents itself (not
    the first, nor the first after the new version). Returns the first run's port forces and the second's child."""
    where, press = centre_press()
    runs = []
    for given in (None, feed):
        coarse, fine = started_chain()
        forces, states, published = [], [], []
        for n in range(30):
            if n == 20:
                hand_over_again(coarse, fine, n, press, where)
            if given is None:
                hand_region_data(coarse, fine)
            else:
                given(n, coarse, fine, published)
            coarse_interval(coarse, fine, n, H_FINE, tool_force=press, position=where, hand=False)
            published.append(((coarse.padded(coarse.Z), coarse.padded(coarse.f_eq0), coarse.padded(coarse.f_eq1),
                               coarse.padded(coarse.u0), coarse.t0, coarse.H, coarse.version,
                               coarse.padded(coarse.S)),
                              coarse.pipeline_data() if given is not None else None))
            forces.append(fine.region_force().copy())
            states.append(fine.consumer.stepper.u.copy())
        runs.append((np.array(forces), np.array(states), fine))
    (f_seq, u_seq, _), (f, u, fine) = runs
    assert np.abs(f_seq).max() > 1e-3  # N: the press reached the port
    assert np.abs(f - f_seq).max() <= 1e-12 * np.abs(f_seq).max()
    assert np.abs(u - u_seq).max() <= 1e-12 * np.abs(u_seq).max()
    assert fine.pipelined_intervals == 30 - 2
    return f_seq, fine


def test_a_child_that_forms_each_region_equivalent_itself_runs_the_sequential_scheme():
    # Pipelining in the units (docs/design.md, "Pipelining a Norton port"): the parent publishes, with
    # each interval, the speculative step of the next one; the child forms that next interval's
    # equivalent itself from it and its own port force, so it would not need the parent's step. Run in
    # the sequential loop, this equals the run that takes the parent's equivalents, to rounding.
    def feed(n, coarse, fine, published):
        fine.set_pipeline(coarse.pipeline_data())
        hand_region_data(coarse, fine)

    f_seq, fine = press_twice(feed)
    assert fine.pipeline_mismatch <= 1e-12 * np.abs(f_seq).max()


def test_a_child_given_the_parents_data_one_interval_late_runs_the_sequential_scheme():
    # The overlapped parent (docs/design.md, "Overlapping the coarse mesh's step"): its step with the port
    # force of interval n - 1 runs while the child steps interval n, so at interval n the child has the
    # data the parent published one interval before (those of n - 1, with the pipelining data of n) and
    # forms n's equivalent itself. A step that hands over (a new version) is waited for: its data are
    # fresh. The run equals the sequential one that takes the parent's equivalents, to rounding.
    fresh = []

    def feed(n, coarse, fine, published):
        if n in (0, 20):  # the parent's data are fresh: waited for
            hand_region_data(coarse, fine)
            fine.set_pipeline(coarse.pipeline_data())
            fresh.append(n)
        elif n - 2 >= fresh[-1]:  # what the parent's step with interval n - 2's force published
            fine.set_region(*published[n - 2][0])
            fine.set_pipeline(published[n - 2][1])

    press_twice(feed)


def test_a_child_refuses_pipelined_region_data_more_than_one_interval_old():
    where, press = centre_press()
    coarse, fine = started_chain()
    hand_region_data(coarse, fine)
    fine.set_pipeline(coarse.pipeline_data())
    for n in (0, 1):  # the second interval formed from the first's pipelining data
        coarse_interval(coarse, fine, n, H_FINE, tool_force=press, position=where, hand=False)
    assert fine.pipelined_intervals == 1
    with pytest.raises(ModelError, match="more than one interval old"):
        fine.tool_outputs(where, 2 * M * H_FINE)


def test_coarse_and_fine_units_reproduce_the_two_level_driver():
    body = coupled_body()
    node = body.surface_node_nearest(CENTRE_TOP)
    pulse = half_sine_pulse(0.05, 0.05)
    reference = TwoLevel(body, H_FINE, M, Load(node, 2, force=pulse))
    # the driver's consumer steps with average acceleration: the unit too here (it ships with a little
    # numerical dissipation, models.units.fine.CHILD_DISSIPATION)
    _, fine, log = run_chain(60, tool_force=lambda t: np.array([0.0, 0.0, pulse(t)]),
                             position=body.region.mesh.nodes[node], dissipation=0.0)
    dof = body.consumer_dof(node, 2)
    worst, scale = 0.0, 0.0
    for _, u, _ in log:
        reference.interval()
        worst = max(worst, np.abs(u - reference.consumer.stepper.u).max())
        scale = max(scale, abs(reference.consumer.stepper.u[dof]))
    assert scale > 1e-4
    assert worst < 1e-9 * scale


def test_single_precision_products_render_the_force_of_double_to_a_few_parts_per_million():
    logs = {}
    for precision in ("double", "single"):
        device = DeviceUnit(H_FINE, preset="press-and-slide", slide=0.01)
        _, fine, log = run_chain(130, device=device, precision=precision)
        stepper = fine.consumer.stepper
        if precision == "single":  # the child's two dense matrices are float32
            assert stepper._K._a.dtype == np.float32 and stepper._factor._single.dtype == np.float32
        logs[precision] = np.array([f for _, _, f in log])
    peak = np.abs(logs["double"]).max()
    assert peak > 0.02  # N: pressing and sliding
    assert np.abs(logs["single"] - logs["double"]).max() < 2e-5 * peak
    with pytest.raises(ModelError, match="unknown precision 'half'"):
        FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH, precision="half")


@pytest.mark.parametrize("substeps", [1, 4])
def test_device_press_comes_to_rest_on_the_body_with_the_operator_force(substeps):
    device = DeviceUnit(H_FINE / substeps, preset="press")
    _, fine, log = run_chain(150, device=device)
    assert device.contact and not device.saturated
    pd_force = device.kp * (device.trajectory(1.5) - device.x) - device.kd * device.v
    # at rest the contact reaction balances the operator's pull (normal is +z on the top face)
    assert abs(device.rendered_force[2] - (-pd_force[2])) < 0.02 * abs(pd_force[2])
    assert device.rendered_force[2] > 0.01  # N, pushing the tool back up
    # the tool sits on the indented surface, within a micrometre
    x_surface = fine.tool_outputs(device.x, fine.time)["x"]
    assert abs(device.x[2] - x_surface[2]) < 1e-6
    assert x_surface[2] < 0.04 - 1e-3  # indented by more than a millimetre


def test_device_without_a_body_follows_its_reference():
    device = DeviceUnit(1e-3, preset="press")
    for i in range(3000):
        device.step(i * 1e-3)
    assert not device.contact
    assert np.allclose(device.x, device.trajectory(3.0), atol=1e-4)


def test_force_saturation_is_reported():
    device = DeviceUnit(H_FINE, preset="press", f_max=0.01)
    run_chain(150, device=device)
    assert device.saturated
    assert np.isclose(np.linalg.norm(device.force), 0.01)


def test_trajectory_from_csv_and_bad_inputs(tmp_path):
    path = tmp_path / "path.csv"
    path.write_text("time,x,y,z\n0,0,0,0.05\n1,0.01,0,0.04\n")
    ref = trajectory_from_csv(path)
    assert np.allclose(ref(0.5), [0.005, 0.0, 0.045])
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n0,1\n")
    with pytest.raises(ModelError, match="time,x,y,z"):
        trajectory_from_csv(bad)
    with pytest.raises(ModelError, match="unknown operator preset 'poke'"):
        DeviceUnit(1e-3, preset="poke")


def test_a_trajectory_is_read_by_its_header_with_its_units_and_a_path_in_the_wrong_unit_is_refused(tmp_path):
    def written(text):
        path = tmp_path / f"p{abs(hash(text))}.csv"
        path.write_text(text)
        return path

    # in ms and mm, columns in another order: read by name, converted (the tool jumped to (35, 40, 43) m)
    mm = trajectory_from_csv(written("x_mm,y_mm,z (mm),t_ms\n0,0,50,0\n10,0,40,1000\n"))
    assert np.allclose(mm(0.5), [0.005, 0.0, 0.045])
    with pytest.raises(ModelError, match="has 4 columns \\(time, x, y, z\\), this one 3"):
        trajectory_from_csv(written("0,0,0\n1,0,0\n"))
    with pytest.raises(ModelError, match="column 'speed'"):
        trajectory_from_csv(written("time,x,y,speed\n0,0,0,0\n1,0,0,0\n"))
    with pytest.raises(ModelError, match="column 'x_in'"):
        trajectory_from_csv(written("time,x_in,y,z\n0,0,0,0\n1,0,0,0\n"))
    with pytest.raises(ModelError, match="each once"):
        trajectory_from_csv(written("time,x,x,z\n0,0,0,0\n1,0,0,0\n"))
    # millimetres without saying so, and a preset given in mm: beyond any device's reach
    with pytest.raises(ModelError, match="moves 10 m from its start, beyond any haptic device's reach"):
        trajectory_from_csv(written("time,x,y,z\n0,35,40,43\n1,45,40,43\n"))
    with pytest.raises(ModelError, match="operator.depth 5, operator.slide 30.*beyond any haptic device's reach"):
        DeviceUnit(1e-3, preset="press-and-slide", depth=5, slide=30)
    DeviceUnit(1e-3, preset="press-and-slide", depth=0.005, slide=0.03)  # the demo's
    with pytest.raises(ModelError, match="mass and step must be positive"):
        DeviceUnit(1e-3, mass=-1.0)


def cutting_chain(cut_force, intervals=120):
    from models.units.cutting import CuttingUnit

    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, M * H_FINE, WIDTH)
    child = CuttingUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH, cut_force=cut_force)
    device = DeviceUnit(H_FINE, preset="press")
    coarse.start()
    forces = []
    for n in range(intervals):
        coarse_interval(coarse, child, n, H_FINE, device=device)
        forces.append(child.region_force())
    return child, device, np.array(forces)


def test_cutting_removes_elements_under_a_hard_press_and_keeps_the_port_valid():
    child, device, port_forces = cutting_chain(cut_force=0.02)
    assert child.cut_count > 0
    mesh = child.body.region.mesh
    cut_centroids = mesh.nodes[mesh.cells[child.removed, :8]].mean(axis=1)
    assert np.all(np.linalg.norm(cut_centroids[:, :2] - device.x[:2], axis=1) < 0.02)  # under the tool
    assert np.all(np.isfinite(port_forces)) and np.abs(port_forces).max() > 0
    # the tool went deeper than the intact surface allowed: the material under it is gone
    assert device.x[2] < 0.0385


def test_a_cut_mid_interval_does_not_start_the_coarse_interval_again(monkeypatch):
    # A cut rebuilds the child's consumer with the same parent port: the interval under way goes on
    # (its profile, its running means), so the child starts each coarse interval once, cut or not.
    from models.norton import MeanConsumer

    starts = []
    original = MeanConsumer.start_interval
    monkeypatch.setattr(MeanConsumer, "start_interval",
                        lambda self, *args, **kwargs: starts.append(1) or original(self, *args, **kwargs))
    child, _, _ = cutting_chain(cut_force=0.02)
    assert child.cut_count > 0
    assert len(starts) == 120


def test_no_cut_below_the_cutting_force():
    child, _, _ = cutting_chain(cut_force=1.0)
    assert child.cut_count == 0


def test_contact_point_lies_under_the_tool_between_nodes():
    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH)
    tip = np.array([0.0413, 0.0377, 0.05])  # between fine nodes
    point = fine.contact_point_for(tip)
    assert point.key[0] == "face"
    weights = point.L.toarray()
    assert np.allclose(weights.sum(axis=1), 1.0)  # the point moves with an average of its face's nodes
    assert np.count_nonzero(weights[2]) > 4
    assert np.allclose(point.rest[:2], tip[:2], atol=1e-12) and np.isclose(point.rest[2], 0.04)
    assert np.allclose(point.normal, [0.0, 0.0, 1.0])
    # beyond the region the nearest free-surface node stands in
    assert fine.contact_point_for([0.09, 0.07, 0.05]).key[0] == "node"


def test_tool_port_from_cached_face_responses_equals_a_fresh_port():
    from models.norton import EndProvider

    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH)
    fine.tool_outputs([0.0413, 0.0377, 0.05], 0.0)  # builds the consumer and the tool port
    stepper = fine.consumer.stepper
    solved = []
    for tip in ([0.0413, 0.0377, 0.05], [0.0416, 0.0379, 0.05], [0.0501, 0.0377, 0.05], [0.09, 0.07, 0.05]):
        point = fine.contact_point_for(tip)
        fine.tool.attach(stepper, point)
        fresh = EndProvider(stepper, interpolation=point.L @ fine.body.consumer_prolongation)
        assert np.abs(fine.tool.port.matrix - fresh.matrix).max() <= 1e-10 * np.abs(fresh.matrix).max()
        assert np.abs(fine.tool.port._response - fresh._response).max() <= 1e-10 * np.abs(fresh._response).max()
        solved.append(len(fine.tool._responses[1]))
    assert solved[1] == solved[0] and solved[3] == solved[2] + 1  # the second point shares the first's face


def test_tool_outputs_read_before_new_region_inputs_are_redone_with_them():
    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 10 * H_FINE, WIDTH)
    coarse.start()
    data = dict(Z=coarse.padded(coarse.Z), f_eq0=coarse.padded(coarse.f_eq0), f_eq1=coarse.padded(coarse.f_eq1),
                u=coarse.padded(coarse.u0), t0=coarse.t0, H=coarse.H, version=coarse.version, S=coarse.padded(coarse.S))
    pushed = dict(data, f_eq0=data["f_eq0"] + 0.01, f_eq1=data["f_eq1"] + 0.02)
    tip, force = np.array([0.04, 0.04, 0.05]), np.array([0.0, 0.0, -0.01])
    late, fresh = (FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH) for _ in range(2))
    late.set_region(**data)
    late.tool_outputs(tip, 0.0)  # read with the old inputs...
    late.set_region(**pushed)  # ...then new ones arrive before the step
    late.discard_tool_outputs()
    fresh.set_region(**pushed)
    a, b = late.tool_outputs(tip, 0.0), fresh.tool_outputs(tip, 0.0)
    for key in ("Z", "f_eq0", "f_eq1", "u", "v"):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-15)
    late.step(0.0, tip, force)
    fresh.step(0.0, tip, force)
    np.testing.assert_allclose(late.region_force(), fresh.region_force(), rtol=0, atol=1e-15)
    assert np.abs(fresh.region_force()).max() > 0


def test_contact_point_on_a_curved_top_face_lies_on_the_face_under_the_tool(rng):
    from models.fe import box_mesh
    from models.units.contact import ToolSurface

    mesh = box_mesh("Hex32", 2, 2, 1, size=(0.02, 0.02, 0.01))
    x, y = mesh.nodes[:, 0], mesh.nodes[:, 1]
    mesh.nodes[:, 2] *= 1.0 + 0.2 * np.sin(100 * x) * np.cos(80 * y)  # a curved top
    mesh.nodes[:, 0] += 0.001 * np.sin(150 * y) * mesh.nodes[:, 2] / 0.01  # and skewed faces
    faces = mesh.boundary_faces()
    touch = ToolSurface(mesh, faces, np.arange(mesh.n_nodes), [])
    for tip in rng.uniform([0.002, 0.002], [0.018, 0.018], size=(20, 2)):
        point = touch.point_for([*tip, 0.05])
        assert point.key[0] == "face"
        e, f = point.support[1:]
        assert np.allclose(point.rest[:2], tip, atol=1e-12)
        # the same point from the element's own shape functions at its reference coordinates
        axis, side = [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)][f]
        xi = np.zeros(3)
        xi[axis] = side
        xi[[d for d in range(3) if d != axis]] = point.key[3:]
        N = mesh.element.shape(xi[None])[0]
        assert np.allclose(N @ mesh.nodes[mesh.cells[e]], point.rest, atol=1e-12)
        assert np.allclose(N[mesh.element.face_nodes(f)], point.weights, atol=1e-12)


def test_a_child_reports_its_state_at_its_time_while_the_next_free_step_is_pending():
    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 10 * H_FINE, WIDTH)
    coarse.start()
    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH)
    from tests.chains import hand_region_data

    hand_region_data(coarse, fine)
    tip = np.array([0.04, 0.04, 0.0395])
    for k in range(5):  # a press, so the state moves
        fine.tool_outputs(tip, k * H_FINE)
        fine.step(k * H_FINE, tip, np.array([0.0, 0.0, -0.02]))
    now = fine.release(), fine.fine_displacement(), fine.energy(), fine.region_force()
    fine.tool_outputs(tip, 5 * H_FINE)  # the free step of [5h, 6h] is taken, not yet completed
    assert np.abs(fine.consumer.stepper.u - fine.tool.committed()[0]).max() > 0
    pending = fine.release(), fine.fine_displacement(), fine.energy(), fine.region_force()
    for a, b in zip(now[0] + now[1:2], pending[0] + pending[1:2]):
        np.testing.assert_array_equal(a, b)
    assert now[2] == pending[2] > 0
    np.testing.assert_array_equal(now[3], pending[3])


def test_the_port_force_at_an_intervals_end_holds_until_the_next_step_completes():
    coarse = CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 10 * H_FINE, WIDTH)
    coarse.start()
    fine = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH)
    from tests.chains import hand_region_data

    hand_region_data(coarse, fine)
    tip, force = np.array([0.04, 0.04, 0.0395]), np.array([0.0, 0.0, -0.02])
    for k in range(10):  # one coarse interval
        fine.tool_outputs(tip, k * H_FINE)
        fine.step(k * H_FINE, tip, force)
    at_end = fine.region_force()
    coarse.step(at_end, tip, fine.release(), force)
    hand_region_data(coarse, fine)  # the next interval's data...
    np.testing.assert_array_equal(fine.region_force(), at_end)
    fine.tool_outputs(tip, 10 * H_FINE)  # ...and the free step that starts it
    np.testing.assert_array_equal(fine.region_force(), at_end)
    fine.step(10 * H_FINE, tip, force)
    assert np.abs(fine.region_force() - at_end).max() > 0


def test_the_held_correction_changes_nothing_when_the_newest_equivalent_was_used():
    """models.units.contact.held_correction: lambda_P = lambda + (f_eq1 - f_eq_used) / 2, applied only
    while the tool pushes; with f_eq_used = f_eq1 (data on time) the force passes bit for bit."""
    from models.units.contact import held_correction

    force, f_eq1, old = np.array([0.01, -0.02, 0.3]), np.array([0.1, 0.2, -0.7]), np.array([0.3, 0.2, -0.1])
    assert np.array_equal(held_correction(force, f_eq1, f_eq1.copy()), force)
    assert np.allclose(held_correction(force, f_eq1, old), force + 0.5 * (f_eq1 - old), rtol=0, atol=1e-15)
    assert np.array_equal(held_correction(np.zeros(3), f_eq1, old), np.zeros(3))  # nothing touches
    assert np.array_equal(held_correction(force, f_eq1, None), force)  # not told (tool.f_eq not connected)
    assert np.array_equal(held_correction(force, None, old), force)  # no free step offered


def test_late_port_data_move_the_devices_contact_point_only_part_way_along_the_normal():
    """Port data whose interval began before the device's step: the point is taken along the surface but
    only LATE_BLEND of the way along the normal (data on time: all the way, as before)."""
    from models.units.device import LATE_BLEND

    def device_after(t0):
        d = DeviceUnit(2.5e-4, preset="press", start=(0.0, 0.0, 0.1))  # far above: no contact
        d.set_tool(Z=np.eye(3), f_eq0=np.zeros(3), f_eq1=np.zeros(3), x=np.array([0.0, 0.0, 0.04]),
                   normal=np.array([0.0, 0.0, 1.0]), v=np.zeros(3), t0=0.0, H=1e-3, version=1)
        d.step(0.0)
        d.set_tool(x=np.array([0.001, 0.0, 0.05]), t0=t0)  # 1 mm along, 10 mm out
        d.step(t0 if t0 == 0.001 else 0.00125)
        return d.x_body

    on_time, late = device_after(0.001), device_after(0.00075)
    assert on_time[2] == pytest.approx(0.05) and on_time[0] == pytest.approx(0.001)
    assert late[2] == pytest.approx(0.04 + LATE_BLEND * 0.01) and late[0] == pytest.approx(0.001)


def test_the_child_sees_the_parents_port_spring_when_given_it_and_the_damper_alone_without():
    # docs/design.md, "The port's spring": region.S moves with the version as Z does; zeros (a provider
    # without it) leave the child with the damper Z alone
    from reference.schemes import StaticProvider

    where, press = centre_press()
    coarse, fine = started_chain()
    hand_region_data(coarse, fine)
    fine.tool_outputs(where, 0.0)
    c = fine.consumer
    static = StaticProvider(coarse.port.stepper, coarse.body.port_provider, "static-schur").matrix
    assert np.abs(c.spring - static).max() <= 1e-9 * np.abs(static).max()  # the parent's static stiffness
    assert np.abs(c.damper - (c.matrix - 0.5 * coarse.H * c.spring)).max() <= 1e-12 * np.abs(c.matrix).max()
    plain = FineUnit(layers(), SOFT_TISSUE, DAMPED, H_FINE, 0, WIDTH)
    plain.set_region(coarse.padded(coarse.Z), coarse.padded(coarse.f_eq0), coarse.padded(coarse.f_eq1),
                     coarse.padded(coarse.u0), coarse.t0, coarse.H, coarse.version)
    plain.tool_outputs(where, 0.0)
    assert plain.consumer.spring is None and plain.consumer.damper is plain.consumer.matrix
    # the same port handed over again with its spring: the child is kept, not factored anew
    kept = fine.consumer
    hand_over_again(coarse, fine, 1, press, where)
    fine.tool_outputs(where, M * H_FINE)
    assert fine.consumer is kept
