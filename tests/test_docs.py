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


def test_describe_prints_the_units_doc_heading_only_when_asked(tiny, capsys):
    # docs/units.md's heading speaks of our default build: not of any FMU a user describes
    from orchestrator.cli import main

    assert main(["describe", str(tiny["HapticDevice"])]) == 0
    plain = capsys.readouterr().out
    assert plain.startswith("## HapticDevice") and "default body" not in plain and "# The units' variables" not in plain
    assert main(["describe", str(tiny["HapticDevice"]), "--units-doc"]) == 0
    doc = capsys.readouterr().out
    assert doc.startswith("# The units' variables") and doc.endswith(plain)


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


def _anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives a file's headings: lower case, punctuation but - and _ dropped, spaces as -,
    a repeated heading numbered (-1, -2, ...)."""
    import re

    seen, anchors = {}, set()
    in_code = False
    for line in markdown.splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not re.match(r"^#{1,6} ", line):
            continue
        slug = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def test_every_link_in_the_readme_and_docs_resolves():
    """Each relative link of README.md and docs/*.md names a file that exists and, after a #, a heading
    of that file."""
    import re

    broken = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = page.read_text()
        text = re.sub(r"```.*?```", "", text, flags=re.S)  # code blocks hold no links
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}: no such file")
            elif anchor and file.suffix == ".md" and anchor not in _anchors(file.read_text()):
                broken.append(f"{page.relative_to(ROOT)}: {target}: no heading #{anchor} in {file.name}")
    assert not broken, "\n".join(broken)


def test_every_section_named_in_the_sources_and_docs_exists():
    """A reference such as docs/design.md, "The port's spring" (or README, "Tutorial") in a source file, a
    test or a page names a heading of that file: the heading itself, or its start before a colon."""
    import re

    def headings(path):
        return {line.lstrip("#").strip() for line in path.read_text().splitlines() if line.startswith("#")}

    pattern = re.compile(r'((?:docs/)?\w+\.md|README),?\s+"([^"]+)"')
    files = [p for d in ("models", "fmus", "orchestrator", "ports", "reference", "tests") for p in (ROOT / d).rglob("*.py")]
    broken, seen = [], 0
    for file in [*files, ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = re.sub(r"\s*\n\s*(#\s*)?", " ", file.read_text())  # a reference may wrap, in a comment too
        for doc, section in pattern.findall(text):
            name = doc.rsplit("/", 1)[-1]
            target = ROOT / "README.md" if doc == "README" else next(
                (t for t in (ROOT / "docs" / name, ROOT / name) if t.exists()), None)
            if target is None:
                broken.append(f"{file.relative_to(ROOT)}: {doc}: no such file")
                continue
            seen += 1
            if not any(h == section or h.startswith(section + ":") for h in headings(target)):
                broken.append(f'{file.relative_to(ROOT)}: {doc}, "{section}": no such heading')
    assert seen > 20  # the pattern still finds the references
    assert not broken, "\n".join(broken)


def test_the_anchor_rule_matches_githubs():
    assert _anchors("# Real time: the device on the wall clock\n## Where no child region is\n## Notes\n## Notes") == {
        "real-time-the-device-on-the-wall-clock", "where-no-child-region-is", "notes", "notes-1"}


def test_the_port_contract_names_every_port_variable_of_the_built_units(tiny):
    """docs/ports.md is enough to write a unit: every quantity the built FMUs have under a port (region.*,
    tool.*) is in it, as `P.<quantity>` (either port) or `<port>.<quantity>`."""
    from orchestrator.fmi import read_variables

    text = (ROOT / "docs" / "ports.md").read_text()
    missing = set()
    for name, fmu in tiny.items():
        for v in read_variables(fmu):
            port, _, quantity = v.name.split("[", 1)[0].partition(".")
            if port in ("region", "tool") and f"`P.{quantity}`" not in text and f"`{port}.{quantity}`" not in text:
                missing.add(f"{name}: {port}.{quantity}")
    assert not missing, sorted(missing)


def test_what_the_readme_and_the_demo_say_of_the_shipped_systems_is_true():
    """palpation.toml and cutting.toml differ in the two lines they and the README say (fine0's fmu and
    the cut count's record), and nothing else."""
    import difflib

    palpation = (ROOT / "models" / "systems" / "palpation.toml").read_text().splitlines()
    cutting = (ROOT / "models" / "systems" / "cutting.toml").read_text().splitlines()
    changed = [line for line in difflib.unified_diff(palpation, cutting, lineterm="", n=0)
               if line[:1] in "+-" and not line.startswith(("+++", "---"))]
    assert changed == ['-fmu = "../../fmus/build/FineMesh.fmu"', '+fmu = "../../fmus/build/Cutting.fmu"',
                       '-           "coarse.active_region", "coarse.energy"]',
                       '+           "coarse.active_region", "coarse.energy", "fine0.cut.count"]']
    assert "differ in two lines" in "\n".join(palpation[:3])
    assert "two lines differ" in (ROOT / "README.md").read_text()
