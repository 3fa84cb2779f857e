"""System descriptions for other tools: OSP system structures (libcosim) and SSP archives, and back.

    norton-cosim export FILE --osp DIR      # DIR/OspSystemStructure.xml, the FMUs where they are
    norton-cosim export FILE --ssp OUT.ssp  # SystemStructure.ssd + resources/*.fmu in one archive
    norton-cosim import OUT.ssp --out DIR   # DIR/<name>.toml and the FMUs

What travels: units (FMU, step), parameters and fixed inputs as start values, and every connection as
one variable-to-variable link (a port expands to its variables). What does not: activation conditions
(neither format has them; exporting a description that has some is refused), FMI 3 arrays (both formats
as written here connect scalars: export the FMI 2 build of our units) and the fast-first order
(another master steps every unit on the values of its last communication point: see docs/design.md,
"Three levels, one order of exchange"). Written by hand: both are small XML formats and no maintained Python writer fits.
"""

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from orchestrator.errors import ScenarioError

OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
STEPS_NS = "urn:norton-cosim:steps"  # our annotation: SSP has no per-component communication step
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


def _resolved(path, what: str):
    from orchestrator.opening import check_system

    desc, system = check_system(path)
    conditional = [u.name for u in desc.units.values() if u.active_when]
    conditional += [f"{c.source[0]}-{c.target[0]}" for c in desc.connections if c.condition]
    if conditional:
        raise ScenarioError(f"{desc.path}: {', '.join(conditional)} have active_when; OSP and SSP have no "
                            "conditional activation, so the system cannot be exported as it is")
    arrays = [link for link in system.links if getattr(link.output, "shape", ())]
    if arrays:
        link = arrays[0]
        raise ScenarioError(f"{desc.path}: {link.source}.{link.output.name} is an FMI 3 array ({len(arrays)} array "
                            f"links): {what} connects scalar variables only (SSP 2's array connectors are not written yet); "
                            "build the units with `norton-cosim build --fmi 2` to export this system")
    return desc, system


def _start_values(desc, system, unit):
    from orchestrator.opening import start_values

    from orchestrator.system import expand, flat_values

    variables = system.variables[unit]
    for name, value in start_values(desc, system, unit).items():
        if name not in variables and isinstance(value, list):  # an FMI 2 vector given by its base name
            for entry, x in zip(expand(variables, name), flat_values(value)):
                yield entry, variables[entry].type, x
        else:
            yield name, variables[name].type, value


def _value_text(vtype, value):
    if vtype == "Boolean":
        return "true" if value else "false"
    return str(value)


def write_osp(path, folder) -> Path:
    """OspSystemStructure.xml for the description at ``path`` (FMU sources absolute)."""
    desc, system = _resolved(path, "an OSP system structure (libcosim)")
    root = ET.Element("OspSystemStructure", {"xmlns": OSP_NS, "version": "0.1"})
    ET.SubElement(root, "StartTime").text = repr(desc.start_time)
    ET.SubElement(root, "BaseStepSize").text = repr(float(system.base_tick))
    ET.SubElement(root, "Algorithm").text = "fixedStep"
    simulators = ET.SubElement(root, "Simulators")
    for u in desc.units.values():
        sim = ET.SubElement(simulators, "Simulator", {"name": u.name, "source": str(u.fmu), "stepSize": repr(u.step)})
        values = ET.SubElement(sim, "InitialValues")
        for name, vtype, value in _start_values(desc, system, u.name):
            item = ET.SubElement(values, "InitialValue", {"variable": name})
            ET.SubElement(item, _TYPES[vtype], {"value": _value_text(vtype, value)})
    connections = ET.SubElement(root, "Connections")
    for link in system.links:
        c = ET.SubElement(connections, "VariableConnection")
        ET.SubElement(c, "Variable", {"simulator": link.source, "name": link.output.name})
        ET.SubElement(c, "Variable", {"simulator": link.target, "name": link.input.name})
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "OspSystemStructure.xml"
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)
    return out


def write_ssp(path, out) -> Path:
    """An SSP archive: SystemStructure.ssd and the FMUs under resources/."""
    desc, system = _resolved(path, "an SSP 1.0 archive")
    ET.register_namespace("ssd", SSD_NS)
    ET.register_namespace("ssc", SSC_NS)
    ET.register_namespace("ssv", SSV_NS)
    ET.register_namespace("nc", STEPS_NS)
    ssd = ET.Element(f"{{{SSD_NS}}}SystemStructureDescription", {"version": "1.0", "name": desc.name})
    sysel = ET.SubElement(ssd, f"{{{SSD_NS}}}System", {"name": desc.name})
    elements = ET.SubElement(sysel, f"{{{SSD_NS}}}Elements")
    sources = {}
    # components in the master's step order: an imported description steps its equal-rate units in
    # their order, and SSP keeps no ports to tell a consumer (which must step first) from its provider
    for u in (desc.units[name] for name in system.step_order()):
        source = sources.setdefault(u.fmu, f"resources/{len(sources):02d}_{u.fmu.name}")
        comp = ET.SubElement(elements, f"{{{SSD_NS}}}Component",
                             {"name": u.name, "type": "application/x-fmu-sharedlibrary", "source": source})
        connectors = ET.SubElement(comp, f"{{{SSD_NS}}}Connectors")
        used = {(link.output.name, "output") for link in system.links if link.source == u.name}
        used |= {(link.input.name, "input") for link in system.links if link.target == u.name}
        for name, kind in sorted(used):
            con = ET.SubElement(connectors, f"{{{SSD_NS}}}Connector", {"name": name, "kind": kind})
            ET.SubElement(con, f"{{{SSC_NS}}}{_TYPES[system.variables[u.name][name].type]}")
        parameters = list(_start_values(desc, system, u.name))
        if parameters:
            bindings = ET.SubElement(comp, f"{{{SSD_NS}}}ParameterBindings")
            binding = ET.SubElement(bindings, f"{{{SSD_NS}}}ParameterBinding")
            values = ET.SubElement(binding, f"{{{SSD_NS}}}ParameterValues")
            pset = ET.SubElement(values, f"{{{SSV_NS}}}ParameterSet", {"version": "1.0", "name": f"{u.name}_start"})
            plist = ET.SubElement(pset, f"{{{SSV_NS}}}Parameters")
            for name, vtype, value in parameters:
                par = ET.SubElement(plist, f"{{{SSV_NS}}}Parameter", {"name": name})
                ET.SubElement(par, f"{{{SSV_NS}}}{_TYPES[vtype]}", {"value": _value_text(vtype, value)})
    connections = ET.SubElement(sysel, f"{{{SSD_NS}}}Connections")
    for link in system.links:
        ET.SubElement(connections, f"{{{SSD_NS}}}Connection",
                      {"startElement": link.source, "startConnector": link.output.name,
                       "endElement": link.target, "endConnector": link.input.name})
    default = ET.SubElement(ssd, f"{{{SSD_NS}}}DefaultExperiment",
                            {"startTime": repr(desc.start_time), "stopTime": repr(desc.stop_time)})
    notes = ET.SubElement(default, f"{{{SSD_NS}}}Annotations")
    note = ET.SubElement(notes, f"{{{SSC_NS}}}Annotation", {"type": "org.norton-cosim.steps"})
    steps = ET.SubElement(note, f"{{{STEPS_NS}}}Steps")  # an annotation holds one element
    for u in desc.units.values():  # SSP has no per-component step: ours travel in an annotation
        ET.SubElement(steps, f"{{{STEPS_NS}}}Step", {"element": u.name, "seconds": repr(u.step)})
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ET.tostring(ssd, encoding="utf-8", xml_declaration=True))
        for fmu, name in sources.items():
            z.write(fmu, name)
    return out


def read_ssp(archive, folder) -> Path:
    """Unpack an SSP archive into ``folder`` and write ``<system>.toml`` there; returns its path.

    Components become units (FMU from the archive, step from our annotation: an archive without one is
    refused, naming the component), parameter bindings become parameters, connections become signals."""
    archive, folder = Path(archive), Path(folder)
    if not zipfile.is_zipfile(archive):
        raise ScenarioError(f"{archive}: not an SSP archive (not a zip)")
    with zipfile.ZipFile(archive) as z:
        names = z.namelist()
        unsafe = [n for n in names if n.startswith("/") or ".." in n.split("/")]
        if unsafe:
            raise ScenarioError(f"{archive}: refused: the archive holds an unsafe path {unsafe[0]!r}")
        if "SystemStructure.ssd" not in names:
            raise ScenarioError(f"{archive}: no SystemStructure.ssd")
        folder.mkdir(parents=True, exist_ok=True)
        z.extractall(folder)
    try:
        root = ET.parse(folder / "SystemStructure.ssd").getroot()
    except ET.ParseError as exc:
        raise ScenarioError(f"{archive}: SystemStructure.ssd is not valid XML ({exc})") from None
    ns = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS}
    system = root.find("ssd:System", ns)
    if system is None:
        raise ScenarioError(f"{archive}: SystemStructure.ssd has no System")
    name = root.get("name") or system.get("name") or archive.stem
    steps = {s.get("element"): float(s.get("seconds")) for s in root.iter(f"{{{STEPS_NS}}}Step")}
    default = root.find("ssd:DefaultExperiment", ns)
    stop = float(default.get("stopTime")) if default is not None and default.get("stopTime") else None
    lines = [f'name = "{name}"'] + ([f"stop_time = {stop!r}"] if stop else [])
    problems = []
    for comp in system.iterfind("ssd:Elements/ssd:Component", ns):
        unit = comp.get("name")
        if unit not in steps:
            problems.append(f"{archive}: component {unit} has no communication step (norton-cosim steps annotation)")
            continue
        lines += ["", f"[units.{unit}]", f'fmu = "{(folder / comp.get("source")).resolve()}"', f"step = {steps[unit]!r}"]
        values = []
        for par in comp.iterfind(".//ssv:Parameter", ns):
            typed = next(iter(par), None)
            if typed is None:
                continue
            kind, text = typed.tag.split("}")[-1], typed.get("value")
            value = {"Real": lambda t: repr(float(t)), "Integer": lambda t: str(int(t)),
                     "Boolean": lambda t: t, "String": lambda t: f'"{t}"'}[kind](text)
            values.append(f'"{par.get("name")}" = {value}')
        if values:
            lines.append("parameters = { " + ", ".join(values) + " }")
    for c in system.iterfind("ssd:Connections/ssd:Connection", ns):
        lines += ["", "[[connections]]", f'signal = ["{c.get("startElement")}.{c.get("startConnector")}", '
                                         f'"{c.get("endElement")}.{c.get("endConnector")}"]']
    if problems:
        raise ScenarioError(problems)
    out = folder / f"{name}.toml"
    out.write_text("\n".join(lines) + "\n")
    return out
