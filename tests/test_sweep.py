"""Sweeps on real Dask processes on loopback: same results as one by one, worker and client kills."""

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from runtime import scenario
from runtime.studies import sweep
from scenarios import interruptible

SCENARIO = """
[train]
vehicles = ["double_deck_coach"]
speed_kmh = 200.0
start = 5.0
[track]
model = "beam"
length = 40.0
bending_stiffness = 1.33e7
mass_per_length = 1500.0
foundation_stiffness = 9.4e7
damping_ratio = 0.05
modes = 20
[irregularity]
kind = "harmonic"
amplitude = 0.001
wavelength = 10.0
[solver]
dt = 5e-4
duration = {duration}
[output]
probes = [20.0]
"""
VARY = ["--vary", "train.speed_kmh=150,200,250", "--vary", "double_deck_coach.carbody.mass=26000,30000"]


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SCENARIO.format(duration=0.3))
    return path


def rows(out):
    with open(out / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def vtsgen(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "runtime.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=interruptible, **kw)


@pytest.fixture(scope="module")
def cluster():
    """One local Dask cluster (two worker processes) for the sweeps that kill nothing."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        yield c.scheduler_address


def test_each_row_is_the_summary_of_its_case_simulated_alone(scenario_file, tmp_path):
    """The sweep on its default local cluster: every row of summary.csv holds, for its case, the values of
    results.summary(runtime.simulate(the scenario with that case's changes)) run here in the test process."""
    from runtime.outputs import results
    from runtime.simulation import simulate

    out = tmp_path / "dask"
    sweep.sweep(scenario_file, VARY[1::2], out, workers=2, progress=False)
    found = rows(out)
    assert len(found) == 6 and {r["status"] for r in found} == {"done"}
    sc = scenario.load(scenario_file)
    speeds, masses = {r["train.speed_kmh"] for r in found}, {r["parameters.double_deck_coach.carbody.mass"] for r in found}
    assert speeds == {"150", "200", "250"} and masses == {"26000", "30000"}
    for row in found[::5]:  # the first and the last case
        changes = {"train.speed_kmh": float(row["train.speed_kmh"]),
                   "parameters.double_deck_coach.carbody.mass": float(row["parameters.double_deck_coach.carbody.mass"])}
        alone = results.summary(simulate(sc.replaced(changes)))
        expected = {f"peak_carbody_acceleration[{v}]": x for v, x in alone["peak_carbody_acceleration"].items()}
        expected |= {f"peak_wheel_unloading_rate[{w}]": x for w, x in alone["peak_wheel_unloading_rate"].items()}
        expected |= {f"peak_rail_deflection[{p}]": x for p, x in alone["peak_rail_deflection"].items()}
        expected |= {f"{index}[{v}]": x for v, ride in alone["ride"].items() for index, x in ride.items()}
        assert len(expected) == 1 + 4 + 1 + 3  # the ride: Sperling W, its records, the Wk rms
        assert any(value is not None for value in expected.values())
        for column, value in expected.items():  # not counted (None) is an empty cell
            assert (row[column] == "") if value is None else float(row[column]) == pytest.approx(value, rel=1e-12), column


def test_seeds_plot_and_manifest(tmp_path, cluster, capsys):
    """--seeds N adds N irregularity seeds to the grid (from the scenario's), --plot draws each output against
    each varied key, and manifest.json records the scenario, the grid, the cases and the versions."""
    from runtime.cli import main

    path = tmp_path / "psd.toml"
    path.write_text(SCENARIO.format(duration=0.3).replace(
        'kind = "harmonic"\namplitude = 0.001\nwavelength = 10.0',
        'kind = "psd"\nspectrum = "german_low"\nseed = 7\nwavelength_min = 2.0\nwavelength_max = 30.0'))
    out, plots = tmp_path / "out", tmp_path / "plots"
    assert main(["sweep", str(path), "--vary", "train.speed_kmh=150,200", "--seeds", "2", "--out", str(out),
                 "--scheduler", cluster, "--plot", str(plots), "--quiet"]) == 0
    found = rows(out)
    assert sorted((r["train.speed_kmh"], r["irregularity.seed"]) for r in found) == \
        [("150", "7"), ("150", "8"), ("200", "7"), ("200", "8")]
    assert {r["status"] for r in found} == {"done"}
    first = {r["irregularity.seed"]: r for r in found if r["train.speed_kmh"] == "150"}
    column = "peak_wheel_unloading_rate[0:bogies[0].wheelsets[0]]"
    assert first["7"][column] and first["7"][column] != first["8"][column]  # another sample, another response
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenario"] == path.read_text() and manifest["source"] == str(path)
    assert manifest["grid"] == {"train.speed_kmh": [150, 200], "irregularity.seed": [7, 8]}
    assert sorted(manifest["cases"]) == sorted(r["case_id"] for r in found)
    assert {"vtsgen", "numpy", "dask"} <= set(manifest["versions"])
    drawn = sorted(p.name for p in plots.iterdir())
    assert "peak_wheel_unloading_rate__vs__train.speed_kmh.png" in drawn
    assert "peak_wheel_unloading_rate__vs__irregularity.seed.png" in drawn
    assert all((plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in drawn)


def finished(out):
    """The cases written whole: a case file with its checksum (a file without one is run again)."""
    return [p for p in (out / "cases").glob("*.nc") if not p.name.startswith(".") and p.with_suffix(".sha256").exists()]


def wait_for_cases(out, count, process, limit=120):
    start = time.time()
    while len(finished(out)) < count:
        assert time.time() - start < limit and process.poll() is None, "the sweep did not start"
        time.sleep(0.05)


def test_a_worker_killed_mid_sweep(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text(SCENARIO.format(duration=1.2))
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--dashboard-address", ":0", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        for _ in range(600):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.05)
        assert sched_file.exists(), "the Dask scheduler did not start"
        import json

        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                           "--no-nanny", "--dashboard-address", ":0"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        out = tmp_path / "out"
        client = vtsgen("sweep", str(path), *VARY, "--out", str(out), "--scheduler", address, "--quiet")
        wait_for_cases(out, 1, client)
        procs[1].kill()  # one worker dies mid-sweep; its running case goes to the other
        _, err = client.communicate(timeout=300)
        assert client.returncode == 0, err
        found = rows(out)
        assert len(found) == 6 and len({r["case_id"] for r in found}) == 6
        assert {r["status"] for r in found} == {"done"}
        assert len(finished(out)) == 6
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_a_client_killed_with_sigkill_resumes(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text(SCENARIO.format(duration=1.2))
    out = tmp_path / "out"
    first = vtsgen("sweep", str(path), *VARY, "--out", str(out), "--workers", "1", "--quiet")
    try:
        wait_for_cases(out, 2, first)
        os.killpg(first.pid, signal.SIGKILL)  # the client and its local cluster, at once
        first.wait()
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    done_before = {p.name: p.stat().st_mtime_ns for p in finished(out)}
    assert 2 <= len(done_before) < 6
    second = vtsgen("sweep", str(path), *VARY, "--out", str(out), "--workers", "2", "--quiet")
    _, err = second.communicate(timeout=300)
    assert second.returncode == 0, err
    found = rows(out)
    assert len(found) == 6 and len({r["case_id"] for r in found}) == 6 and {r["status"] for r in found} == {"done"}
    for name, mtime in done_before.items():  # finished cases were skipped, not run again
        assert (out / "cases" / name).stat().st_mtime_ns == mtime
    names = sorted(p.name for p in finished(out))  # each case file with its checksum, nothing else
    assert sorted(p.name for p in (out / "cases").iterdir()) == sorted(names + [n[:-3] + ".sha256" for n in names])


def test_ctrl_c_keeps_the_finished_cases_and_records_no_interrupted_one(tmp_path):
    """SIGINT to the sweep's process group (a terminal's Ctrl-C reaches the client and its workers): one line, exit
    130; the finished cases are kept and in summary.csv, the interrupted ones are not recorded as failed, no
    temporary file is left, and the same command runs the rest."""
    path = tmp_path / "slow.toml"
    # cases of about a second each (60 000 steps), so that the signal after the first finds others running
    path.write_text(SCENARIO.format(duration=1.2).replace("dt = 5e-4", "dt = 2e-5"))
    out = tmp_path / "out"
    first = vtsgen("sweep", str(path), *VARY, "--out", str(out), "--workers", "2", "--quiet")
    try:
        wait_for_cases(out, 1, first)
        os.killpg(first.pid, signal.SIGINT)
        _, err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    lines = [line for line in err.splitlines() if not line.startswith("dask dashboard:")]
    assert first.returncode == 130 and "Traceback" not in err
    done = len(finished(out))
    assert lines[0] == f"vtsgen sweep: interrupted; {done} of 6 cases finished, kept in {out}; the same command " \
                       "runs the others", err
    found = rows(out)
    assert len(found) == done and {r["status"] for r in found} == {"done"}
    assert not list((out / "cases").glob("*.error.json")) and not list(out.rglob(".*"))
    second = vtsgen("sweep", str(path), *VARY, "--out", str(out), "--workers", "2", "--quiet")
    _, err = second.communicate(timeout=300)
    assert second.returncode == 0, err
    assert len(rows(out)) == 6 and {r["status"] for r in rows(out)} == {"done"}


def test_a_changed_scenario_is_refused_until_restarted(tmp_path, cluster, capsys, monkeypatch):
    """A sweep's folder holds one sweep: the same command after the scenario's amplitude changed, or its profile
    file's content, is refused with exit 2 and nothing changed; --restart runs the cases anew. The identity covers
    the vehicle modules' bytes too."""
    from runtime.cli import main

    path, profile = tmp_path / "s.toml", tmp_path / "profile.csv"
    path.write_text(SCENARIO.format(duration=0.3))
    out = tmp_path / "out"
    command = ["sweep", str(path), "--vary", "train.speed_kmh=150,200", "--out", str(out), "--scheduler", cluster,
               "--quiet"]
    assert main(command) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    path.write_text(SCENARIO.format(duration=0.3).replace("amplitude = 0.001", "amplitude = 0.004"))
    capsys.readouterr()
    assert main(command) == 2
    err = capsys.readouterr().err
    assert f"{out}: --out: holds a sweep of another scenario (its scenario differ)" in err and "--restart" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert main([*command, "--restart"]) == 0
    new = {r["train.speed_kmh"]: r for r in rows(out)}
    column = "peak_wheel_unloading_rate[0:bogies[0].wheelsets[0]]"
    assert float(new["150"][column]) > 2 * float(rows_of(before, out)["150"][column])  # four times the amplitude
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["identity"]["scenario"]["irregularity"]["amplitude"] == 0.004
    # a measured profile: its content is part of the identity
    def measured(amplitude):
        profile.write_text("x,z\n" + "".join(f"{0.1 * i - 30:.1f},{amplitude * math.sin(0.1 * i):.6g}\n" for i in range(801)))

    measured(0.001)
    path.write_text(SCENARIO.format(duration=0.3).replace('kind = "harmonic"\namplitude = 0.001\nwavelength = 10.0',
                                                          'kind = "file"\nfile = "profile.csv"'))
    assert main([*command, "--restart"]) == 0
    measured(0.002)
    capsys.readouterr()
    assert main(command) == 2 and "(its profile differ)" in capsys.readouterr().err
    # and the bytes of a vehicle module
    sc = scenario.load(path)
    key = sweep.identity(sc)["key"]
    monkeypatch.setattr(sc.modules[0], "MODULE_SHA256", "0" * 64)
    assert sweep.identity(sc)["key"] != key


def rows_of(files: dict, out) -> dict:
    """The summary rows, by speed, of a folder's files as read before."""
    return {r["train.speed_kmh"]: r for r in csv.DictReader(io.StringIO(files[out / "summary.csv"].decode()))}


def test_a_failing_case_is_recorded_and_the_others_finish(scenario_file, tmp_path, monkeypatch):
    """A case whose run fails (here the simulation made to fail for one amplitude, on an in-process cluster so that
    the test can make it fail) is recorded with its error; the other runs."""
    from dask.distributed import LocalCluster

    from modelgen.errors import SimulationError
    from runtime import simulation

    original = simulation.simulate

    def failing(sc, **options):
        if sc.irregularity.amplitude == 0.004:
            raise SimulationError("the state became non-finite at step 7 (t = 0.0035 s)")
        return original(sc, **options)

    monkeypatch.setattr(simulation, "simulate", failing)
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as local:
        sweep.sweep(scenario_file, ["irregularity.amplitude=0.001,0.004"], out, scheduler=local.scheduler_address,
                    progress=False)
    status = {r["irregularity.amplitude"]: (r["status"], r["error"]) for r in rows(out)}
    assert status["0.001"] == ("done", "")
    assert status["0.004"][0] == "failed" and "non-finite at step 7" in status["0.004"][1]


@pytest.mark.parametrize("args, words", [
    (["--vary", "train.sped_kmh=100,200"], "did you mean 'speed_kmh'"),
    (["--vary", "nothing.at_all=1,2"], "neither a scenario key nor a vehicle parameter"),
    (["--vary", "train.speed_kmh=100,fast"], "do not parse"),
    ([], "the grid is empty"),
    (["--vary", "train.speed_kmh=100", "--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answers"),
])
def test_bad_input_exits_2_and_writes_nothing(scenario_file, tmp_path, args, words, capsys, monkeypatch):
    from runtime.cli import main

    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT", "0.5s")  # nothing listens on port 9: no need to wait long
    out = tmp_path / "out"
    assert main(["sweep", str(scenario_file), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_sweep_on_a_following_track_says_what_it_could_not_count(tmp_path, cluster):
    """Two speeds on a following beam; the runs are shorter than one 5 s Sperling record: the cells are empty and
    the notes column says why."""
    path = tmp_path / "line.toml"
    path.write_text(SCENARIO.format(duration=0.6).replace('model = "beam"\nlength = 40.0', 'model = "beam"\n'
                                                          'extent = "following"').replace(
        "probes = [20.0]", "probes = [20.0]\nwindow = [0.0, 60.0]"))
    out = tmp_path / "out"
    sweep.sweep(path, ["train.speed_kmh=150,200"], out, scheduler=cluster, progress=False)
    found = rows(out)
    assert [r["status"] for r in found] == ["done", "done"]
    for r in found:
        assert r["sperling_w[0:double_deck_coach]"] == "" and "shorter than one Sperling record" in r["notes"]
        assert float(r["wk_rms[0:double_deck_coach]"]) > 0


def test_a_sweep_closes_its_cluster_without_warnings(scenario_file, tmp_path):
    """The command's whole output on a local cluster: the dashboard and the summary, nothing of Dask's closing
    ("Worker process still alive after 4.0 seconds, killing", stream or shutdown errors)."""
    run = vtsgen("sweep", str(scenario_file), "--vary", "train.speed_kmh=150,200", "--out", str(tmp_path / "out"),
                 "--workers", "2", "--quiet")
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    assert [line.split(": ")[0] for line in out.splitlines()] == ["summary"]
    assert [line.split(": ")[0] for line in err.splitlines()] == ["dask dashboard"], err
