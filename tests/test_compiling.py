"""The notice while Numba compiles (runtime/step/compiling.py): what compiles, how long it took the last time on
this machine, nothing once it is cached; a progress bar without a rate or a time left until it has moved twice;
the second process of a first compilation, and the cache's stale builds."""

import json
from pathlib import Path
import subprocess
import sys
import textwrap

from modelgen import progress

ROOT = Path(__file__).resolve().parent.parent
TINY = "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n"


def fresh(tmp_path, numba_cache: str = "numba") -> dict:
    """The environment of a fresh install: its own Numba cache and vtsgen cache under tmp_path."""
    return {"NUMBA_CACHE_DIR": str(tmp_path / numba_cache), "VTSGEN_CACHE": str(tmp_path / "vtsgen"),
            "PATH": "/usr/bin:/bin"}


SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {folder!r})
    from modelgen import progress
    progress.shown = lambda: True  # as on a terminal
    import tiny
    from runtime.step.compiling import first_call
    with first_call((tiny.twice,), "the tiny kernel"):
        assert tiny.twice(2.0) == 4.0
""")


def run(tmp_path, numba_cache):
    (tmp_path / "tiny.py").write_text(TINY)
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(folder=str(tmp_path))], capture_output=True,
                          text=True, env=fresh(tmp_path, numba_cache))
    assert done.returncode == 0, done.stderr
    return done.stderr.splitlines()


def test_the_notice_names_what_compiles_and_the_last_time_it_took(tmp_path):
    first = run(tmp_path, "numba-1")
    assert first[0].startswith("vtsgen: compiling the tiny kernel for this install, once (Numba caches it on disk): "
                               "no earlier compilation recorded on this machine")
    assert first[1].startswith("vtsgen: compiled the tiny kernel in ") and len(first) == 2
    recorded = json.loads((tmp_path / "vtsgen" / "compile_times.json").read_text())["the tiny kernel"]
    assert run(tmp_path, "numba-1") == []  # cached: nothing to say
    again = run(tmp_path, "numba-2")  # a fresh Numba cache (a new install) on the same machine
    assert f"it took {recorded:.0f} s on this machine last time" in again[0]


def test_a_bar_shows_no_rate_until_it_has_moved_twice(monkeypatch, capsys):
    monkeypatch.setattr(progress, "shown", lambda: True)
    with progress.bar(100, "step", "run") as bar:
        bar.update(10)  # the first move holds whatever ran before (a compilation)
        assert "step/s" not in str(bar) and "<" not in str(bar)
        bar.update(10)
        assert "step/s" in str(bar)


STEPPER = textwrap.dedent("""
    import hashlib, sys
    import runtime
    from runtime import scenario
    from runtime.step import compiled
    sc = scenario.load({scenario!r}).replaced({{"solver.duration": 0.02}})
    ds = runtime.simulate(sc, progress=False)
    print(hashlib.sha256(ds.wheel_load.values.tobytes() + ds.carbody_acceleration.values.tobytes()).hexdigest())
    print(len(compiled._operator._cache._cache_file._load_index()), len(compiled._advance._cache._cache_file._load_index()))
    print(sum(compiled._advance._cache_hits.values()), len(compiled._advance.signatures))
""")


def test_the_first_run_compiles_ahead_on_two_cores_what_the_stepper_then_loads(tmp_path):
    """A first run (an empty Numba cache) compiles the stepper ahead, in another process, while it sets up
    (runtime.step.compiling.ahead), and that process compiles _operator in a third (alongside), all with the signatures
    that the run calls them with: each has one entry in the cache, not a second one compiled where the first did
    not fit, and the run loads _advance from there rather than compiling it. The results equal a run with
    everything cached, to the bit."""

    env = fresh(tmp_path)
    script = STEPPER.format(scenario=str(ROOT / "examples" / "harmonic_beam.toml"))
    runs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT)
            for _ in range(2)]  # the first compiles, the second loads
    for done in runs:
        assert done.returncode == 0, done.stderr
    (first, entries, loaded), (again, _, _) = (done.stdout.split("\n")[:3] for done in runs)
    assert entries == "1 1" and loaded == "1 1"
    assert first == again


def test_the_part_compiled_alongside_has_the_signature_the_stepper_calls(tmp_path):
    """compile_stepper declares the signatures it compiles: the process alongside compiles _operator for the one
    _step calls it with, and says so. A declaration that does not fit fails there silently, and _advance then
    compiles _operator itself, on one core: a first run seconds longer, with the same results."""
    env = fresh(tmp_path)
    script = "from runtime.step import compiled; print(compiled.compile_stepper(False))"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True"]


def test_builds_of_other_sources_are_dropped(tmp_path):
    """Numba keys a cached build by its own file only; tangent.py's builds hold compiled.py's functions. The cache
    keeps the SHA-256 of the kernel sources (runtime.step.compiling.drop_stale_builds): where it differs, the kernel
    modules' builds go (a build of tangent.py after a change of compiled.py alone); where it matches, they stay."""
    env = fresh(tmp_path)
    script = "import runtime.step.compiled as c; print(c._advance._cache._cache_path)"

    def imported() -> Path:
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
        assert done.returncode == 0, done.stderr
        return Path(done.stdout.strip())

    folder = imported()
    stamp = (folder / "kernels.sha256").read_text()
    builds = [folder / "tangent.forward-1.py311.nbi", folder / "compiled._step-2.py311.1.nbc"]
    other = folder / "sweep.kernel-3.py311.nbi"  # not a kernel module's
    for path in [*builds, other]:
        path.write_bytes(b"a build")
    imported()
    assert all(path.exists() for path in [*builds, other])  # the sources match: nothing goes
    (folder / "kernels.sha256").write_text("the sources of another version")
    imported()
    assert not any(path.exists() for path in builds) and other.exists()
    assert (folder / "kernels.sha256").read_text() == stamp


def test_a_second_process_that_does_not_end_is_killed_at_the_wait():
    """wait(timeout) does not hang the first run on a second process that never ends: it is killed and
    reaped after the timeout, and the body goes on (compiling here what it needs)."""
    script = textwrap.dedent("""
        import os, time
        from runtime.step import compiling
        with compiling.alongside(lambda: time.sleep(60)) as wait:
            start = time.monotonic()
            wait(0.5)
            waited = time.monotonic() - start
            try:
                os.waitpid(-1, os.WNOHANG)
                print("a child left", waited)
            except ChildProcessError:
                print("none left", waited)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    left, waited = done.stdout.rsplit(" ", 1)
    assert left == "none left" and 0.5 <= float(waited) < 10


AHEAD = textwrap.dedent("""
    import sys, time
    import numba
    sys.path.insert(0, {folder!r})
    import tiny
    from runtime.step import compiling

    def compile_all(ready):  # the part on two cores, then the rest on one
        time.sleep(1.0)
        ready()
        time.sleep(2.0)
        tiny.twice.compile((numba.float64,))  # the argument types, as the call looks them up

    start = time.monotonic()
    with compiling.ahead((tiny.twice,), "the tiny kernel", compile_all):
        began = time.monotonic() - start
        with compiling.first_call((tiny.twice,), "the tiny kernel") as compiles:
            value = tiny.twice(2.0)
        print(began, time.monotonic() - start, compiles, value, sum(tiny.twice._cache_hits.values()))
""")


def test_a_compilation_ahead_lets_the_body_go_on_at_its_word_and_its_first_call_load_it(tmp_path):
    """runtime.step.compiling.ahead: the body (a run's set-up) waits until the other process says that what is left of
    its compilation runs on one core, then goes on beside it; the first call waits for that process to end, and
    loads what it compiled from the cache, compiling nothing itself."""
    (tmp_path / "tiny.py").write_text(TINY)
    done = subprocess.run([sys.executable, "-c", AHEAD.format(folder=str(tmp_path))], capture_output=True, text=True,
                          env=fresh(tmp_path), cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    began, called, compiles, value, hits = done.stdout.split()
    assert 1.0 <= float(began) < 2.5 and float(called) >= 3.0  # went on at the word; the call waited for the end
    assert (compiles, value, hits) == ("False", "4.0", "1")
