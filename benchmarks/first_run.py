"""A newcomer's first result: a fresh virtual environment with vtsgen installed from this checkout (not
editable, so that Numba's cache starts empty beside the installed modules), an empty vtsgen cache, and the
README's main job timed from the command to its results; then the same command again (caches warm), and the
compilation as the first run recorded it (runtime/compiling.py). Usage:

    python benchmarks/first_run.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAIN_JOB = ["simulate", "examples/line_beam.toml", "--out", "{out}/result.nc", "--summary", "{out}/summary.json",
            "--plot", "{out}/plots"]  # the README's first set-up command, after the install


def measure() -> dict:
    """{"install": s, "first": s, "again": s, "first_table": s, "again_table": s, "compile": {what: s}}: each
    run's whole time and the time to its table (the first line it prints), printed."""
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(folder / "venv")], check=True)
        pip = [str(folder / "venv" / "bin" / "python"), "-m", "pip", "install", "--quiet"]
        subprocess.run([*pip, str(ROOT)], check=True, capture_output=True)
        install = time.perf_counter() - start
        env = {"PATH": f"{folder / 'venv' / 'bin'}:/usr/bin:/bin", "HOME": str(folder), "VTSGEN_CACHE": str(folder / "cache")}
        walls, tables = [], []
        for run in ("first", "again"):
            out = folder / run
            out.mkdir()
            start = time.perf_counter()
            with subprocess.Popen([str(folder / "venv" / "bin" / "vtsgen"), *(a.format(out=out) for a in MAIN_JOB)],
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT,
                                  env=env) as job:
                job.stdout.readline()  # the first line of the table: the indices are out
                tables.append(time.perf_counter() - start)
                job.stdout.read()
            if job.returncode:
                sys.exit(f"the main job failed (exit {job.returncode})")
            walls.append(time.perf_counter() - start)
        times = folder / "cache" / "compile_times.json"
        compile_times = json.loads(times.read_text()) if times.exists() else {}
    result = {"install": install, "first": walls[0], "again": walls[1], "first_table": tables[0],
              "again_table": tables[1], "compile": compile_times}
    print(f"fresh virtual environment and install: {install:.0f} s (not counted)")
    print(f"the README's main job, first run (empty caches): its table after {tables[0]:.1f} s, done with the plots "
          f"after {walls[0]:.1f} s; again: {tables[1]:.1f} s, {walls[1]:.1f} s; compiled on the first: "
          + (", ".join(f"{what} {s:.0f} s" for what, s in compile_times.items()) or "nothing"))
    return result


if __name__ == "__main__":
    measure()
