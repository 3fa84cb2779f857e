"""Reading an FMU: its model description (cached by file and time), variables with their shapes and
units, the checks before loading it (binaries, platform), its declared dependencies, whether the tree it
was built from has changed since, and the FMI status codes."""

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from orchestrator.errors import ScenarioError


@dataclass(frozen=True)
class Variable:
    """What the conformance rules need to know of one FMU variable."""

    name: str
    type: str  # Real, Integer, Boolean, String
    causality: str
    variability: str
    value_reference: int
    low: float | None = None  # declared min and max (FMI: inclusive), when the model description gives them
    high: float | None = None
    declared_type: str | None = None  # e.g. FilePath: a String that names a file
    start: str | None = None  # the start value as the model description writes it
    unit: str | None = None  # its unit: the model description's, or the end of its description ("..., N")
    shape: tuple = ()  # an FMI 3 array's dimensions (row-major); () for a scalar
    native: str | None = None  # the model description's own type name (FMI 3: Float32, UInt8, Binary, ...)

    @property
    def size(self) -> int:
        """How many values it holds: 1 for a scalar."""
        return math.prod(self.shape)


def _bound(text):
    try:
        return None if text is None else float(text)
    except ValueError:
        return None


def model_description(fmu):
    """fmpy's ModelDescription of ``fmu``, read once per file version (wide ports make it slow to parse)."""
    path = Path(fmu)
    if not path.exists():
        raise ScenarioError(f"{path}: no such FMU")
    return _model_description(str(path.resolve()), path.stat().st_mtime_ns)


def _unsafe_names(path) -> list[str]:
    """Members of the FMU archive that would land outside its folder when extracted."""
    import zipfile

    if not zipfile.is_zipfile(path):
        return []  # an extracted folder, or not a zip (reported when read)
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    return [n for n in names if n.startswith(("/", "\\")) or ":" in n.split("/")[0]
            or ".." in n.replace("\\", "/").split("/")]


@lru_cache(maxsize=32)
def _model_description(path, mtime):
    from fmpy import read_model_description

    unsafe = _unsafe_names(path)
    if unsafe:
        raise ScenarioError(f"{path}: refused: the archive holds an unsafe path {unsafe[0]!r} (absolute or with ../)")
    try:
        return read_model_description(path, validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for unreadable files
        raise ScenarioError(f"{path}: not a readable FMU ({exc})") from None


def binary_problem(fmu) -> str | None:
    """Why ``fmu`` cannot run on this machine (no co-simulation binary for this platform), or None."""
    import zipfile

    from fmpy import platform, sharedLibraryExtension

    md = model_description(fmu)
    if md.coSimulation is None:
        return f"{fmu}: not a co-simulation FMU"
    if not zipfile.is_zipfile(fmu):
        return None
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    folder = "binaries/" + (platform if md.fmiVersion.startswith("2") else fmi3_platform())
    if f"{folder}/{md.coSimulation.modelIdentifier}{sharedLibraryExtension}" in names:
        return None
    has = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    return f"{fmu}: no binary for {folder.split('/')[1]} (has: {', '.join(has) or 'none'})"


def unsupported(fmu) -> str | None:
    """What of ``fmu`` this master cannot run (FMI 3 clocks, scheduled execution), or None."""
    md = model_description(fmu)
    clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
    if clocks:
        return (f"{Path(fmu).name} has clocks ({', '.join(clocks[:3])}{', ...' if len(clocks) > 3 else ''}): "
                "FMI 3 clocked co-simulation is not supported by this master")
    if md.coSimulation is None and md.scheduledExecution is not None:
        return f"{Path(fmu).name} offers only scheduled execution, which this master does not support"
    return None


def fmi3_platform() -> str:
    from fmpy import platform_tuple

    return platform_tuple


def read_variables(fmu) -> list[Variable]:
    """The variables of ``fmu`` (path to a .fmu or an extracted folder)."""
    md = model_description(fmu)
    by_vr = {v.valueReference: v for v in md.modelVariables}
    return [Variable(v.name, kind(v.type), v.causality, v.variability, v.valueReference, _bound(v.min), _bound(v.max),
                     getattr(v.declaredType, "name", None), v.start, unit_of(v), shape_of(v, by_vr), v.type)
            for v in md.modelVariables]


def shape_of(v, by_vr: dict) -> tuple:
    """An FMI 3 variable's dimensions: each a fixed start, or a structural parameter's start value."""
    shape = []
    for d in getattr(v, "dimensions", None) or []:
        if d.start is not None:
            shape.append(int(d.start))
            continue
        ref = by_vr.get(d.valueReference) if d.variable is None else d.variable
        try:
            shape.append(int(ref.start))
        except (AttributeError, TypeError, ValueError):
            raise ScenarioError(f"{v.name}: a dimension of this array names no structural parameter with a start "
                                "value") from None
    return tuple(shape)


def unit_of(v) -> str | None:
    """A model variable's unit: its declared unit, else what its description ends with after a comma
    when that reads as a unit ("force on the operator, N" -> "N")."""
    import re

    declared = v.unit or getattr(v.declaredType, "unit", None)
    if declared:
        return declared
    m = re.search(r",\s*([A-Za-z0-9/^*]+(?: [A-Za-z0-9/^*]+)?)\s*$", v.description or "")
    return m[1] if m and len(m[1]) <= 8 else None


def validate(fmu) -> list[str]:
    """fmpy's validation of ``fmu``: a list of problems, empty when it passes."""
    from fmpy.validation import validate_fmu

    path = Path(fmu)
    if not path.exists():
        return [f"{path}: no such FMU"]
    try:
        return [f"{path.name}: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:
        return [f"{path.name}: cannot be validated ({exc})"]


KINDS = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String", "Enumeration": "Integer",
         "Binary": "Binary", **{f"{u}Int{b}": "Integer" for u in ("", "U") for b in (8, 16, 32, 64)}}
# FMI 3 passes an Enumeration as an Int64 (fmi3GetInt64 / fmi3SetInt64; fmpy has no get/setEnumeration)
CALLS = {"Enumeration": "Int64"}


def kind(native: str) -> str:
    """The FMI 2 type name (Real, Integer, Boolean, String) of an FMI 2 or FMI 3 variable type."""
    return KINDS.get(native, native)



def stale_sources(fmu) -> list[str]:
    """Source files (relative to the tree the FMU was built from) that changed or vanished since the
    build, when the FMU records them (resources/build_info.json) and that tree is still there."""
    import hashlib
    import json
    import zipfile

    try:
        with zipfile.ZipFile(fmu) as z:
            info = json.loads(z.read("resources/build_info.json"))
        root, sources = Path(info["built_from"]), dict(info["sources"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return []
    if not root.is_dir():
        return []
    changed = []
    for rel, digest in sources.items():
        path = root / rel
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            changed.append(rel)
    return changed



WARNING = 1  # fmi2Warning and fmi3Warning
DISCARD = 2  # fmi2Discard
ERROR = 3  # fmi2Error and fmi3Error
FATAL = 4  # fmi2Fatal and fmi3Fatal. pythonfmu returns it when a unit's Python code raised, after
# releasing the unit's Python objects; its fmi2FreeInstance releases them again (a heap corruption)


def binary_value(value) -> bytes:
    """A Binary's value from a description: bytes, or its hex text ("0a1b2c")."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    try:
        return bytes.fromhex(str(value))
    except ValueError:
        raise ScenarioError(f"a Binary value is written as hex digits, got {value!r}") from None


def as_text(value) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def raise_status(status):
    from fmpy.fmi1 import FMICallException

    raise FMICallException(function="fmi2", status=status)


def read_dependencies(fmu) -> dict:
    """Output name -> names of the inputs it depends on directly (empty: none declared)."""
    md = model_description(fmu)
    out = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        out[unknown.variable.name] = [] if deps is None else [d.name for d in deps]
    return out
