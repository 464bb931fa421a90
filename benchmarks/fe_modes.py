"""The FE track's eigen-solve at the issue's size: a 100 m long, 10 m deep section with 0.25 m
elements, 200 modes. Prints the wall time of each stage, the peak memory of the process, and
the time of a second construction read from the mode cache, and of the rail flexibility that
the mode-acceleration correction needs.

Target: under 60 s and under 4 GiB peak. The cache goes to a temporary folder, removed at the
end (so the solve really runs), unless VTSGEN_CACHE is set. Usage:

    python benchmarks/fe_modes.py [--modes N] [--element-size H]
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from peak import peak_bytes  # noqa: E402

LAYERS = [  # textbook ranges of parameters.md, "Typical soil layers for an embankment"
    {"name": "ballast", "thickness": 0.35, "youngs_modulus": 1.5e8, "poisson_ratio": 0.27, "density": 1800.0},
    {"name": "subgrade_bed", "thickness": 0.65, "youngs_modulus": 1.2e8, "poisson_ratio": 0.28, "density": 1950.0},
    {"name": "embankment", "thickness": 3.0, "youngs_modulus": 6.0e7, "poisson_ratio": 0.3, "density": 1900.0},
    {"name": "foundation", "thickness": 6.0, "youngs_modulus": 3.0e7, "poisson_ratio": 0.33, "density": 1800.0},
]


def track_table(modes: int, element_size: float) -> dict:
    return {"model": "fe", "length": 100.0, "element_size": element_size, "width": 3.0, "modes": modes,
            "damping_ratio": 0.05, "ends": "rollers",
            "rail": {"bending_stiffness": 1.33e7, "mass_per_length": 121.3},
            "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
            "layers": LAYERS, "zones": [{"layer": "subgrade_bed", "start": 40.0, "end": 48.0, "youngs_modulus": 3.0e7}]}


def peak_rss_gib() -> float:
    return peak_bytes() / 2**30


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", type=int, default=200)
    parser.add_argument("--element-size", type=float, default=0.25)
    args = parser.parse_args()
    if os.environ.get("VTSGEN_CACHE"):
        run(args)
        return
    with tempfile.TemporaryDirectory(prefix="vtsgen-bench-") as cache:
        os.environ["VTSGEN_CACHE"] = cache
        run(args)


def run(args) -> None:
    from modelgen.errors import Collector
    from runtime.tracks import fe

    def build():
        c = Collector("benchmark")
        track = fe.from_table(track_table(args.modes, args.element_size), c)
        c.raise_if_any()
        return track

    t0 = time.perf_counter()
    track = build()
    g = track.grid
    k, _ = track.free_matrices
    t1 = time.perf_counter()
    track.factor
    t2 = time.perf_counter()
    omega = track.omega
    t3 = time.perf_counter()
    peak = peak_rss_gib()
    again = build()
    again.omega
    t4 = time.perf_counter()
    track.residual([50.0], [50.0])
    t5 = time.perf_counter()
    print(f"FE section 100 m x {g.depth[-1]:g} m, {len(g.x) - 1} x {len(g.depth) - 1} elements, "
          f"{k.shape[0]} free DOFs, {k.nnz} non-zeros in K, {len(omega)} modes up to {omega[-1] / (2 * math.pi):.1f} Hz")
    print(f"  check + mesh + assembly   {t1 - t0:7.2f} s")
    print(f"  sparse LU of K            {t2 - t1:7.2f} s")
    print(f"  eigsh (shift-invert)      {t3 - t2:7.2f} s")
    print(f"  total                     {t3 - t0:7.2f} s   (target < 60 s)")
    print(f"  peak memory (max RSS)     {peak:7.2f} GiB (target < 4 GiB)")
    print(f"  second construction       {t4 - t3:7.2f} s   (mode cache, no eigen-solve)")
    print(f"  rail flexibility          {t5 - t4:7.2f} s   (for the mode-acceleration correction, once, then cached)")
    print(f"  peak memory at the end    {peak_rss_gib():7.2f} GiB")


if __name__ == "__main__":
    main()
