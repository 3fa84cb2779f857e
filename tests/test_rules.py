"""Each rule of orchestrator/rules.py alone, on a small description of made-up variables: what it adds
to the problems and what it returns. resolve() runs them in turn (tests/test_master.py and
tests/test_bad_descriptions.py check the composition)."""

from orchestrator.description import parse_description
from orchestrator.fmi import Variable
from orchestrator.rules import (Checking, given_parameters, parameter_rules, port_links, record_rules, signal_links,
                                rate_rules, source_rules, tick_rules, unit_rules)


def var(name, causality, type_="Real", shape=(), low=None, high=None, vr=[0]):
    vr[0] += 1
    variability = "fixed" if causality == "parameter" else "discrete" if type_ == "Integer" else "continuous"
    return Variable(name, type_, causality, variability, vr[0], low=low, high=high, shape=shape)


def described(tmp_path, units, connections=(), **extra):
    fmu = tmp_path / "unit.fmu"
    fmu.write_bytes(b"")
    data = {"stop_time": 1.0, "units": {n: {"fmu": str(fmu), "step": 0.01, **u} for n, u in units.items()},
            "connections": list(connections), **extra}
    return parse_description(data, tmp_path / "system.toml")


def checking(**variables):
    return Checking("system.toml", {u: {v.name: v for v in vs} for u, vs in variables.items()})


def test_body_values_reach_the_units_that_have_them_and_an_unknown_one_is_named(tmp_path):
    desc = described(tmp_path, {"a": {"parameters": {"E": 3.0}}, "b": {}}, body={"E": 5.0, "nu": 0.4})
    check = checking(a=[var("E", "parameter")], b=[var("E", "parameter"), var("y", "output")])
    assert given_parameters(check, desc) == {"a": {"E": 3.0}, "b": {"E": 5.0}}  # a unit's own value first
    assert check.problems == ["system.toml: [body]: no unit has a parameter 'nu'"]


def test_a_value_out_of_its_declared_range_and_an_output_given_a_value_are_named(tmp_path):
    desc = described(tmp_path, {"a": {"parameters": {"E": -1.0, "y": 2.0}}})
    check = checking(a=[var("E", "parameter", low=0.0), var("y", "output")])
    parameter_rules(check, desc, given_parameters(check, desc))
    assert check.problems == ["system.toml: unit a: E = -1.0 is below its declared minimum 0",
                              "system.toml: unit a: y is output, expected parameter or input"]


def test_a_record_of_nothing_is_named(tmp_path):
    desc = described(tmp_path, {"a": {}}, record={"signals": ["a.y", "a.z"]})
    check = checking(a=[var("y", "output")])
    record_rules(check, desc)
    assert check.problems == ["system.toml: unit a: nothing named 'z' to record"]


def test_a_signal_links_entry_by_entry_and_a_missing_output_fails_its_target(tmp_path):
    desc = described(tmp_path, {"a": {}, "b": {}}, [{"signal": ["a.x", "b.u"]}, {"signal": ["a.w", "b.v"]}])
    check = checking(a=[var("x[1]", "output"), var("x[2]", "output")], b=[var("u[1]", "input"), var("u[2]", "input")])
    failed = set()
    good, bad = (signal_links(check, c, failed) for c in desc.connections)
    assert [(link.output.name, link.input.name) for link in good] == [("x[1]", "u[1]"), ("x[2]", "u[2]")]
    assert bad == [] and failed == {"b"}
    assert check.problems == ["system.toml: unit a: no output 'w'"]


def test_a_port_links_both_ways_with_the_provider_first_and_its_impedance_gated_by_the_version(tmp_path):
    desc = described(tmp_path, {"p": {}, "c": {}}, [{"ports": ["p.region", "c.region"]}])
    provided = [var("region.f_eq0", "output", shape=(3,)), var("region.f_eq1", "output", shape=(3,)),
                var("region.Z", "output", shape=(3, 3)), var("region.version", "output", "Integer"),
                var("region.t0", "output"), var("region.H", "output")]
    consumed = [var("region.f_eq0", "input", shape=(3,)), var("region.f_eq1", "input", shape=(3,)),
                var("region.Z", "input", shape=(3, 3)), var("region.version", "input", "Integer"),
                var("region.t0", "input"), var("region.H", "input"),
                var("region.S", "input", shape=(3, 3))]  # optional: the provider does not offer it
    check = checking(p=provided + [var("region.f", "input", shape=(3,))],
                     c=consumed + [var("region.f", "output", shape=(3,))])
    links, pair = port_links(check, desc, desc.connections[0], set())
    assert pair == ("p", "c") and check.problems == []
    moved = {(x.source, x.output.name): x for x in links}
    assert set(moved) == {("p", "region.f_eq0"), ("p", "region.f_eq1"), ("p", "region.Z"), ("p", "region.version"),
                          ("p", "region.t0"), ("p", "region.H"), ("c", "region.f")}
    assert moved["p", "region.Z"].gate.name == "region.version" and moved["p", "region.f_eq0"].gate is None


def test_ports_of_different_sizes_are_refused(tmp_path):
    desc = described(tmp_path, {"p": {}, "c": {}}, [{"ports": ["p.region", "c.region"]}])
    check = checking(p=[var("region.f_eq0", "output", shape=(3,))], c=[var("region.f_eq0", "input", shape=(6,))])
    assert port_links(check, desc, desc.connections[0], set()) == ([], ("p", "c"))
    assert check.problems == ["system.toml: port sizes differ: p.region has n = 3, c.region has n = 6"]


def test_an_input_without_a_source_is_named_unless_its_unit_already_failed(tmp_path):
    desc = described(tmp_path, {"a": {}, "b": {}})
    check = checking(a=[var("u", "input")], b=[var("v", "input"), var("region.S", "input")])
    source_rules(check, desc, [], {"a": {}, "b": {}}, failed={"b"})
    assert check.problems == ["system.toml: unit a: input u is not connected (connect it, or give it a value under "
                              "parameters)"]


def test_steps_on_a_common_tick_and_one_that_is_not_a_multiple(tmp_path):
    desc = described(tmp_path, {"a": {"step": 0.001}, "b": {"step": 0.01}, "c": {"step": 0.0015}})
    check = checking(a=[], b=[], c=[])
    ticks, tick = tick_rules(check, desc)
    assert float(tick) == 0.001 and ticks["a"] == 1 and ticks["b"] == 10
    assert check.problems == ["system.toml: unit c: step 0.0015 s is not a whole multiple of the base tick 0.001 s"]


def test_units_that_differ_across_a_link_are_named_once_per_quantity():
    import dataclasses

    from orchestrator.system import Link

    def u(v, unit):
        return dataclasses.replace(v, unit=unit)

    f_mN = [u(var(f"tool.f[{i}]", "output"), "mN") for i in (1, 2, 3)]  # a device from another lab, in mN
    f_N = [u(var(f"tool.f[{i}]", "input"), "N") for i in (1, 2, 3)]
    x_m, x_plain = u(var("tool.position", "output"), "m"), var("tool.position", "input")  # the other side declares none
    z = u(var("tool.Z", "output"), "N s/m"), u(var("tool.Z", "input"), "N  s/m")  # the same, spaced otherwise
    links = [Link("device", a, "fine", b) for a, b in zip(f_mN, f_N)] + [Link("device", x_m, "fine", x_plain),
                                                                         Link("fine", z[0], "device", z[1])]
    check = checking()
    unit_rules(check, links)
    assert check.problems == ["system.toml: device.tool.f is in mN but fine.tool.f takes N: the units differ (convert "
                              "one side, or declare the same unit)"]


def test_a_port_missing_a_quantity_or_declared_with_the_wrong_causality_is_refused_before_t0(tmp_path):
    # a device from another lab: no tool.t0, and tool.Z a parameter (it rendered zero force and exited 0)
    desc = described(tmp_path, {"body": {}, "device": {}}, [{"ports": ["body.tool", "device.tool"]}])
    body = [var("tool.f_eq0", "output", shape=(3,)), var("tool.f_eq1", "output", shape=(3,)),
            var("tool.Z", "output", shape=(3, 3)), var("tool.version", "output", "Integer"), var("tool.t0", "output"),
            var("tool.H", "output"), var("tool.x", "output", shape=(3,)), var("tool.normal", "output", shape=(3,)),
            var("tool.f", "input", shape=(3,)), var("tool.position", "input", shape=(3,))]
    device = [var("tool.f_eq0", "input", shape=(3,)), var("tool.f_eq1", "input", shape=(3,)),
              var("tool.Z", "parameter", shape=(3, 3)), var("tool.version", "input", "Integer"),
              var("tool.H", "input"), var("tool.x", "input", shape=(3,)), var("tool.normal", "input", shape=(3,)),
              var("tool.f", "output", shape=(3,)), var("tool.position", "output", shape=(3,))]
    check, failed = checking(body=body, device=device), set()
    port_links(check, desc, desc.connections[0], failed)
    said = "\n".join(check.problems)
    assert "unit device (consumer of port tool): tool.t0: missing (input Real)" in said
    assert "unit device (consumer of port tool): tool.Z" in said and "parameter" in said
    assert failed == {"device"} and not any("unit body" in p for p in check.problems)


def test_a_ports_consumer_slower_than_its_provider_is_refused(tmp_path):
    desc = described(tmp_path, {"coarse": {"step": 0.01}, "fine": {"step": 1.0}, "device": {"step": 0.00025}})
    check = checking()
    rate_rules(check, desc, [("coarse", "fine"), ("fine", "device")])
    assert check.problems == ["system.toml: unit fine steps 1 s, more than coarse's 0.01 s: the consumer of a Norton "
                              "port (here fine) steps at least as often as its provider"]
