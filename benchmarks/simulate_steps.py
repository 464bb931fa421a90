"""Per-step cost of the compiled structured step, against the naive dense baseline and between its
configurations, all in the same run.

Reference scenario (examples/reference_train.toml): 8 four-axle vehicles (48 vehicle DOFs, 32
wheels), 350 km/h, dt = 1e-4 s, the whole train on the section. ``--track beam`` (default): its beam
with 200 modes. ``--track fe``: the section of examples/embankment_soft_zone.toml (without its soft
zone) lengthened to 300 m, 200 modes (solved and cached on first use, which takes a few minutes).
``--track ballasted``: the compiled step on Zhai's ballasted track (examples/zhai_ballasted.toml, 300 m, 200
modes) against the FE track's, nothing else.

Printed: the dense baseline, the NumPy structured step and the compiled one in the default
configuration (full formulation, static correction), then the compiled step in each combination of
formulation and static correction, as a ratio to the paper's formulation without the correction (the
step of the earlier versions), and the compiled step with Hertz contact against the default
compatibility step. Each is the best of 7 interleaved repeats, one BLAS thread for all, so
the ratios measure the methods on this shared machine. Usage:

    python benchmarks/simulate_steps.py [--track beam|fe|ballasted] [--steps N]
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from runtime import scenario
from runtime.compiled import CompiledStepper
from runtime.coupling import DenseStepper, StructuredStepper
from runtime.simulation import build

EXAMPLES = Path(__file__).parent.parent / "examples"


def reference(track: str) -> scenario.Scenario:
    sc = scenario.load(EXAMPLES / "reference_train.toml")
    if track == "fe":
        fe = tomllib.loads((EXAMPLES / "embankment_soft_zone.toml").read_text())["track"]
        fe = {k: v for k, v in fe.items() if k != "zones"} | {"length": 300.0}
        sc = scenario.from_dict(sc.data | {"track": fe, "solver": sc.data["solver"] | {"dt": 1e-4}}, sc.source, sc.base_dir)
    if track == "ballasted":  # Zhai's track of examples/zhai_ballasted.toml, 300 m, 200 modes
        zhai = tomllib.loads((EXAMPLES / "zhai_ballasted.toml").read_text())["track"]
        zhai = {k: v for k, v in zhai.items() if k != "max_frequency"} | {"length": 300.0, "modes": 200}
        sc = scenario.from_dict(sc.data | {"track": zhai}, sc.source, sc.base_dir)
    return sc


def ballasted_against_fe(steps: int) -> dict:
    """The compiled default step on the ballasted track against the FE track, the same train and 200 modes each:
    seconds per step of each, printed."""
    with threadpool_limits(limits=1):
        cost = timed({track: prepared(CompiledStepper, reference(track)) for track in ("fe", "ballasted")}, steps)
    for track, t in cost.items():
        print(f"  {track:9s} track, 200 modes: {t * 1e6:7.1f} us/step")
    print(f"  the ballasted track's step costs {cost['ballasted'] / cost['fe']:.2f} x the FE track's")
    return cost


def timed(steppers: dict, steps: int, repeats: int = 7) -> dict:
    """Best seconds per step of each (stepper, u, v, a), interleaved over ``repeats`` rounds."""
    best = {key: np.inf for key in steppers}
    for _ in range(repeats):
        for key, (stepper, u, v, a) in steppers.items():
            start = time.perf_counter()
            stepper.advance(0, steps, u, v, a, steps)
            best[key] = min(best[key], time.perf_counter() - start)
    return {key: t / steps for key, t in best.items()}


def prepared(stepper_class, sc):
    coupling, newmark = build(sc)
    stepper = stepper_class(coupling, newmark)
    u, v, a = coupling.initial_state(sc.initial)
    stepper.advance(0, 2, u, v, a, 1)  # compile or warm up
    return stepper, u, v, a


def measure(track: str, steps: int) -> dict:
    """Seconds per step of the dense baseline, the NumPy and the compiled structured steps (default
    configuration), of the compiled step in each (formulation, static correction) and with Hertz contact; and
    the compiled step's largest relative difference from the baseline after ``steps`` steps."""
    sc = reference(track)
    coupling, _ = build(sc)
    with threadpool_limits(limits=1):
        methods = timed({name: prepared(cls, sc) for name, cls in (("dense baseline", DenseStepper),
                                                                   ("structured NumPy", StructuredStepper))},
                        steps, repeats=3)
        configurations = {(f, c): prepared(CompiledStepper, sc.replaced({"solver.formulation": f,
                                                                         "track.static_correction": c}))
                          for f in ("paper", "full") for c in (False, True)}
        configurations["hertz"] = prepared(CompiledStepper, sc.replaced({"contact.model": "hertz"}))
        compiled = timed(configurations, 10 * steps)
        hertz = compiled.pop("hertz")
        finals = {}
        for name, cls in (("dense baseline", DenseStepper), ("compiled", CompiledStepper)):
            stepper, u, v, a = prepared(cls, sc)
            finals[name] = stepper.advance(0, steps, u, v, a, steps)[0]
    methods["compiled"] = compiled[("full", True)]
    scale = np.abs(finals["dense baseline"]).max()
    return {"dt": sc.dt, "vehicles": len(sc.modules), "nq": coupling.nq, "modes": coupling.N, "wheels": coupling.W,
            "methods": methods, "compiled": compiled, "hertz": hertz,
            "difference": float(np.abs(finals["compiled"] - finals["dense baseline"]).max() / scale)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", choices=("beam", "fe", "ballasted"), default="beam",
                        help="ballasted: its compiled step against the FE track's, nothing else")
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    if args.track == "ballasted":
        print("reference train, compiled default step (full formulation, static correction), one BLAS thread:")
        ballasted_against_fe(10 * args.steps)
        return
    r = measure(args.track, args.steps)
    print(f"reference train on the {args.track} track: {r['vehicles']} vehicles, {r['nq']} vehicle DOFs, "
          f"{r['modes']} modes, {r['wheels']} wheels, dt = {r['dt']} s, one BLAS thread")
    methods, compiled, hertz = r["methods"], r["compiled"], r["hertz"]
    print("default configuration (full formulation, static correction):")
    for name, t in methods.items():
        print(f"  {name:18s} {t * 1e6:9.1f} us/step  speed-up {methods['dense baseline'] / t:7.1f}x  "
              f"real-time factor {r['dt'] / t:6.2f}")
    print(f"  compiled against the baseline after {args.steps} steps: max relative difference {r['difference']:.1e}")
    base = compiled[("paper", False)]
    print("compiled step by configuration:")
    for (formulation, correction), t in compiled.items():
        print(f"  formulation {formulation:5s} static correction {'on ' if correction else 'off'}  {t * 1e6:7.1f} us/step"
              f"  {t / base:4.2f} x paper without the correction")
    for formulation in ("paper", "full"):
        ratio = compiled[(formulation, True)] / compiled[(formulation, False)]
        print(f"  the correction costs {ratio:.2f} x the step without it ({formulation} formulation)")
    print(f"Hertz contact, static correction on: {hertz * 1e6:7.1f} us/step, {hertz / compiled[('full', True)]:.2f} x "
          "the default compatibility step")


if __name__ == "__main__":
    main()
