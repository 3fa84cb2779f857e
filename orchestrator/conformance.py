"""Port conformance: does an FMU offer a Norton port with every variable the protocol needs?

The variables a port P with n DOFs has are those of ports (its docstring): the provider's equivalent
(Z, the force line, the interval, the version) and the consumer's port force; the `tool` port adds the
contact point, its normal and the tool tip; a port may also offer the provider's spring, checked when it is
there. In an FMI 3 FMU each is one variable, an array of that shape; in an FMI 2 FMU its entries are
scalars (indices from 1). Each rule returns a list of problems; an empty list is a pass.
"""

import re
from collections import defaultdict

import ports
from orchestrator.fmi import Variable

ROLES = ("provider", "consumer")
# name -> (shape, type, provider causality); shape "n", "nxn", "1", or a fixed length (ports)
PORT_VARIABLES = ports.NORTON
# what a port may offer beyond that, checked when it is there: the provider's port spring
OPTIONAL_VARIABLES = ports.OPTIONAL
TOOL_VARIABLES = ports.TOOL
_INDEXED = re.compile(r"^(?P<base>.+)\[(?P<idx>\d+(?:,\d+)?)\]$")


def _flip(causality: str, role: str) -> str:
    if role == "provider":
        return causality
    return {"output": "input", "input": "output"}[causality]


def _group(variables, prefix):
    """base name -> {index tuple, (), or None: Variable} for the variables under ``prefix.``: an FMI 2 entry
    under its index (from 1), a scalar under (), an FMI 3 array under None (once: an n x n array of a wide
    port has millions of entries)."""
    groups = defaultdict(dict)
    for v in variables:
        if not v.name.startswith(prefix + "."):
            continue
        rest = v.name[len(prefix) + 1:]
        m = _INDEXED.match(rest)
        if m:
            groups[m["base"]][tuple(int(i) for i in m["idx"].split(","))] = v
        elif getattr(v, "shape", ()):
            groups[rest][None] = v
        else:
            groups[rest][()] = v
    return groups


def detect_ports(variables) -> dict:
    """Ports an FMU appears to offer: prefix -> role, from where its P.f_eq0 variables point (an FMI 3
    array, or FMI 2 entries P.f_eq0[i])."""
    ports = {}
    for v in variables:
        m = re.match(r"^(?P<prefix>[\w.]+)\.f_eq0(\[\d+\])?$", v.name)
        if m and (m[2] or getattr(v, "shape", ())):
            ports[m["prefix"]] = "provider" if v.causality == "output" else "consumer"
    return ports


def check_port(variables: list[Variable], prefix: str, role: str) -> list[str]:
    """Every problem with port ``prefix`` in role ``role`` ("provider" or "consumer")."""
    if role not in ROLES:
        return [f"port {prefix}: role must be provider or consumer, got {role!r}"]
    groups = _group(variables, prefix)
    fmi3 = _fmi3(variables)
    problems = []
    spec = dict(PORT_VARIABLES)
    if prefix == "tool" or "normal" in groups:
        spec.update(TOOL_VARIABLES)
    spec.update({base: v for base, v in OPTIONAL_VARIABLES.items() if base in groups})
    n = _port_size(groups)
    if n is None:
        return [f"port {prefix}: no {prefix}.f_eq0 array or {prefix}.f_eq0[i] variables, so no port of that name"]
    if "n" in groups:  # a wide port: n is the live count, vectors carry padding
        problems += _check_scalar(groups["n"], f"{prefix}.n", "Integer", _flip("output", role))
    for base, (shape, vtype, provider_causality) in spec.items():
        name = f"{prefix}.{base}"
        causality = _flip(provider_causality, role)
        entries = groups.get(base)
        if not entries:
            problems.append(f"{name}: missing ({causality} {_type_name(vtype, fmi3)}"
                            f"{'' if shape == '1' else ' ' + _shape_text(shape, n)})")
            continue
        if shape == "1":
            problems += _check_scalar(entries, name, vtype, causality)
            continue
        expected = _indices(shape, n)
        arrays = {v.name: v for v in entries.values() if getattr(v, "shape", ())}
        if arrays:  # FMI 3: one variable of a shape
            want = (n, n) if shape == "nxn" else ((n,) if shape == "n" else (shape,))
            for v in arrays.values():
                if v.shape != want:
                    problems.append(f"{v.name}: shape {list(v.shape)}, expected {list(want)}")
                problems += _check_kind(v, vtype, causality)
            continue
        found = [(f"{name}[{','.join(map(str, idx))}]", f"missing (the port has n = {n})")
                 for idx in sorted(set(expected) - set(entries))]
        found += [(entries[idx].name, f"outside the port's size (n = {n})") for idx in sorted(set(entries) - set(expected))]
        for idx, v in sorted(entries.items()):
            found += [(v.name, why) for why in _kind_problems(v, vtype, causality)]
        problems += _summary(name, found, len(expected))
    return problems


def _summary(name: str, found: list, total: int) -> list[str]:
    """One line per kind of problem of a port quantity's entries (a wrong role would otherwise give one
    line per scalar: 18,634 for a 135-DOF port): ``found`` is (entry name, problem) pairs."""
    kinds = {}
    for entry, why in found:
        kinds.setdefault(why, []).append(entry)
    out = []
    for why, entries in kinds.items():
        if len(entries) == 1:
            out.append(f"{entries[0]}: {why}")
        else:
            out.append(f"{name}: {len(entries)} of {total} entries {why} ({entries[0]} to {entries[-1]})")
    return out


def _shape_text(shape, n):
    return f"{n} x {n}" if shape == "nxn" else f"[{n if shape == 'n' else shape}]"


def _port_size(groups):
    sizes = [groups[b][None].shape[0] if None in groups[b] else max(i[0] for i in groups[b])
             for b in (ports.F_EQ0, ports.F_EQ1, ports.F) if b in groups and () not in groups[b]]
    return max(sizes) if sizes else None


def _indices(shape, n):
    if shape == "nxn":
        return [(i, j) for i in range(1, n + 1) for j in range(1, n + 1)]
    return [(i,) for i in range(1, (n if shape == "n" else shape) + 1)]


def _check_scalar(entries, name, vtype, causality):
    if () not in entries:
        return [f"{name}: expected a scalar, found indexed variables"]
    return _check_kind(entries[()], vtype, causality)


def _check_kind(v: Variable, vtype, causality):
    return [f"{v.name}: {why}" for why in _kind_problems(v, vtype, causality)]


# how a problem names a port type in an FMI 3 unit (its own type names; any integer type is accepted)
FMI3_TYPES = {"Real": "Float64", "Integer": "Int64", "Boolean": "Boolean", "String": "String"}


def _fmi3(variables) -> bool:
    """Whether the variables are an FMI 3 unit's (their own type names are FMI 3's)."""
    return any(v.native in ("Float64", "Float32") or (v.native or "").startswith(("Int", "UInt")) for v in variables)


def _type_name(vtype: str, fmi3: bool) -> str:
    return FMI3_TYPES.get(vtype, vtype) if fmi3 else vtype


def _kind_problems(v: Variable, vtype, causality) -> list[str]:
    problems = []
    if v.type != vtype:
        fmi3 = _fmi3([v])
        wanted = _type_name(vtype, fmi3) + (" (or another integer type)" if fmi3 and vtype == "Integer" else "")
        problems.append(f"type {v.native if fmi3 and v.native else v.type}, expected {wanted}")
    if v.causality != causality:
        problems.append(f"causality {v.causality}, expected {causality}")
    allowed = ("continuous", "discrete") if vtype == "Real" else ("discrete",)
    if v.variability not in allowed:
        problems.append(f"variability {v.variability}, expected {' or '.join(allowed)}")
    return problems


def check_fmu(path, ports: dict | None = None, validate_model=True) -> list[str]:
    """fmpy validation plus the port rules; ``ports`` maps prefix -> role (default: detected)."""
    from orchestrator.errors import ScenarioError
    from orchestrator.fmi import read_variables, validate

    problems = validate(path) if validate_model else []
    try:
        variables = read_variables(path)
    except ScenarioError as exc:
        return problems + exc.problems
    ports = ports if ports is not None else detect_ports(variables)
    if not ports:
        problems.append(f"{path}: offers no Norton port (no P.f_eq0 array or P.f_eq0[i] variables)")
    for prefix, role in ports.items():
        problems += check_port(variables, prefix, role)
    return problems
