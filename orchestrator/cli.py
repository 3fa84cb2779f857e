"""The norton-cosim command line: parses arguments and calls library functions, nothing else."""

import argparse
import sys
from importlib.metadata import PackageNotFoundError, version


def _version() -> str:
    try:
        return version("norton-cosim")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="norton-cosim",
        description="Multi-rate finite-element haptics as an FMI co-simulation (Norton-equivalent coupling).",
        epilog="The run, check, build and plot commands arrive with the orchestrator and the FMUs; "
               "until then `make demo` runs the finite-element example (python -m models.demo).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    return parser


def main(argv=None) -> int:
    build_parser().parse_args(argv)
    build_parser().print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
