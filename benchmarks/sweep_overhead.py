"""The cost a sweep adds per case, on a local Dask cluster of 2 workers: tiny cases (a two-axle wagon,
20 steps on a 40 m beam of 20 modes), so that the time is the bookkeeping (submitting, scheduling,
loading the scenario on the worker, writing the case file, the summary). Measured for 50 and for 500
cases in the same run, from the first submission to the summary written (the cluster's start-up is
timed apart): a constant cost per case shows as the same figure. Usage:

    python benchmarks/sweep_overhead.py [--cases 50 500]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from runtime.studies import sweep

SCENARIO = """
[train]
vehicles = ["two_axle_wagon"]
speed_kmh = 100.0
start = 20.0
[track]
model = "beam"
length = 40.0
bending_stiffness = 1.33e7
mass_per_length = 1500.0
foundation_stiffness = 9.4e7
damping_ratio = 0.05
modes = 20
[solver]
dt = 5e-4
duration = 0.01
[output]
window = [0.0, 40.0]
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, nargs="+", default=[50, 500])
    measure(parser.parse_args().cases)


def measure(counts: list[int]) -> dict:
    """{"startup": s, n: s a case beyond the start-up}, printed."""
    out = {}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "tiny.toml"
        path.write_text(SCENARIO)
        start = time.perf_counter()
        sweep.sweep(path, ["train.speed_kmh=100"], Path(folder) / "warm", workers=2, progress=False)
        out["startup"] = startup = time.perf_counter() - start
        print(f"a sweep of one case (the cluster's start-up, mostly): {startup:.1f} s")
        for n in counts:
            speeds = ",".join(f"{100 + 0.01 * i:.2f}" for i in range(n))
            start = time.perf_counter()
            sweep.sweep(path, [f"train.speed_kmh={speeds}"], Path(folder) / f"sweep{n}", workers=2, progress=False)
            wall = time.perf_counter() - start
            out[n] = (wall - startup) / n
            print(f"{n:5d} cases: {wall:6.1f} s in all, {1e3 * out[n]:6.1f} ms a case beyond the start-up "
                  "(2 workers)")
    return out

if __name__ == "__main__":
    main()
