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
    """{"install": s, "first": s, "again": s, "compile": {what: s}}, printed."""
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(folder / "venv")], check=True)
        pip = [str(folder / "venv" / "bin" / "python"), "-m", "pip", "install", "--quiet"]
        subprocess.run([*pip, str(ROOT)], check=True, capture_output=True)
        install = time.perf_counter() - start
        env = {"PATH": f"{folder / 'venv' / 'bin'}:/usr/bin:/bin", "HOME": str(folder), "VTSGEN_CACHE": str(folder / "cache")}
        walls = []
        for run in ("first", "again"):
            out = folder / run
            out.mkdir()
            start = time.perf_counter()
            subprocess.run([str(folder / "venv" / "bin" / "vtsgen"), *(a.format(out=out) for a in MAIN_JOB), "--quiet"],
                           check=True, capture_output=True, cwd=ROOT, env=env)
            walls.append(time.perf_counter() - start)
        times = folder / "cache" / "compile_times.json"
        compile_times = json.loads(times.read_text()) if times.exists() else {}
    result = {"install": install, "first": walls[0], "again": walls[1], "compile": compile_times}
    print(f"fresh virtual environment and install: {install:.0f} s (not counted)")
    print(f"the README's main job, first run (empty caches): {walls[0]:.1f} s; again: {walls[1]:.1f} s; compiled on "
          "the first: " + (", ".join(f"{what} {s:.0f} s" for what, s in compile_times.items()) or "nothing"))
    return result


if __name__ == "__main__":
    measure()
