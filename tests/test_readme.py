"""The README keeps exactly two set-up commands, and CI runs the second one verbatim."""

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parent.parent


def setup_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    return [line.strip() for line in section.splitlines() if line.startswith("    ")]


def test_two_setup_commands_and_ci_runs_the_test_command():
    commands = setup_commands()
    assert len(commands) == 2
    assert re.search(r"vtsgen simulate examples/\S+\.toml", commands[0])
    assert (ROOT / commands[0].split("vtsgen simulate ")[1].split()[0]).exists()
    assert "pytest" in commands[1]
    assert commands[1] in (ROOT / ".ci" / "run").read_text().splitlines()


def test_the_verify_table_in_the_readme_is_what_verify_says(verify_once):
    from modelgen import derivation, topology, verify

    text = (ROOT / "README.md").read_text()
    table = text.split("Four-axle vehicle (`china_star_power_car`):", 1)[1].split("\n\n", 2)[1]
    rows = [line.split("|")[1:4] for line in table.splitlines()[2:]]
    readme = {eq.strip(): (printed.strip(), intended.strip()) for eq, printed, intended in rows}
    model = derivation.derive(topology.load(topology.bundled()["china_star_power_car"]))
    found = {r["equation"]: (r["as_printed"], r["intended"]) for r in verify.to_json(verify.verify(model))}
    assert readme == found


def test_the_toml_examples_in_the_readme_are_valid(tmp_path):
    from modelgen import derivation, topology
    from runtime import scenario

    blocks = [b.split("```", 1)[0] for b in (ROOT / "README.md").read_text().split("```toml\n")[1:]]
    vehicle = [b for b in blocks if "[vehicle]" in b]
    scenarios = [b for b in blocks if "[train]" in b]
    assert vehicle and scenarios
    for text in vehicle:
        assert derivation.derive(topology.parse(text, "README")).dofs
    for text in scenarios:
        assert scenario.from_text(text, "README", tmp_path).steps > 0


def test_every_example_scenario_loads(monkeypatch):
    """Every example passes every check; the FE examples' modes are not solved for it (their time-step
    check sees a 10 Hz track: the modes themselves are the FE tests' and the examples' business)."""
    from runtime import scenario
    from runtime.tracks.fe import FETrack

    monkeypatch.setattr(FETrack, "omega", property(lambda self: np.array([2 * np.pi * 10.0])))
    examples = sorted((ROOT / "examples").glob("*.toml"))
    assert len(examples) >= 5
    for path in examples:
        assert scenario.load(path).steps > 0, path


def test_every_document_the_project_cites_is_in_the_project():
    """Paths the README, the docs, the examples and the code cite (docs/..., examples/..., benchmarks/...,
    tests/..., runtime/..., modelgen/...) exist; nothing cites a file outside the project."""
    pattern = re.compile(r"(?<![\w/.])((?:docs|examples|benchmarks|tests|runtime|modelgen)/[\w./-]*\w)")
    sources = [ROOT / "README.md", *ROOT.glob("docs/*.md"), *ROOT.glob("examples/*"), *ROOT.glob("runtime/**/*.py"),
               *ROOT.glob("modelgen/*.py"), *ROOT.glob("benchmarks/*.py")]
    cited = {}
    for source in sources:
        for path in pattern.findall(source.read_text()):
            cited.setdefault(path.rstrip("."), source.relative_to(ROOT))
    missing = {p: str(s) for p, s in cited.items() if not (ROOT / p).exists() and "*" not in p}
    assert not missing, missing
    assert "docs/validation.md" in cited
    for source in sources:
        text = source.read_text()
        assert "shared/reference" not in text and "../shared" not in text, source


def test_the_tests_cache_is_temporary(temporary_cache):
    """The FE and vehicle caches of the tests are in pytest's temporary folder, not ~/.cache/vtsgen."""
    import os

    from runtime import vehicles
    from runtime.tracks.fe import cache

    home = Path.home() / ".cache" / "vtsgen"
    assert os.environ["VTSGEN_CACHE"] == temporary_cache or Path(os.environ["VTSGEN_CACHE"]).is_relative_to(
        Path(temporary_cache).parent.parent)
    for folder in (vehicles.cache_dir(), cache.cache_dir()):
        assert not folder.resolve().is_relative_to(home.resolve()) and "pytest" in str(folder)


def test_the_examples_write_their_figures_outside_docs_unless_asked(tmp_path, monkeypatch):
    """Every example with a figure takes its path from examples/figures.py: ./example_output by default, docs/ only
    with --docs, so that running an example never rewrites the tracked figures."""
    import sys

    sys.path.insert(0, str(ROOT / "examples"))
    import figures

    scripts = [p for p in (ROOT / "examples").glob("*.py") if "savefig" in p.read_text() or ".png" in p.read_text()]
    for path in scripts:
        if path.name != "figures.py":
            text = path.read_text()
            assert "from figures import target" in text and "target(" in text, path.name
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["example"])
    assert figures.target("x.png", "an example") == Path("example_output") / "x.png"
    assert (tmp_path / "example_output").is_dir() and not (figures.DOCS / "x.png").exists()
    monkeypatch.setattr(sys, "argv", ["example", "--docs"])
    assert figures.target("x.png", "an example") == figures.DOCS / "x.png"


def test_the_casadi_design_example_in_the_readme_runs(monkeypatch, capsys):
    """The README's nlpsol over runtime.casadi_function, as printed there: IPOPT converges."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Design optimisation"):]
    code = section[section.index("```python\n") + len("```python\n"):section.index("```\n", section.index("```python"))]
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {})
    assert capsys.readouterr().out.startswith("Solve_Succeeded")
