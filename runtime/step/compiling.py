"""What Numba compiles, said while it compiles: the stepper (runtime/step/compiled.py) and the sensitivities' sweeps
(runtime/step/tangent.py) are compiled on their first call on an install, and cached on disk beside their modules.

:func:`first_call` wraps such a call. When Numba has no cached build of the function, a one-line notice names
what compiles and how long it took the last time on this machine; the time it takes is kept in
``$VTSGEN_CACHE/compile_times.json`` for the next notice (a fresh install, a new Python or a change of the
source compile again). :func:`ahead` starts such a compilation in another process before the run's set-up,
:func:`alongside` lets a second core compile part of a call tree meanwhile, and :func:`drop_stale_builds` keeps
the cache from running a kernel built from another version of the sources.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import select
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from numba.core import event

from modelgen import progress
from modelgen.atomic import atomic_path


# this folder's modules of compiled functions that call each other
KERNELS = ("compiled.py", "tangent.py", "contact.py")


def drop_stale_builds(folder) -> None:
    """Removes the cached builds of the KERNELS modules from Numba's cache ``folder`` when their sources are not
    the ones they were built from. Numba keys a cached build by its own file's time stamp only, while a build
    holds the functions it calls from the other files (tangent.py's hold compiled.py's and contact.py's): after
    a change of compiled.py alone (an editable install that pulls a commit), tangent.py's old builds would still
    load, and run the old step. The folder keeps the SHA-256 of the three sources; where it differs, their
    builds go and compile again. A folder that cannot be written is left as it is (a read-only install changes
    only with a new install, which compiles anew)."""
    here, folder = Path(__file__).parent, Path(folder)
    digest = hashlib.sha256(b"".join((here / name).read_bytes() for name in KERNELS)).hexdigest()
    stamp = folder / "kernels.sha256"
    with contextlib.suppress(OSError):
        if stamp.read_text() == digest:
            return
    with contextlib.suppress(OSError):
        for name in KERNELS:
            for build in folder.glob(f"{Path(name).stem}.*.nb[ic]"):
                build.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(stamp) as tmp:
            tmp.write_text(digest)


def times_path() -> Path:
    from runtime.vehicles import cache_dir

    return cache_dir() / "compile_times.json"


def _cached(dispatcher) -> bool:
    """Whether this process has it compiled, or Numba's cache on disk has an index for it (unknown: True)."""
    try:
        return bool(dispatcher.signatures) or Path(dispatcher._cache._cache_file._index_path).exists()
    except AttributeError:  # another Numba: no notice
        return True


def _can_fork() -> bool:
    """On Linux (fork), from a process with no other Python thread (a Dask worker has several: a lock one of them
    held would stay held in the fork)."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


@contextlib.contextmanager
def alongside(compile_part):
    """``compile_part()`` in a forked process while the body runs here: Numba compiles part of a call tree
    there and caches it on disk, where this process's compilation of the rest of the tree finds it, so that a
    first run compiles on two cores. Yields ``wait(timeout)``, which waits for the other process to end, at
    most ``timeout`` seconds (then it is killed), and returns whether it compiled its part (None where none
    was forked): call it where the body needs that part, rather than compile the same code twice. Nothing
    depends on the other process: a function it has not cached is compiled here too (the same code, the same
    cache entry; Numba writes its cache files whole, by renaming), and it is killed when the body ends,
    whatever it is doing then. Where it cannot fork (_can_fork), the body runs
    alone."""
    if not _can_fork():
        yield lambda timeout=None: None
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Python 3.12+: fork of a process with BLAS threads
        pid = os.fork()
    if pid == 0:  # the other process: compile, and leave without the parent's exit handlers and buffers
        for number in (signal.SIGINT, signal.SIGTERM):  # nor its signal handlers: Ctrl-C simply ends it
            signal.signal(number, signal.SIG_DFL)
        code = 1
        try:
            compile_part()
            code = 0
        finally:
            os._exit(code)
    running, compiled = True, False

    def wait(timeout: float = 300.0) -> bool:
        nonlocal running, compiled
        end = time.monotonic() + timeout
        while running:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                compiled = os.waitstatus_to_exitcode(status) == 0
                break
            if time.monotonic() > end:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                break
            time.sleep(0.02)
        running = False
        return compiled

    try:
        yield wait
    finally:
        if running:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)


_ahead: dict = {}  # what -> (wait, start, record) of a compilation running ahead in another process


@contextlib.contextmanager
def ahead(dispatchers, what: str, compile_all):
    """While the body runs (a run's set-up and the run), another process compiles the compiled functions
    ``dispatchers`` by ``compile_all(ready)``, which caches them on disk (alongside), when Numba has none of them
    cached: a first run's compilation starts before its set-up rather than after it. compile_all calls
    ``ready()`` once what is left of it runs on one core (it compiles on two first): the body waits for that,
    since its set-up would only slow the compilation down on a 2-core machine. The notice is said at once;
    first_call(dispatchers, what) then waits for that process, and its call loads them from the cache. Where
    the other process fails, or cannot be forked, first_call compiles them as without it."""
    if what in _ahead or all(_cached(d) for d in dispatchers) or not _can_fork():
        yield
        return
    record, start = _notice(what), time.monotonic()
    said, say = os.pipe()

    def compile_and_say():
        os.close(said)
        compile_all(lambda: os.write(say, b"."))

    with alongside(compile_and_say) as wait:
        os.close(say)
        select.select([said], [], [], 300.0)  # the word, or the end of the other process (its end of the pipe)
        os.close(said)
        _ahead[what] = (wait, start, record)
        try:
            yield
        finally:
            _ahead.pop(what, None)


def _notice(what: str):
    """Says that ``what`` compiles, and how long it took the last time on this machine; returns record(seconds),
    which says how long it took and keeps that for the next notice."""
    path = times_path()
    try:
        times = json.loads(path.read_text())
    except (OSError, ValueError):
        times = {}
    last = times.get(what)
    when = f"it took {last:.0f} s on this machine last time" if isinstance(last, (int, float)) else \
        "no earlier compilation recorded on this machine (15-60 s on a 2-core one, by what it compiles)"
    progress.stage(f"compiling {what} for this install, once (Numba caches it on disk): {when}")

    def record(seconds: float) -> None:
        progress.stage(f"compiled {what} in {seconds:.0f} s")
        with contextlib.suppress(OSError):  # a notice's record: a cache that cannot be written goes without it
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(path) as tmp:
                tmp.write_text(json.dumps({**times, what: round(seconds, 1)}, indent=1, sort_keys=True) + "\n")

    return record


@contextlib.contextmanager
def first_call(dispatchers, what: str):
    """Around a call of the compiled functions ``dispatchers`` (a tuple): the notice when one of them compiles,
    and the compile time recorded; yields whether it compiles here. One that compiles ahead (ahead) is waited
    for first."""
    pending = _ahead.pop(what, None)
    if pending is not None:
        wait, start, record = pending
        wait()
    if all(_cached(d) for d in dispatchers):
        if pending is not None:
            record(time.monotonic() - start)
        yield False
        return
    if pending is None:
        record = _notice(what)
    with event.install_timer("numba:compile", record):
        yield True
