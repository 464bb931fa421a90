"""Cost of a gradient against one simulation of the same scenario (same run), and the peak memory of a
reverse gradient over 10^5 steps. Targets (issue 16): at most 3 times one default simulation for 10
parameters and 3 outputs, reverse-mode memory under 1 GiB.

Scenario: examples/reference_train.toml (8 vehicles, 48 vehicle DOFs, 200 modes, 32 wheels, dt = 1e-4 s,
its defaults: full formulation, static correction, static start, interior window). Gradients with
respect to the 10 parameters of PARAMETERS (every kind: masses, suspension, an offset, the speed, track
keys) of the 3 outputs (carbody_acceleration_rms: 8 values, wheel_unloading_rate_rms: 32,
rail_deflection_rms: 1) together by the automatic choice (forward here: 10 directions against 41
entries), and of carbody_acceleration_rms alone by each sweep; the derivative data and the start
included, imports and Numba's compilation not (a short warm-up run first). Against runtime.simulate
with its default stepper (compiled), each the best of REPEATS interleaved runs. All with one BLAS thread (threadpoolctl). Memory: a child process
runs the reverse sweep over --memory-steps steps, the section lengthened to 1250 m so that the train
stays on it, and reports its peak resident set size (getrusage). With --pieces, the kernels of one forward
step with its 10 directions are timed alone as well (compiled loops of 300 calls, the best of 7, at the wheel
positions of step 200): what the directions' pseudo-loads share, the pseudo-loads, the right-hand side, the
products with the shapes, the solve and the signals' tangents. Usage:

    python benchmarks/sensitivity_cost.py [--steps N] [--memory-steps N] [--pieces]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import runtime
from runtime import scenario
from peak import peak_bytes  # noqa: E402

REFERENCE = Path(__file__).parent.parent / "examples" / "reference_train.toml"
OUTPUTS = ["carbody_acceleration_rms", "wheel_unloading_rate_rms", "rail_deflection_rms"]
REPEATS = 3
PARAMETERS = [
    "china_star_power_car.carbody.mass", "double_deck_coach.carbody.mass",
    "double_deck_coach.bogies[0].secondary.stiffness", "double_deck_coach.bogies[0].secondary.damping",
    "double_deck_coach.bogies[0].primary.stiffness", "double_deck_coach.bogies[0].offset", "train.speed_kmh",
    "track.bending_stiffness", "track.foundation_stiffness", "track.damping_ratio",
]


def timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def cost(steps: int) -> dict:
    """Seconds of one simulation and of the gradients ("3 auto", "1 forward", "1 reverse": outputs, mode),
    best of interleaved repeats, printed."""
    sc = scenario.load(scenario.load(REFERENCE).replaced({"solver.duration": steps * 1e-4}))
    print(f"reference train, {sc.steps} steps, {len(PARAMETERS)} parameters")
    with threadpool_limits(limits=1):
        warm = scenario.load(sc.replaced({"solver.duration": 10 * sc.dt}))  # imports and compilation, not timed
        runtime.simulate(warm)
        runtime.sensitivity(warm, wrt=PARAMETERS, of=OUTPUTS)
        runtime.sensitivity(warm, wrt=PARAMETERS, of=OUTPUTS[:1], mode="reverse")
        cases = [(tuple(OUTPUTS), "auto"), (tuple(OUTPUTS[:1]), "forward"), (tuple(OUTPUTS[:1]), "reverse")]
        best = {key: float("inf") for key in ["simulation", *cases]}
        for _ in range(REPEATS):  # interleaved, the best of each: the ratios measure the methods on a shared machine
            best["simulation"] = min(best["simulation"], timed(lambda: runtime.simulate(sc)))
            for outputs, mode in cases:
                seconds = timed(lambda: runtime.sensitivity(sc, wrt=PARAMETERS, of=list(outputs), mode=mode))
                best[outputs, mode] = min(best[outputs, mode], seconds)
    compiled = best["simulation"]
    print(f"simulation, default (compiled) stepper: {compiled:6.2f} s  ({compiled / sc.steps * 1e6:5.0f} us/step)")
    for outputs, mode in cases:
        seconds = best[outputs, mode]
        label = f"{len(outputs)} outputs" if len(outputs) > 1 else outputs[0]
        print(f"gradient of {label:24s} {mode:7s}: {seconds:6.2f} s  ({seconds / sc.steps * 1e6:5.0f} us/step)  "
              f"{seconds / compiled:5.2f} x one simulation (target <= 3)")
    return {"steps": sc.steps, "simulation": compiled, **{f"{len(o)} {m}": best[o, m] for o, m in cases}}


def pieces() -> dict:
    """Seconds a call of each kernel of a forward step with the 10 directions of PARAMETERS (the pseudo-loads: the
    state's kernel with them less that without them), printed."""
    import numpy as np
    from kernel_timing import best_per_call, looped

    from runtime.step import compiled, tangent
    from runtime.studies import sensitivities

    sc = scenario.load(scenario.load(REFERENCE).replaced({"solver.duration": 0.05}))
    params, outputs = sensitivities.resolve(sc, PARAMETERS, OUTPUTS[:1], "forward")
    sweeps = sensitivities.Sweeps(sc, params, outputs)
    (u, v, a), (du, dv, da), y0, _ = sweeps.initial()
    r, dr, ddr, r3, _, _ = sweeps._inputs(np.array([200]))
    veh, trk, st, wk, dirs = sweeps.vehicle, sweeps.track, sweeps.step, sweeps.work, sweeps.directions
    probes, carbody, nq = sweeps.probes, sweeps.carbody, sweeps.coupling.nq
    N, W, B = trk.Lam.size, veh.x0.size, len(params)
    t = 200 * sc.dt
    compiled._operator(st.V * t, veh, trk, st, wk, tangent._kept(dirs), *compiled.shapes_only(N, W))
    z, zd, zdd, P, prod, slopes = np.empty(W), np.empty(W), np.empty(W), np.empty(W), np.zeros((9, W)), np.zeros((W, W))
    loads, y, dY = np.empty((B, nq + 2 * W + N)), np.empty(len(y0)), np.empty((B, len(y0)))
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    f_q, w, b_A, b_d = np.zeros((B, nq)), np.zeros((B, W)), np.zeros((B, N)), np.zeros((B, W))
    q, A, d, dP, modal, at = (np.zeros((B, nq)), np.zeros((B, N)), np.zeros((B, W)), np.zeros((B, W)),
                              np.zeros((3, B, N)), np.zeros((6, B, W)))

    at_state, products, rhs, solve, signal_tangents = (looped(k) for k in (
        tangent._at_state, compiled._products, compiled._rhs, compiled._solve, tangent._signal_tangents))
    state = (veh, trk, st, wk, dirs, probes, carbody, t, u, v, a, nq, r[0], dr[0], ddr[0], r3[0], z, zd, zdd, P, prod,
             slopes)
    best = best_per_call({
        "shared": lambda n: at_state(n, *state, loads[:0], R_p, S_p, y),
        "with the pseudo-loads": lambda n: at_state(n, *state, loads, R_p, S_p, y),
        "products": lambda n: products(n, wk, trk, modal, b_A, st.e != 0.0, at),
        "right-hand side": lambda n: rhs(n, veh, st, du, dv, da, nq, at, f_q, w),
        "solve": lambda n: solve(n, veh, trk, st, wk, at, modal[2], f_q, w, b_d, q, A, d, dP),
        "signal tangents": lambda n: signal_tangents(n, veh, trk, st, wk, dirs, probes, carbody, t, u, du, da, nq, P,
                                                     dP, R_p, S_p, dY)}, 300)
    best["pseudo-loads"] = best.pop("with the pseudo-loads") - best["shared"]
    timings = ", ".join(f"{name} {seconds * 1e6:.1f} us" for name, seconds in best.items())
    print(f"forward step, {B} directions, kernels alone: {timings}")
    return best


def memory(steps: int) -> dict:
    """In a child process: the reverse sweep over ``steps`` steps; prints its peak RSS, returns the child's record."""
    run = subprocess.run([sys.executable, __file__, "--child", str(steps)], capture_output=True, text=True, check=True)
    child = json.loads(run.stdout.splitlines()[-1])
    print(f"reverse sweep over {child['steps']} steps (all its states would be {child['state_bytes'] / 2**20:.0f} MiB): "
          f"{child['seconds']:.0f} s, peak RSS {child['peak'] / 2**30:.2f} GiB "
          f"(before the sweep {child['before'] / 2**30:.2f} GiB; target < 1 GiB)")
    return child


def child(steps: int) -> None:
    data = scenario.load(REFERENCE).data | {"solver": {"dt": 1e-4, "duration": steps * 1e-4}}
    data["track"] = data["track"] | {"length": 1250.0}
    sc = scenario.from_dict(data, str(REFERENCE), REFERENCE.parent)
    before = peak_bytes()
    with threadpool_limits(limits=1):
        seconds = timed(lambda: runtime.sensitivity(sc, wrt=PARAMETERS, of=OUTPUTS[:1], mode="reverse"))
    n = 3 * (sum(len(m.DOFS) for m in sc.modules) + sc.track.modes)
    print(json.dumps({"steps": sc.steps, "seconds": seconds, "before": before, "state_bytes": (sc.steps + 1) * n * 8,
                      "peak": peak_bytes()}))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps of the cost comparison (default 2000)")
    parser.add_argument("--memory-steps", type=int, default=100_000, help="steps of the memory run (default 10^5)")
    parser.add_argument("--pieces", action="store_true", help="time the kernels of a forward step alone too")
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return
    cost(args.steps)
    if args.pieces:
        pieces()
    memory(args.memory_steps)


if __name__ == "__main__":
    main()
