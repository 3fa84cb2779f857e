"""Build the FMUs: stage the sources, write each FMU's script, run pythonfmu3 (FMI 3, the default) or
pythonfmu (FMI 2), and complete the model description.

One facade per unit (fmus/*_fmu.py) declares every port quantity once; the script this module writes
joins it with fmus/fmi3.py's base (arrays: one variable per quantity) or fmus/fmi2.py's (one scalar per
entry). Neither builder writes the output dependencies, the parameters' declared ranges or the
declared type FilePath of String parameters that name a file (which a master resolves relative to its
system description); pythonfmu 0.7 also writes no InitialUnknowns. ``finish_model_description`` adds
them all, from the facade's declarations, so both builds pass fmpy.validation.validate_fmu.
"""

import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parents[1]
FACADES = {
    "CoarseMesh": "coarse_mesh_fmu.py",
    "FineMesh": "fine_mesh_fmu.py",
    "HapticDevice": "haptic_device_fmu.py",
    "Cutting": "cutting_fmu.py",
}
SHARED = ("__init__.py", "facade.py", "child_facade.py")  # the fmus/ modules besides the facades and FMI bases (stage)
FMI_VERSIONS = (3, 2)  # the default first
DEFAULT_OUT = ROOT / "fmus" / "build"  # FMI 3; the FMI 2 build's default is its fmi2/ folder


def default_out(fmi: int = 3) -> Path:
    return DEFAULT_OUT if fmi == 3 else DEFAULT_OUT / "fmi2"


def load_config(path=None) -> dict:
    """Build configuration from a TOML file (keys of models.bodyconfig.BodyConfig); default: the paper's body.
    ``mesh = "file"`` (relative to the configuration) reads the body from a mesh file (meshio)."""
    import tomllib

    from models.bodyconfig import BodyConfig

    data = {}
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            from models.errors import ModelError

            raise ModelError(f"{path}: cannot read the build configuration ({exc})") from None
    data = dict(data.get("body", data))
    if data.get("mesh"):  # a mesh file, relative to the configuration: its nodes, cells and named sets go into it
        data.update(_mesh_file_body(data, path.parent if path is not None else Path(".")))
    return BodyConfig.from_dict(data).to_dict()


def _mesh_file_body(data: dict, folder: Path) -> dict:
    """The keys a mesh file gives a configuration: nodes, cells, and its named sets resolved to indices."""
    from models.errors import ModelError
    from models.fe import read_mesh_sets

    file = folder / data["mesh"]
    options = data.get("mesh_options", {})
    if not isinstance(options, dict):
        raise ModelError(f"{file}: mesh_options is a table of the script's make() arguments, e.g. {{ size = 0.01 }}")
    if file.suffix == ".py":  # a script that makes the mesh (models/bodies/organ.py): run at every build
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            read = read_mesh_sets(_run_mesh_script(file, options, Path(tmp)), element=data.get("element"))
    elif options:
        raise ModelError(f"{file}: mesh_options are for a mesh script (mesh = \"script.py\"), not a mesh file")
    else:
        read = read_mesh_sets(file, element=data.get("element"))
    body = dict(mesh=str(file), element=read.mesh.element.name, nodes=read.mesh.nodes.tolist(),
                cells=read.mesh.cells.tolist())
    if data.get("fixed_set"):
        name = data["fixed_set"]
        if name not in read.nodes:
            raise ModelError(f"{file}: fixed_set '{name}': no such set in the file (it has: {read.names()})")
        body["fixed_nodes"] = read.nodes[name].tolist()
    if data.get("region_sets"):
        if isinstance(data["region_sets"], str):
            raise ModelError(f"{file}: region_sets is a list of set names, e.g. [\"{data['region_sets']}\"]")
        cells = []
        for name in data["region_sets"]:
            if name not in read.cells:
                kind = "holds no volume cells" if name in read.nodes else "no such set in the file"
                raise ModelError(f"{file}: region_sets '{name}': {kind} (sets with cells: "
                                 f"{', '.join(sorted(read.cells)) or 'none'})")
            cells.append(read.cells[name].tolist())
        body["region_cells"] = cells
    return body


def _run_mesh_script(script: Path, options: dict, folder: Path) -> Path:
    """The mesh file ``script``'s ``make(path, **options)`` writes into ``folder``."""
    import importlib.util

    from models.errors import ModelError

    if not script.is_file():
        raise ModelError(f"{script}: no such mesh script")
    spec = importlib.util.spec_from_file_location(f"mesh_script_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        make = module.make
    except Exception as exc:
        raise ModelError(f"{script}: cannot load the mesh script, which must define make(path, **options) "
                         f"({type(exc).__name__}: {exc})") from None
    try:
        return Path(make(folder / f"{script.stem}.msh", **options))
    except TypeError as exc:
        raise ModelError(f"{script}: make() refused mesh_options {options} ({exc})") from None


def build_all(config: dict, out_dir=None, names=None, progress=print, fmi: int = 3) -> list[Path]:
    """Build every facade (or ``names``) for ``config`` as FMI ``fmi`` (3 or 2) FMUs into ``out_dir``
    (default: ``default_out(fmi)``); returns the FMU paths."""
    paths = []
    for name in names or FACADES:
        progress(f"building {name} (FMI {fmi}) ...")
        paths.append(build_fmu(name, config, out_dir or default_out(fmi), fmi))
    return paths


# which mesh each FMU's field.u lives on: the parent's, or each child region's fine mesh
FIELD_MESHES = {"CoarseMesh": "parent", "FineMesh": "regions", "Cutting": "regions"}


def write_field_meshes(config: dict, into: Path, name: str):
    """The meshes FMU ``name``'s field output lives on, for the recorder's VTU series and pictures:
    fields/field.u.vtu (the parent, with cell data region_mask: bit k set on region k's elements,
    orchestrator.fields.in_region) for
    the coarse mesh, fields/field.u.<k>.vtu (region k's fine mesh) for a child mesh. None for an FMU
    without a field."""
    import numpy as np

    from models.bodyconfig import BodyConfig
    from models.fe import write_mesh

    kind = FIELD_MESHES.get(name)
    if kind is None:
        return None
    layers = BodyConfig.from_dict(config).layers()
    folder = into / "fields"
    folder.mkdir()
    if kind == "parent":
        # bit k % 62 of word k // 62: the element belongs to region k (one word, a plain column, up to 62)
        from orchestrator.fields import REGION_BITS  # the reader's format

        words = -(-len(layers.regions) // REGION_BITS)
        mask = np.zeros((layers.parent.n_elements, words), dtype=np.int64)
        for k, region in enumerate(layers.regions):
            mask[region.elements, k // REGION_BITS] |= 1 << (k % REGION_BITS)
        mask = mask[:, 0] if words == 1 else mask
        write_mesh(layers.parent, folder / "field.u.vtu", cell_data={"region_mask": mask})
    else:
        for k, region in enumerate(layers.regions):
            write_mesh(region.mesh, folder / f"field.u.{k}.vtu")
    return folder


def stage(config: dict, into: Path, name: str, fmi: int = 3) -> list[Path]:
    """Copy the packages FMU ``name`` carries (models/, ports/ and fmus/'s facades and FMI bases), the
    build configuration and its field meshes."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "build")
    shutil.copytree(ROOT / "models", into / "models", ignore=ignore)
    shutil.copytree(ROOT / "ports", into / "ports", ignore=ignore)
    (into / "fmus").mkdir()
    # Every facade and both FMI bases, not just this FMU's: a process imports one FMU's copy of fmus/ first
    # (fmus.use_packages_beside), and that copy must serve every other FMU loaded beside it.
    for shared in SHARED + tuple(FACADES.values()) + tuple(f"fmi{v}.py" for v in FMI_VERSIONS):
        shutil.copy2(ROOT / "fmus" / shared, into / "fmus" / shared)
    (into / "build_config.json").write_text(json.dumps(config, indent=1))
    (into / "build_info.json").write_text(json.dumps(build_info(), indent=1))
    meshes = write_field_meshes(config, into, name)
    return [into / "models", into / "ports", into / "fmus", into / "build_config.json", into / "build_info.json"] + (
        [meshes] if meshes else [])


def build_info() -> dict:
    """Where the FMU was built from and a hash of every source it carries or was made from, so a run can
    tell that the sources changed since (orchestrator.fmi.stale_sources)."""
    import hashlib

    files = sorted(p for p in (ROOT / "models").rglob("*.py")) + sorted((ROOT / "fmus").glob("*.py")) + sorted(
        (ROOT / "ports").glob("*.py"))
    return {"built_from": str(ROOT), "sources": {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest()
                                                 for p in files}}


SCRIPT = '''"""{name} as an FMI {fmi} co-simulation FMU. Written by fmus/build.py: the facade is
fmus/{facade}, the base fmus/fmi{fmi}.py."""

import fmus

fmus.use_packages_beside(__file__)  # before anything else from models/ or fmus/

from fmus.{module} import {name} as Facade  # noqa: E402
from fmus.fmi{fmi} import Fmi{fmi}Slave  # noqa: E402


class {name}(Facade, Fmi{fmi}Slave):
    """{name}, FMI {fmi}."""

    def __init__(self, **kwargs):  # a function defined here: see fmus/build.py, SCRIPT
        super().__init__(**kwargs)
'''
# pythonfmu 0.7's loader gives up one reference to the script module's namespace that it does not own.
# A function defined in the script holds one (its globals): without one, the namespace was freed
# after the first instance and the second found nothing in it ("[ctor] findClass"). The old scripts had
# methods, so they never showed it.


def script_name(name: str, fmi: int) -> str:
    """The file (and Python module) name of FMU ``name``'s script: one per FMI version, so an FMI 2 and
    an FMI 3 FMU of the same unit can run in one process (each loader imports its module by name)."""
    return f"{Path(FACADES[name]).stem}{fmi}.py"


def write_script(name: str, fmi: int, into: Path) -> Path:
    facade = FACADES[name]
    path = Path(into) / script_name(name, fmi)
    path.write_text(SCRIPT.format(name=name, fmi=fmi, facade=facade, module=Path(facade).stem))
    return path


def build_fmu(name: str, config: dict, out_dir: Path = DEFAULT_OUT, fmi: int = 3) -> Path:
    """Build one FMU (``name`` in FACADES) as FMI ``fmi`` (3 or 2) into ``out_dir``; returns its path."""
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"FMI version must be 3 or 2, got {fmi!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="norton_stage_") as tmp, \
            tempfile.TemporaryDirectory(prefix="norton_script_") as script_dir:
        files = stage(config, Path(tmp), name, fmi)
        script = write_script(name, fmi, Path(script_dir))
        if fmi == 3:
            from pythonfmu3.builder import FmuBuilder

            _check_builder(FmuBuilder, "pythonfmu3")
            path = FmuBuilder.build_FMU(script, dest=out_dir, project_files=files, canGetAndSetFMUState=True,
                                        needsExecutionTool=True, canHandleVariableCommunicationStepSize=False)
        else:
            from pythonfmu.builder import FmuBuilder

            _check_builder(FmuBuilder, "pythonfmu")
            path = FmuBuilder.build_FMU(script, dest=out_dir, project_files=files, canGetAndSetFMUstate=True,
                                        needsExecutionTool=True, canHandleVariableCommunicationStepSize=False)
    ports = declarations_of(name, config, fmi)
    if fmi == 3:
        facade = facade_class(name, fmi)
        internal = facade.experiment[2] if getattr(facade, "steps_inside", False) else None
        finish_fmi3_description(Path(path), ports.feedthrough, ports.ranges, ports.paths, ports.array_starts,
                                internal)
    else:
        finish_model_description(Path(path), ports.feedthrough, ports.ranges, ports.paths)
    return Path(path)


def _check_builder(builder, package: str):
    """Refuse to build with a copy of ``package`` that has no binaries to put in the FMU. Each FMU carries
    pythonfmu's Python files (not its libraries) in its resources, and a process that loaded one has that
    folder on its path: a first import of the builder after that finds the FMU's copy, which would
    build FMUs without a binary."""
    import sys

    binaries = Path(sys.modules[builder.__module__].__file__).parent / "resources" / "binaries"
    if not any(binaries.glob("*/*")):
        raise RuntimeError(f"{package} was imported from {binaries.parents[1]}, which has no binaries (an FMU's "
                           f"copy, found first once an FMU was loaded in this process): build in a process that "
                           f"has loaded no FMU, or import {package}.builder before loading one")


def facade_class(name: str, fmi: int = 3):
    """The class FMU ``name``'s script defines for FMI ``fmi``, made here from this tree's fmus/ (for
    the build and for tests that drive a facade without an FMU)."""
    import importlib

    facade = getattr(importlib.import_module(f"fmus.{Path(FACADES[name]).stem}"), name)
    base = getattr(importlib.import_module(f"fmus.fmi{fmi}"), f"Fmi{fmi}Slave")
    return type(name, (facade, base), {"__doc__": f"{name}, FMI {fmi}.", "__module__": __name__})


def declarations_of(name: str, config: dict, fmi: int = 3):
    """A facade instance's PortVariables: per output the inputs it depends on directly (feedthrough),
    the parameters' declared ranges and which String parameters are file paths."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "build_config.json").write_text(json.dumps(config))
        slave = facade_class(name, fmi)(instance_name="build", resources=tmp)
    return slave.ports


def _members(names, quantity: str) -> list[str]:
    """The variables among ``names`` that hold quantity ``quantity``: itself, or its FMI 2 entries."""
    return [n for n in names if n == quantity or (n.startswith(quantity + "[") and n.endswith("]"))]


def _quantity(name: str) -> str:
    return name.split("[", 1)[0] if name.endswith("]") else name


def _rewrite(fmu: Path, edit):
    """Replace modelDescription.xml inside ``fmu`` by ``edit(root)``'s changes to it."""
    with zipfile.ZipFile(fmu) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    edit(root)
    ET.indent(root)
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in entries.items():
            z.writestr(n, data)
    tmp.replace(fmu)


def finish_model_description(fmu: Path, feedthrough: dict, ranges=None, paths=()):
    """FMI 2: rewrite modelDescription.xml inside ``fmu`` with a complete ModelStructure (``feedthrough``:
    output quantity -> input quantities), the parameters' ``ranges`` (name -> (min, max), either None)
    and the declared type FilePath on ``paths``."""
    from fmus.facade import FILE_PATH

    def edit(root):
        variables = root.find("ModelVariables").findall("ScalarVariable")
        index = {v.get("name"): i + 1 for i, v in enumerate(variables)}
        structure = root.find("ModelStructure")
        if structure is not None:
            root.remove(structure)
        structure = ET.SubElement(root, "ModelStructure")
        outputs = [v for v in variables if v.get("causality") == "output"]
        calculated = [v for v in variables if v.get("causality") == "calculatedParameter"]

        def deps(v):
            inputs = feedthrough.get(_quantity(v.get("name")), [])
            return " ".join(str(i) for i in sorted(index[n] for q in inputs for n in _members(index, q)))

        if outputs:
            node = ET.SubElement(structure, "Outputs")
            for v in outputs:
                ET.SubElement(node, "Unknown", {"index": str(index[v.get("name")]), "dependencies": deps(v)})
        if outputs or calculated:
            initial = ET.SubElement(structure, "InitialUnknowns")
            for v in sorted(outputs + calculated, key=lambda v: index[v.get("name")]):
                attrib = {"index": str(index[v.get("name")])}
                if v.get("causality") == "output":
                    attrib["dependencies"] = deps(v)
                ET.SubElement(initial, "Unknown", attrib)  # a calculated parameter: on every parameter (no list)
        by_name = {v.get("name"): v for v in variables}
        for name, (low, high) in (ranges or {}).items():
            element = by_name[name][0]  # <Real> or <Integer>
            for key, value in (("min", low), ("max", high)):
                if value is not None:
                    element.set(key, repr(float(value)) if element.tag == "Real" else str(int(value)))
        if paths:
            types = ET.Element("TypeDefinitions")
            simple = ET.SubElement(types, "SimpleType", {"name": FILE_PATH, "description": FILE_PATH_DOC})
            ET.SubElement(simple, "String")
            after = [k for k, child in enumerate(root) if child.tag in ("CoSimulation", "ModelExchange",
                                                                         "UnitDefinitions")]
            root.insert(max(after) + 1 if after else 0, types)
            for name in paths:
                by_name[name][0].set("declaredType", FILE_PATH)
        root.find("CoSimulation").set("canGetAndSetFMUstate", "true")

    _rewrite(fmu, edit)


FILE_PATH_DOC = "a file; a system description gives it relative to itself"
CO_SIMULATION_FLAGS = {"needsExecutionTool": "true", "canGetAndSetFMUState": "true",
                       "canHandleVariableCommunicationStepSize": "false", "canSerializeFMUState": "false"}


def finish_fmi3_description(fmu: Path, feedthrough: dict, ranges=None, paths=(), starts=None, internal_step=None):
    """FMI 3: rewrite modelDescription.xml inside ``fmu`` with the outputs' dependencies (value
    references of the inputs each depends on directly), the parameters' ``ranges``, the declared type
    FilePath on ``paths``, whole start values of arrays (``starts``: name -> values; pythonfmu3 0.3
    writes one character of a start longer than 1,000) and the co-simulation flags as this project
    sets them (pythonfmu3 0.3 writes every one of them with the value of its last common option).
    ``internal_step``: the step (s) the FMU takes inside any doStep (its default step parameter), declared
    as ``fixedInternalStepSize`` with variable communication steps: a master may then give it several of
    its steps in one call where nothing it reads changes between them (orchestrator.master)."""
    from fmus.facade import FILE_PATH

    def edit(root):
        variables = list(root.find("ModelVariables"))
        vr = {v.get("name"): v.get("valueReference") for v in variables}
        by_name = {v.get("name"): v for v in variables}
        structure = root.find("ModelStructure")
        for unknown in structure:
            name = next(n for n, r in vr.items() if r == unknown.get("valueReference"))
            if unknown.tag in ("Output", "InitialUnknown") and by_name[name].get("causality") == "output":
                unknown.set("dependencies", " ".join(sorted((vr[q] for q in feedthrough.get(name, [])), key=int)))
        for name, values in (starts or {}).items():
            by_name[name].set("start", " ".join(repr(float(x)) for x in values))
        for name, (low, high) in (ranges or {}).items():
            for key, value in (("min", low), ("max", high)):
                if value is not None:
                    kind = by_name[name].tag
                    by_name[name].set(key, repr(float(value)) if kind.startswith("Float") else str(int(value)))
        if paths:
            types = root.find("TypeDefinitions")
            if types is None:
                types = ET.Element("TypeDefinitions")
                after = [k for k, child in enumerate(root) if child.tag in ("CoSimulation", "ModelExchange",
                                                                             "ScheduledExecution", "UnitDefinitions")]
                root.insert(max(after) + 1 if after else 0, types)
            ET.SubElement(types, "StringType", {"name": FILE_PATH, "description": FILE_PATH_DOC})
            for name in paths:
                by_name[name].set("declaredType", FILE_PATH)
        cs = root.find("CoSimulation")
        for key, value in CO_SIMULATION_FLAGS.items():
            cs.set(key, value)
        if internal_step is not None:
            cs.set("canHandleVariableCommunicationStepSize", "true")
            cs.set("fixedInternalStepSize", repr(float(internal_step)))

    _rewrite(fmu, edit)
