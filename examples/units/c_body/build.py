"""Builds SpringBodyC.fmu from spring_body.c, unsupported.c and modelDescription.xml with the C compiler
(cc) and the FMI 3 headers that fmpy ships. It imports nothing of norton-cosim.

    python examples/units/c_body/build.py [OUT_FOLDER]      (default: the current folder)
    norton-cosim check OUT_FOLDER/SpringBodyC.fmu --port tool:provider --behaviour

Linux x86-64 only (binaries/x86_64-linux); another platform needs its own folder name and flags.
"""

import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def build(out: Path) -> Path:
    """SpringBodyC.fmu in ``out``; raises RuntimeError with the compiler's message when it fails."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler (cc or gcc) on the PATH")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        library = Path(folder) / "SpringBodyC.so"
        done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-std=c99", f"-I{headers()}",
                               str(HERE / "spring_body.c"), str(HERE / "unsupported.c"), "-lm", "-o", str(library)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{cc} failed:\n{done.stderr}")
        fmu = out / "SpringBodyC.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(HERE / "modelDescription.xml", "modelDescription.xml")
            z.write(library, "binaries/x86_64-linux/SpringBodyC.so")
    return fmu


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else Path.cwd()))
