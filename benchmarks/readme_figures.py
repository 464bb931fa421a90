"""Every figure of the README's performance and cost statements, measured together in one run and printed as
the README writes them, so that they cannot disagree with each other: the steppers and configurations (beam
and FE), Hertz contact, the ballasted track's step, the step's kernels alone, the sensitivities' cost and
memory, runs on a following track, a sweep's cost per case, a newcomer's first run, and the test command's
time. Each part is one of the benchmarks beside this file (their own usage prints more). About 30 minutes on
a 2-core machine. Usage:

    python benchmarks/readme_figures.py [--only steps step_pieces sensitivity following sweep first_run tests]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
PARTS = ("steps", "step_pieces", "sensitivity", "following", "sweep", "first_run", "tests")


def us(seconds: float) -> str:
    return f"{seconds * 1e6:.1f} us"


def steps() -> list[str]:
    import simulate_steps

    beam, fe = simulate_steps.measure("beam", 400), simulate_steps.measure("fe", 400)
    m, dt = beam["methods"], beam["dt"]
    names = {"dense baseline": "naive dense baseline (assemble and solve everything)",
             "structured NumPy": "structured, NumPy (`StructuredStepper`)", "compiled": "structured, compiled (default)"}
    lines = ["| stepper | us per step | speed-up | real-time factor |", "|---|---|---|---|"]
    lines += [f"| {names[k]} | {t * 1e6:.1f} | {m['dense baseline'] / t:.1f} | {dt / t:.2f} |" for k, t in m.items()]
    lines += ["", "| formulation, static correction | beam track, 200 modes | FE track (300 m, 200 modes) |", "|---|---|---|"]
    for key in beam["compiled"]:
        cells = [f"{us(r['compiled'][key])} ({r['compiled'][key] / r['compiled'][('paper', False)]:.2f})" for r in (beam, fe)]
        lines.append(f"| {key[0]}, {'on' if key[1] else 'off'}{' (default)' if key == ('full', True) else ''} | "
                     + " | ".join(cells) + " |")
    default = {name: r["compiled"][("full", True)] for name, r in (("beam", beam), ("fe", fe))}
    lines += ["", f"Hertz contact (static correction on): {us(beam['hertz'])} on the beam track, "
              f"{beam['hertz'] / default['beam']:.2f} x the default compatibility step; {us(fe['hertz'])} on the FE "
              f"track, {fe['hertz'] / default['fe']:.2f} x.",
              f"FE track: dense baseline {us(fe['methods']['dense baseline'])}, NumPy structured "
              f"{us(fe['methods']['structured NumPy'])}, compiled {us(fe['methods']['compiled'])} "
              f"({fe['methods']['dense baseline'] / fe['methods']['compiled']:.0f} x the baseline).",
              f"The static correction costs {beam['compiled'][('paper', True)] / beam['compiled'][('paper', False)]:.2f}"
              f"-{beam['compiled'][('full', True)] / beam['compiled'][('full', False)]:.2f} x the step without it (beam; "
              f"FE {fe['compiled'][('paper', True)] / fe['compiled'][('paper', False)]:.2f}-"
              f"{fe['compiled'][('full', True)] / fe['compiled'][('full', False)]:.2f}).",
              f"Compiled against the dense baseline after 400 steps: {beam['difference']:.1e} (beam), "
              f"{fe['difference']:.1e} (FE) relative."]
    count = beam["count"]
    total = sum(count["flops"].values())
    lines += ["", f"Work of the default step on the beam: {total / 1e3:.0f} kflop and {count['bytes'] / 2**10:.0f} KiB over "
              f"the (W, N) arrays; achieved {total / m['compiled'] / 1e9:.1f} GFlop/s.", "",
              "| term | kflop |", "|---|---|"] + [f"| {term} | {f / 1e3:.1f} |" for term, f in count["flops"].items()]
    ballasted = simulate_steps.ballasted_against_fe(4000)
    lines.append(f"Ballasted track's step: {us(ballasted['ballasted'])} against {us(ballasted['fe'])} for the FE "
                 f"track ({ballasted['ballasted'] / ballasted['fe']:.2f} x).")
    grown = simulate_steps.scaling(4000)
    modes, wheels = grown["modes"], grown["wheels"]
    lines += ["", "| modes N (32 wheels) | " + " | ".join(str(n) for n in modes) + " |", "|---" * (len(modes) + 1) + "|",
              "| us per step | " + " | ".join(f"{t * 1e6:.1f}" for t in modes.values()) + " |",
              "| per mode, relative to 100 modes | " + " | ".join(f"{t / n / (modes[100] / 100):.2f}"
                                                            for n, t in modes.items()) + " |",
              "", "| wheels W (200 modes) | " + " | ".join(str(w) for w in wheels) + " |", "|---" * (len(wheels) + 1) + "|",
              "| us per step | " + " | ".join(f"{t * 1e6:.1f}" for t in wheels.values()) + " |",
              "| per (W N + W^2), relative to 8 wheels | " + " | ".join(
                  f"{t / (w * 200 + w * w) / (wheels[8] / (8 * 200 + 64)):.2f}" for w, t in wheels.items()) + " |"]
    return lines


def step_pieces() -> list[str]:
    import simulate_steps

    tracks = ("beam", "fe", "ballasted")
    cost = {track: simulate_steps.pieces(track) for track in tracks}
    lines = ["| kernel (us a call) | beam, 200 modes | FE track (300 m, 200 modes) | ballasted track (300 m, 200 modes) |",
             "|---|---|---|---|"]
    for name in cost["beam"]:
        lines.append(f"| {name} | " + " | ".join(f"{cost[t][name] * 1e6:.1f}" for t in tracks) + " |")
    return lines


def sensitivity() -> list[str]:
    import sensitivity_cost

    r = sensitivity_cost.cost(2000)
    n, base = r["steps"], r["simulation"]
    labels = {"3 auto": "3 outputs (8 + 32 + 1 entries), `auto` (forward)",
              "1 forward": "`carbody_acceleration_rms` (8 entries), forward", "1 reverse": "`carbody_acceleration_rms`, reverse"}
    lines = ["| gradient (10 parameters of every kind) | time per step | against one simulation |", "|---|---|---|"]
    lines += [f"| {label} | {r[key] / n * 1e6:.0f} us | {r[key] / base:.1f} x |" for key, label in labels.items()]
    kernels = sensitivity_cost.pieces()
    memory = sensitivity_cost.memory(100_000)
    lines += ["", f"The simulation {base / n * 1e6:.0f} us a step. A forward step's kernels alone, for its 10 directions: "
              + ", ".join(f"{name} {seconds * 1e6:.0f} us" for name, seconds in kernels.items()) + ". "
              f"The reverse sweep over {memory['steps']} steps peaks at {memory['peak'] / 2**30:.2f} GiB resident (all its "
              f"states would be {memory['state_bytes'] / 2**20:.0f} MiB)."]
    return lines


def following() -> list[str]:
    import following_cost

    lines = ["| run | segment | s per km | real-time factor | peak memory |", "|---|---|---|---|---|"]
    for r in following_cost.runs([1.0, 5.0, 20.0], [1.0, 5.0]):
        what = ("reference train, endless beam" if r["track"] == "beam" else
                "power car and coach at 300 km/h, FE line with two zones") + f", {r['km']:g} km"
        segment = f"{r['length']:.0f} m, {r['modes']} modes, {r['segments']} segments ({r['models']} models)"
        lines.append(f"| {what} | {segment} | {r['wall'] / r['km']:.1f} | {r['simulated'] / r['wall']:.2f} | "
                     f"{r['peak'] / 2**30:.2f} GiB |")
    return lines


def sweep() -> list[str]:
    import sweep_overhead

    r = sweep_overhead.measure([50, 500])
    return [f"Sweep: {1e3 * r[50]:.0f} ms a case beyond the cluster's start-up ({r['startup']:.1f} s) for 50 tiny cases, "
            f"{1e3 * r[500]:.0f} ms for 500, on 2 local workers."]


def first_run() -> list[str]:
    import first_run as first

    return ["First run of the README's main job after a fresh install, empty caches, 5 times: "
            + first.describe(first.measure(5)) + "."]


def tests() -> list[str]:
    """The README's test command in this checkout, with a temporary vtsgen cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"VTSGEN_CACHE": cache}
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "runtime.cli", "generate", "--check"], cwd=ROOT, env=env, check=True,
                       capture_output=True)
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2"], cwd=ROOT, env=env, capture_output=True,
                              text=True)
        wall = time.perf_counter() - start
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-300:]
    return [f"The test command (vtsgen generate --check && python -m pytest -q -n 2): {wall / 60:.1f} min ({summary})."]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS))
    args = parser.parse_args()
    for part in args.only:
        lines = globals()[part]()
        print(f"\n== {part}\n" + "\n".join(lines), flush=True)


if __name__ == "__main__":
    main()
