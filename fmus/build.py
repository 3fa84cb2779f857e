"""Build the FMUs: stage the sources, run pythonfmu, and complete the model description.

pythonfmu 0.7 writes no InitialUnknowns and no output dependencies, so its FMUs fail
fmpy.validation.validate_fmu; ``finish_model_description`` adds both (dependencies from each
facade's declared direct feedthrough), declares canGetAndSetFMUstate, and adds what pythonfmu cannot
say: each parameter's declared range (min, max) and the declared type FilePath of String parameters
that name a file, which a master resolves relative to its system description.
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
SHARED = ("__init__.py", "facade.py", "child_facade.py")  # the fmus/ modules every FMU carries
DEFAULT_OUT = ROOT / "fmus" / "build"


def load_config(path=None) -> dict:
    """Build configuration from a TOML file (keys of models.bodyconfig.BodyConfig); default: the paper's body."""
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
    return BodyConfig.from_dict(data.get("body", data)).to_dict()


def build_all(config: dict, out_dir: Path = DEFAULT_OUT, names=None, progress=print) -> list[Path]:
    """Build every facade (or ``names``) for ``config``; returns the FMU paths."""
    paths = []
    for name in names or FACADES:
        progress(f"building {name} ...")
        paths.append(build_fmu(name, config, out_dir))
    return paths


# which mesh each FMU's field.u lives on: the parent's, or each child region's fine mesh
FIELD_MESHES = {"CoarseMesh": "parent", "FineMesh": "regions", "Cutting": "regions"}


def write_field_meshes(config: dict, into: Path, name: str):
    """The meshes FMU ``name``'s field output lives on, for the recorder's VTU series and pictures:
    fields/field.u.vtu (the parent, with cell data region_mask: bit k set on region k's elements) for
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
        mask = np.zeros(layers.parent.n_elements, dtype=np.int64)  # bit k: the element belongs to region k
        for k, region in enumerate(layers.regions):
            mask[region.elements] |= 1 << k
        write_mesh(layers.parent, folder / "field.u.vtu", cell_data={"region_mask": mask})
    else:
        for k, region in enumerate(layers.regions):
            write_mesh(region.mesh, folder / f"field.u.{k}.vtu")
    return folder


def stage(config: dict, into: Path, name: str) -> list[Path]:
    """Copy the packages FMU ``name`` carries (models/, fmus/facade.py), the build configuration and
    its field meshes."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "build")
    shutil.copytree(ROOT / "models", into / "models", ignore=ignore)
    (into / "fmus").mkdir()
    for shared in SHARED:
        shutil.copy2(ROOT / "fmus" / shared, into / "fmus" / shared)
    (into / "build_config.json").write_text(json.dumps(config, indent=1))
    (into / "build_info.json").write_text(json.dumps(build_info(), indent=1))
    meshes = write_field_meshes(config, into, name)
    return [into / "models", into / "fmus", into / "build_config.json", into / "build_info.json"] + (
        [meshes] if meshes else [])


def build_info() -> dict:
    """Where the FMU was built from and a hash of every source it carries or was made from, so a run can
    tell that the sources changed since (orchestrator.fmi.stale_sources)."""
    import hashlib

    files = sorted(p for p in (ROOT / "models").rglob("*.py")) + sorted((ROOT / "fmus").glob("*.py"))
    return {"built_from": str(ROOT), "sources": {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest()
                                                 for p in files}}


def build_fmu(name: str, config: dict, out_dir: Path = DEFAULT_OUT) -> Path:
    """Build one FMU (``name`` in FACADES) into ``out_dir``; returns its path."""
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="norton_stage_") as tmp:
        files = stage(config, Path(tmp), name)
        path = FmuBuilder.build_FMU(ROOT / "fmus" / FACADES[name], dest=out_dir, project_files=files,
                                    canGetAndSetFMUstate=True, needsExecutionTool=True,
                                    canHandleVariableCommunicationStepSize=False)
    ports = declarations_of(name, config)
    finish_model_description(Path(path), ports.feedthrough, ports.ranges, ports.paths)
    return Path(path)


def declarations_of(name: str, config: dict):
    """A facade instance's PortVariables: per output the inputs it depends on directly (feedthrough),
    the parameters' declared ranges and which String parameters are file paths."""
    import importlib.util
    import sys

    module_path = ROOT / "fmus" / FACADES[name]
    spec = importlib.util.spec_from_file_location(f"_norton_build_{name}", module_path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT))
    try:
        spec.loader.exec_module(module)
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "build_config.json").write_text(json.dumps(config))
            slave = getattr(module, name)(instance_name="build", resources=tmp)
    finally:
        sys.path.remove(str(ROOT))
    return slave.ports


def finish_model_description(fmu: Path, feedthrough: dict, ranges=None, paths=()):
    """Rewrite modelDescription.xml inside ``fmu`` with a complete ModelStructure, the parameters'
    ``ranges`` (name -> (min, max), either None) and the declared type FilePath on ``paths``."""
    from fmus.facade import FILE_PATH

    with zipfile.ZipFile(fmu) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    variables = root.find("ModelVariables").findall("ScalarVariable")
    index = {v.get("name"): i + 1 for i, v in enumerate(variables)}
    structure = root.find("ModelStructure")
    if structure is not None:
        root.remove(structure)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.get("causality") == "output"]
    calculated = [v for v in variables if v.get("causality") == "calculatedParameter"]
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for v in outputs:
            deps = " ".join(str(index[d]) for d in feedthrough.get(v.get("name"), []))
            ET.SubElement(node, "Unknown", {"index": str(index[v.get("name")]), "dependencies": deps})
    if outputs or calculated:
        initial = ET.SubElement(structure, "InitialUnknowns")
        for v in sorted(outputs + calculated, key=lambda v: index[v.get("name")]):
            attrib = {"index": str(index[v.get("name")])}
            if v.get("causality") == "output":
                attrib["dependencies"] = " ".join(str(index[d]) for d in feedthrough.get(v.get("name"), []))
            ET.SubElement(initial, "Unknown", attrib)  # a calculated parameter: on every parameter (no list)
    by_name = {v.get("name"): v for v in variables}
    for name, (low, high) in (ranges or {}).items():
        element = by_name[name][0]  # <Real> or <Integer>
        for key, value in (("min", low), ("max", high)):
            if value is not None:
                element.set(key, repr(float(value)) if element.tag == "Real" else str(int(value)))
    if paths:
        types = ET.Element("TypeDefinitions")
        simple = ET.SubElement(types, "SimpleType", {"name": FILE_PATH, "description": "a file; a system "
                                                     "description gives it relative to itself"})
        ET.SubElement(simple, "String")
        after = [k for k, child in enumerate(root) if child.tag in ("CoSimulation", "ModelExchange", "UnitDefinitions")]
        root.insert(max(after) + 1 if after else 0, types)
        for name in paths:
            by_name[name][0].set("declaredType", FILE_PATH)
    root.find("CoSimulation").set("canGetAndSetFMUstate", "true")
    ET.indent(root)
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in entries.items():
            z.writestr(n, data)
    tmp.replace(fmu)
