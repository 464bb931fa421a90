"""Design optimisation through CasADi (`vtsgen optimize`): IPOPT over runtime.casadi_function.

    vtsgen optimize SCENARIO --vary NAME=LOW:HIGH ... --minimize OUTPUT[:AGG]
        [--subject-to OUTPUT[:AGG]<=VALUE ...] [--seeds N] [--json FILE] [--plot FILE] [--out DIR]

NAME is a parameter of `vtsgen sensitivity` (its value in the scenario is the start), OUTPUT one of its
outputs, AGG how the output's entries become one number: ``max`` (the default for several entries, ca.mmax:
nonsmooth where the largest entry changes, for which the p-norm outputs are the smooth stand-ins), ``mean``,
or an entry's index. IPOPT (casadi.nlpsol, limited-memory Hessian) works on x in [0, 1]^n, p = LOW + (HIGH -
LOW) x, and on the objective divided by its value at the start, so that it sees numbers near 1; a
constraint g <= b is posed as (g - b) / s <= 0, with s the constraint's change across the box by its gradient
at the start (sum over the parameters of |dg/dx|), so that a constraint that the parameters move little (a
wheel's unloading, set mostly by the track) still moves by about 1 over the box, far above IPOPT's
feasibility tolerance. With ``--seeds N`` every output is the mean over N irregularity samples (the
scenario's seed and the next N - 1, as `vtsgen sweep --seeds`; a random irregularity only) before it is
reduced: a design for random track, at N runs a point. The optimum is simulated once more (with the
scenario's own seed): its summary (the true peaks beside
their p-norm stand-ins) and, with --out, DIR/optimum.nc and DIR/summary.json.

IPOPT failing to converge is a result, not a crash: the status, the best feasible iterate and exit code 1.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

import numpy as np

from modelgen.errors import Collector

AGGREGATES = ("max", "mean")
FEASIBLE = 1e-6  # largest constraint violation of an iterate counted feasible (relative to its bound, or absolute)
ACTIVE = 1e-6  # smallest multiplier (objective and constraint as IPOPT sees them, scaled) of a constraint counted active


@dataclass(frozen=True)
class Term:
    """An output reduced to one number: its name, the aggregate ("max", "mean" or an entry index) and, for a
    constraint, its upper bound."""

    output: str
    aggregate: str | int
    bound: float | None = None

    @property
    def label(self) -> str:
        return f"{self.output}:{self.aggregate}" + ("" if self.bound is None else f" <= {self.bound:g}")


@dataclass
class Design:
    """The parameters with their bounds, the objective and the constraints of a design problem."""

    names: list[str]
    low: np.ndarray
    high: np.ndarray
    objective: Term
    constraints: list[Term] = field(default_factory=list)
    seeds: int = 1

    @property
    def outputs(self) -> list[str]:
        """The outputs the objective and the constraints use, each once."""
        return list(dict.fromkeys([self.objective.output] + [t.output for t in self.constraints]))


def _term(c: Collector, where: str, text: str, sizes: dict, bound: float | None = None) -> Term | None:
    from runtime.studies.sensitivities import OUTPUTS

    output, _, aggregate = text.partition(":")
    if output not in OUTPUTS:
        c.add(where, f"'{output}' is not an output", f"use one of {', '.join(OUTPUTS)}")
        return None
    size = sizes[OUTPUTS[output]]
    if size == 0:
        c.add(where, f"'{output}' needs rail probes, and the scenario has none",
              "add [output] probes = [x, ...] to the scenario")
        return None
    if not aggregate:
        return Term(output, "max" if size > 1 else 0, bound)
    if aggregate in AGGREGATES:
        return Term(output, aggregate, bound)
    if re.fullmatch(r"\d+", aggregate) and int(aggregate) < size:
        return Term(output, int(aggregate), bound)
    c.add(where, f"'{aggregate}' in '{text}' is neither max, mean nor an entry of {output} (0 to {size - 1})",
          f"write {output}:max, {output}:mean or {output}:<entry index>")
    return None


def parse(sc, vary: list[str], minimize: str, subject_to: list[str], seeds: int | None = None) -> Design:
    """The problem of the command's arguments; every bad argument at once (InputError: exit 2)."""
    from runtime.studies.sensitivities import entry_counts, resolve

    c = Collector("vtsgen optimize")
    sizes = entry_counts(sc)
    names, low, high = [], [], []
    for item in vary:
        name, sep, bounds = item.partition("=")
        lo, colon, hi = bounds.partition(":")
        try:
            lo, hi = float(lo), float(hi)
        except ValueError:
            lo = hi = None
        if not sep or not colon or lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
            c.add("--vary", f"'{item}' is not NAME=LOW:HIGH", "give bounds as numbers, e.g. "
                  "double_deck_coach.bogies[0].secondary.stiffness=4e5:1.2e6")
            continue
        if lo >= hi:
            c.add("--vary", f"'{item}': LOW {lo:g} is not below HIGH {hi:g}", "give LOW < HIGH")
            continue
        names.append(name)
        low.append(lo)
        high.append(hi)
    objective = _term(c, "--minimize", minimize, sizes)
    constraints = []
    for item in subject_to:
        text, sep, bound = item.partition("<=")
        try:
            value = float(bound)
        except ValueError:
            value = None
        if not sep or value is None or not math.isfinite(value):
            c.add("--subject-to", f"'{item}' is not OUTPUT[:AGG]<=VALUE", "write e.g. wheel_unloading_rate_pnorm:max<=0.6")
            continue
        term = _term(c, "--subject-to", text.strip(), sizes, value)
        if term is not None:
            constraints.append(term)
    if seeds is not None and seeds < 1:
        c.add("--seeds", f"must be >= 1, got {seeds}", "give the number of irregularity samples")
    elif seeds is not None and sc.data.get("irregularity", {}).get("kind") != "psd":
        c.add("--seeds", "needs a random irregularity", 'use [irregularity] kind = "psd" in the scenario')
    c.raise_if_any()
    design = Design(names, np.array(low), np.array(high), objective, constraints, seeds or 1)
    params, _ = resolve(sc, names, design.outputs)
    for p, lo, hi in zip(params, low, high):
        if not lo <= p.value <= hi:
            c.add("--vary", f"{p.name}: the scenario's value {p.value:g} (the start) is outside {lo:g}:{hi:g}",
                  "widen the bounds to hold it, or set the start in the scenario")
    c.raise_if_any()
    return design


def _reduce(term: Term, y):
    import casadi as ca

    if term.aggregate == "max":
        return ca.mmax(y)
    if term.aggregate == "mean":
        return ca.sum1(y) / y.numel()
    return y[term.aggregate]


class SampleMean:
    """Each output and its Jacobian as the mean over the irregularity samples of a design problem (the interface
    of runtime.studies.design.Model): a point's samples run together, on Dask with a ``client``, else in turn."""

    def __init__(self, sc, problem: Design, client=None):
        from runtime.studies.design import Model
        from runtime.studies.sweep import irregularity_seeds

        samples = [sc] if problem.seeds == 1 else [sc.replaced({"irregularity.seed": seed})
                                                   for seed in irregularity_seeds(sc, problem.seeds)]
        self.models = [Model(s, problem.names, problem.outputs) for s in samples]
        first = self.models[0]
        self.names, self.outputs, self.sizes, self.nominal = first.names, first.outputs, first.sizes, first.nominal
        self.client, self.runs, self._seen = client, 0, {}

    def at(self, p) -> tuple[list[np.ndarray], list[np.ndarray]]:
        p = np.asarray(p, dtype=float).ravel()
        key = p.tobytes()
        if key not in self._seen:
            if self.client is None:
                results = [m.at(p) for m in self.models]
            else:
                jobs = [(m.sc.data, m.sc.source, str(m.sc.base_dir), self.names, self.outputs, p) for m in self.models]
                results = self.client.gather(self.client.map(_sample_at, jobs, pure=False))
            self.runs += len(results)
            self._seen[key] = tuple([np.mean([r[part][k] for r in results], axis=0) for k in range(len(self.outputs))]
                                    for part in (0, 1))
        return self._seen[key]


def _sample_at(job):
    """On a Dask worker: one sample's (values, Jacobians) at p."""
    from pathlib import Path

    from runtime import scenario
    from runtime.studies.design import Model

    data, source, base_dir, names, outputs, p = job
    return Model(scenario.from_dict(data, source, Path(base_dir)), names, outputs).at(p)


def optimize(sc, problem: Design, *, tolerance: float = 1e-6, iterations: int = 100, client=None) -> dict:
    """IPOPT over the problem (module docstring): the result as the command's JSON (history of every iterate).
    With a Dask ``client`` the samples of each point run on its cluster."""
    import casadi as ca

    from runtime.studies.design import SimulationFunction

    model = SampleMean(sc, problem, client)
    f = SimulationFunction(model, "vtsgen_simulation", False)
    outputs = model.outputs
    start_time = time.perf_counter()
    span = problem.high - problem.low
    x0 = (model.nominal - problem.low) / span
    x = ca.MX.sym("x", len(problem.names))
    y = dict(zip(outputs, f.call([problem.low + span * x])))
    objective = _reduce(problem.objective, y[problem.objective.output])
    start = float(ca.Function("start", [x], [objective])(x0))
    scale = abs(start) if start != 0.0 else 1.0
    g = ca.vertcat(*[_reduce(t, y[t.output]) for t in problem.constraints]) if problem.constraints else ca.MX(0, 1)
    bounds = np.array([t.bound for t in problem.constraints])
    change = np.abs(np.array(ca.Function("slopes", [x], [ca.jacobian(g, x)])(x0))).sum(axis=1)
    spread = np.where(change > 0.0, change, np.maximum(np.abs(bounds), 1.0))  # the constraints' scales, s
    history = []
    recorder = _Iterates(len(problem.names), g.numel(), history)
    solver = ca.nlpsol("optimize", "ipopt", {"x": x, "f": objective / scale, "g": (g - bounds) / spread},
                       {"ipopt.hessian_approximation": "limited-memory", "ipopt.print_level": 0, "ipopt.sb": "yes",
                        "print_time": False,
                        "ipopt.tol": tolerance, "ipopt.max_iter": iterations, "iteration_callback": recorder})
    solution = solver(x0=x0, lbx=0.0, ubx=1.0, lbg=-ca.inf, ubg=0.0)
    stats = solver.stats()
    seconds = time.perf_counter() - start_time
    for row in history:
        row["parameters"] = dict(zip(problem.names, (problem.low + span * np.array(row.pop("x"))).tolist()))
        row["objective"] *= scale
        row["constraints"] = (bounds + spread * np.array(row["constraints"])).tolist()
        row["violation"] = max([0.0] + [c - b for c, b in zip(row["constraints"], bounds)])
    feasible = [r for r in history if r["violation"] <= FEASIBLE * max([1.0] + [abs(b) for b in bounds])]
    best = min(feasible, key=lambda r: r["objective"]) if feasible else None
    x_opt = np.array(solution["x"]).ravel()
    multipliers = np.array(solution["lam_g"]).ravel()
    values = bounds + spread * np.array(solution["g"]).ravel()
    return {
        "status": stats["return_status"], "success": bool(stats["success"]),
        "optimum": dict(zip(problem.names, (problem.low + span * x_opt).tolist())),
        "start": dict(zip(problem.names, model.nominal.tolist())), "seeds": problem.seeds,
        "bounds": {n: [lo, hi] for n, lo, hi in zip(problem.names, problem.low.tolist(), problem.high.tolist())},
        "objective": {"term": problem.objective.label, "start": start, "optimum": float(solution["f"]) * scale},
        "constraints": [{"term": t.label, "value": float(v), "bound": t.bound, "multiplier": float(m * scale / sp),
                         "active": bool(m > ACTIVE)}
                        for t, v, m, sp in zip(problem.constraints, values, multipliers, spread)],
        "best_feasible": best, "simulations": model.runs, "iterations": stats["iter_count"],
        "seconds": seconds, "history": history,
    }


class _Iterates:
    """IPOPT's accepted iterates (nlpsol's iteration_callback): x, objective (scaled) and constraints, appended to
    ``history``."""

    def __new__(cls, n: int, m: int, history: list):
        import casadi as ca

        class Recorder(ca.Callback):
            def __init__(self):
                ca.Callback.__init__(self)
                self.construct("iterates", {})

            def get_n_in(self):
                return ca.nlpsol_n_out()

            def get_n_out(self):
                return 1

            def get_name_in(self, i):
                return ca.nlpsol_out(i)

            def get_name_out(self, i):
                return "ret"

            def get_sparsity_in(self, i):
                name = ca.nlpsol_out(i)
                return {"x": ca.Sparsity.dense(n, 1), "lam_x": ca.Sparsity.dense(n, 1), "g": ca.Sparsity.dense(m, 1),
                        "lam_g": ca.Sparsity.dense(m, 1), "f": ca.Sparsity.dense(1, 1)}.get(name, ca.Sparsity(0, 0))

            def eval(self, arg):
                names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
                values = dict(zip(names, arg))
                history.append({"iteration": len(history), "x": np.array(values["x"]).ravel().tolist(),
                                "objective": float(values["f"]), "constraints": np.array(values["g"]).ravel().tolist()})
                return [0]

        return Recorder()


def format_table(result: dict, peaks: dict | None = None) -> str:
    """The command's table: the optimum against the start, the constraints, the cost; the optimum's peaks."""
    samples = f", the mean over {result['seeds']} irregularity samples" if result["seeds"] > 1 else ""
    lines = [f"IPOPT: {result['status']} after {result['iterations']} iterations, {result['simulations']} "
             f"simulations (each with its gradient{samples}), {result['seconds']:.1f} s"]
    width, last = max(len(n) for n in result["optimum"]), "optimum" if result["success"] else "last iterate"
    lines.append(f"  {'parameter':{width}s}  {'start':>12s}  {last:>12s}  bounds")
    for name, value in result["optimum"].items():
        lo, hi = result["bounds"][name]
        lines.append(f"  {name:{width}s}  {result['start'][name]:12.6g}  {value:12.6g}  {lo:g}:{hi:g}")
    o = result["objective"]
    lines.append(f"  minimised {o['term']}: {o['start']:.6g} at the start, {o['optimum']:.6g} at the {last} "
                 f"({(o['optimum'] / o['start'] - 1) * 100 if o['start'] else 0.0:+.1f} %)")
    for c in result["constraints"]:
        over = c["value"] - c["bound"]
        state = (f"violated by {over:.3g}" if over > FEASIBLE * max(1.0, abs(c["bound"])) else
                 f"active, multiplier {c['multiplier']:.3g}" if c["active"] else "inactive")
        lines.append(f"  subject to {c['term']}: {c['value']:.6g} ({state})")
    if not result["success"]:
        best = result["best_feasible"]
        lines.append("  not converged; best feasible iterate: " + (
            "none" if best is None else f"iteration {best['iteration']}, objective {best['objective']:.6g}, "
            + ", ".join(f"{k} = {v:.6g}" for k, v in best["parameters"].items())))
    if peaks:
        lines.append(f"  at the {last} (its own simulation): " + ", ".join(f"{k} {v:.4g}" for k, v in peaks.items()))
    return "\n".join(lines)




def contour(sc, problem: Design, points: int = 7, client=None) -> dict:
    """The objective and the constraints on a coarse points x points grid of a two-parameter box (the same
    sample mean as the optimiser's), for the plot: {"axes": [a, b], "objective": (points, points) indexed
    [i_b, i_a], "constraints": [same]}. points^2 sensitivity runs a sample."""
    import casadi as ca

    model = SampleMean(sc, problem, client)
    outputs = model.outputs
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(problem.low, problem.high)]
    objective = np.empty((points, points))
    constraints = np.empty((len(problem.constraints), points, points))
    for i, b in enumerate(axes[1]):
        for j, a in enumerate(axes[0]):
            y = dict(zip(outputs, model.at([a, b])[0]))
            objective[i, j] = float(_reduce(problem.objective, ca.DM(y[problem.objective.output])))
            for k, term in enumerate(problem.constraints):
                constraints[k, i, j] = float(_reduce(term, ca.DM(y[term.output])))
    return {"axes": [a.tolist() for a in axes], "objective": objective.tolist(), "constraints": constraints.tolist()}


def plot(result: dict, path, grid: dict | None = None) -> None:
    """The convergence history: the objective and the largest constraint violation against the iteration; with
    ``grid`` (two parameters, :func:`contour`) beside it the iterates over the objective's contours, each
    constraint's bound drawn and the side that breaks it hatched."""
    import matplotlib.pyplot as plt

    from modelgen.atomic import atomic_path

    history = result["history"]
    fig = plt.figure(figsize=(12 if grid else 7, 5), layout="constrained")
    left, right = (fig.subfigures(1, 2, width_ratios=[1, 1]) if grid else (fig, None))
    top, bottom = left.subplots(2, 1, sharex=True)
    iterations = [r["iteration"] for r in history]
    top.plot(iterations, [r["objective"] for r in history], "o-")
    top.set_ylabel(result["objective"]["term"])
    top.set_title(f"IPOPT: {result['status']}, {result['simulations']} simulations", fontsize=9, loc="left")
    bottom.plot(iterations, [r["violation"] for r in history], "o-")
    bottom.set_ylabel("largest constraint violation")
    bottom.set_xlabel("iteration")
    if grid:
        ax = right.subplots()
        a, b = grid["axes"]
        filled = ax.contourf(a, b, grid["objective"], levels=12, cmap="viridis")
        right.colorbar(filled, ax=ax, label=result["objective"]["term"])
        for k, c in enumerate(result["constraints"]):
            values = np.asarray(grid["constraints"][k])
            if values.max() > c["bound"]:  # the side that breaks it, hatched
                ax.contourf(a, b, values, levels=[c["bound"], values.max()], colors="none", hatches=["//"])
            lines = ax.contour(a, b, values, levels=[c["bound"]], colors="red", linewidths=1.5)
            ax.clabel(lines, fmt=lambda _, c=c: c["term"], fontsize=7)
        names = list(result["optimum"])
        path_a = [r["parameters"][names[0]] for r in history]
        path_b = [r["parameters"][names[1]] for r in history]
        ax.plot(path_a, path_b, "w.-", lw=1, label="iterates")
        ax.plot(path_a[:1], path_b[:1], "ws", label="start")
        ax.plot([result["optimum"][names[0]]], [result["optimum"][names[1]]], "r*", ms=12, label="optimum")
        ax.set_xlabel(names[0], fontsize=8)
        ax.set_ylabel(names[1], fontsize=8)
        ax.set_title(f"objective on a {len(a)} x {len(b)} grid", fontsize=9, loc="left")
        ax.legend(fontsize=7, loc="upper right")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)

