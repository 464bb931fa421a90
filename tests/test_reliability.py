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
from runtime import scenario, vehicles
from runtime.step.compiled import stepper_kernels
from runtime.step.compiling import _cached
from runtime.studies import sweep
from scenarios import cli, interruptible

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
    other = tmp_path / "heavy.toml"  # another topology of the same name: its module, intact, under this one's key
    other.write_text(topo.read_text().replace(f"mass = {mass}", f"mass = {2 * mass}", 1))
    foreign = Path(vehicles.load(str(other)).__file__).read_text()
    assert foreign != file.read_text()
    for damage in (lambda t: t.replace(repr(mass), repr(2 * mass), 1), lambda t: t[: len(t) // 2], lambda t: "",
                   lambda t: foreign):
        file.write_text(damage(file.read_text()))
        run = subprocess.run([sys.executable, "-c", f"from runtime import vehicles; m = vehicles.load({str(topo)!r}); "
                              "print(m.DEFAULTS[0])"], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert float(run.stdout) == mass and "did not match its checksum or its key" in run.stderr


def test_a_result_names_the_bytes_of_the_module_it_ran(tmp_path):
    """A deliberate edit with its checksum line recomputed is used (the trust model: README, "What is checked"),
    and the results say so: their module hash is that of the edited bytes, not the generated module's."""
    import hashlib
    import json

    from modelgen.checksum import checksummed

    topo = tmp_path / "wagon.toml"
    topo.write_text((ROOT / "modelgen/vehicles/two_axle_wagon.toml").read_text().replace('"two_axle_wagon"', '"wagon"'))
    path = tmp_path / "s.toml"
    path.write_text(short(**{'vehicles = ["china_star_power_car", "double_deck_coach"]': 'vehicles = ["wagon.toml"]',
                             "start = 0.0": "start = 100.0"}))

    def run():
        done = subprocess.run([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--summary",
                               str(tmp_path / "s.json")], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        out = json.loads((tmp_path / "s.json").read_text())
        return out["vehicle_modules"]["wagon"], out["peak_wheel_unloading_rate"], done.stdout

    generated, load, text = run()
    [file] = (tmp_path / "cache").glob("*/*/wagon_numpy.py")  # the module the run imported
    assert generated == hashlib.sha256(file.read_bytes()).hexdigest() and f"wagon {generated[:16]}" in text
    body = file.read_text().split("\n", 1)[1]
    assert "GRAVITY = 9.81" in body
    file.write_text(checksummed(body.replace("GRAVITY = 9.81", "GRAVITY = 19.62")))
    edited, edited_load, _ = run()
    assert edited == hashlib.sha256(file.read_bytes()).hexdigest() != generated and edited_load != load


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
    from runtime import cli
    from runtime.outputs import results

    path = tmp_path / "s.toml"
    path.write_text(short())
    (tmp_path / "out.nc").write_text("old")

    def broken(ds, directory, peaks=None):
        raise InputError("plot", [])

    monkeypatch.setattr(results, "plot", broken)
    assert cli.main(["simulate", str(path), "--out", str(tmp_path / "out.nc"), "--summary", str(tmp_path / "s.json"),
                     "--plot", str(tmp_path / "plots"), "--quiet"]) == 2
    assert (tmp_path / "out.nc").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["out.nc", "s.toml"]


def test_a_killed_run_leaves_a_temporary_file_that_the_next_run_removes(tmp_path):
    path = tmp_path / "long.toml"
    # 3 million steps (the train stays on a 60 km section): long enough that the signal finds it running
    path.write_text(EXAMPLE.replace("dt = 2e-4", "dt = 2e-4\nduration = 600.0").replace("length = 200.0",
                                                                                         "length = 60000.0"))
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


def one_case(tmp_path):
    """A sweep's first case run into tmp_path/out by a worker's function: (scenario, case, key, out, its row)."""
    path = tmp_path / "s.toml"
    path.write_text(short())
    sc = scenario.load(path)
    _, cases = sweep.parse_vary(["train.speed_kmh=200,250"], sc, None)
    key = sweep.identity(sc)["key"]
    out = tmp_path / "out"
    (out / "cases").mkdir(parents=True)
    return sc, cases[0], key, out, sweep.run_case(sc.data, sc.source, str(sc.base_dir), cases[0], str(out), key)


def test_a_truncated_case_file_runs_again_and_a_finished_one_does_not(tmp_path, monkeypatch):
    sc, case, key, out, first = one_case(tmp_path)
    assert first["status"] == "done"
    # a finished case is read back, not computed (Dask may hand it out again after a worker died)
    import runtime.simulation

    with monkeypatch.context() as m:
        m.setattr(runtime.simulation, "simulate", lambda *a, **k: pytest.fail("computed twice"))
        assert sweep.run_case(sc.data, sc.source, str(sc.base_dir), case, str(out), key) == first
    # a truncated one is not finished: it runs again
    file = out / "cases" / f"{case.id}.nc"
    file.write_bytes(file.read_bytes()[:1000])
    assert sweep.finished_row(out, case, key) is None and not file.exists()
    assert sweep.run_case(sc.data, sc.source, str(sc.base_dir), case, str(out), key) == first


def test_a_damaged_case_file_or_another_sweeps_runs_again(tmp_path, capsys):
    """64 flipped bytes in the middle of a case file (it may still open, with garbage in its arrays) fail its checksum;
    a whole case file of another sweep (another identity) is not this sweep's: both run again, and the row is
    the one the case gives."""
    sc, case, key, out, first = one_case(tmp_path)
    file = out / "cases" / f"{case.id}.nc"
    data = bytearray(file.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(b ^ 0xFF for b in data[middle:middle + 64])
    file.write_bytes(bytes(data))
    assert sweep.finished_row(out, case, key) is None and not file.exists()
    assert "do not match its checksum): the case runs again" in capsys.readouterr().err
    assert sweep.run_case(sc.data, sc.source, str(sc.base_dir), case, str(out), key) == first
    assert sweep.finished_row(out, case, "another sweep") is None and not file.exists()
    assert "another sweep's file" in capsys.readouterr().err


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
    from runtime.outputs import results

    def full(data, target):
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(results, "write_json", full)
    run = vtsgen("simulate", path, "--out", out, "--summary", tmp_path / "s.json", "--quiet")
    assert run.returncode == 1 and run.stderr.strip().count("\n") == 0, run.stderr
    assert "no space left writing" in run.stderr and "s.json" in run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_ctrl_c_is_one_line_exit_130_and_nothing_left(tmp_path):
    path = tmp_path / "long.toml"
    # 3 million steps (the train stays on a 60 km section): long enough that the signal finds it running
    path.write_text(EXAMPLE.replace("dt = 2e-4", "dt = 2e-4\nduration = 600.0").replace("length = 200.0",
                                                                                         "length = 60000.0"))
    out = tmp_path / "r.nc"
    out.write_text("old")
    run = subprocess.Popen([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--out", str(out), "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=interruptible)
    # the signal once the run steps: its temporary output is there and its stepper compiled (a first run's
    # compilation, which a signal does not break into, can take a minute on a busy machine)
    (stepper,), _ = stepper_kernels(hertz=False)
    start = time.time()
    while not (list(tmp_path.glob(".r.nc.*")) and _cached(stepper)) and time.time() - start < 300:
        time.sleep(0.1)
    time.sleep(0.5)
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and err.strip() == "vtsgen simulate: interrupted; no output was changed", err
    left = sorted(p.name for p in tmp_path.iterdir() if p.name != "cache")  # (the vtsgen cache: compile times)
    assert out.read_text() == "old" and left == ["long.toml", "r.nc"]


# --- what the records keep does not change the verdict ---------------------------------------------------------------

DIP = """
[train]
vehicles = ["double_deck_coach"]
speed_kmh = 200.0
start = 9.5
[track]
model = "beam"
length = 80.0
bending_stiffness = 1.33e7
mass_per_length = 1500.0
foundation_stiffness = 9.4e7
damping_ratio = 0.05
modes = 240
[irregularity]
kind = "dip"
depth = 0.002
length = 1.0
position = 10.0
[solver]
dt = 1e-5
duration = 0.12
[output]
probes = [40.0]
"""


@pytest.fixture(scope="module")
def dipped_weld():
    """A dipped weld at 10 m, outside the default window (20 to 60 m), at 200 km/h with compatibility contact:
    its two leading wheels are pulled in tension there. Recorded at every step and at every 2000th."""
    from runtime.outputs.results import summary
    from runtime.simulation import simulate

    runs = {}
    for every in (1, 2000):
        ds = simulate(DIP + f"every = {every}\n")
        runs[every] = ds, summary(ds)
    return runs


def test_peaks_tension_and_contact_loss_come_from_every_step(dipped_weld):
    """Kept at 2000th steps (50 Hz), the records miss the dip; the peaks, the seconds in tension and their onset
    are those of every step all the same, and so is every safety verdict."""
    (full, every_step), (_, coarse) = dipped_weld[1], dipped_weld[2000]
    for key in ("peak_carbody_acceleration", "peak_wheel_unloading_rate", "peak_rail_deflection", "contact_loss",
                "contact_loss_outside_window", "contact_loss_onset"):
        assert coarse[key] == every_step[key], key
    assert sum(every_step["contact_loss_outside_window"].values()) > 0
    rows = {(r["item"], r["index"]): r["status"] for r in every_step["assessment"]}
    for r in coarse["assessment"]:
        if r["index"] not in ("sperling_w", "wk_rms"):
            assert r["status"] == rows[(r["item"], r["index"])]
    # the peaks are those of the full records
    in_wheel = full.in_window_wheel.values == 1
    assert every_step["peak_wheel_unloading_rate"] == {
        str(w): float(np.max(full.wheel_unloading_rate.values[in_wheel[:, k], k])) if in_wheel[:, k].any() else None
        for k, w in enumerate(full.wheel.values)}


def test_ride_indices_are_not_counted_from_records_under_200_hz():
    from runtime.outputs.results import summary
    from runtime.simulation import simulate

    fine, coarse = (summary(simulate(short(**{"start = 0.0": "start = 100.0", "probes = [100.0]": f"probes = [100.0]\nevery = {every}\n"
                                                                  "window = [0.0, 200.0]"}))) for every in (25, 26))
    assert all(v["wk_rms"] is not None for v in fine["ride"].values())  # 200 Hz
    assert all(v["sperling_w"] is None and v["wk_rms"] is None for v in coarse["ride"].values())
    assert any("192 Hz, too coarse for the ride indices" in w and "every <= 25" in w for w in coarse["warnings"])
    assert any(r["status"] == "not counted" and "every <= 25" in r["reason"] for r in coarse["assessment"]
               if r["index"] == "wk_rms")


def test_tension_outside_the_window_is_reported_and_invalidates(dipped_weld):
    """The window is for the indices: the wheels in tension at the dip, before the window, are reported with
    their seconds (counted on every step), the place and that it was outside; their rows are INVALID."""
    from runtime.outputs.results import format_summary

    full, out = dipped_weld[1]
    inside = full.in_window_wheel.values == 1
    tension = full.wheel_load.values < 0
    lead = "0:bogies[0].wheelsets[0]"
    assert tension[:, 0].any() and not (tension & inside).any()  # all of it before the window
    assert out["contact_loss"][lead] == 0.0
    assert out["contact_loss_outside_window"][lead] == pytest.approx(tension[:, 0].sum() * 1e-5)
    onset = out["contact_loss_onset"][lead]
    assert onset["inside_window"] is False and 9.5 < onset["position"] < 12.0  # at the dip
    text = format_summary(out)
    assert f"WARNING: wheel {lead} is in tension" in text and "outside the window" in text
    lost = {lead, "0:bogies[0].wheelsets[1]", "0:double_deck_coach"}  # the leading bogie's wheels, their vehicle
    assert {r["item"] for r in out["assessment"] if r["status"] == "invalid"} == lost


def test_hertz_wheels_started_at_rest_off_the_rail_are_reported(tmp_path):
    """Hertz contact from rest: the wheels start at z = 0, above a rail that the 2 mm dip under the first wheel
    lowers: that wheel flies until it lands, before the window, and the summary says so."""
    from runtime.outputs.results import format_summary, summary
    from runtime.simulation import simulate

    text = DIP.replace("start = 9.5", "start = 12.55").replace("duration = 0.12", "duration = 0.02")  # wheel at 10 m
    text = text.replace("[solver]", '[contact]\nmodel = "hertz"\nwheel_radius = 0.43\n[solver]\ninitial = "rest"')
    out = summary(simulate(text))
    lead = "0:bogies[0].wheelsets[0]"
    assert out["contact_loss_outside_window"][lead] > 0 and out["contact_loss_onset"][lead]["time"] == 0.0
    assert f"NOTE: wheel {lead} leaves the rail (Hertz contact lost)" in format_summary(out)
    assert 'the rest start holds the wheels at z = 0' in format_summary(out)


# --- resources -------------------------------------------------------------------------------------------------------

def test_work_that_would_not_finish_is_refused_before_it_starts(tmp_path):
    """A train of 1000 two-axle wagons for 10 minutes: refused with the estimate (steps x us = days); a sweep of
    a million cases and a billion seeds: refused before a case is enumerated."""
    wagons = ", ".join(['"two_axle_wagon"'] * 1000)
    path = tmp_path / "long.toml"
    path.write_text(f"""
[train]
vehicles = [{wagons}]
speed_kmh = 100.0
[track]
model = "beam"
extent = "following"
modes = 2000
bending_stiffness = 1.33e7
mass_per_length = 1500.0
foundation_stiffness = 9.4e7
damping_ratio = 0.05
[irregularity]
kind = "none"
[solver]
dt = 5e-4
duration = 600.0
[output]
every = 10
""")
    start = time.time()
    refused(vtsgen("simulate", path, "--quiet"), "solver.duration", "steps x", "(2000 wheels, 2000 modes)", "days")
    short_path = tmp_path / "s.toml"
    short_path.write_text(short())
    many = ",".join(str(100 + i / 10) for i in range(1000))
    refused(vtsgen("sweep", short_path, "--vary", f"train.speed_kmh={many}", "--vary",
                   f"track.damping_ratio={','.join(str(0.01 + i / 1e5) for i in range(1000))}", "--out",
                   tmp_path / "out"), "the grid has 1e+06 cases")
    psd = short(**{'kind = "harmonic"': 'kind = "psd"\nspectrum = "german_low"\nseed = 1', "amplitude = 0.002": "",
                   "wavelength = 20.0": "", "phase = 0.0": ""})
    short_path.write_text(psd)
    refused(vtsgen("sweep", short_path, "--seeds", "1000000000", "--out", tmp_path / "out"), "--seeds", "1e+09 cases")
    assert not (tmp_path / "out").exists() and time.time() - start < 60


def test_a_long_run_states_its_estimate_before_it_starts(tmp_path, monkeypatch):
    import runtime.simulation

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runtime.simulation, "simulate", stop)
    path = tmp_path / "s.toml"
    line = (ROOT / "examples" / "line_beam.toml").read_text().replace("duration = 18.0", "duration = 2000.0")
    profile = line[line.index("[irregularity]"):line.index("[solver]")]
    path.write_text(line.replace(profile, '[irregularity]\nkind = "harmonic"\namplitude = 0.002\nwavelength = 20.0\n'))
    run = vtsgen("simulate", path, "--out", tmp_path / "r.nc")
    assert run.returncode == 130
    assert "vtsgen simulate: about 1e+07 steps x" in run.stderr and "min" in run.stderr and "records about" in run.stderr


def test_bad_input_crosses_a_process_pool_whole():
    """An InputError raised in a worker of a process pool reaches the caller with its source, its problems and
    its message (pickled by them, not by the message, which its constructor does not take)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1) as pool:
        future = pool.submit(scenario.load, {"train": {"vehicles": ["no_such_car"], "speed_kmh": 100.0}})
        with pytest.raises(InputError) as raised:
            future.result()
    with pytest.raises(InputError) as expected:
        scenario.load({"train": {"vehicles": ["no_such_car"], "speed_kmh": 100.0}})
    assert raised.value.source == expected.value.source and str(raised.value) == str(expected.value)
    assert raised.value.problems == expected.value.problems and "Fix:" in str(raised.value)


def test_a_reader_that_leaves_the_pipe_early_gets_no_traceback(tmp_path):
    """`vtsgen derive --latex | head -1`: the command stops when its reader has gone, without a traceback
    (unbuffered, so that it writes after head has left, as a long output does)."""
    env = {**os.environ, "VTSGEN_CACHE": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    done = subprocess.run(f"{sys.executable} -m runtime.cli derive china_star_power_car --latex | head -1",
                          shell=True, capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert done.stdout.startswith("% china_star_power_car")
    assert done.stderr == ""
