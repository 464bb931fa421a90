"""vtsgen optimize against a grid of the same box: the coach of the README's main job (examples/line_beam.toml),
its secondary stiffness and damping within 0.5 to 2 times their values, minimising its car-body acceleration's
rms with the unloading rate's p-norm (the stand-in for the peak) of one of the coach's wheels held at a bound
that is active.

The constraint: the optimum without it is found first; the coach's wheel whose p-norm it raises most from the
start (the wheel that the objective's optimum trades away) is bounded half-way between its start and that
optimum, so that the start is feasible and the constraint binds. Every design is assessed over the start's
window (runtime.studies.design.scenario_at). The grid: 15 x 15 points of the box (each a sensitivity run's values, the same numbers the optimiser
sees), its best feasible point. Checked: the optimum within one grid cell of that point, and the constraint
met at the optimum's own run; printed with the number of runs of each. ``--duration`` shortens the run (the
whole main job by default: 225 runs of it take about half an hour on two cores). Usage:

    python benchmarks/optimize_against_grid.py [--duration S] [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
NAMES = ["double_deck_coach.bogies[0].secondary.stiffness", "double_deck_coach.bogies[0].secondary.damping"]
OBJECTIVE = "carbody_acceleration_rms:1"
POINTS = 15


def load(duration):
    from runtime import scenario

    sc = scenario.load(ROOT / "examples" / "line_beam.toml")
    return sc.replaced({"solver.duration": duration}) if duration else sc


def evaluate(args):
    """(objective, constraint) at one point of the grid, in a worker."""
    duration, wheel, point = args
    from runtime.studies.design import Model

    model = Model(load(duration), NAMES, ["carbody_acceleration_rms", "wheel_unloading_rate_pnorm"])
    values, _ = model.at(np.asarray(point))
    return float(values[0][1]), float(values[1][wheel])


def main():
    from runtime.studies import optimize

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="s of the run (default: the main job's)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    sc = load(args.duration)
    from runtime.studies.design import Model

    nominal = Model(sc, NAMES, ["carbody_acceleration_rms"]).nominal
    box = [f"{n}={0.5 * v:g}:{2.0 * v:g}" for n, v in zip(NAMES, nominal)]
    free = optimize.optimize(sc, optimize.parse(sc, box, OBJECTIVE, []))
    wheels = Model(sc, NAMES, ["wheel_unloading_rate_pnorm"])
    start = wheels.at(nominal)[0][0]
    at_free = wheels.at(np.array([free["optimum"][n] for n in NAMES]))[0][0]
    coach = [w for w, name in enumerate(sc.train.wheels) if name.startswith("1:")]  # the coach's wheels
    wheel = max(coach, key=lambda w: at_free[w] / start[w])
    if at_free[wheel] <= start[wheel]:
        raise SystemExit("the optimum without a constraint lowers every coach wheel's unloading p-norm: no bound on "
                         "them binds with the start feasible (try another --duration)")
    constraint = f"wheel_unloading_rate_pnorm:{wheel}"
    start_value, free_value = start[wheel], at_free[wheel]
    bound = free_value - 0.5 * (free_value - start_value)
    started = time.perf_counter()
    result = optimize.optimize(sc, optimize.parse(sc, box, OBJECTIVE, [f"{constraint}<={bound:.12g}"]))
    optimiser_seconds = time.perf_counter() - started
    low, high = 0.5 * nominal, 2.0 * nominal
    axes = [np.linspace(lo, hi, POINTS) for lo, hi in zip(low, high)]
    grid = list(itertools.product(*axes))
    started = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        values = list(pool.map(evaluate, [(args.duration, wheel, p) for p in grid]))
    grid_seconds = time.perf_counter() - started
    feasible = [(obj, p) for (obj, con), p in zip(values, grid) if con <= bound]
    best_value, best_point = min(feasible)
    optimum = np.array([result["optimum"][n] for n in NAMES])
    cells = np.abs(optimum - np.array(best_point)) / ((high - low) / (POINTS - 1))
    own = Model(sc, NAMES, ["wheel_unloading_rate_pnorm"]).at(optimum)[0][0][wheel]
    print(f"main job{'' if not args.duration else f', first {args.duration:g} s'}: bound {bound:.6g} on {constraint} "
          f"(start {start_value:.6g}, optimum without it {free_value:.6g})")
    print(f"optimiser: {result['status']}, {result['simulations']} runs, {optimiser_seconds:.0f} s; objective "
          f"{result['objective']['optimum']:.6g} at " + ", ".join(f"{v:.6g}" for v in optimum) + " ("
          + ", ".join(f"{v / n:.3g}" for v, n in zip(optimum, nominal)) + f" times the start); constraint at its own run {own:.6g} "
          f"({'met' if own <= bound * (1 + 1e-6) else 'NOT met'}), "
          f"{'active' if result['constraints'][0]['active'] else 'inactive'}")
    print(f"grid {POINTS} x {POINTS}: {len(grid)} runs, {grid_seconds:.0f} s on {args.workers} workers; best feasible "
          f"{best_value:.6g} at " + ", ".join(f"{v:.6g}" for v in best_point) + " ("
          + ", ".join(f"{v / n:.3g}" for v, n in zip(best_point, nominal)) + " times the start)")
    print(f"optimum - best grid point: {cells[0]:.2f} and {cells[1]:.2f} grid cells "
          f"({'within one cell' if np.all(cells <= 1.0) else 'NOT within one cell'})")


if __name__ == "__main__":
    main()
