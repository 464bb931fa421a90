"""The cost of runs of any length on a following track (docs/following.md): the reference train
(examples/reference_train.toml: 8 four-axle vehicles, 350 km/h, dt = 1e-4 s) over 1, 5 and 20 km of German
low-interference random profile on the endless beam, and a shorter train over an FE line with two zones.
Each run is a child process streaming its records to a temporary file (every ``--every``-th step kept);
printed: wall time, cost per km, real-time factor, the number of segments and crossings, and the peak
resident memory, which must not grow with the distance. Targets: the cost per km of the longer runs within
10 % of the 1 km run's, memory bounded. Usage:

    python benchmarks/following_cost.py [--km 1 5 20] [--fe-km 5] [--every 10]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from peak import peak_bytes  # noqa: E402

ROOT = Path(__file__).parent.parent
BEAM = {"model": "beam", "extent": "following", "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
        "foundation_stiffness": 9.4e7, "damping_ratio": 0.05}
FE = {"model": "fe", "extent": "following", "element_size": 0.6, "width": 3.0, "max_frequency": 60.0,
      "damping_ratio": 0.05, "ends": "rollers", "rail": {"bending_stiffness": 1.3248e7, "mass_per_length": 121.28},
      "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
      "layers": [{"name": "ballast", "thickness": 0.6, "youngs_modulus": 1.5e8, "poisson_ratio": 0.27, "density": 1800.0},
                 {"name": "bed", "thickness": 0.6, "youngs_modulus": 1.2e8, "poisson_ratio": 0.28, "density": 1950.0},
                 {"name": "fill", "thickness": 1.8, "youngs_modulus": 6.0e7, "poisson_ratio": 0.3, "density": 1900.0}]}


def scenario(track: str, km: float, every: int) -> dict:
    import tomllib

    reference = tomllib.loads((ROOT / "examples" / "reference_train.toml").read_text())
    train = dict(reference["train"], start=0.0)
    if track == "fe":  # a power car and a coach over a soft spot in the bed at 40 % of the line and a stiff one at 70 %
        train["vehicles"], train["speed_kmh"] = ["china_star_power_car", "double_deck_coach"], 300.0
        zones = [{"layer": "bed", "start": 400.0 * km, "end": 400.0 * km + 12.0, "youngs_modulus": 3.0e7},
                 {"layer": "fill", "start": 700.0 * km, "end": 700.0 * km + 30.0, "youngs_modulus": 3.0e8}]
        track_table, dt = dict(FE, zones=zones), 2e-4
    else:
        track_table, dt = BEAM, reference["solver"]["dt"]
    return {"train": train, "track": track_table,
            "irregularity": {"kind": "psd", "spectrum": "german_low", "seed": 1},
            "solver": {"dt": dt, "duration": 1000.0 * km / (train["speed_kmh"] / 3.6)},
            "output": {"every": every, "probes": [500.0 * km]}}


def child(track: str, km: float, every: int, folder: str) -> dict:
    from runtime import scenario as scenario_module
    from runtime.simulation import segments, simulate

    sc = scenario_module.load(scenario(track, km, every))
    plan = segments(sc)
    if track == "fe":  # reduce every segment model first (cached on disk): the cost of the run is the stepping
        for segment in plan:
            segment.track.eigen, segment.track.rail_residual
    start = time.perf_counter()
    simulate(sc, out=Path(folder) / "run.nc").close()
    wall = time.perf_counter() - start
    return {"wall": wall, "simulated": sc.duration, "km": km, "segments": len(plan),
            "models": len({id(s.track) for s in plan}), "modes": len(sc.track.omega), "length": sc.following.length,
            "peak": peak_bytes(),
            "file": (Path(folder) / "run.nc").stat().st_size}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--km", type=float, nargs="+", default=[1.0, 5.0, 20.0])
    parser.add_argument("--fe-km", type=float, nargs="*", default=[1.0, 5.0])
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        track, km, every, folder = args.child
        print(json.dumps(child(track, float(km), int(every), folder)))
        return
    runs(args.km, args.fe_km, args.every)


def runs(km: list[float], fe_km: list[float], every: int = 10) -> list[dict]:
    """Each run in a child process (its peak memory its own), printed; the records of the children."""
    cache = tempfile.TemporaryDirectory()  # the FE segments' modes: solved in this benchmark, not the user's
    env = os.environ | {"VTSGEN_CACHE": os.environ.get("VTSGEN_CACHE", cache.name)}
    records = []
    for track, distances in (("beam", km), ("fe", fe_km)):
        first = None
        for distance in distances:
            with tempfile.TemporaryDirectory() as folder:
                run = subprocess.run([sys.executable, __file__, "--child", track, str(distance), str(every), folder],
                                     capture_output=True, text=True, env=env)
            if run.returncode:
                sys.exit(run.stderr)
            r = json.loads(run.stdout.splitlines()[-1]) | {"track": track}
            records.append(r)
            per_km = r["wall"] / r["km"]
            first = first or per_km
            print(f"{track:4s} {distance:5g} km: segment {r['length']:.0f} m, {r['modes']} modes, {r['segments']} "
                  f"segments ({r['models']} models); wall {r['wall']:7.1f} s, {per_km:6.1f} s/km ({per_km / first:.2f} "
                  f"of the first), real-time factor {r['simulated'] / r['wall']:.2f}; file {r['file'] / 2**20:.0f} MiB, "
                  f"peak memory {r['peak'] / 2**30:.2f} GiB", flush=True)
    return records

if __name__ == "__main__":
    main()
