"""The multi-rate master with mock units: when each unit steps, what it receives, and validation.

    slow (H = 10 ticks) -> mid (2 ticks) -> fast (1 tick), each passing a counter down and up.
"""

from pathlib import Path

import pytest

from orchestrator.description import parse_description
from orchestrator.errors import ScenarioError, SimulationError
from orchestrator.master import Master
from orchestrator.rules import resolve
from tests.mock_slave import MockSlave


def description(tmp_path, units, connections, stop_time=0.02, **extra):
    fmu = tmp_path / "unit.fmu"
    fmu.write_bytes(b"")
    data = {"stop_time": stop_time, "units": {n: {"fmu": str(fmu), **u} for n, u in units.items()},
            "connections": connections, **extra}
    return parse_description(data, tmp_path / "system.toml")


def counting(slave, t, h):
    slave.values["y"] = round(t + h, 12)  # each unit outputs the time it has reached


def chain(tmp_path, steps, **extra):
    """Three units; each sends its time down (to faster) and receives the faster one's time back."""
    names = ["slow", "mid", "fast"][: len(steps)]
    log = []
    slaves = {}
    for i, n in enumerate(names):
        inputs = [x for x, ok in (("from_slower", i > 0), ("from_faster", i < len(names) - 1)) if ok]
        slaves[n] = MockSlave(n, inputs=inputs, outputs=["y"], step=counting, log=log)
    conns = []
    for a, b in zip(names, names[1:]):
        conns += [{"signal": [f"{a}.y", f"{b}.from_slower"]}, {"signal": [f"{b}.y", f"{a}.from_faster"]}]
    desc = description(tmp_path, {n: {"step": s} for n, s in zip(names, steps)}, conns, **extra)
    system = resolve(desc, {n: s.variables for n, s in slaves.items()})
    return Master(system, slaves), log


def steps_of(log):
    return [(e[1], e[2]) for e in log if e[0] == "step"]


def test_rates_1_2_10_step_fast_first_and_slow_units_wait_for_faster_ones(tmp_path):
    master, log = chain(tmp_path, [0.010, 0.002, 0.001])
    master.run(0.02)
    order = steps_of(log)
    # every unit steps [t, t + H] only after the faster ones have reached t + H
    assert order[:4] == [("fast", 0.0), ("fast", 0.001), ("mid", 0.0), ("fast", 0.002)]
    i_slow = order.index(("slow", 0.0))
    assert order[i_slow - 2: i_slow] == [("fast", 0.009), ("mid", 0.008)]
    assert [u for u, _ in order].count("fast") == 20 and [u for u, _ in order].count("slow") == 2
    # before its step the slow unit has the mid unit's output at the end of the interval
    slow_steps = [e for e in log if e[0] == "step" and e[1] == "slow"]
    assert slow_steps[0][4]["from_faster"] == 0.01 and slow_steps[1][4]["from_faster"] == 0.02


def test_faster_units_read_slower_outputs_held_from_their_last_communication_point(tmp_path):
    master, log = chain(tmp_path, [0.010, 0.002, 0.001])
    master.run(0.02)
    fast = [e for e in log if e[0] == "step" and e[1] == "fast"]
    received = [e[4]["from_slower"] for e in fast]
    # mid outputs the time it reached at each of its communication points, held in between
    assert received[:6] == [0, 0, 0.002, 0.002, 0.004, 0.004]
    mid = [e for e in log if e[0] == "step" and e[1] == "mid"]
    assert [e[4]["from_slower"] for e in mid][:6] == [0, 0, 0, 0, 0, 0.01]


def test_jacobi_steps_every_unit_on_the_values_of_the_last_tick(tmp_path):
    master, log = chain(tmp_path, [0.002, 0.001], algorithm="jacobi")
    master.run(0.004)
    slow = [e for e in log if e[0] == "step" and e[1] == "slow"]
    # fast-first hands the slow unit the faster one's output at the end of the interval (0.002);
    # Jacobi, the one of the last tick before it (0.001)
    assert [e[4]["from_faster"] for e in slow] == [0.001, 0.003]
    fast_first, log2 = chain(tmp_path, [0.002, 0.001])
    fast_first.run(0.004)
    assert [e[4]["from_faster"] for e in log2 if e[0] == "step" and e[1] == "slow"] == [0.002, 0.004]


def test_rates_1_3(tmp_path):
    master, log = chain(tmp_path, [0.003, 0.001])
    master.run(0.009)
    assert steps_of(log) == [("mid", 0.0), ("mid", 0.001), ("mid", 0.002), ("slow", 0.0), ("mid", 0.003),
                             ("mid", 0.004), ("mid", 0.005), ("slow", 0.003), ("mid", 0.006), ("mid", 0.007),
                             ("mid", 0.008), ("slow", 0.006)]


def port_units():
    provider_out = ["p.Z[1,1]", "p.Z[1,2]", "p.Z[2,1]", "p.Z[2,2]", "p.f_eq0[1]", "p.f_eq0[2]", "p.f_eq1[1]",
                    "p.f_eq1[2]", "p.t0", "p.H", "p.version"]
    consumer_in = list(provider_out)
    provider = MockSlave("coarse", inputs=["p.f[1]", "p.f[2]"], outputs=provider_out, integer=["p.version"])
    consumer = MockSlave("fine", inputs=consumer_in, outputs=["p.f[1]", "p.f[2]"], integer=["p.version"])
    return provider, consumer


def test_port_connection_joins_every_output_to_the_same_input_both_ways(tmp_path):
    provider, consumer = port_units()
    desc = description(tmp_path, {"coarse": {"step": 0.01}, "fine": {"step": 0.001}},
                       [{"ports": ["coarse.p", "fine.p"]}])
    system = resolve(desc, {"coarse": provider.variables, "fine": consumer.variables})
    pairs = {(l.source, l.output.name, l.target, l.input.name) for l in system.links}
    assert ("coarse", "p.Z[2,1]", "fine", "p.Z[2,1]") in pairs and ("fine", "p.f[2]", "coarse", "p.f[2]") in pairs
    assert len(pairs) == 11 + 2


def test_feedthrough_outputs_move_after_the_inputs_they_depend_on(tmp_path):
    coarse = MockSlave("coarse", inputs=[], outputs=["a"])
    fine = MockSlave("fine", inputs=["a"], outputs=["b"])
    device = MockSlave("device", inputs=["b"], outputs=[])
    desc = description(tmp_path, {"coarse": {"step": 0.01}, "fine": {"step": 0.001}, "device": {"step": 0.001}},
                       [{"signal": ["fine.b", "device.b"]}, {"signal": ["coarse.a", "fine.a"]}])
    system = resolve(desc, {u.name: u.variables for u in (coarse, fine, device)}, {"fine": {"b": ["a"]}})
    assert [(l.source, l.output.name) for l in system.links] == [("coarse", "a"), ("fine", "b")]
    # without the declared dependency, description order stands
    plain = resolve(desc, {u.name: u.variables for u in (coarse, fine, device)})
    assert [(l.source, l.output.name) for l in plain.links] == [("fine", "b"), ("coarse", "a")]


def test_conditional_activation_steps_only_the_active_unit(tmp_path):
    log = []

    def switcher(slave, t, h):
        slave.values["active"] = 1 if t + h >= 0.005 else 0

    coarse = MockSlave("coarse", outputs=["active", "y"], step=switcher, log=log, integer=["active"])
    fines = [MockSlave(f"fine{i}", inputs=["y"], outputs=[], log=log) for i in range(2)]
    desc = description(tmp_path, {"coarse": {"step": 0.005},
                                  "fine0": {"step": 0.001, "active_when": "coarse.active == 0"},
                                  "fine1": {"step": 0.001, "active_when": "coarse.active == 1"}},
                       [{"signal": ["coarse.y", "fine0.y"]}, {"signal": ["coarse.y", "fine1.y"]}], stop_time=0.01)
    system = resolve(desc, {u.name: u.variables for u in (coarse, *fines)})
    reads, get = [], coarse.get_values
    coarse.get_values = lambda vtype, refs: reads.append((vtype, list(refs))) or get(vtype, refs)
    Master(system, {u.name: u for u in (coarse, *fines)}).run()
    order = steps_of(log)
    assert [t for u, t in order if u == "fine0"] == [0.0, 0.001, 0.002, 0.003, 0.004]
    assert [t for u, t in order if u == "fine1"] == [0.005, 0.006, 0.007, 0.008, 0.009]
    # both conditions read coarse.active: one read at the start and after each coarse step, not two
    active = [coarse.variables[0].value_reference]
    assert [r for r in reads if r[0] == "Integer"] == [("Integer", active)] * 3


def test_a_conditioned_connection_moves_only_while_its_condition_holds(tmp_path):
    """coarse serves the device's input x while coarse.active == -1, fine0 while it is 0: the device
    gets each one's value only then, the one that just became its source at once."""
    log = []

    def switcher(slave, t, h):
        slave.values["active"] = -1 if 0.003 <= t + h < 0.006 else 0
        slave.values["y"] = 100 + round((t + h) * 1000)

    def fine_out(slave, t, h):
        slave.values["y"] = round((t + h) * 1000)

    coarse = MockSlave("coarse", outputs=["active", "y"], step=switcher, log=log, integer=["active"])
    fine0 = MockSlave("fine0", outputs=["y"], step=fine_out, log=log)
    device = MockSlave("device", inputs=["x"], log=log)
    desc = description(tmp_path, {"coarse": {"step": 0.001}, "fine0": {"step": 0.001, "active_when": "coarse.active == 0"},
                                  "device": {"step": 0.001}},
                       [{"signal": ["fine0.y", "device.x"]},
                        {"signal": ["coarse.y", "device.x"], "active_when": "coarse.active == -1"}], stop_time=0.009)
    system = resolve(desc, {u.name: u.variables for u in (coarse, fine0, device)})
    Master(system, {u.name: u for u in (coarse, fine0, device)}).run()
    received = [e[4]["x"] for e in log if e[0] == "step" and e[1] == "device"]
    # at one rate the device steps last, on the newest value of the source active at the tick's start:
    # coarse.active turns -1 with coarse's step ending at 3 ms and 0 with the one ending at 6 ms
    assert received == [1, 2, 3, 104, 105, 106, 7, 8, 9]
    with pytest.raises(ScenarioError, match="input x has two sources"):  # no condition: not exclusive
        resolve(description(tmp_path, {"coarse": {"step": 0.001}, "fine0": {"step": 0.001}, "device": {"step": 0.001}},
                            [{"signal": ["fine0.y", "device.x"]}, {"signal": ["coarse.y", "device.x"]}]),
                {u.name: u.variables for u in (coarse, fine0, device)})


class Feedthrough(MockSlave):
    """z = 10 y, computed when z is read (a direct feedthrough, as a child's tool port is)."""

    def get_values(self, vtype, refs):
        self.values["z"] = 10 * self.values.get("y", 0)
        return super().get_values(vtype, refs)


def test_a_unit_whose_condition_variable_changes_is_fed_afresh(tmp_path):
    """A follower (active_when "coarse.active != -1") stays active when coarse.active goes from 0 to 1
    at 4 ms; the master feeds it as a unit that just became active: its inputs first, then what it
    provides, so the faster device's next step gets z = 10 y of the new y (40), not of the old (20).
    A provider it shares exclusively ("== -1") serves the same input only when it does not."""
    log = []

    def switcher(slave, t, h):
        slave.values["active"] = 0 if t + h < 0.004 else (1 if t + h < 0.008 else -1)
        slave.values["y"] = round((t + h) * 1000)

    coarse = MockSlave("coarse", outputs=["active", "y"], step=switcher, log=log, integer=["active"])
    follower = Feedthrough("fine", inputs=["y"], outputs=["z"], log=log)
    device = MockSlave("device", inputs=["z"], log=log)
    units = {"coarse": {"step": 0.004}, "fine": {"step": 0.002, "active_when": "coarse.active != -1"},
             "device": {"step": 0.001}}
    links = [{"signal": ["fine.z", "device.z"]}, {"signal": ["coarse.y", "fine.y"]},
             {"signal": ["coarse.y", "device.z"], "active_when": "coarse.active == -1"}]
    system = resolve(description(tmp_path, units, links, stop_time=0.012),
                     {u.name: u.variables for u in (coarse, follower, device)})
    Master(system, {u.name: u for u in (coarse, follower, device)}).run()
    assert [e[2] for e in log if e[0] == "step" and e[1] == "fine"] == [0.0, 0.002, 0.004, 0.006]  # to 8 ms
    received = {e[2]: e[4]["z"] for e in log if e[0] == "step" and e[1] == "device"}
    assert received[0.004] == 40 and received[0.005] == 40  # the new y's, from the switch on
    assert received[0.008] == 8  # coarse serves z while coarse.active == -1
    with pytest.raises(ScenarioError, match="input z has two sources"):  # "!= 0" and "== -1" can hold together
        resolve(description(tmp_path, {**units, "fine": {"step": 0.002, "active_when": "coarse.active != 0"}}, links),
                {u.name: u.variables for u in (coarse, follower, device)})


def test_conditions_read_equal_or_not_equal():
    from orchestrator.description import Condition

    follow, none, zero = Condition("c", "r", -1, negated=True), Condition("c", "r", -1), Condition("c", "r", 0)
    assert str(follow) == "c.r != -1" and str(none) == "c.r == -1"
    assert [follow.holds(v) for v in (-1, 0, 5)] == [False, True, True]
    assert follow.excludes(none) and none.excludes(follow) and none.excludes(zero)
    assert not follow.excludes(zero) and not follow.excludes(Condition("c", "r", 3, negated=True))
    assert not none.excludes(Condition("d", "r", 0))  # another variable: may hold together


def test_nan_output_stops_the_run_naming_unit_time_and_variable(tmp_path):
    def diverge(slave, t, h):
        slave.values["y"] = float("nan") if t > 0.003 else 1.0

    a = MockSlave("a", outputs=["y"], step=diverge)
    b = MockSlave("b", inputs=["x"])
    desc = description(tmp_path, {"a": {"step": 0.001}, "b": {"step": 0.001}}, [{"signal": ["a.y", "b.x"]}])
    master = Master(resolve(desc, {"a": a.variables, "b": b.variables}), {"a": a, "b": b})
    with pytest.raises(SimulationError, match=r"unit a: output y is nan at t = 0.005 s"):
        master.run()


# --- validation: every problem at once, each naming file, unit and variable --------------------------
def problems_of(tmp_path, units, connections, variables, dependencies=None, **extra):
    with pytest.raises(ScenarioError) as info:
        resolve(description(tmp_path, units, connections, **extra), variables, dependencies)
    return info.value.problems


def test_validation_reports_all_problems_together(tmp_path):
    provider, consumer = port_units()
    other = MockSlave("other", inputs=["x", "z"], outputs=["y"])
    problems = problems_of(
        tmp_path, {"coarse": {"step": 0.01}, "fine": {"step": 0.0015}, "other": {"step": 0.001}},
        [{"ports": ["coarse.p", "fine.p"]}, {"signal": ["other.nope", "coarse.p.f[1]"]},
         {"signal": ["fine.p.f[1]", "other.x"]}, {"signal": ["coarse.p.t0", "other.x"]}],
        {"coarse": provider.variables, "fine": consumer.variables, "other": other.variables})
    text = "\n".join(problems)
    assert "unit other: no output 'nope'" in text
    assert "unit other: input z is not connected" in text
    assert "unit other: input x has two sources (fine, coarse)" in text
    assert "unit fine: step 0.0015 s is not a whole multiple of the base tick 0.001 s" in text
    assert all(p.startswith(str(tmp_path / "system.toml")) for p in problems)


def test_an_input_given_a_fixed_value_needs_no_connection(tmp_path):
    other = MockSlave("other", inputs=["x", "z"], outputs=["y"])
    problems = problems_of(tmp_path, {"other": {"step": 0.001, "parameters": {"x": 1.5}}}, [],
                           {"other": other.variables})
    assert problems == [f"{tmp_path / 'system.toml'}: unit other: input z is not connected "
                        "(connect it, or give it a value under parameters)"]


def test_port_size_mismatch_and_two_providers(tmp_path):
    provider, consumer = port_units()
    small = MockSlave("small", inputs=["p.f_eq0[1]"], outputs=[])
    assert any("port sizes differ: coarse.p has n = 2, small.p has n = 1" in p for p in problems_of(
        tmp_path, {"coarse": {"step": 0.01}, "small": {"step": 0.001}}, [{"ports": ["coarse.p", "small.p"]}],
        {"coarse": provider.variables, "small": small.variables}))
    other_provider, _ = port_units()
    assert any("both providers" in p for p in problems_of(
        tmp_path, {"coarse": {"step": 0.01}, "twin": {"step": 0.01}}, [{"ports": ["coarse.p", "twin.p"]}],
        {"coarse": provider.variables, "twin": other_provider.variables}))


def test_unmatched_port_input_is_named(tmp_path):
    provider, consumer = port_units()
    consumer.variables.append(type(consumer.variables[0])("p.extra", "Real", "input", "continuous", 99))
    problems = problems_of(tmp_path, {"coarse": {"step": 0.01}, "fine": {"step": 0.001}},
                           [{"ports": ["coarse.p", "fine.p"]}],
                           {"coarse": provider.variables, "fine": consumer.variables})
    assert any("unit fine: input p.extra has no matching output p.extra in coarse" in p for p in problems)


def test_a_providers_f_eq_input_is_optional_but_nothing_else_is(tmp_path):
    """<port>.f_eq (the equivalent the consumer solved its force against) may be missing on the consumer:
    a consumer written before it, or one that cannot say, still joins the port; any other unmatched input
    is still an error."""
    provider, consumer = port_units()
    Var = type(provider.variables[0])
    provider.variables += [Var("p.f_eq[1]", "Real", "input", "continuous", 98),
                           Var("p.f_eq[2]", "Real", "input", "continuous", 99)]
    units = {"coarse": {"step": 0.01}, "fine": {"step": 0.001}}
    ports = [{"ports": ["coarse.p", "fine.p"]}]
    system = resolve(description(tmp_path, units, ports), {"coarse": provider.variables, "fine": consumer.variables})
    assert not any(link.input.name.startswith("p.f_eq[") for link in system.links)  # resolved, f_eq unlinked
    consumer.variables += [Var("p.f_eq[1]", "Real", "output", "continuous", 98),
                           Var("p.f_eq[2]", "Real", "output", "continuous", 99)]
    system = resolve(description(tmp_path, units, ports), {"coarse": provider.variables, "fine": consumer.variables})
    assert ("fine", "p.f_eq[2]", "coarse", "p.f_eq[2]") in {(l.source, l.output.name, l.target, l.input.name)
                                                             for l in system.links}  # given: it moves
    provider.variables.append(Var("p.g", "Real", "input", "continuous", 97))
    problems = problems_of(tmp_path, units, ports, {"coarse": provider.variables, "fine": consumer.variables})
    assert len(problems) == 2 and "input p.g has no matching output p.g in fine" in problems[0]


def test_feedthrough_loop_is_an_error_before_t0(tmp_path):
    a = MockSlave("a", inputs=["x"], outputs=["y"])
    b = MockSlave("b", inputs=["x"], outputs=["y"])
    problems = problems_of(tmp_path, {"a": {"step": 0.001}, "b": {"step": 0.001}},
                           [{"signal": ["a.y", "b.x"]}, {"signal": ["b.y", "a.x"]}],
                           {"a": a.variables, "b": b.variables}, {"a": {"y": ["x"]}, "b": {"y": ["x"]}})
    loop = next(p for p in problems if "direct-feedthrough loop" in p)
    assert "a.y" in loop and "b.y" in loop  # the loop's links, each once
    assert loop.count("a.y") == 1 and loop.count("b.y") == 1


@pytest.mark.parametrize("data,message", [
    ({"stop_time": 1.0}, r"no \[units.NAME\] tables"),
    ({"units": {"a": {"fmu": "missing.fmu", "step": 0.001}}, "stop_time": 1.0}, "unit a: FMU file"),
    ({"units": {"a": {"fmu": "x.fmu", "step": -1}}, "stop_time": 1.0}, "unit a: step: must be positive"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0}}, "stop_time": 1.0}, "unit a: step: must be positive"),
    ({"units": {"a": {"fmu": "x.fmu"}}, "stop_time": 1.0}, "unit a: 'step'"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0.1}}, "stop_time": 1.0, "start_time": 2.0}, "not after start_time"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0.1}}}, "stop_time is missing"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0.1}}, "stop_time": 1.0,
      "connections": [{"signal": ["ghost.y", "a.x"]}]}, "unknown unit 'ghost'"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0.1, "active_when": "whenever"}}, "stop_time": 1.0}, "active_when must"),
    ({"units": {"a": {"fmu": "x.fmu", "step": 0.1, "colour": "red"}}, "stop_time": 1.0}, "unknown key 'colour'"),
])
def test_description_errors(tmp_path, data, message):
    (tmp_path / "x.fmu").write_bytes(b"")
    with pytest.raises(ScenarioError, match=message):
        parse_description(data, tmp_path / "system.toml")


def test_malformed_toml_is_named(tmp_path):
    from orchestrator.description import load_description

    bad = tmp_path / "bad.toml"
    bad.write_text("[units\nx = ")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_description(bad)
    with pytest.raises(ScenarioError, match="no such system description"):
        load_description(Path(tmp_path / "nope.toml"))


def test_at_equal_rates_a_port_consumer_steps_before_its_provider(tmp_path):
    provider, consumer = port_units()
    log = []
    provider.log = consumer.log = log
    desc = description(tmp_path, {"coarse": {"step": 0.001}, "fine": {"step": 0.001}},
                       [{"ports": ["coarse.p", "fine.p"]}], stop_time=0.002)
    system = resolve(desc, {"coarse": provider.variables, "fine": consumer.variables})
    Master(system, {"coarse": provider, "fine": consumer}).run()
    assert steps_of(log) == [("fine", 0.0), ("coarse", 0.0), ("fine", 0.001), ("coarse", 0.001)]


def test_port_impedance_moves_only_when_its_version_changes(tmp_path):
    provider, consumer = port_units()
    log = []
    consumer.log = log

    def bump_at_3(slave, t, h):
        slave.values["p.version"] = 2 if t + h > 0.0025 else 1

    provider._step = bump_at_3
    provider.values["p.version"] = 1
    desc = description(tmp_path, {"coarse": {"step": 0.001}, "fine": {"step": 0.001}},
                       [{"ports": ["coarse.p", "fine.p"]}], stop_time=0.005)
    system = resolve(desc, {"coarse": provider.variables, "fine": consumer.variables})
    Master(system, {"coarse": provider, "fine": consumer}).run()
    z_sets = [e for e in log if e[0] == "set" and e[2] == "p.Z[1,1]"]
    t0_sets = [e for e in log if e[0] == "set" and e[2] == "p.t0"]
    assert len(z_sets) == 2  # at the start, and once after the version changed
    assert len(t0_sets) == 6  # everything else moves at every communication point


@pytest.mark.parametrize("feeds_through", [False, True])
def test_values_pulled_within_a_tick_move_again_after_it_only_when_they_feed_through(tmp_path, feeds_through):
    # two units at one rate: a steps first, b pulls a.y before its own step (Gauss-Seidel); a.y is
    # moved again after the tick only when it depends directly on an input of a (set after the tick)
    log = []
    a = MockSlave("a", inputs=["u"], outputs=["y"], step=counting, log=log)
    b = MockSlave("b", inputs=["u"], outputs=["y"], step=counting, log=log)
    desc = description(tmp_path, {"a": {"step": 0.001}, "b": {"step": 0.001}},
                       [{"signal": ["a.y", "b.u"]}, {"signal": ["b.y", "a.u"]}])
    dependencies = {"a": {"y": ["u"] if feeds_through else []}, "b": {"y": []}}
    system = resolve(desc, {"a": a.variables, "b": b.variables}, dependencies)
    master = Master(system, {"a": a, "b": b})
    master.run(0.005)
    sets_into_b = [e for e in log if e[:3] == ("set", "b", "u")]
    assert len(sets_into_b) == 1 + 5 * (2 if feeds_through else 1)  # initialization, then per tick
    steps = [e for e in log if e[0] == "step" and e[1] == "b"]
    assert [s[4]["u"] for s in steps] == [0.001, 0.002, 0.003, 0.004, 0.005]  # a's output of the same tick


def test_a_stop_request_ends_the_run_before_the_next_tick_and_idle_observers_are_not_called(tmp_path):
    master, log = chain(tmp_path, [0.002, 0.001])

    class Stopper:
        every = 1

        def __init__(self):
            self.ticks = []

        def on_tick(self, m, tick):
            self.ticks.append(tick)
            if tick == 5:
                m.request_stop()  # as the Ctrl-C handler does

    class Idle:
        idle = True

        def on_tick(self, m, tick):
            raise AssertionError("an idle observer was called")

    stopper = Stopper()
    master = Master(master.system, master.slaves, observers=[stopper, Idle()])
    master.run(0.02)
    assert master.tick == 5 and stopper.ticks == [0, 1, 2, 3, 4, 5]
    master.run(0.012, should_stop=lambda: master.tick >= 9)  # checked before each tick, as the request
    assert master.tick == 9 and stopper.ticks[-1] == 9
    master.run(0.02)  # a request stops one run: the next goes on to the end
    assert master.tick == 20 and [u for u, _ in steps_of(log)].count("mid") == 20


def test_the_master_times_each_units_steps_and_nothing_around_them(tmp_path):
    import time

    master, _ = chain(tmp_path, [0.002, 0.001])

    def slow_step(slave, t, h):
        time.sleep(0.003)
        counting(slave, t, h)

    class Sleeper:  # time between the steps, which no unit's steps may count
        every = 1

        def on_tick(self, m, tick):
            time.sleep(0.001)

    master.slaves["slow"]._step = slow_step
    master = Master(master.system, master.slaves, observers=[Sleeper()])
    master.run(0.02)
    assert master.steps == {"slow": 10, "mid": 20}  # chain names two units slow and mid
    assert master.step_seconds["slow"] >= 10 * 0.003  # each of its steps slept 3 ms
    assert master.step_seconds["mid"] < 20 * 0.001  # the observer's 1 ms per tick is not a step's


def test_without_a_cycle_of_plans_the_units_step_in_the_same_order(tmp_path):
    # rates whose common cycle is too long (lcm of the ticks over 100,000) keep a plan per pattern of
    # ending units instead of one per phase; forced here on rates whose cycle is short
    cycled, log_cycled = chain(tmp_path, [0.010, 0.002, 0.001])
    patterned, log_patterned = chain(tmp_path, [0.010, 0.002, 0.001])
    patterned._period = None
    cycled.run(0.05)
    patterned.run(0.05)
    assert steps_of(log_patterned) == steps_of(log_cycled) and len(steps_of(log_cycled)) == 80
    assert not cycled._plans and len(patterned._plans) == 3 and not patterned._cycles


def test_initialize_names_each_unit_before_its_set_up(tmp_path):
    """Master.initialize's on_setup (what the run's progress bar shows: a large body's set-up takes a
    minute) is called once per unit, before that unit's set-up, with its place in the order."""
    master, log = chain(tmp_path, [0.01, 0.005, 0.001])
    master.initialize(on_setup=lambda unit, i, n: log.append(("announced", unit, i, n)))
    events = [(e[0], e[1]) for e in log if e[0] in ("announced", "setup")]
    assert events == [x for u in master.units for x in (("announced", u), ("setup", u))]
    assert [e[2:] for e in log if e[0] == "announced"] == [(i, 3) for i in range(3)]


def test_the_progress_bar_says_which_unit_it_sets_up_then_co_simulation():
    from orchestrator.timing import Progress

    shown = Progress(10)
    try:
        shown.setting_up("coarse", 0, 4)
        assert shown.bar.desc.startswith("setting up coarse (1 of 4)")
        shown.on_tick(None, 0)
        assert shown.bar.desc.startswith("co-simulation")
    finally:
        shown.close()


def inside(slave, t, h):
    """A unit that takes its 1 ms steps inside a call: its output counts them."""
    n = round(h / 0.001)
    assert abs(n * 0.001 - h) < 1e-12, "a call of a fraction of its step"
    slave.values["y"] = round(t + h, 12)
    slave.values.setdefault("steps", 0)
    slave.values["steps"] += n


def fused_chain(tmp_path, internal=0.001, observers=(), **extra):
    master, log = chain(tmp_path, [0.010, 0.002, 0.001], **extra)
    master.slaves["fast"]._step = inside
    master.slaves["fast"].fixed_internal_step = internal
    return Master(master.system, master.slaves, observers=list(observers)), log


def test_a_unit_that_steps_inside_a_call_gets_the_steps_between_two_reads_in_one_and_nothing_else_changes(tmp_path):
    plain, plain_log = chain(tmp_path, [0.010, 0.002, 0.001])
    plain.run(0.02)
    master, log = fused_chain(tmp_path)
    master.run(0.02)
    fast = [e for e in log if e[0] == "step" and e[1] == "fast"]
    # the mid unit (2 ms) reads it and writes it: two of its 1 ms steps per call
    assert [(e[2], e[3]) for e in fast] == [(round(0.002 * k, 12), 0.002) for k in range(10)]
    assert master.steps["fast"] == 20 and master.calls["fast"] == 10 and master.slaves["fast"].values["steps"] == 20
    # the slower units step in the same order on the same values
    others = [e for e in log if e[0] == "step" and e[1] != "fast"]
    assert others == [e for e in plain_log if e[0] == "step" and e[1] != "fast"]
    assert plain.calls["fast"] == plain.steps["fast"] == 20


class Reader:
    """An observer of every tick that reads the units (the default: ``touches_units`` not said)."""

    every = 1

    def on_tick(self, m, tick):
        pass


class Quiet(Reader):
    touches_units = False


@pytest.mark.parametrize("why, make", [
    ("an observer reads every tick", lambda tmp: fused_chain(tmp, observers=[Reader()])),
    ("its declared step is not its step here", lambda tmp: fused_chain(tmp, internal=0.0005)),
    ("jacobi", lambda tmp: fused_chain(tmp, algorithm="jacobi")),
])
def test_a_unit_steps_one_step_per_call_where_anything_could_change_or_read_it_between(tmp_path, why, make):
    master, _ = make(tmp_path)
    master.run(0.02)
    assert master.calls["fast"] == master.steps["fast"] == 20, why


def test_an_observer_that_touches_no_unit_and_a_stop_between_calls(tmp_path):
    master, log = fused_chain(tmp_path, observers=[Quiet()])
    master.run(0.02, should_stop=lambda: master.tick >= 5)  # stopped within a call's span
    fast = [(e[2], e[3]) for e in log if e[0] == "step" and e[1] == "fast"]
    assert fast == [(0.0, 0.002), (0.002, 0.002), (0.004, 0.001)]  # the last brought up to the tick
    assert master.steps["fast"] == 5 == master.slaves["fast"].values["steps"]
    master.run(0.02)  # on from tick 5: a step a call, its times continuing where it stood
    fast = [(e[2], e[3]) for e in log if e[0] == "step" and e[1] == "fast"]
    assert [t for t, _ in fast[3:]] == [round(0.001 * k, 12) for k in range(5, 20)]
    assert master.steps["fast"] == 20 == master.slaves["fast"].values["steps"]


def test_the_master_finds_each_slaves_capabilities_and_each_observers_calls_once(tmp_path):
    from orchestrator.protocols import Capabilities, Watching

    class Bare:  # Slave's five methods and nothing else
        def setup(self, t): ...
        def get_values(self, vtype, refs): return [0.0] * len(refs)
        def set_values(self, vtype, refs, values): ...
        def do_step(self, t, h): ...
        def terminate(self): ...

    bare, mock = Capabilities.of(Bare()), Capabilities.of(MockSlave("m"))
    assert bare == Capabilities(False, False, None, False)
    assert not mock.prepares_exchange and mock.internal_step is None  # declared, but None: one step a call
    fused = MockSlave("f")
    fused.fixed_internal_step = 0.001
    assert Capabilities.of(fused).internal_step == 0.001
    assert Watching.of(Reader()) == Watching(1, False, True) and Watching.of(Quiet()).touches_units is False
    master, _ = fused_chain(tmp_path, observers=[Quiet()])
    assert master.capabilities["fast"].internal_step == 0.001 and master.capabilities["slow"].internal_step is None
