"""FMU facades over models/, and the script that builds them (fmus/build.py)."""

import sys
from pathlib import Path

CARRIED = ("models", "fmus", "ports")  # the packages every FMU carries in its resources


def use_packages_beside(script: str):
    """Forget packages imported from an FMU that has since been unloaded.

    Each FMU carries its own copy of models/, fmus/ and ports/; in one process the first FMU's copy is the one
    imported. When that FMU is unloaded its folder is deleted, and a later FMU could not import a
    submodule the first never loaded. Called first thing by each facade script.
    """
    for package in CARRIED:
        module = sys.modules.get(package)
        paths = list(getattr(module, "__path__", []) or [])
        if module is not None and not all(Path(p).is_dir() for p in paths):
            for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
                del sys.modules[name]
    here = str(Path(script).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
