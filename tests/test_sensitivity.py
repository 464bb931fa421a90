"""Sensitivities (runtime/studies/sensitivities.py, runtime/step/tangent.py): the gradient against central finite
differences of runtime.simulate in every configuration (formulations, static and rest start, with and
without the static correction, beam and FE tracks, Hertz contact, every kind of parameter and irregularity), forward
against reverse, the transposed pieces of the step against the pieces (on random vectors), the
pseudo-loads against the derivative of the coupled equations of runtime.step.coupling.Coupling.dense, the
JSON and the bad input."""

import json
import warnings

import numpy as np
import pytest

import runtime
from runtime import irregularity, scenario
from runtime.cli import main
from runtime.outputs import results
from runtime.simulation import build, simulate
from runtime.step import compiled, tangent
from runtime.step.coupling import StructuredStepper
from runtime.studies import sensitivities as S
from scenarios import as_toml

TRACK = {"model": "beam", "length": 60.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
         "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 16}
KINDS = {  # one parameter of each kind, then every numeric key of the beam track
    "mass": "double_deck_coach.carbody.mass",
    "stiffness": "double_deck_coach.bogies[0].primary.stiffness",
    "damping": "double_deck_coach.bogies[1].primary.damping",
    "offset": "double_deck_coach.bogies[0].offset",
    "speed": "train.speed_kmh",
    **{f"track {key}": f"track.{key}" for key in S.BEAM_KEYS},
}
OUTPUTS = list(S.OUTPUTS)
CONFIGURATIONS = [("full", "static", True), ("paper", "static", True), ("full", "rest", False), ("paper", "rest", True)]
FE = {"model": "fe", "length": 12.0, "element_size": 0.3, "width": 3.0, "modes": 6, "damping_ratio": 0.05,
      "ends": "rollers", "rail": {"bending_stiffness": 1.33e7, "mass_per_length": 121.3},
      "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
      "layers": [{"name": name, "thickness": h, "youngs_modulus": e, "poisson_ratio": nu, "density": rho}
                 for name, h, e, nu, rho in (("ballast", 0.3, 1.5e8, 0.27, 1800.0), ("bed", 0.6, 1.2e8, 0.28, 1950.0))]}


def base(formulation="full", initial="static", correction=True, **tables):
    """A coach wholly on a 60 m beam for 200 steps (0.1 s), probes between its wheels and ahead of it. The
    window (10-50 m) leaves out the rear wheels until they pass x = 10 m."""
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 250.0, "start": 30.0},
            "track": dict(TRACK, static_correction=correction),
            "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 12.0},
            "solver": {"dt": 5e-4, "duration": 0.1, "formulation": formulation, "initial": initial},
            "output": {"probes": [20.0, 40.0], "every": 2, "window": [10.0, 50.0]}}
    data.update(tables)
    return data


def fe_case(formulation="paper", correction=True):
    """A two-axle wagon on the 12 m FE section, 200 steps."""
    return base(track=FE | {"static_correction": correction},
                train={"vehicles": ["two_axle_wagon"], "speed_kmh": 100.0, "start": 11.0},
                solver={"dt": 2e-4, "duration": 0.04, "formulation": formulation},
                output={"probes": [6.0], "window": [0.0, 12.0]})


def written_out(ds, outputs):
    """The outputs over a simulation's samples in the window, written out here: the rms, or the p-norm (p = 8) of
    the positive part (runtime/studies/sensitivities.py)."""
    counted = {"carbody": ds.in_window_carbody.values, "wheel": ds.in_window_wheel.values,
               "probe": np.repeat(ds.in_window_probe.values[:, None], ds.sizes["probe"], axis=1)}
    out = []
    for o in outputs:
        y, w = ds[S.SIGNALS[o]].values, counted[S.OUTPUTS[o]]
        if o.endswith("_pnorm"):
            out.append(((np.maximum(y, 0) ** 8 * w).sum(axis=0) / w.sum(axis=0)) ** (1 / 8))
        else:
            out.append(np.sqrt((y**2 * w).sum(axis=0) / w.sum(axis=0)))
    return np.concatenate(out)


def central_difference(sc, name, value, h):
    """dJ/dp by central differences D(h) = (J(p + h) - J(p - h)) / 2h, Richardson-extrapolated,
    (4 D(h) - D(2h)) / 3 (error O(h^4)); each J the rms over the time samples of runtime.simulate."""
    key = name if name.startswith(("train.", "track.", "contact.")) else f"parameters.{name}"

    def J(x):
        return written_out(simulate(sc.replaced({key: x})), OUTPUTS)

    D = [(J(value + k * h) - J(value - k * h)) / (2 * k * h) for k in (1, 2)]
    return (4 * D[0] - D[1]) / 3


def flat(result, part, name=None):
    """One array over the outputs, of result[part][output] (the values) or of result[part][output][name]; NaN for
    None (an output that is zero throughout: a p-norm of a wheel that is never unloaded)."""
    values = [result[part][o] if name is None else result[part][o][name] for o in OUTPUTS]
    return np.array([np.nan if v is None else v for v in np.concatenate(values)], dtype=float)


STEPS = {"track.bending_stiffness": 5e-3, "track.foundation_stiffness": 1e-3, "track.mass_per_length": 1e-3,
         "contact.hertz_constant": 1e-3, "contact.wheel_radius": 1e-2}  # relative; others 1e-4


def check_against_differences(sc, result, names, matters=0.01):
    """Where an elasticity matters (|e| > ``matters``) the relative error is under 1e-5; everywhere the error of
    the elasticity is under 1e-6. The relative steps keep the differences' own error (h^4 truncation,
    rounding over h) near 1e-8: 1e-4, and 1e-3 to 1e-2 for the track's stiffnesses and mass, the Hertz
    constant and the wheel radius, on which some outputs depend so weakly that rounding (with Hertz contact
    also the contact's Newton tolerance, 1e-10) would dominate a smaller step; a larger
    step in an offset or the speed would move a wheel's entry into the window across a sample."""
    J = flat(result, "value")
    zero = ~(J > 0)  # J = 0, no derivative: a p-norm of a signal never positive (a probe the rail lifts at)
    of = [o for o in OUTPUTS for _ in result["value"][o]]  # the output of each entry
    assert all(of[k].endswith("_pnorm") for k in np.flatnonzero(zero))  # an rms of a moving signal is never 0
    for name in names:
        p = S.resolve(sc, [name], OUTPUTS)[0][0]
        fd = central_difference(sc, name, p.value, STEPS.get(name, 1e-4) * abs(p.value))[~zero]
        exact, elasticity = flat(result, "gradient", name)[~zero], flat(result, "elasticity", name)[~zero]
        assert np.allclose(elasticity, exact * p.value / J[~zero], rtol=1e-12, atol=0)
        significant = np.abs(elasticity) > matters
        assert significant.any(), f"no output depends on {name}"
        relative = np.abs(exact - fd)[significant] / np.abs(fd)[significant]
        assert relative.max() < 1e-5, (name, relative)
        assert np.max(np.abs(exact - fd) * abs(p.value) / J[~zero]) < 1e-6, name


@pytest.mark.parametrize("formulation, initial, correction", CONFIGURATIONS)
def test_gradient_equals_central_differences_of_the_simulation(formulation, initial, correction):
    sc = scenario.load(base(formulation, initial, correction))
    check_against_differences(sc, runtime.sensitivity(sc, wrt=list(KINDS.values()), of=OUTPUTS), KINDS.values())


@pytest.mark.parametrize("formulation, initial, correction", CONFIGURATIONS)
def test_forward_and_reverse_give_the_same_gradient(formulation, initial, correction):
    sc = scenario.load(base(formulation, initial, correction))
    forward = runtime.sensitivity(sc, wrt=list(KINDS.values()), of=OUTPUTS, mode="forward")
    reverse = runtime.sensitivity(sc, wrt=list(KINDS.values()), of=OUTPUTS, mode="reverse")
    assert np.allclose(flat(forward, "value"), flat(reverse, "value"), rtol=1e-9, atol=0)  # two kernels' roundings
    for name in KINDS.values():
        f, r = flat(forward, "gradient", name), flat(reverse, "gradient", name)
        # the same derivative through two kernels: equal to their roundings, amplified by the W x W system's
        # conditioning (1.2e-9 seen with the full formulation and the static start); a wrong transpose is O(1)
        assert np.abs(f - r).max() <= 1e-8 * np.abs(f).max(), name


@pytest.mark.parametrize("kind", ["none", "psd", "file", "dip"])
def test_speed_under_every_irregularity_kind(kind, tmp_path):
    """A moving wheel follows the irregularity by its jet, the third derivative included: speed against
    finite differences. A measured profile's cubic spline has a piecewise constant third derivative,
    undefined at its knots: the samples are placed so that no wheel meets a knot at a time step (V dt is
    25/36 of their 0.05 m spacing); the dip's curvature jumps at its ends, which the small step avoids."""
    table = {"none": {"kind": "none"}, "psd": {"kind": "psd", "spectrum": "german_high", "seed": 3,
                                               "wavelength_min": 2.0, "wavelength_max": 50.0, "components": 200},
             "file": {"kind": "file", "file": "profile.csv"},
             "dip": {"kind": "dip", "depth": 0.002, "length": 3.0, "position": 33.07}}[kind]
    if kind == "file":
        irregularity.write_csv(irregularity.HarmonicIrregularity(0.001, 9.0), np.arange(-5.0123, 80.0, 0.05),
                               tmp_path / "profile.csv")
    sc = scenario.from_dict(base(irregularity=table), "test", tmp_path)
    result = runtime.sensitivity(sc, wrt=["train.speed_kmh"], of=OUTPUTS)
    fd = central_difference(sc, "train.speed_kmh", 250.0, 2.5e-4 if kind in ("file", "dip") else 0.025)
    exact = flat(result, "gradient", "train.speed_kmh")
    assert np.abs(exact - fd).max() / np.abs(fd).max() < 1e-5


def random_step(data, seed=0):
    """The kernel's constants and an operator mid-run (t = 0.03 s) of a scenario, and a random generator."""
    sc = scenario.load(data)
    coupling, newmark = build(sc)
    veh, trk, s = compiled.run_constants(coupling, newmark, StructuredStepper(coupling, newmark))
    wk = compiled.work(trk, veh.x0)
    compiled._operator(s.V * 0.03, veh, trk, s, wk, True, *compiled.shapes_only(*wk.Phi.T.shape))
    return np.random.default_rng(seed), coupling, veh, trk, s, wk


@pytest.mark.parametrize("formulation, correction, track", [(f, c, t) for f in ("paper", "full") for c in (True, False)
                                                            for t in ("beam", "fe")])
def test_the_transposed_pieces_of_the_step_are_the_transposes(formulation, correction, track, tmp_path, monkeypatch):
    """<S^-1 b, l> = <b, S^-T l> and <rhs(x), m> = <x, rhs^T(m)> on random vectors: a term that goes into
    the step and not into its transpose (or the other way) fails here."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case(formulation, correction) if track == "fe" else base(formulation, "static", correction)
    rng, c, veh, trk, s, wk = random_step(data)
    nq, N, W = c.nq, c.N, c.W
    f_q, w, b_A, b_d = rng.normal(size=nq), rng.normal(size=W), rng.normal(size=N), rng.normal(size=W)
    if not correction:
        b_d[:] = 0.0
    q, A, d = np.empty((1, nq)), np.empty((1, N)), np.empty((1, W))
    modal, at = np.zeros((3, 1, N)), np.zeros((6, 1, W))
    compiled._products(wk, trk, modal, b_A[None], s.e != 0.0, at)  # c = Lambda^-1 b_A and its products
    compiled._solve(veh, trk, s, wk, at, modal[2], *(x[None] for x in (f_q, w, b_d)), q, A, d, np.empty((1, W)))
    q, A, d = q[0], A[0], d[0]
    for K in (1, 5):  # adjoints as rows: one, and several (matrix products)
        lq, lA, ld = rng.normal(size=(K, nq)), rng.normal(size=(K, N)), rng.normal(size=(K, W))
        f_bar, w_bar, bA_bar, bd_bar = np.empty((K, nq)), np.empty((K, W)), np.empty((K, N)), np.empty((K, W))
        compiled._solve_T(veh, trk, s, wk, lq, lA, ld, f_bar, w_bar, bA_bar, bd_bar)
        forward = lq @ q + lA @ A + (ld @ d if correction else 0.0)
        backward = f_bar @ f_q + w_bar @ w + bA_bar @ b_A + bd_bar @ b_d
        assert np.all(np.abs(forward - backward) <= 1e-11 * np.abs(forward))
    u, v, a = (rng.normal(size=c.size) for _ in range(3))
    f_q, w, b_A = f_q[None], w[None], b_A[None]
    compiled._predict(s, trk, u[None], v[None], a[None], nq, modal, b_A)  # with _products, the right-hand side
    compiled._products(wk, trk, modal, b_A, s.e != 0.0, at)
    compiled._rhs(veh, s, u[None], v[None], a[None], nq, at, f_q, w)
    f_q, w, b_A = f_q[0], w[0], b_A[0]
    for K in (1, 5):
        mq, mw, mA = rng.normal(size=(K, nq)), rng.normal(size=(K, W)), rng.normal(size=(K, N))
        lam = np.zeros((K, 3, c.size))
        compiled._rhs_T(veh, trk, s, wk, mq, mw, mA, nq, lam)
        dynamic = slice(0, nq + N)
        forward = mq @ f_q + mw @ w + mA @ b_A
        backward = lam[:, 0, dynamic] @ u[dynamic] + lam[:, 1, dynamic] @ v[dynamic] + lam[:, 2, dynamic] @ a[dynamic]
        assert np.all(np.abs(forward - backward) <= 1e-11 * np.abs(forward))


@pytest.mark.parametrize("formulation, track", [(f, t) for f in ("paper", "full") for t in ("beam", "fe")])
def test_the_products_formed_with_the_shapes_are_the_matrix_products(formulation, track, tmp_path, monkeypatch):
    """The step's products at the wheels that _shapes sums in its loops for one state (the simulation's step)
    equal _products' matrix products with the shapes it formed (the tangent directions'), and c = Lambda^-1 b_A."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case(formulation) if track == "fe" else base(formulation, "static", True)
    rng, c, veh, trk, s, wk = random_step(data)
    N, W = c.N, c.W
    modal, b_A = rng.normal(size=(3, 1, N)), rng.normal(size=(1, N))
    fused, product = np.full((6, 1, W), np.nan), np.zeros((6, 1, W))
    compiled._operator(s.V * 0.03, veh, trk, s, wk, False, modal, b_A, fused)
    c_fused = modal[2].copy()
    modal[2] = 0.0
    compiled._products(wk, trk, modal, b_A, s.e != 0.0, product)
    assert np.array_equal(c_fused, modal[2])
    rows = [0, 1, 3] + ([2, 4, 5] if s.e != 0.0 else [])  # Phi'^T and Phi''^T only in the full formulation
    scale = np.abs(product[rows]).max()
    assert scale > 0.0 and np.abs(fused[rows] - product[rows]).max() <= 1e-13 * scale


@pytest.mark.parametrize("track", ["beam", "fe"])
def test_the_shapes_third_derivative_is_the_slope_of_the_second(track, tmp_path, monkeypatch):
    """The shapes' third x-derivative (for the tangents, a pass of its own in _shapes) against the central
    difference of their second at the wheels moved by +-eps, and the same whether or not the step's products
    are summed with the shapes."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case("full") if track == "fe" else base("full", "static", True)
    rng, c, veh, trk, s, wk = random_step(data)
    N, W = c.N, c.W
    shift, eps = s.V * 0.03, 1e-5
    none = compiled.shapes_only(N, W)
    compiled._shapes(shift, trk, True, compiled.KEPT_THIRD, wk, *none)
    d3 = wk.d3Phi.copy()
    curvature = []
    for sign in (1.0, -1.0):
        compiled._shapes(shift + sign * eps, trk, True, compiled.KEPT_DERIVATIVES, wk, *none)
        curvature.append(wk.ddPhi.copy())
    slope = (curvature[0] - curvature[1]) / (2 * eps)
    assert np.abs(d3).max() > 0.0 and np.abs(d3 - slope).max() <= 1e-5 * np.abs(d3).max()
    fused = rng.normal(size=(3, 1, N)), rng.normal(size=(1, N)), np.zeros((6, 1, W))
    compiled._shapes(shift, trk, True, compiled.KEPT_THIRD, wk, *fused)
    assert np.array_equal(wk.d3Phi, d3)


@pytest.mark.parametrize("track", ["beam", "fe"])
def test_the_products_formed_with_the_shapes_are_those_of_the_shapes(track, tmp_path, monkeypatch):
    """The step's six products at the wheels as _shapes forms them in its loops over the modes, with only Phi
    kept (the simulation's leaner loop on the beam) and with every row kept (the tangents'), against the
    products of the shapes it writes with the modal vectors."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case("full") if track == "fe" else base("full", "static", True)
    rng, c, veh, trk, s, wk = random_step(data)
    N, W = c.N, c.W
    shift = s.V * 0.03
    compiled._shapes(shift, trk, True, compiled.KEPT_DERIVATIVES, wk, *compiled.shapes_only(N, W))
    Phi, dPhi, ddPhi = wk.Phi.copy(), wk.dPhi.copy(), wk.ddPhi.copy()
    modal, b_A = rng.normal(size=(3, 1, N)), rng.normal(size=(1, N))
    mu, cu, lam_c = modal[0, 0], modal[1, 0], trk.inv_lam * b_A[0]
    expected = np.array([Phi @ mu, Phi @ cu, dPhi @ cu, Phi @ lam_c, dPhi @ lam_c, ddPhi @ lam_c])
    for kept in (compiled.KEPT_PHI, compiled.KEPT_DERIVATIVES):
        at = np.zeros((6, 1, W))
        compiled._shapes(shift, trk, True, kept, wk, modal.copy(), b_A, at)
        assert np.abs(wk.Phi - Phi).max() <= 1e-14 * np.abs(Phi).max()
        for row, value in zip(at[:, 0], expected):
            assert np.abs(row - value).max() <= 1e-12 * np.abs(value).max()


@pytest.mark.parametrize("formulation, correction, start", [("full", True, 30.0), ("paper", True, 30.0),
                                                            ("full", False, 30.0), ("full", True, 18.0)])
def test_the_pseudo_loads_are_the_derivative_of_the_coupled_equations(formulation, correction, start):
    """-dR/dp at a state, R = M a + C v + K u - F of Coupling.dense (the definition of the equations), by
    central differences of the assembled system, against the kernel's structured pseudo-loads, for every
    kind of parameter: a term in the equations that the pseudo-loads lack fails here. From the start at 18 m,
    the rear wheel is still off the beam at the state's time, where the residual is zero."""
    data = base(formulation, "static", correction)
    window = {"window": [0.0, 50.0]}  # (the default's, 10-50 m, would leave out the coach starting at 18 m)
    sc = scenario.load(data | {"train": data["train"] | {"start": start}, "output": data["output"] | window})
    params, _ = S.resolve(sc, list(KINDS.values()), OUTPUTS)
    sweeps = S.Sweeps(sc, params, OUTPUTS)
    c = sweeps.coupling
    rng = np.random.default_rng(2)
    step = 100
    t = step * sc.dt
    u, v, a = (rng.normal(size=c.size) * scale for scale in (1e-4, 1e-3, 1e-1))
    v[c.dynamic:], a[c.dynamic:] = 0.0, 0.0
    r, dr, ddr, r3, _, _ = sweeps._inputs(np.array([step]))
    loads = np.zeros((len(params), c.nq + 2 * c.W + c.N))
    ny = len(sweeps.window[0])
    zero = np.zeros((len(params), c.size))
    tangent.at_time(t, r[0], dr[0], ddr[0], r3[0], u, v, a, zero, zero, zero, c.nq, sweeps.vehicle, sweeps.track,
                    sweeps.step, sweeps.work, sweeps.directions, sweeps.probes, sweeps.carbody, loads,
                    np.zeros(ny), np.zeros((len(params), ny)))
    k = c.kinematics(t)
    L_q, L_w, L_A, L_d = np.split(loads, [c.nq, c.nq + c.W, c.nq + c.W + c.N], axis=1)
    pseudo = np.concatenate([L_q, L_A + L_w @ k.Phi.T, L_d + L_w @ k.R.T], axis=1)

    def residual(changes):
        other, _ = build(sc.replaced(changes))
        M, C, K, F = other.dense(other.kinematics(t))
        return M @ a + C @ v + K @ u - F

    for j, p in enumerate(params):
        key = p.name if p.name.startswith(("train.", "track.")) else f"parameters.{p.name}"
        h = 1e-4 * abs(p.value)
        D = [(residual({key: p.value + m * h}) - residual({key: p.value - m * h})) / (2 * m * h) for m in (1, 2)]
        expected = -(4 * D[0] - D[1]) / 3
        assert np.abs(pseudo[j] - expected).max() <= 1e-6 * np.abs(expected).max(), p.name


def test_fe_track(monkeypatch, tmp_path):
    """The modal damping, a moving wheel (paper formulation) and a wheel's stiffness exactly against finite
    differences, with the static correction and the static start; a layer's modulus by finite
    differences, said so; the full formulation refuses a moving wheel (Phi'' jumps at the FE nodes)."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case()
    sc = scenario.load(data)
    wrt = ["track.damping_ratio", "train.speed_kmh", "two_axle_wagon.wheelsets[0].primary.stiffness",
           "track.layers[0].youngs_modulus"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = runtime.sensitivity(sc, wrt=wrt, of=OUTPUTS)
    assert [str(w.message).split(":")[0] for w in caught] == ["track.layers[0].youngs_modulus"]
    assert "finite differences" in str(caught[0].message)
    for name, value in (("track.damping_ratio", 0.05), ("train.speed_kmh", 100.0),
                        ("two_axle_wagon.wheelsets[0].primary.stiffness", sc.parameters[0][4])):
        fd = central_difference(sc, name, value, 1e-3 * value)
        exact = flat(result, "gradient", name)
        assert np.abs(exact - fd).max() / np.abs(fd).max() < 1e-5, name
    # the modulus by the code's central differences (relative step 1e-4) against the test's Richardson-extrapolated
    # ones at ten times the step: where the output depends on it (|elasticity| > 0.01) they agree to 1e-5
    modulus = 1.5e8
    fd = central_difference(sc, "track.layers[0].youngs_modulus", modulus, 1e-3 * modulus)
    given = flat(result, "gradient", "track.layers[0].youngs_modulus")
    significant = np.abs(flat(result, "elasticity", "track.layers[0].youngs_modulus")) > 0.01
    assert significant.any() and np.max(np.abs(given - fd)[significant] / np.abs(fd)[significant]) < 1e-5
    full = scenario.load(fe_case("full"))
    with pytest.raises(S.InputError, match="formulation"):
        runtime.sensitivity(full, wrt=["train.speed_kmh"], of=OUTPUTS)
    check_against_differences(full, runtime.sensitivity(full, wrt=["track.damping_ratio"], of=OUTPUTS),
                              ["track.damping_ratio"])


def test_command_writes_the_pinned_json_and_a_tornado_chart(tmp_path, capsys):
    path = tmp_path / "case.toml"
    path.write_text(as_toml(base()))
    out, png = tmp_path / "s.json", tmp_path / "tornado.png"
    wrt = ["double_deck_coach.carbody.mass", "track.damping_ratio"]
    assert main(["sensitivity", str(path), "--wrt", *wrt, "--of", "carbody_acceleration_rms", "--of",
                 "rail_deflection_rms", "--json", str(out), "--plot", str(png), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["value", "gradient", "elasticity"]
    assert {k: len(v) for k, v in data["value"].items()} == {"carbody_acceleration_rms": 1, "rail_deflection_rms": 2}
    for part in ("gradient", "elasticity"):
        assert {o: list(v) for o, v in data[part].items()} == {o: wrt for o in data["value"]}
    assert data == runtime.sensitivity(path, wrt=wrt, of=["carbody_acceleration_rms", "rail_deflection_rms"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.toml", "s.json", "tornado.png"]
    main(["sensitivity", str(path), "--wrt", wrt[0], "--of", "carbody_acceleration_rms"])
    table = capsys.readouterr().out
    assert "0:double_deck_coach" in table and wrt[0] in table and "elasticity" in table


BAD = [
    (["--wrt", "double_deck_coach.mass"], "not a parameter of double_deck_coach", "carbody.mass"),
    (["--wrt", "china_star_power_car.carbody.mass"], "not in the train", "double_deck_coach"),
    (["--wrt", "track.modes"], "not differentiable", "track.length"),
    (["--wrt", "track.rail.bending_stiffness"], "not a numeric key of the beam", "track.foundation_stiffness"),
    (["--wrt", "train.start"], "not a parameter here", "train.speed_kmh"),
    (["--of", "peak_acceleration"], "not an output", "wheel_unloading_rate_rms"),
]


@pytest.mark.parametrize("change, words, listed", BAD)
def test_bad_names_exit_2_listing_the_valid_ones(tmp_path, capsys, change, words, listed):
    path = tmp_path / "case.toml"
    path.write_text(as_toml(base()))
    args = {"--wrt": ["track.damping_ratio"], "--of": ["carbody_acceleration_rms"]}
    args[change[0]] = [change[1]]
    out = tmp_path / "s.json"
    assert main(["sensitivity", str(path), *sum(([k, *v] for k, v in args.items()), []), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert words in err and listed in err and "Traceback" not in err
    assert not out.exists()


HERTZ = {"model": "hertz"}
DIP = {"kind": "dip", "depth": 3e-4, "length": 1.0, "position": 36.0}  # an impact under the leading wheels


@pytest.mark.parametrize("correction", [True, False])
def test_hertz_gradient_equals_central_differences_and_reverse(correction):
    """The kinematic static start, contact kept throughout: every kind of parameter."""
    sc = scenario.load(base(correction=correction, contact=HERTZ))
    names = list(KINDS.values())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no contact opens here
        forward = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="forward")
        reverse = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="reverse")
    check_against_differences(sc, forward, names)
    for name in names:
        f, r = flat(forward, "gradient", name), flat(reverse, "gradient", name)
        assert np.abs(f - r).max() <= 1e-9 * np.abs(f).max(), name


def test_hertz_constant_and_wheel_radius():
    """G matters at a dip; the wheel radius, through G = 4.57e-8 R^-0.149, against differences of the simulation."""
    sc = scenario.load(base(contact=HERTZ | {"hertz_constant": 5.0e-8}, irregularity=DIP))
    check_against_differences(sc, runtime.sensitivity(sc, wrt=["contact.hertz_constant"], of=OUTPUTS),
                              ["contact.hertz_constant"])
    by_radius = scenario.load(base(contact=HERTZ | {"wheel_radius": 0.45}, irregularity=DIP))
    # G varies as R^-0.149: the outputs' elasticities to R are 0.149 times those to G, a few 1e-3 here
    check_against_differences(by_radius, runtime.sensitivity(by_radius, wrt=["contact.wheel_radius"], of=OUTPUTS),
                              ["contact.wheel_radius"], matters=1e-3)


def test_hertz_rest_start_warns_when_a_contact_opens():
    """The start at rest on a 1 mm harmonic: the wheels over the crests lose contact in the first steps. The
    gradient is still the discrete solution's (its contact history held), and a warning says so."""
    data = base(initial="rest", contact=HERTZ)
    data["solver"] |= {"duration": 0.005}
    data["output"] |= {"every": 1, "window": [1.0, 55.0]}
    sc = scenario.load(data)
    names = ["double_deck_coach.carbody.mass", "double_deck_coach.bogies[0].offset", "track.foundation_stiffness",
             "contact.wheel_radius"]
    with pytest.warns(UserWarning, match="left the rail"):
        forward = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="forward")
    with pytest.warns(UserWarning, match="left the rail"):
        reverse = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="reverse")
    check_against_differences(sc, forward, names)
    for name in names:
        f, r = flat(forward, "gradient", name), flat(reverse, "gradient", name)
        assert np.abs(f - r).max() <= 1e-9 * np.abs(f).max(), name


def test_hertz_plain_static_start_and_contact_names_are_refused(tmp_path, capsys):
    path = tmp_path / "case.toml"
    short = {"kind": "harmonic", "amplitude": 0.002, "wavelength": 0.6}  # the wheels cannot follow it at speed
    path.write_text(as_toml(base(contact=HERTZ, irregularity=short)))
    args = ["--wrt", "track.damping_ratio", "--of", "carbody_acceleration_rms"]
    assert main(["sensitivity", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert "solver.initial" in err and 'initial = "rest"' in err and "Traceback" not in err
    path.write_text(as_toml(base()))
    assert main(["sensitivity", str(path), "--wrt", "contact.hertz_constant", *args[2:]]) == 2
    assert 'model = "hertz"' in capsys.readouterr().err
    path.write_text(as_toml(base(contact=HERTZ | {"hertz_constant": 5e-8})))
    assert main(["sensitivity", str(path), "--wrt", "contact.wheel_radius", *args[2:]]) == 2
    assert "use contact.hertz_constant" in capsys.readouterr().err


def test_bad_override_and_several_problems_at_once(tmp_path, capsys):
    path = tmp_path / "case.toml"
    path.write_text(as_toml(base(parameters={"double_deck_coach.carbody.mass": "heavy"})))
    assert main(["sensitivity", str(path), "--wrt", "track.damping_ratio", "--of", "carbody_acceleration_rms"]) == 2
    assert 'parameters."double_deck_coach.carbody.mass": must be a finite number' in capsys.readouterr().err
    path.write_text(as_toml(base(output={"probes": []})))
    assert main(["sensitivity", str(path), "--wrt", "x.y", "--wrt", "track.modes", "--of", "rail_deflection_rms"]) == 2
    err = capsys.readouterr().err
    assert "needs rail probes" in err and "'x.y' names vehicle 'x'" in err and "track.modes" in err




@pytest.mark.parametrize("kept", [None, 0, 3])
def test_the_reverse_sweep_across_checkpoint_segments(monkeypatch, kept):
    """With a checkpoint every 30 steps, 200 steps are 7 segments, each replayed from its checkpoint and its
    solved unknowns, kept from the primal pass (``kept`` segments' worth of KEPT_BYTES: None all of them) or
    recomputed: the reverse gradient still equals the forward one, the primal runs once more for each segment
    not kept, and no segment holds more than CHUNK + 1 states (the memory of a segment, not of the run)."""
    sc = scenario.load(base())
    names = [KINDS["mass"], KINDS["speed"], "track.foundation_stiffness"]
    forward = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="forward")
    monkeypatch.setattr(S, "CHUNK", 30)
    if kept is not None:
        size = S.Sweeps(sc, [], OUTPUTS).coupling.size
        monkeypatch.setattr(S, "KEPT_BYTES", kept * 30 * size * 8)
    held, primal_runs = [], []
    adjoint, primal = tangent.adjoint, tangent.primal

    def recording(times, r, dr, ddr, r3, states, *rest):
        held.append(len(states))
        return adjoint(times, r, dr, ddr, r3, states, *rest)

    def counting(times, *rest):
        primal_runs.append(times.size)
        return primal(times, *rest)

    monkeypatch.setattr(tangent, "adjoint", recording)
    monkeypatch.setattr(tangent, "primal", counting)
    reverse = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="reverse")
    assert len(held) == 7 and max(held) == 31
    assert len(primal_runs) == 7 + (0 if kept is None else 7 - kept)
    for name in names:
        f, r = flat(forward, "gradient", name), flat(reverse, "gradient", name)
        assert np.abs(f - r).max() <= 1e-8 * np.abs(f).max(), name


def test_replayed_states_are_the_primal_states():
    """tangent.replay makes from a run's solved unknowns the very states the run stepped through (bit for bit:
    the reverse sweep's states are the primal's)."""
    sc = scenario.load(base())
    sweeps = S.Sweeps(sc, [], OUTPUTS)
    c = sweeps.coupling
    (u, v, a), *_ = sweeps.initial()
    start = np.stack([u, v, a])
    steps = 1 + np.arange(50)
    ends, solved = [], np.empty((steps.size, c.size))
    for n in (25, 50):  # the state after 25 and after 50 steps
        state = start.copy()
        sweeps._primal(steps[:n], state, np.zeros(0, dtype=np.int64), np.zeros((0, 1)), solved if n == 50 else
                       np.empty((0, c.size)))
        ends.append(state)
    states = np.empty((steps.size + 1, 3, c.size))
    states[0] = start
    tangent.replay(solved, c.nq + c.N, sweeps.step, states)
    assert np.array_equal(states[25], ends[0]) and np.array_equal(states[50], ends[1])
    assert not np.array_equal(states[25], states[50])


def test_auto_takes_the_sweep_with_fewer_directions(monkeypatch):
    """forward (one tangent a parameter) while the parameters are no more than the output entries plus 2 (the
    reverse sweep's extra work: its primal pass and the operator formed again), else reverse (one adjoint an
    output entry)."""
    class Chosen(Exception):
        pass

    def sweep(mode):
        def run(self):
            raise Chosen(mode)
        return run

    monkeypatch.setattr(S.Sweeps, "forward", sweep("forward"))
    monkeypatch.setattr(S.Sweeps, "reverse", sweep("reverse"))
    sc = scenario.load(base())
    chosen = []
    for count in (1, 3, 4):  # parameters, against one output entry (one vehicle): 1 and 3 <= 1 + 2, 4 > 3
        with pytest.raises(Chosen) as info:
            runtime.sensitivity(sc, wrt=list(KINDS.values())[:count], of=["carbody_acceleration_rms"])
        chosen.append(str(info.value))
    assert chosen == ["forward", "forward", "reverse"]


def test_a_parameter_applies_to_every_car_of_its_type():
    """Two coaches and a power car: ``double_deck_coach.carbody.mass`` moves both coaches, in the gradient as in
    the differences (which replace the value for the type)."""
    data = base(train={"vehicles": ["double_deck_coach", "china_star_power_car", "double_deck_coach"],
                       "speed_kmh": 250.0, "start": 95.0}, track=dict(TRACK, length=120.0, modes=30),
                output={"probes": [60.0], "every": 2, "window": [10.0, 110.0]})
    sc = scenario.load(data)
    name = "double_deck_coach.carbody.mass"
    result = runtime.sensitivity(sc, wrt=[name], of=OUTPUTS)
    check_against_differences(sc, result, [name])
    gradient = result["gradient"]["carbody_acceleration_rms"][name]
    assert abs(gradient[0]) > 0 and abs(gradient[2]) > 0  # each coach's own mass


@pytest.mark.parametrize("track", ["no correction", "hertz"])
def test_fe_track_without_the_correction_and_with_hertz_contact(track, monkeypatch, tmp_path):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = fe_case(correction=track != "no correction")
    if track == "hertz":
        data["contact"] = HERTZ
        data["solver"] = {k: v for k, v in data["solver"].items() if k != "formulation"}
    sc = scenario.load(data)
    names = ["track.damping_ratio", "two_axle_wagon.wheelsets[0].primary.stiffness", "two_axle_wagon.carbody.mass"]
    check_against_differences(sc, runtime.sensitivity(sc, wrt=names, of=OUTPUTS), names)


def test_the_p_norms_derivative_is_what_central_differences_converge_to():
    """The p-norm (p = 8) of the unloading rate and of the rail deflection: the error of central differences
    against the exact derivative falls as h^4 (Richardson-extrapolated differences), the order fitted over
    three steps, so the exact value is their limit."""
    sc = scenario.load(base(contact=HERTZ))
    of = ["wheel_unloading_rate_pnorm", "rail_deflection_pnorm"]
    name, value = "track.bending_stiffness", 1.33e7
    result = runtime.sensitivity(sc, wrt=[name], of=of, mode="forward")
    exact = np.concatenate([result["gradient"][o][name] for o in of])
    J = np.concatenate([result["value"][o] for o in of])
    peaks = results.summary(simulate(sc))
    counted = [v is not None for v in peaks["peak_wheel_unloading_rate"].values()]
    assert np.all(np.array(result["value"]["wheel_unloading_rate_pnorm"])[counted] <=
                  np.array([v for v in peaks["peak_wheel_unloading_rate"].values() if v is not None]))  # a norm <= peak

    steps = np.array([2e-2, 1e-2, 5e-3])
    errors = []
    for rel in steps:
        D = [(written_out(simulate(sc.replaced({name: value * (1 + k * rel)})), of)
              - written_out(simulate(sc.replaced({name: value * (1 - k * rel)})), of)) / (2 * k * rel * value)
             for k in (1, 2)]
        errors.append(np.max(np.abs((4 * D[0] - D[1]) / 3 - exact) * value / J))
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 3.5 < order < 4.5, (order, errors)

