"""runtime.casadi_function: the simulation as a CasADi Function, its derivatives and its use in nlpsol."""

import casadi as ca
import numpy as np
import pytest

import runtime
from modelgen.errors import InputError
from test_sensitivity import base

WRT = ["double_deck_coach.bogies[0].secondary.stiffness", "double_deck_coach.bogies[0].secondary.damping",
       "track.damping_ratio"]
OF = ["carbody_acceleration_rms", "wheel_unloading_rate_rms", "rail_deflection_rms"]


@pytest.fixture(scope="module")
def function():
    return runtime.casadi_function(base(), WRT, OF)


def test_its_values_and_derivatives_are_the_sensitivities(function):
    """The Function's outputs, its Jacobian and its forward and reverse products equal runtime.sensitivity's
    values and gradient to 1e-9; one sensitivity run serves the point."""
    p0 = function.model.nominal
    expected = runtime.sensitivity(base(), WRT, OF)
    outputs = function(p0)
    jacobians = function.jacobian()(p0, *outputs)
    seeds = np.eye(len(WRT))
    forward = function.forward(len(WRT))  # (p, outputs, seeds of p) -> the outputs' tangents
    tangents = forward(p0, *outputs, ca.DM(seeds))
    reverse = function.reverse(1)  # (p, outputs, seeds of the outputs) -> the adjoint of p
    for k, name in enumerate(OF):
        value = np.array(expected["value"][name])
        gradient = np.array([expected["gradient"][name][n] for n in WRT]).T  # (entries, parameters)
        assert np.allclose(np.array(outputs[k]).ravel(), value, rtol=1e-12, atol=0)
        scale = np.abs(gradient).max()
        assert np.abs(np.array(jacobians[k]) - gradient).max() <= 1e-9 * scale
        assert np.abs(np.array(tangents[k]) - gradient).max() <= 1e-9 * scale
        seed = np.linspace(1.0, 2.0, value.size)
        adjoint = reverse(p0, *outputs, *[ca.DM(seed) if j == k else ca.DM.zeros(s)
                                         for j, s in enumerate(function.model.sizes)])
        assert np.abs(np.array(adjoint).ravel() - seed @ gradient).max() <= 1e-9 * np.abs(seed @ gradient).max()
    assert function.model.runs == 1


def test_casadi_s_finite_differences_agree_with_the_derivatives(function):
    """CasADi's own central differences (finite_differences=True: of the relative changes s, p = p0 + |p0| s,
    at a step of 1e-4) against the Function's Jacobian: agreement to 1e-4 of each column's largest derivative
    (the differences' truncation and the rounding of the runs)."""
    p0 = function.model.nominal
    exact = function.jacobian()(p0, *function(p0))
    fd = runtime.casadi_function(base(), WRT, OF, finite_differences=True)
    s0 = np.zeros(len(WRT))
    differences = fd.jacobian()(s0, *fd(s0))
    for k in range(len(OF)):
        e, d = np.array(exact[k]), np.array(differences[k]) / fd.scale  # d y / d s = d y / d p |p0|
        for j in range(len(WRT)):  # each parameter's column against its own scale
            assert np.abs(d[:, j] - e[:, j]).max() <= 1e-4 * np.abs(e[:, j]).max(), (OF[k], WRT[j])


def test_it_composes_into_an_nlp_with_bounds_and_a_general_constraint():
    """IPOPT (nlpsol) over the secondary stiffness and damping scaled to their nominal values, within
    [0.5, 2]: the car-body acceleration's rms plus a CasADi term, with the largest wheel unloading rate's rms
    held to its nominal value (mmax of an output; without it the optimum raises it by 0.6 %). It converges with
    the constraint active (a positive multiplier), lowers the objective, meets the constraint at the optimum's
    own run, and pays one sensitivity run a point."""
    wrt, of = WRT[:2], ["carbody_acceleration_rms", "wheel_unloading_rate_rms"]
    f = runtime.casadi_function(base(), wrt, of)
    p0 = f.model.nominal
    x = ca.MX.sym("x", 2)
    acceleration, unloading = f(x * p0)
    a0, u0 = float(f(p0)[0]), float(ca.mmax(f(p0)[1]))
    objective = acceleration[0] / a0 + 1e-3 * ca.sumsqr(x - 1)
    solver = ca.nlpsol("design", "ipopt", {"x": x, "f": objective, "g": ca.mmax(unloading) / u0},
                       {"ipopt.hessian_approximation": "limited-memory", "ipopt.print_level": 0, "print_time": False,
                        "ipopt.tol": 1e-6})
    solution = solver(x0=[1.0, 1.0], lbx=[0.5, 0.5], ubx=[2.0, 2.0], lbg=-ca.inf, ubg=1.0)
    stats = solver.stats()
    assert stats["success"], stats["return_status"]
    best = np.array(solution["x"]).ravel()
    assert float(solution["f"]) < 1.0 and float(solution["lam_g"]) > 0.0  # the start's objective is 1
    at_best = f(best * p0)  # the optimum's own run
    assert float(ca.mmax(at_best[1])) == pytest.approx(u0, rel=1e-6)
    calls = sum(stats[f"n_call_nlp_{k}"] for k in ("f", "g", "grad_f", "jac_g"))
    assert f.model.runs <= stats["n_call_nlp_f"] + 2 < calls  # a point's value and gradients: one run


def test_bad_names_are_refused_with_the_fix():
    with pytest.raises(InputError) as error:
        runtime.casadi_function(base(), ["double_deck_coach.no_such.parameter"], ["carbody_acceleration_rms"])
    assert "no_such" in str(error.value)
    with pytest.raises(InputError) as error:
        runtime.casadi_function(base(), WRT[:1], ["no_such_output"])
    assert "no_such_output" in str(error.value) and "use one of" in str(error.value)


def test_every_design_is_assessed_over_the_start_s_window():
    """On a following track the default window begins after the vehicles' start-up, which the suspension sets: a
    design's scenario (runtime.studies.design.scenario_at) keeps the start's window, where its own default would begin
    later (an overdamped secondary suspension: half the stiffness, four times the damping)."""
    from runtime import scenario
    from runtime.studies.design import scenario_at
    from test_sensitivity import TRACK

    data = base(track={k: v for k, v in TRACK.items() if k != "length"} | {"extent": "following", "modes": 40})
    data["output"] = {"probes": [40.0], "every": 2}
    sc = scenario.load(data)
    changes = {"parameters.double_deck_coach.bogies[0].secondary.stiffness": 0.5 * 8.2e5,
               "parameters.double_deck_coach.bogies[0].secondary.damping": 4 * 2.174e5}
    own = sc.replaced(changes)
    assert own.window.after > 1.5 * sc.window.after > 0  # the design's own default: a later start
    held = scenario_at(sc, changes)
    assert held.window == sc.window
    assert held.parameters[0].tolist() == own.parameters[0].tolist() != sc.parameters[0].tolist()
