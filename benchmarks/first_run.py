"""A newcomer's first result: a fresh virtual environment with vtsgen installed from this checkout (not
editable, so that Numba's cache starts empty beside the installed modules), an empty vtsgen cache, and the
README's main job timed from the command to its results; then the same command again (caches warm), and the
compilation as the first run recorded it (runtime/step/compiling.py). With ``--repeat K`` the pair runs K times, the
caches emptied before each first run (Numba's builds beside the installed modules and the vtsgen cache: as after
a fresh install), and the median and the range are printed, since one run on a shared machine says little.
Usage:

    python benchmarks/first_run.py [--repeat K]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAIN_JOB = ["simulate", "examples/line_beam.toml", "--out", "{out}/result.nc", "--summary", "{out}/summary.json",
            "--plot", "{out}/plots"]  # the README's first set-up command, after the install


def measure(repeat: int = 1) -> dict:
    """{"install": s, "first": [s], "again": [s], "first_table": [s], "again_table": [s], "compile": [{what: s}]}:
    each run's whole time and the time to its table (the first line it prints), a list over the repeats; printed."""
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(folder / "venv")], check=True)
        python = folder / "venv" / "bin" / "python"
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", str(ROOT)], check=True, capture_output=True)
        install = time.perf_counter() - start
        installed = Path(subprocess.run([str(python), "-c", "import runtime, os; print(os.path.dirname(runtime.__file__))"],
                                        check=True, capture_output=True, text=True, cwd=folder).stdout.strip())
        env = {"PATH": f"{folder / 'venv' / 'bin'}:/usr/bin:/bin", "HOME": str(folder), "VTSGEN_CACHE": str(folder / "cache")}
        result = {"install": install, "first": [], "again": [], "first_table": [], "again_table": [], "compile": []}
        for k in range(repeat):
            for build in installed.rglob("__pycache__/*.nb[ic]"):  # as after a fresh install
                build.unlink()
            shutil.rmtree(folder / "cache", ignore_errors=True)
            for run in ("first", "again"):
                out = folder / f"{run}-{k}"
                out.mkdir()
                start = time.perf_counter()
                with subprocess.Popen([str(folder / "venv" / "bin" / "vtsgen"), *(a.format(out=out) for a in MAIN_JOB)],
                                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT,
                                      env=env) as job:
                    job.stdout.readline()  # the first line of the table: the indices are out
                    result[f"{run}_table"].append(time.perf_counter() - start)
                    job.stdout.read()
                if job.returncode:
                    sys.exit(f"the main job failed (exit {job.returncode})")
                result[run].append(time.perf_counter() - start)
            times = folder / "cache" / "compile_times.json"
            result["compile"].append(json.loads(times.read_text()) if times.exists() else {})
    print(f"fresh virtual environment and install: {install:.0f} s (not counted)")
    print(f"the README's main job, first run (empty caches), {repeat} time(s): " + describe(result))
    return result


def describe(r: dict) -> str:
    def spread(values) -> str:
        if len(values) == 1:
            return f"{values[0]:.1f} s"
        return f"{statistics.median(values):.1f} s (median; {min(values):.1f}-{max(values):.1f} s)"

    compiled = [s for times in r["compile"] for s in times.values()]
    return (f"its table after {spread(r['first_table'])}, done with the plots after {spread(r['first'])}; compiling "
            f"{spread(compiled) if compiled else 'nothing'}; the same command again: its table after "
            f"{spread(r['again_table'])}, done after {spread(r['again'])}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1)
    measure(parser.parse_args().repeat)
