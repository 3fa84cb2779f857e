"""The documentation that is generated stays current, and the README keeps its promises."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_units_reference_is_what_describe_writes_for_the_default_build(paper):
    """docs/units.md against `norton-cosim describe` of FMUs built now from this tree (`make units-doc`
    rewrites it): a variable added, renamed or redescribed without it fails here."""
    from orchestrator.describe import reference

    paths = [paper[k] for k in ("CoarseMesh", "FineMesh", "HapticDevice", "Cutting")]
    assert reference(paths) + "\n" == (ROOT / "docs" / "units.md").read_text(), "run `make units-doc`"


def test_describe_names_sizes_units_and_ranges(tiny):
    from orchestrator.describe import describe

    text = describe(tiny["FineMesh"])
    assert "| `E` | Float64 | 1 | Pa | 0 ..  | 5000 | Young's modulus, Pa |" in text
    assert "| `region_index` | Int64 | 1 |  | -1 .. 1 | 0 |" in text
    assert "| `region.Z` | Float64 | " in text and "N s/m" in text and text.count("`region.Z`") == 1
    assert "| `tool.normal` | Float64 | 3 |" in text  # an FMI 3 array, with its size


def test_describe_reads_an_fmi2_build_the_same_way(tiny2):
    from orchestrator.describe import describe

    text = describe(tiny2["FineMesh"])  # FMI 2: a vector or matrix of scalars is one row
    assert "| `E` | Real | 1 | Pa | 0 ..  | 5000 | Young's modulus, Pa |" in text
    assert "| `tool.normal` | Real | 3 |" in text and text.count("`region.Z`") == 1


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert "```\nmake demo\nmake test\n```" in text
    for link in ("docs/reference.md", "docs/design.md", "docs/performance.md", "LICENSE"):
        assert (ROOT / link).is_file() and link in text
