"""Peak memory of long runs streamed to disk, through the API and through the command (which adds the
summary and the plots). Reference scenario (examples/reference_train.toml, dt = 1e-4 s), every
``--every``-th step kept, at two lengths, so that memory that grows with the run shows as a slope.
Each run is a child process; its peak resident set size is read with getrusage. Target: bounded
(under 2 GiB, and nearly the same at both lengths). Usage:

    python benchmarks/simulate_memory.py [--steps N] [--every N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from peak import peak_bytes  # noqa: E402

REFERENCE = Path(__file__).parent.parent / "examples" / "reference_train.toml"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, steps, every, folder = args.child
        print(json.dumps(run(kind, int(steps), int(every), folder)))
        return
    print(f"reference train, every {args.every}th step kept; peak resident memory of a child process per run")
    for kind in ("api", "command"):
        for steps in (args.steps // 4, args.steps):
            with tempfile.TemporaryDirectory() as folder:
                line = subprocess.run([sys.executable, __file__, "--child", kind, str(steps), str(args.every), folder],
                                      capture_output=True, text=True, check=True).stdout.splitlines()[-1]
            r = json.loads(line)
            print(f"  {kind:8s} {r['steps']:>9d} steps ({r['simulated']:g} s): wall {r['wall']:6.1f} s, real-time "
                  f"factor {r['simulated'] / r['wall']:5.2f}, file {r['file'] / 2**20:6.0f} MiB, "
                  f"peak memory {r['peak'] / 2**30:.2f} GiB")


def run(kind: str, steps: int, every: int, folder: str) -> dict:
    from runtime import scenario
    from runtime.cli import main as command
    from runtime.simulation import simulate

    base = scenario.load(REFERENCE)
    length = 300.0 + base.speed * steps * base.dt  # the train stays on the section
    text = REFERENCE.read_text().replace("length = 300.0", f"length = {length}").replace(
        "duration = 0.5", f"duration = {steps * base.dt}").replace("probes = [150.0]", f"probes = [150.0]\nevery = {every}")
    path, out = Path(folder) / "long.toml", Path(folder) / "long.nc"
    path.write_text(text)
    start = time.perf_counter()
    if kind == "api":
        simulate(path, out=out).close()
    else:
        command(["simulate", str(path), "--out", str(out), "--summary", str(Path(folder) / "s.json"),
                 "--plot", str(Path(folder) / "plots"), "--quiet"])
    wall = time.perf_counter() - start
    return {"steps": steps, "simulated": steps * base.dt, "wall": wall, "file": out.stat().st_size,
            "peak": peak_bytes()}


if __name__ == "__main__":
    main()
