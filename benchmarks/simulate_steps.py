"""Per-step cost of the compiled structured step, against the naive dense baseline and between its
configurations, all in the same run.

Reference scenario (examples/reference_train.toml): 8 four-axle vehicles (48 vehicle DOFs, 32
wheels), 350 km/h, dt = 1e-4 s, the whole train on the section. ``--track beam`` (default): its beam
with 200 modes. ``--track fe``: the section of examples/embankment_soft_zone.toml (without its soft
zone) lengthened to 300 m, 200 modes (solved and cached on first use, which takes a few minutes).
``--track ballasted``: the compiled step on Zhai's ballasted track (examples/zhai_ballasted.toml, 300 m, 200
modes) against the FE track's, nothing else. ``--scaling``: the compiled default step on the beam against the
number of modes (100 to 800, the reference train) and of wheels (8 to 64: 2 to 16 coaches, 200 modes), each
with its cost per mode or per W N + W^2 relative to the smallest, nothing else. ``--against REV``: the compiled
default step of this tree against that of the commit REV (a git worktree), on the beam, the FE and the ballasted
track, alone and with every step recorded, in child processes taking turns, nothing else. ``--pieces``: the
kernels of the compiled default step on ``--track``, each timed alone, nothing else.

Printed: the dense baseline, the NumPy structured step and the compiled one in the default
configuration (full formulation, static correction), then the compiled step in each combination of
formulation and static correction, as a ratio to the paper's formulation without the correction (the
step of the earlier versions), and the compiled step with Hertz contact against the default
compatibility step. Each is the best of 7 interleaved repeats, one BLAS thread for all, so
the ratios measure the methods on this shared machine. Usage:

    python benchmarks/simulate_steps.py [--track beam|fe|ballasted] [--scaling] [--against REV] [--pieces] [--steps N]
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path

import numba
import numpy as np
from threadpoolctl import threadpool_limits

from runtime import scenario
from runtime.simulation import build
from runtime.step import compiled
from runtime.step.compiled import CompiledStepper
from runtime.step.coupling import DenseStepper, StructuredStepper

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


def step_count(coupling) -> dict:
    """The work of one default step on the beam (full formulation, static correction) by term, counted from
    runtime/step/compiled.py's loops: flops (a multiply-add is 2) and the bytes moved over the (W, N) arrays of the
    shapes (each pass reads or writes N W doubles); the beam's tables read once for each distinct sum of the
    wheels' positions (S of them); the vehicle terms by its blocks (car k: n_k DOFs, w_k wheels)."""
    N, W = coupling.N, coupling.W
    dofs, wheels = np.diff(compiled._offsets(coupling.train.dofs)), np.diff(compiled._offsets(coupling.train.wheels))
    i, j = np.triu_indices(W)
    sums = np.unique(coupling.train.x0[i] + coupling.train.x0[j]).size
    n2, nw, w2 = int((dofs**2).sum()), int((dofs * wheels).sum()), int((wheels**2).sum())
    flops = {"shapes Phi, Phi' (angle sums; the step's rows of k_n cos, k_n sin, -k_n^2)": 6 * N * W + 12 * N,
             f"residual R (cubic Hermite at the {sums} distinct sums)": 20 * sums + W * W,
             f"Gram matrices G0, G1, G2 (Horner at the {sums} distinct sums)": 33 * sums + 3 * W * W,
             "W x W system (X G0, X2 G1, Xd R by blocks, one pass)": 2 * 3 * w2 * W + 2 * W * W,
             "LU of the W x W system (whole rows)": W * W * (W - 1),
             "products with the shapes (6 in the shapes' loops), Lambda^-1 Phi P": 7 * 2 * N * W + 2 * N,
             "LU solve, G0^T P, G1^T P": 6 * W * W,
             "vehicle blocks (M, C, S^-1; Cc, Gq, Z..; X..), Newmark": 2 * (3 * n2 + 6 * nw + 3 * w2) + 10 * (coupling.nq + N)}
    passes = {"sines and cosines of the wheels read": 2, "Phi written": 1, "Phi read for Lambda^-1 Phi P": 1}
    return {"flops": flops, "bytes": 8 * N * W * sum(passes.values()), "passes": passes}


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
            "count": step_count(coupling), "methods": methods, "compiled": compiled, "hertz": hertz,
            "difference": float(np.abs(finals["compiled"] - finals["dense baseline"]).max() / scale)}


def scaling(steps: int) -> dict:
    """Seconds per compiled default step on the beam against the modes N (the reference train, dt = 5e-5 s so
    that 800 modes are resolved) and against the wheels W (coaches on a section twice the train's length, 200
    modes), printed with the cost per N and per (W N + W^2), each relative to the first row."""
    sc = reference("beam")
    modes = {N: sc.replaced({"track.modes": N, "solver.dt": 5e-5}) for N in (100, 200, 400, 800)}
    wheels = {}
    for coaches in (2, 4, 8, 16):
        length = max(300.0, 60.0 * coaches)
        wheels[4 * coaches] = scenario.from_dict(sc.data | {
            "train": sc.data["train"] | {"vehicles": ["double_deck_coach"] * coaches, "start": length - 40.0},
            "track": sc.data["track"] | {"length": length}}, sc.source, sc.base_dir)
    with threadpool_limits(limits=1):
        by_modes = timed({N: prepared(CompiledStepper, s) for N, s in modes.items()}, steps)
        by_wheels = timed({W: prepared(CompiledStepper, s) for W, s in wheels.items()}, steps)
    print("compiled default step against the number of modes (reference train, 32 wheels):")
    first = by_modes[100] / 100
    for N, cost in by_modes.items():
        print(f"  {N:4d} modes  {cost * 1e6:7.1f} us/step  per mode {cost / N / first:5.2f} x that of 100 modes")
    print("compiled default step against the number of wheels (coaches, 200 modes):")
    first = by_wheels[8] / (8 * 200 + 64)
    for W, cost in by_wheels.items():
        print(f"  {W:3d} wheels  {cost * 1e6:7.1f} us/step  per (W N + W^2) {cost / (W * 200 + W * W) / first:5.2f} x "
              "that of 8 wheels")
    return {"modes": by_modes, "wheels": by_wheels}


# A child's measurement, run in either tree: only the interfaces both have (this file's reference() inlined).
CHILD = """
import json, sys, time, tomllib
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from threadpoolctl import threadpool_limits
from runtime import scenario
from runtime.simulation import build
from runtime.step import compiled
from runtime.step.compiled import CompiledStepper
examples, steps = Path(sys.argv[1]) / "examples", int(sys.argv[2])
sc = scenario.load(examples / "reference_train.toml")
fe = tomllib.loads((examples / "embankment_soft_zone.toml").read_text())["track"]
fe = {k: v for k, v in fe.items() if k != "zones"} | {"length": 300.0}
zhai = tomllib.loads((examples / "zhai_ballasted.toml").read_text())["track"]
zhai = {k: v for k, v in zhai.items() if k != "max_frequency"} | {"length": 300.0, "modes": 200}
tracks = {"beam": sc, "fe": scenario.from_dict(sc.data | {"track": fe, "solver": sc.data["solver"] | {"dt": 1e-4}},
                                               sc.source, sc.base_dir),
          "ballasted": scenario.from_dict(sc.data | {"track": zhai}, sc.source, sc.base_dir)}
best = {}
with threadpool_limits(limits=1):
    for name, s in tracks.items():
        coupling, newmark = build(s)
        stepper = CompiledStepper(coupling, newmark)
        u, v, a = coupling.initial_state(s.initial)
        stepper.advance(0, 2, u, v, a, 1)
        for key, every in ((name, steps), (name + ", every step recorded", 1)):
            best[key] = float("inf")
            for _ in range(3):
                start = time.perf_counter()
                stepper.advance(0, steps, u, v, a, every)
                best[key] = min(best[key], (time.perf_counter() - start) / steps)
print(json.dumps(best))
"""


@numba.njit
def _copied(wk, system):
    """wk.system = system (what _factored's copy costs)."""
    wk.system[:] = system


@numba.njit
def _step(shift, veh, trk, s, wk, u, v, a, nq, load_q, load_w, kept, new, P):
    """compiled._step, which is inlined into its callers (looped cannot call it with *args)."""
    compiled._step(shift, veh, trk, s, wk, u, v, a, nq, load_q, load_w, kept, new, P)


@numba.njit
def _factored(wk, system):
    """wk.system = system, then its LU factors in place."""
    wk.system[:] = system
    compiled._lu_factor(wk.system, wk.pivots)


def pieces(track: str) -> dict:
    """Seconds a call of each kernel of the compiled default step, timed alone (compiled loops of 2000 calls, the
    best of 7 interleaved, one BLAS thread) at the wheel positions of t = 0.3 s: the Newmark predictors, the shapes
    with their six products, the residual R, the Gram matrices, the W x W system formed (_operator less those,
    the LU and, on the FE and ballasted tracks, _hold, which copies nothing at a fixed position), its LU, the
    right-hand side, the solve, the Newmark update, the whole step (_step: the pieces but the update) and, per
    step, ``advance`` over 2000 steps: with each chunk's irregularity and loads and, on those tracks, the blocks
    _hold copies as the wheels enter elements; printed."""
    from kernel_timing import best_per_call, looped

    stepper, u, v, a = prepared(CompiledStepper, reference(track))
    veh, trk, s, c = stepper.vehicle, stepper.track, stepper.step_constants, stepper.coupling
    N, W, nq = c.N, c.W, c.nq
    wk, shift, kept = compiled.work(trk, veh.x0), s.V * 0.3, compiled.KEPT_PHI
    modal, at, b_A = np.empty((3, 1, N)), np.empty((6, 1, W)), np.empty((1, N))
    u1, v1, a1 = u.reshape(1, -1), v.reshape(1, -1), a.reshape(1, -1)
    compiled._predict(s, trk, u1, v1, a1, nq, modal, b_A)
    compiled._operator(shift, veh, trk, s, wk, kept, modal, b_A, at)
    factors = wk.system.copy()  # the system back from its factors (P M = L U), for the LU to factor again
    system = np.tril(factors, -1) @ np.triu(factors) + np.triu(factors)
    for k in range(W - 1, -1, -1):
        system[[k, wk.pivots[k]]] = system[[wk.pivots[k], k]]
    f_q, w, b_d = np.empty((1, nq)), np.empty((1, W)), np.zeros((1, W))
    q, A, d, P = np.empty((1, nq)), np.empty((1, N)), np.empty((1, W)), np.empty((1, W))
    new, load_q, load_w = np.empty(u.size), np.zeros(nq), np.zeros(W)

    C = compiled
    predict, shapes, residual, grams, operator, lu, copy, rhs, solve, update, step = (looped(k) for k in (
        C._predict, C._shapes, C._residual, C._grams, C._operator, _factored, _copied, C._rhs, C._solve,
        C._newmark_update, _step))
    state = [x.copy() for x in (u, v, a)]
    best = best_per_call({
        "predictors": lambda n: predict(n, s, trk, u1, v1, a1, nq, modal, b_A),
        "shapes and their products": lambda n: shapes(n, shift, trk, True, kept, wk, modal, b_A, at),
        "residual R": lambda n: residual(n, shift, trk, wk),
        "Gram matrices": lambda n: grams(n, shift, trk, wk, True),
        "operator": lambda n: operator(n, shift, veh, trk, s, wk, kept, modal, b_A, at),
        "LU and copy": lambda n: lu(n, wk, system),
        "copy": lambda n: copy(n, wk, system),
        "right-hand side": lambda n: rhs(n, veh, s, u1, v1, a1, nq, at, f_q, w),
        "solve": lambda n: solve(n, veh, trk, s, wk, at, modal[2], f_q, w, b_d, q, A, d, P),
        "Newmark update": lambda n: update(n, *state, u, nq + N, s),
        "step": lambda n: step(n, shift, veh, trk, s, wk, u, v, a, nq, load_q, load_w, kept, new, P[0]),
        "advance": lambda n: stepper.advance(0, n, u.copy(), v.copy(), a.copy(), n)}, 2000)
    best["LU"] = best.pop("LU and copy") - best.pop("copy")
    parts = ("shapes and their products", "residual R", "Gram matrices")
    best["W x W system"] = best.pop("operator") - best["LU"] - sum(best[k] for k in parts)
    order = ("predictors", *parts, "W x W system", "LU", "right-hand side", "solve", "Newmark update", "step", "advance")
    best = {k: best[k] for k in order}
    print(f"compiled default step on the {track} track, kernels alone: "
          + ", ".join(f"{name} {t * 1e6:.1f} us" for name, t in best.items()))
    return best


def against(rev: str, steps: int, rounds: int = 5) -> dict:
    """Seconds per compiled default step of this tree and of the commit ``rev`` on each track: the best of
    ``rounds`` child runs of each, taking turns (five: with three, the ratio swung by 20 % between runs on
    this shared machine); printed with their ratio."""
    import json
    import subprocess
    import sys
    import tempfile

    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as folder:
        tree = Path(folder) / "before"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev], check=True,
                       capture_output=True)
        try:
            best = {}
            for _ in range(rounds):
                for label, path in ((rev, tree), ("this tree", root)):
                    run = subprocess.run([sys.executable, "-c", CHILD, str(path), str(steps)], check=True,
                                         capture_output=True, text=True, cwd=path)
                    for track, t in json.loads(run.stdout.splitlines()[-1]).items():
                        best[label, track] = min(best.get((label, track), np.inf), t)
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=True)
    print("compiled default step (full formulation, static correction), reference train, one BLAS thread; alone, "
          "and with every step recorded as a simulation records it:")
    for track in ("beam", "fe", "ballasted"):
        for key in (track, track + ", every step recorded"):
            before, now = best[rev, key], best["this tree", key]
            print(f"  {key:31s} {rev}: {before * 1e6:6.1f} us/step, this tree: {now * 1e6:6.1f} us/step, "
                  f"{now / before:.2f} x")
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--track", choices=("beam", "fe", "ballasted"), default="beam",
                        help="ballasted: its compiled step against the FE track's, nothing else")
    parser.add_argument("--scaling", action="store_true", help="the step against the modes and the wheels, nothing else")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--against", metavar="REV", help="this tree's step against the commit REV's, nothing else")
    parser.add_argument("--pieces", action="store_true", help="the step's kernels timed alone on --track, nothing else")
    args = parser.parse_args()
    if args.pieces:
        pieces(args.track)
        return
    if args.against:
        against(args.against, 10 * args.steps)
        return
    if args.scaling:
        scaling(10 * args.steps)
        return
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
    count = r["count"]
    total = sum(count["flops"].values())
    print(f"work of the default step ({args.track} counted as the beam's): {total / 1e3:.0f} kflop, "
          f"{count['bytes'] / 2**10:.0f} KiB over the (W, N) arrays; achieved {total / methods['compiled'] / 1e9:.1f} GFlop/s")
    for term, flops in count["flops"].items():
        print(f"  {term:45s} {flops / 1e3:6.1f} kflop")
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
