"""vtsgen optimize: IPOPT over the simulation's CasADi Function, its outputs, its bad input and its failure."""

import json

import numpy as np
import pytest

from runtime import scenario
from runtime.studies import optimize
from scenarios import as_toml, cli
from test_sensitivity import base

STIFFNESS = "double_deck_coach.bogies[0].secondary.stiffness"
DAMPING = "double_deck_coach.bogies[0].secondary.damping"
VARY = ["--vary", f"{STIFFNESS}=4e5:1.6e6", "--vary", f"{DAMPING}=1e5:4e5"]


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "coach.toml"
    path.write_text(as_toml(base()))
    return path


def test_the_command_optimises_and_writes_its_results(scenario_file, tmp_path):
    """The coach's secondary suspension against its car-body acceleration with the wheels' unloading held:
    exit 0, a lower objective, the constraint met at the optimum's own simulation, every iterate within the
    bounds in the history, and the optimum's results and plot on disk."""
    out, history, figure = tmp_path / "optimum", tmp_path / "history.json", tmp_path / "history.png"
    run = cli("optimize", scenario_file, *VARY, "--minimize", "carbody_acceleration_rms",
              "--subject-to", "wheel_unloading_rate_rms:max<=0.032", "--json", history, "--plot", figure, "--out", out)
    assert run.returncode == 0, run.stderr
    assert "Solve_Succeeded" in run.stdout and "at the optimum (its own simulation): peak" in run.stdout
    result = json.loads(history.read_text())
    assert result["objective"]["optimum"] < result["objective"]["start"]
    assert result["constraints"][0]["value"] <= 0.032 * (1 + 1e-6)
    assert result["simulations"] >= 2 and len(result["history"]) == result["iterations"] + 1
    for row in result["history"]:
        for name, (lo, hi) in result["bounds"].items():
            assert lo <= row["parameters"][name] <= hi
    assert result["history"][0]["parameters"] == pytest.approx(result["start"])
    assert (out / "optimum.nc").stat().st_size > 0 and figure.stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary == result["summary_at_optimum"]


@pytest.mark.parametrize("arguments, words", [
    ([f"--vary={STIFFNESS}=9e5:4e5", "--minimize", "carbody_acceleration_rms"], ["is not below HIGH", "LOW < HIGH"]),
    ([f"--vary={STIFFNESS}=9e5:1.6e6", "--minimize", "carbody_acceleration_rms"],
     ["the scenario's value 820000", "outside 900000:1.6e+06", "widen the bounds"]),
    ([f"--vary={STIFFNESS}=4e5", "--minimize", "carbody_acceleration_rms"], ["is not NAME=LOW:HIGH"]),
    ([f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rmz"], ["is not an output", "use one of"]),
    ([f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "wheel_unloading_rate_rms:9"], ["neither max, mean nor an entry"]),
    ([f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms", "--subject-to", "rail_deflection_rms<0.1"],
     ["is not OUTPUT[:AGG]<=VALUE"]),
    (["--vary=double_deck_coach.no_such=1:2", "--minimize", "carbody_acceleration_rms"], ["no_such"]),
])
def test_bad_input_is_refused_with_the_fix_and_nothing_written(scenario_file, tmp_path, arguments, words):
    run = cli("optimize", scenario_file, *arguments, "--json", tmp_path / "r.json", "--out", tmp_path / "out")
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    assert all(w in run.stderr for w in words), run.stderr
    assert not (tmp_path / "r.json").exists() and not (tmp_path / "out").exists()


def test_a_constraint_on_probes_the_scenario_lacks_is_refused(tmp_path):
    data = base()
    data["output"] = {k: v for k, v in data["output"].items() if k != "probes"}
    path = tmp_path / "no_probes.toml"
    path.write_text(as_toml(data))
    run = cli("optimize", path, f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms",
              "--subject-to", "rail_deflection_rms:max<=1e-3")
    assert run.returncode == 2 and "needs rail probes" in run.stderr and "add [output] probes" in run.stderr


def test_not_converging_is_a_result_with_the_best_feasible_iterate():
    """Two iterations are not enough: the status says so, success is False, and the best feasible iterate is
    the feasible one with the lowest objective (the table names it)."""
    sc = scenario.load(base())
    design = optimize.parse(sc, [f"{STIFFNESS}=4e5:1.6e6", f"{DAMPING}=1e5:4e5"], "carbody_acceleration_rms",
                            ["wheel_unloading_rate_rms:max<=0.032"])
    result = optimize.optimize(sc, design, iterations=2)
    assert not result["success"] and result["status"] == "Maximum_Iterations_Exceeded"
    feasible = [r for r in result["history"] if r["violation"] <= optimize.FEASIBLE]  # bound 0.032 < 1: absolute
    assert result["best_feasible"]["objective"] == min(r["objective"] for r in feasible)
    table = optimize.format_table(result)
    assert "not converged; best feasible iterate: iteration" in table
    assert np.isfinite(result["objective"]["optimum"])


def test_seeds_optimise_the_mean_over_irregularity_samples():
    """--seeds 2 on a random profile: the objective at the start is the mean of the two samples' values, and
    every point costs one run a sample."""
    data = base(irregularity={"kind": "psd", "spectrum": "german_low", "seed": 3})
    sc = scenario.load(data)
    design = optimize.parse(sc, [f"{STIFFNESS}=4e5:1.6e6"], "carbody_acceleration_rms", [], seeds=2)
    result = optimize.optimize(sc, design, iterations=3)
    import runtime

    samples = [runtime.sensitivity(sc.replaced({"irregularity.seed": s}), [STIFFNESS], ["carbody_acceleration_rms"])
               for s in (3, 4)]
    mean = np.mean([s["value"]["carbody_acceleration_rms"][0] for s in samples])
    assert result["objective"]["start"] == pytest.approx(mean, rel=1e-12)
    assert result["seeds"] == 2 and result["simulations"] % 2 == 0


def test_seeds_need_a_random_irregularity(scenario_file):
    run = cli("optimize", scenario_file, f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms",
              "--seeds", "2")
    assert run.returncode == 2 and "needs a random irregularity" in run.stderr


def test_the_samples_of_a_point_run_on_a_dask_scheduler(tmp_path):
    """--seeds 2 --scheduler ADDRESS: the same result as the samples in turn (the same runs, the same numbers)."""
    from distributed import LocalCluster

    data = base(irregularity={"kind": "psd", "spectrum": "german_low", "seed": 3})
    path = tmp_path / "random.toml"
    path.write_text(as_toml(data))
    sc = scenario.load(path)
    design = optimize.parse(sc, [f"{STIFFNESS}=4e5:1.6e6"], "carbody_acceleration_rms", [], seeds=2)
    in_turn = optimize.optimize(sc, design)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster:
        run = cli("optimize", path, f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms",
                  "--seeds", "2", "--scheduler", cluster.scheduler_address, "--json", tmp_path / "r.json", "--quiet")
    assert run.returncode == 0, run.stderr
    on_dask = json.loads((tmp_path / "r.json").read_text())
    assert on_dask["optimum"] == in_turn["optimum"] and on_dask["simulations"] == in_turn["simulations"]
    assert on_dask["objective"]["optimum"] == in_turn["objective"]["optimum"]


def test_a_scheduler_that_does_not_answer_is_refused(scenario_file):
    run = cli("optimize", scenario_file, f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms",
              "--scheduler", "tcp://127.0.0.1:9")
    assert run.returncode == 2 and "no Dask scheduler answers there" in run.stderr


def test_an_infeasible_constraint_exits_1_with_the_status(scenario_file):
    """No point of the box meets the bound: IPOPT says so, the table shows the last iterate and the violation,
    exit 1, no traceback."""
    run = cli("optimize", scenario_file, f"--vary={STIFFNESS}=4e5:1.6e6", "--minimize", "carbody_acceleration_rms",
              "--subject-to", "wheel_unloading_rate_rms:max<=0.001")
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
    assert "Infeasible_Problem_Detected" in run.stdout and "violated by" in run.stdout
    assert "not converged; best feasible iterate: none" in run.stdout and "last iterate" in run.stdout
