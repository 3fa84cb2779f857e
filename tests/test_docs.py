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


def test_what_the_readme_says_of_the_shipped_bodies_is_what_they_are():
    """The README's sizes and counts of the paper's body, the large and the extra-large one, taken from
    the bodies as built (the organ's: tests/test_organ.py)."""
    import numpy as np

    from fmus.build import load_config
    from models.bodyconfig import BodyConfig

    text = " ".join((ROOT / "README.md").read_text().split())
    paper = BodyConfig.from_dict(load_config(None)).layers()
    extent = np.ptp(paper.parent.nodes, axis=0) * 100  # cm
    said = "the paper's body (10 x 8 x 4 cm, 40 Hex20 bricks, soft tissue) is pressed and slid across two fine regions"
    assert said in text
    assert [round(float(x)) for x in extent] == [10, 8, 4] and paper.parent.n_elements == 40
    assert paper.parent.element.name == "Hex20" and len(paper.regions) == 2
    for name, said in (("large", "`large.toml` (36k DOFs"), ("xlarge", "`xlarge.toml` (100k DOFs")):
        assert said in text, said
        n = BodyConfig.from_dict(load_config(ROOT / "models" / "bodies" / f"{name}.toml")).layers().parent.n_dofs
        assert round(n / 1000) == int(said.split("(")[1].split("k")[0]), (name, n)


# a measured figure in prose: a number or a range with a unit of time, a ratio, a size or a share
MEASURED = r"(?<![\w.])(\d[\d,]*(?:\.\d+)?)(?:-(\d[\d,]*(?:\.\d+)?))?(?:x|%|\s?(?:ms|s|min|GB|MB)|\s/s)(?!\w)"


def quoted_figures(text: str) -> list[tuple[str, list[str], list[str]]]:
    """(paragraph or list item, its measured figures' numbers, its links to files of the repository) for
    every paragraph of ``text`` (markdown) that states a measured figure (MEASURED)."""
    import re

    text = re.sub(r"```.*?```", "", text, flags=re.S)
    chunks = re.split(r"\n(?=- |\| |\n)", text)
    out = []
    for chunk in chunks:
        numbers = [n for pair in re.findall(MEASURED, chunk) for n in pair if n]
        if numbers:
            links = [t.partition("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", chunk) if not re.match(r"^[a-z]+:", t)]
            out.append((" ".join(chunk.split()), numbers, [t for t in links if t.endswith(".md")]))
    return out


def test_every_figure_the_readme_states_is_quoted_from_a_dated_benchmark_file():
    """Each paragraph or list item of the README's quick start, limits and speed that states a measured
    figure (a time, a ratio, a size) links to the results file or the docs section it comes from, which
    has a date, and every number of those figures is in that file (so a figure cannot drift from its
    measurement, or outlive it, without this failing)."""
    import re

    readme = (ROOT / "README.md").read_text()
    start, end = readme.index("## Quick start"), readme.index("## Documentation")
    wrong = []
    for chunk, numbers, links in quoted_figures(readme[start:end]):
        if not links:
            wrong.append(f"no source linked: {chunk[:90]}")
            continue
        sources = " ".join(" ".join((ROOT / link).read_text().split()) for link in links)
        if not re.search(r"20\d\d-\d\d-\d\d", sources):
            wrong.append(f"its sources have no date: {links}")
        for number in numbers:
            if not re.search(rf"(?<![\d.,]){re.escape(number)}(?![\d])", sources):
                wrong.append(f"{number} is in none of {links}: {chunk[:90]}")
    assert not wrong, "\n".join(wrong)


def test_the_figure_rule_finds_what_a_reader_reads_as_a_measurement():
    found = quoted_figures("Runs at 0.9-1.3x real time ([ledger](results/benchmarks/ledger.md)).\n\n"
                           "- a pause of 3.25 s at each region\n- 40 Hex20 bricks, 4 kHz")
    assert found == [("Runs at 0.9-1.3x real time ([ledger](results/benchmarks/ledger.md)).", ["0.9", "1.3"],
                      ["results/benchmarks/ledger.md"]), ("- a pause of 3.25 s at each region", ["3.25"], [])]


def test_the_readmes_speed_table_is_the_ledgers():
    """The README's speed table gives, for each shipped system, the loop's real-time factor and the set-up
    of the ledger's table (results/benchmarks/ledger.md), and the ledger's date."""
    import re

    readme = (ROOT / "README.md").read_text()
    speed = readme[readme.index("## Speed"):readme.index("## Documentation")]
    ledger = (ROOT / "results" / "benchmarks" / "ledger.md").read_text()
    started = re.search(r"Started (20\d\d-\d\d-\d\d \d\d:\d\d) UTC", ledger).group(1)
    assert f"{started} UTC" in " ".join(speed.split())
    first = ledger[ledger.index("| body | simulated (s) | set-up (s) | loop (s) | loop, times real time |"):].split("\n\n")[0]
    rows = {r[0]: r for r in (line.strip("|").split("|") for line in first.splitlines()[2:])}
    body = {"palpation": "paper", "organ": "organ", "large": "large", "xlarge": "xlarge"}
    shown = re.findall(r"^\| `(\w+)\.toml`[^|]*\| ([\d.]+) \| ([\d.]+) \|$", speed, flags=re.M)
    assert sorted(name for name, *_ in shown) == sorted(body)
    for name, factor, setup in shown:
        row = [c.strip() for c in rows[f" {body[name]} "]]
        assert (factor, setup) == (row[4], row[2]), (name, row)  # loop, times real time; set-up (s)
