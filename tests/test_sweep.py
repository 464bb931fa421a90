"""Sweeps on real Dask processes on loopback: same results as one by one, worker and client kills."""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from runtime import scenario, sweep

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
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def test_local_cluster_gives_the_same_summary_as_one_by_one(scenario_file, tmp_path):
    out = tmp_path / "dask"
    sweep.sweep(scenario_file, VARY[1::2], out, workers=2, progress=False)
    sc = scenario.load(scenario_file)
    grid, cases = sweep.parse_vary(VARY[1::2], sc, None)
    serial = tmp_path / "serial"
    (serial / "cases").mkdir(parents=True)
    rows_by_id = {}
    for case in cases:
        row = sweep.run_case(sc.data, sc.source, str(sc.base_dir), case, str(serial))
        assert row["status"] == "done" and row["case_id"] == case.id
        rows_by_id[case.id] = row
    sweep.write_summary(serial, grid, cases, rows_by_id)
    assert (out / "summary.csv").read_text() == (serial / "summary.csv").read_text()
    assert len(rows(out)) == 6 and {r["status"] for r in rows(out)} == {"done"}


def finished(out):
    return [p for p in (out / "cases").glob("*.nc") if not p.name.startswith(".")]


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
    assert sorted(p.name for p in (out / "cases").iterdir()) == sorted(p.name for p in finished(out))


def test_a_failing_case_is_recorded_and_the_others_finish(scenario_file, tmp_path):
    out = tmp_path / "out"
    # an amplitude of 1e300 makes the state overflow: that case fails, the other runs
    sweep.sweep(scenario_file, ["irregularity.amplitude=0.001,1e300"], out, workers=1, progress=False)
    status = {r["irregularity.amplitude"]: (r["status"], r["error"]) for r in rows(out)}
    assert status["0.001"] == ("done", "")
    assert status["1e+300"][0] == "failed" and "non-finite" in status["1e+300"][1]


@pytest.mark.parametrize("args, words", [
    (["--vary", "train.sped_kmh=100,200"], "did you mean 'speed_kmh'"),
    (["--vary", "nothing.at_all=1,2"], "neither a scenario key nor a vehicle parameter"),
    (["--vary", "train.speed_kmh=100,fast"], "do not parse"),
    ([], "the grid is empty"),
    (["--vary", "train.speed_kmh=100", "--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answers"),
])
def test_bad_input_exits_2_and_writes_nothing(scenario_file, tmp_path, args, words):
    out = tmp_path / "out"
    start = time.time()
    run = subprocess.run([sys.executable, "-m", "runtime.cli", "sweep", str(scenario_file), *args, "--out", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    assert words in run.stderr
    assert not out.exists()
    assert time.time() - start < 20
