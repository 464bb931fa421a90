"""Scenario dicts written as TOML files for the command-line tests."""

import json
from dataclasses import dataclass


def as_toml(data: dict) -> str:
    """Tables of scalars and arrays (sub-tables inline) as TOML text."""
    def value(v):
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)

    lines = []
    for name, table in data.items():
        lines.append(f"[{name}]")
        lines += [f"{json.dumps(k)} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Run:
    returncode: int
    stdout: str
    stderr: str


def cli(*args, cwd=None) -> Run:
    """``vtsgen ARGS`` in this process (runtime.cli.main), its output captured: what a subprocess would give,
    without a second of interpreter start-up. An uncaught exception propagates and fails the test with its
    traceback (a command must never end in one)."""
    import contextlib
    import io

    from runtime.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    return Run(code, out.getvalue(), err.getvalue())


def interruptible():
    """A child's start (subprocess's preexec_fn): Ctrl-C as a terminal delivers it. A shell that runs the tests
    as a background job starts them with SIGINT ignored, and a child inherits that."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
