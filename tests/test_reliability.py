"""No silent wrong answer, no lost or clobbered file, no traceback: one test per class of failure
(bad bytes and numbers, name collisions, cache integrity, clobbering, stale temporary files,
geometry, the time-step rules, sweep bookkeeping)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from modelgen.errors import InputError
from runtime import scenario, sweep, vehicles
from scenarios import cli

ROOT = Path(__file__).parent.parent
EXAMPLE = (ROOT / "examples" / "harmonic_beam.toml").read_text()


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path / "cache"))


vtsgen = cli  # the command in this process (tests/scenarios.py); a test that needs its own process says so


def short(text=EXAMPLE, **replace):
    """The example scenario for 0.05 s, with some lines replaced."""
    text = text.replace("dt = 2e-4", "dt = 2e-4\nduration = 0.05")
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


def refused(run, *words):
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr and all(w in run.stderr for w in words), run.stderr


# --- bad bytes and numbers -------------------------------------------------------------------------

@pytest.mark.parametrize("content, words", [
    (short().replace("speed_kmh = 300.0", "speed_kmh = " + "9" * 400).encode(), ["train.speed_kmh", "400 characters"]),
    (short().encode().replace(b"# The paper", b"# The p\xe4per"), ["not UTF-8 text", "line 1"]),
    (b"\x00\x01\x02\xff" * 50, ["not UTF-8"]),
    (short().replace("speed_kmh = 300.0", "speed_kmh = nan").encode(), ["train.speed_kmh", "finite"]),
])
def test_bad_bytes_and_numbers(tmp_path, content, words):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    refused(vtsgen("simulate", path, "--quiet"), str(path), *words)


def test_a_path_with_an_equals_sign_is_a_path(tmp_path):
    path = tmp_path / "speed=100.toml"
    path.write_text(short())
    assert scenario.load(str(path)).source == str(path)
    assert vtsgen("simulate", path, "--quiet").returncode == 0


def test_a_topology_that_is_not_utf8_or_not_a_file(tmp_path):
    path = tmp_path / "car.toml"
    path.write_bytes((ROOT / "modelgen/vehicles/two_axle_wagon.toml").read_bytes().replace(b"#", b"\xff", 1))
    refused(vtsgen("derive", path), "not UTF-8")
    refused(vtsgen("derive", tmp_path), "is not a file")


# --- name collisions ----------------------------------------------------------------------------------

def impostor(tmp_path) -> Path:
    """A topology named like the bundled double_deck_coach, heavier."""
    text = (ROOT / "modelgen/vehicles/double_deck_coach.toml").read_text().replace("mass = 29600.0", "mass = 40000.0")
    path = tmp_path / "my.toml"
    path.write_text(text)
    return path


def test_a_file_cannot_take_a_bundled_name_in_generated(tmp_path):
    before = {p.name: p.read_bytes() for p in (ROOT / "generated").glob("double_deck_coach_*.py")}
    refused(vtsgen("generate", impostor(tmp_path)), "double_deck_coach", "bundled vehicle's name", "--out")
    assert {p.name: p.read_bytes() for p in (ROOT / "generated").glob("double_deck_coach_*.py")} == before
    assert vtsgen("generate", impostor(tmp_path), "--out", tmp_path / "mine").returncode == 0


def test_two_vehicles_cannot_share_a_name_in_a_train(tmp_path):
    text = short().replace('vehicles = ["china_star_power_car", "double_deck_coach"]',
                           'vehicles = ["double_deck_coach", "my.toml"]')
    impostor(tmp_path)
    (tmp_path / "train.toml").write_text(text)
    refused(vtsgen("simulate", tmp_path / "train.toml", "--quiet"), "train.vehicles[1]", "double_deck_coach",
            "its own vehicle.name")


# --- cache integrity ------------------------------------------------------------------------------------

def test_an_edited_or_cut_cached_module_is_generated_again(tmp_path):
    topo = tmp_path / "wagon.toml"
    topo.write_text((ROOT / "modelgen/vehicles/two_axle_wagon.toml").read_text().replace('"two_axle_wagon"', '"wagon"'))
    module = vehicles.load(str(topo))
    file = Path(module.__file__)
    mass = float(module.DEFAULTS[0])
    for damage in (lambda t: t.replace(repr(mass), repr(2 * mass), 1), lambda t: t[: len(t) // 2], lambda t: ""):
        file.write_text(damage(file.read_text()))
        run = subprocess.run([sys.executable, "-c", f"from runtime import vehicles; m = vehicles.load({str(topo)!r}); "
                              "print(m.DEFAULTS[0])"], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert float(run.stdout) == mass and "did not match its checksum: generated again" in run.stderr


def test_an_edited_committed_bundled_module_is_not_used(tmp_path, monkeypatch):
    import generated

    folder = tmp_path / "generated"
    folder.mkdir()
    for p in Path(generated.__file__).parent.glob("*.py"):
        (folder / p.name).write_bytes(p.read_bytes())
    text = (folder / "double_deck_coach_numpy.py").read_text()
    (folder / "double_deck_coach_numpy.py").write_text(text.replace("29600.0", "40000.0"))
    monkeypatch.setattr(generated, "__file__", str(folder / "__init__.py"))
    monkeypatch.setattr(generated, "__path__", [str(folder)])
    for name in [m for m in sys.modules if m.startswith("generated.double_deck_coach")]:
        monkeypatch.delitem(sys.modules, name)
    module = vehicles.load("double_deck_coach")
    assert module.DEFAULTS[0] == 29600.0 and "_vtsgen_cache_" in module.__name__


def test_the_cache_key_covers_every_source_of_a_generated_module(tmp_path, monkeypatch):
    """A change of the topology reader, its checks, the derivation, the emitter, the checksum or a template
    changes the key of the vehicle cache. Edited in a copy of modelgen/ (the source tree is never written)."""
    import shutil

    from modelgen import topology

    copy = tmp_path / "modelgen"
    shutil.copytree(Path(topology.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(topology, "__file__", str(copy / "topology.py"))
    fingerprint = vehicles.generator_fingerprint()
    templates = sorted((copy / "templates").glob("*.j2"))
    assert templates
    for source in [copy / name for name in ("topology.py", "checks.py", "derivation.py", "emit.py", "checksum.py")] \
            + templates:
        original = source.read_bytes()
        source.write_bytes(original + b"\n# a change\n")
        assert vehicles.generator_fingerprint() != fingerprint, source.name
        source.write_bytes(original)
    assert vehicles.generator_fingerprint() == fingerprint


# --- clobbering and stale temporary files -------------------------------------------------------------------

@pytest.mark.parametrize("change, words", [
    ({"dt = 2e-4\nduration = 0.05": "dt = 2e-4\nduration = 1e-4"}, ["solver.duration", "shorter than one step"]),
    ({"probes = [100.0]": "probes = [100.0]\nevery = 1000"}, ["output.every", "every <= 250"]),
])
def test_a_run_that_cannot_be_made_leaves_the_old_output(tmp_path, change, words):
    path = tmp_path / "s.toml"
    path.write_text(short(**change))
    (tmp_path / "out.nc").write_text("old")
    refused(vtsgen("simulate", path, "--out", tmp_path / "out.nc"), *words)
    assert (tmp_path / "out.nc").read_text() == "old"


def test_bad_targets_are_refused_before_the_run(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(short())
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("")
    refused(vtsgen("simulate", path, "--out", tmp_path / "folder"), "--out", "is a folder")
    refused(vtsgen("simulate", path, "--out", tmp_path / "r.nc", "--summary", tmp_path / "file" / "s.json"),
            "--summary", "is a file")
    refused(vtsgen("simulate", path, "--plot", tmp_path / "file"), "--plot", "is a file")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["file", "folder", "s.toml"]


def test_a_failing_summary_leaves_no_output(tmp_path, monkeypatch):
    """Everything the command writes moves into place only when it has all succeeded."""
    from runtime import cli, results

    path = tmp_path / "s.toml"
    path.write_text(short())
    (tmp_path / "out.nc").write_text("old")

    def broken(ds, directory):
        raise InputError("plot", [])

    monkeypatch.setattr(results, "plot", broken)
    assert cli.main(["simulate", str(path), "--out", str(tmp_path / "out.nc"), "--summary", str(tmp_path / "s.json"),
                     "--plot", str(tmp_path / "plots"), "--quiet"]) == 2
    assert (tmp_path / "out.nc").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["out.nc", "s.toml"]


def test_a_killed_run_leaves_a_temporary_file_that_the_next_run_removes(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(EXAMPLE.replace("dt = 2e-4", "dt = 2e-4\nduration = 60.0").replace("length = 200.0",
                                                                                        "length = 6000.0"))
    out = tmp_path / "r.nc"
    run = subprocess.Popen([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--out", str(out), "--quiet"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    start = time.time()
    while not list(tmp_path.glob(".r.nc.*")) and time.time() - start < 120:
        time.sleep(0.1)
    time.sleep(1.0)
    os.killpg(run.pid, signal.SIGKILL)
    run.wait()
    assert list(tmp_path.glob(".r.nc.*")) and not out.exists()
    path.write_text(short())
    assert vtsgen("simulate", path, "--out", out, "--quiet").returncode == 0
    assert not list(tmp_path.glob(".r.nc.*")) and out.exists()


# --- geometry ----------------------------------------------------------------------------------------------------

def car(**replace):
    text = (ROOT / "modelgen/vehicles/double_deck_coach.toml").read_text()
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


@pytest.mark.parametrize("replace, where, words", [
    ({"offset = 1.2, mass": "offset = 40.0, mass"}, "bogies[0].wheelsets[0]", "outside the vehicle"),
    ({"offset = 9.0": "offset = 19.0"}, "bogies[0]", "outside the vehicle"),
    ({"length = ": "front = 30.0\nlength = "}, "vehicle.front", "outside the vehicle"),
    ({"offset = -1.2, mass": "offset = 1.2, mass"}, "bogies[0].wheelsets", "two wheelsets at one offset"),
])
def test_geometry_of_a_topology(tmp_path, replace, where, words):
    text = car(**replace)
    assert text != car(), replace
    path = tmp_path / "car.toml"
    path.write_text(text)
    refused(vtsgen("derive", path), where, words)


@pytest.mark.parametrize("override, words", [
    ('"double_deck_coach.bogies[0].wheelsets[0].offset" = 40.0', "outside the vehicle"),
    ('"double_deck_coach.bogies[0].wheelsets[1].offset" = 1.2', "two wheelsets at one position"),
    ('"double_deck_coach.carbody.mass" = 1e308', "outside the plausible range"),
])
def test_geometry_and_numbers_of_overrides(tmp_path, override, words):
    path = tmp_path / "s.toml"
    path.write_text(short() + f"\n[parameters]\n{override}\n")
    refused(vtsgen("simulate", path, "--quiet"), "parameters.", words)
    out = tmp_path / "sweep"
    refused(vtsgen("sweep", path, "--vary", "train.speed_kmh=200,250", "--out", out), words)
    assert not out.exists()


# --- the time-step rules -------------------------------------------------------------------------------------------

def test_the_time_step_must_resolve_the_vehicles_and_the_passage(tmp_path):
    """A primary stiffness of 1e12 N/m (a 2 kHz bogie mode) with dt = 2e-3 s gave 62 537 m/s^2 where
    dt = 2e-5 s gives 30 220: refused, with the step that would do."""
    path = tmp_path / "s.toml"
    path.write_text(short(**{"dt = 2e-4": "dt = 2e-4"}) + '\n[parameters]\n"double_deck_coach.bogies[0].primary.stiffness" = 1e12\n')
    refused(vtsgen("simulate", path, "--quiet"), "solver.dt", "the vehicle double_deck_coach on rigid track", "use dt <=")
    path.write_text(short(**{"speed_kmh = 300.0": "speed_kmh = 3000.0", "wavelength = 20.0": "wavelength = 0.5"}))
    refused(vtsgen("simulate", path, "--quiet"), "solver.dt", "irregularity's shortest wavelength", "lower the speed")


# --- sweep bookkeeping ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, words", [
    (["--vary", "train.speed_kmh=100,100,90"], ["repeats the value 100"]),
    (["--vary", "train.speed_kmh=100", "--vary", "train.speed_kmh=90"], ["two --vary options"]),
    (["--vary", "train.sped_kmh=100", "--vary", "train.speed_kmh=1,x"], ["did you mean 'speed_kmh'", "do not parse"]),
    (["--vary", "train.speed_kmh=100,90", "--workers", "-1"], ["--workers", "from 1"]),
])
def test_sweep_options_are_checked(tmp_path, args, words):
    path = tmp_path / "s.toml"
    path.write_text(short())
    start = time.time()
    refused(vtsgen("sweep", path, *args, "--out", tmp_path / "out"), *words)
    assert not (tmp_path / "out").exists() and time.time() - start < 30


def test_a_truncated_case_file_runs_again_and_a_finished_one_does_not(tmp_path, monkeypatch):
    path = tmp_path / "s.toml"
    path.write_text(short())
    sc = scenario.load(path)
    _, cases = sweep.parse_vary(["train.speed_kmh=200,250"], sc, None)
    out = tmp_path / "out"
    (out / "cases").mkdir(parents=True)
    first = sweep.run_case(sc.data, sc.source, str(sc.base_dir), cases[0], str(out))
    assert first["status"] == "done"
    # a finished case is read back, not computed (Dask may hand it out again after a worker died)
    import runtime.simulation

    monkeypatch.setattr(runtime.simulation, "simulate", lambda *a, **k: pytest.fail("computed twice"))
    assert sweep.run_case(sc.data, sc.source, str(sc.base_dir), cases[0], str(out)) == first
    monkeypatch.undo()
    # a truncated one is not finished: it runs again
    file = out / "cases" / f"{cases[0].id}.nc"
    file.write_bytes(file.read_bytes()[:1000])
    assert sweep.finished_row(out, cases[0]) is None and not file.exists()
    assert sweep.run_case(sc.data, sc.source, str(sc.base_dir), cases[0], str(out)) == first


# --- outputs that would clobber inputs, all-or-nothing renames, permissions, full disks, Ctrl-C ----------------

def test_no_output_is_an_input_or_another_output(tmp_path):
    """Each refused with exit 2 before any work, every file as it was: the scenario as --out, a topology as
    --summary, the profile as --csv, the scenario as --json, one file for two outputs, a symlink to the scenario."""
    from runtime import irregularity

    wagon = tmp_path / "wagon.toml"
    wagon.write_text((ROOT / "modelgen/vehicles/two_axle_wagon.toml").read_text().replace('"two_axle_wagon"', '"wagon"'))
    irregularity.write_csv(irregularity.HarmonicIrregularity(0.001, 9.0), np.arange(-60.0, 400.0, 0.25),
                           tmp_path / "ok.csv")
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text(short(EXAMPLE.replace('vehicles = ["china_star_power_car", "double_deck_coach"]',
                                                   'vehicles = ["wagon.toml"]').replace(
        'kind = "harmonic"\namplitude = 0.002\nwavelength = 20.0\nphase = 0.0', 'kind = "file"\nfile = "ok.csv"')))
    (tmp_path / "link.toml").symlink_to(scenario_file)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    cases = [(["simulate", scenario_file, "--out", scenario_file], "--out", "the scenario"),
             (["simulate", scenario_file, "--summary", wagon], "--summary", "a topology file of the scenario"),
             (["irregularity", scenario_file, "--csv", tmp_path / "ok.csv"], "--csv", "the scenario's profile file"),
             (["sensitivity", scenario_file, "--wrt", "track.damping_ratio", "--of", "carbody_acceleration_rms",
               "--json", scenario_file], "--json", "the scenario"),
             (["simulate", scenario_file, "--out", tmp_path / "same.nc", "--summary", tmp_path / "same.nc"], "--summary",
              "also the --out output"),
             (["simulate", scenario_file, "--out", tmp_path / "link.toml"], "--out", "the scenario"),
             (["simulate", scenario_file, "--out", tmp_path / "." / "s.toml"], "--out", "the scenario")]
    for args, option, words in cases:
        run = vtsgen(*args)
        refused(run, option, words)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_renames_are_all_or_nothing(tmp_path):
    """A target that turns out to be a folder when the command's files move into place: no target changes and no
    temporary file stays."""
    from modelgen.atomic import atomic_path, transaction

    keep, blocked = tmp_path / "keep.nc", tmp_path / "d.json"
    keep.write_text("old")
    with pytest.raises(IsADirectoryError):
        with transaction():
            with atomic_path(keep) as tmp:
                tmp.write_text("new")
            with atomic_path(blocked) as tmp:
                tmp.write_text("{}")
            blocked.mkdir()  # a folder appears where the summary goes
    assert keep.read_text() == "old" and blocked.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json", "keep.nc"]


def test_a_replaced_output_keeps_its_permissions(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(short())
    out = tmp_path / "summary.json"
    out.write_text("old")
    out.chmod(0o600)
    assert vtsgen("simulate", path, "--summary", out, "--quiet").returncode == 0
    assert (out.stat().st_mode & 0o777) == 0o600 and out.read_text() != "old"


def test_no_room_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """A run whose records exceed what may be written (here ulimit -f) is refused before any work; a write that
    finds the disk full ends with one line, exit 1, and no temporary file."""
    import errno
    import resource

    path = tmp_path / "s.toml"
    path.write_text(short())
    out = tmp_path / "r.nc"
    run = subprocess.run([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--out", str(out), "--quiet"],
                         capture_output=True, text=True,
                         preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000)))
    assert run.returncode == 2 and "ulimit -f" in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]
    from runtime import results

    def full(data, target):
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(results, "write_json", full)
    run = vtsgen("simulate", path, "--out", out, "--summary", tmp_path / "s.json", "--quiet")
    assert run.returncode == 1 and run.stderr.strip().count("\n") == 0, run.stderr
    assert "no space left writing" in run.stderr and "s.json" in run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_ctrl_c_is_one_line_exit_130_and_nothing_left(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(EXAMPLE.replace("dt = 2e-4", "dt = 2e-4\nduration = 60.0").replace("length = 200.0",
                                                                                        "length = 6000.0"))
    out = tmp_path / "r.nc"
    out.write_text("old")
    run = subprocess.Popen([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--out", str(out), "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    start = time.time()
    while not list(tmp_path.glob(".r.nc.*")) and time.time() - start < 120:
        time.sleep(0.1)
    time.sleep(0.5)
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and err.strip() == "vtsgen simulate: interrupted; no output was changed", err
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["long.toml", "r.nc"]
