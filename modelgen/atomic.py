"""Atomic file output: write to a temporary file beside the target, rename it over the target on success.

A reader never sees a half-written file, and a failed write leaves the old file (or none) in place.
Inside :func:`transaction` the renames wait for the end of the whole block: a command that fails
part-way (its summary, a plot) leaves every target as it was. A temporary file is named
``.<target name>.pid<pid>.<random><suffix>``; one whose process is gone (killed mid-write) is removed
the next time its target is written.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import re
import stat
import tempfile
from pathlib import Path

_pending: contextvars.ContextVar[list | None] = contextvars.ContextVar("pending", default=None)


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Make the target's folder if needed and yield a temporary path in it (same suffix, so writers can tell the format);
    on leaving the block without an exception it replaces ``path`` (at the end of the transaction, inside one),
    otherwise it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.pid{os.getpid()}.", suffix=path.suffix)
    os.close(fd)
    if path.is_file():  # a file replaced keeps its permissions
        os.chmod(tmp, stat.S_IMODE(os.stat(path).st_mode))
    else:  # mkstemp makes it private; give it the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
    keep = False
    try:
        yield Path(tmp)
        pending = _pending.get()
        if pending is None:
            os.replace(tmp, path)
        else:
            pending[:] = [(t, p) for t, p in pending if p != path] + [(Path(tmp), path)]
            keep = True
    finally:
        if not keep:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


@contextlib.contextmanager
def transaction():
    """Every atomic_path written inside is renamed onto its target only when the block ends without an
    exception; otherwise every temporary file is removed and no target changes."""
    pending: list[tuple[Path, Path]] = []
    token = _pending.set(pending)
    try:
        yield
    except BaseException:
        for tmp, _ in pending:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    else:
        commit(pending)
    finally:
        _pending.reset(token)


def commit(pending: list[tuple[Path, Path]]) -> None:
    """Rename every temporary file onto its target, all or nothing: every target is checked first, each old file
    is kept under a second name (a hard link) until all renames have succeeded, and put back if one fails."""
    try:
        for _, path in pending:
            if path.is_dir():
                raise IsADirectoryError(f"{path} is a folder")
        done = []  # (target, its old file's second name, or None for a new target)
        try:
            for tmp, path in pending:
                backup = None
                if path.is_file():
                    backup = path.with_name(f".{path.name}.pid{os.getpid()}.backup")
                    with contextlib.suppress(FileNotFoundError):
                        backup.unlink()
                    os.link(path, backup)
                os.replace(tmp, path)
                done.append((path, backup))
        except BaseException:
            for path, backup in done:
                if backup is None:
                    path.unlink()
                else:
                    os.replace(backup, path)
            raise
        for _, backup in done:
            if backup is not None:
                with contextlib.suppress(FileNotFoundError):
                    backup.unlink()
    finally:
        for tmp, _ in pending:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()


@contextlib.contextmanager
def immediate():
    """Writes inside go into place at once, even within a transaction (for scratch files)."""
    token = _pending.set(None)
    try:
        yield
    finally:
        _pending.reset(token)


def location(path: str | Path) -> Path:
    """Where the content of ``path`` is now: its temporary file while a transaction holds it back, else ``path``."""
    path = Path(path)
    for tmp, target in _pending.get() or ():
        if target == path:
            return tmp
    return path


def remove_stale(path: Path, pattern: str | None = None) -> None:
    """Remove the temporary files of ``path`` (of every file in the folder ``path`` when ``pattern`` is
    "*") left by processes that are gone."""
    folder, name = (path, pattern) if pattern else (path.parent, path.name)
    for tmp in folder.glob(f".{name}.*"):
        pid = re.search(r"\.pid(\d+)\.", tmp.name)
        if pid is None or not _alive(int(pid.group(1))):  # no pid: a temporary file of an earlier version
            with contextlib.suppress(OSError):
                tmp.unlink()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def check_target(c, option: str, path, *, folder: bool = False) -> None:
    """Report to ``c`` an output path that cannot be written: a file where a folder is meant, a folder where
    a file is meant, or a parent that is a file. Checked before any work is done."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        c.add(option, f"{path} is a file, not a folder", "give a folder for the output files")
    elif not folder and path.is_dir():
        c.add(option, f"{path} is a folder", f"give a file name, e.g. {path / ('result' + (path.suffix or '.out'))}")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                c.add(option, f"{parent} is a file, so {path} cannot be made", "give a path inside a folder")
            elif not os.access(parent, os.W_OK):
                c.add(option, f"cannot write in {parent}", "give a path in a folder you can write to")
            break
