"""Hertz wheel-rail contact (runtime/step/contact.py): an independent solve_ivp reference with events, the limit
G -> 0, energy through flights and landings, rough track at speed, the three steppers, the contact
equation, the static start, and bad input."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp

from runtime import scenario
from runtime.cli import main
from runtime.outputs import results
from runtime.simulation import build, default_stepper, simulate
from runtime.step import contact
from runtime.step.coupling import DenseStepper, StructuredStepper
from scenarios import as_toml

BEAM = {"model": "beam", "length": 120.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
        "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 60}
# a two-axle wagon over rigid rail (far beyond a short beam section: rail there is rigid) and a cosine dip
DIP = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 150.0, "start": 100.0},
       "track": {**BEAM, "length": 10.0, "modes": 4},
       "irregularity": {"kind": "dip", "depth": 0.003, "length": 1.5, "position": 101.0},
       "contact": {"model": "hertz"}, "solver": {"dt": 2e-5, "duration": 0.1}}


def crossings(t, delta):
    """Times at which delta changes sign, linearly interpolated, in order."""
    i = np.flatnonzero(np.sign(delta[1:]) != np.sign(delta[:-1]))
    return t[i] - delta[i] * (t[i + 1] - t[i]) / (delta[i + 1] - delta[i])


def reference(sc):
    """The wagon on its Hertz springs over rigid rail, written apart from the steppers: the generated
    module's matrices, M q'' + C q' + K q = Kc z + Cc z', m z'' = P_s - P - k1 z - c1 z' + Kc^T q + Cc^T q',
    P = 2 ((G (P_s/2)^(2/3) + z - r) / G)^(3/2) where positive, integrated by DOP853 to 1e-11, restarted
    at every loss of contact and landing (terminal events). Returns the front wheel's peak force and the
    times of its contact changes."""
    mod, p, tr, G = sc.modules[0], sc.parameters[0], sc.train, sc.contact.constant
    M, C, K, Kc, Cc = (f(p) for f in (mod.mass_matrix, mod.damping_matrix, mod.stiffness_matrix,
                                      mod.wheel_stiffness_coupling, mod.wheel_damping_coupling))
    m, k1, c1, Ps = (np.asarray(f(p)) for f in (mod.wheel_masses, mod.wheel_primary_stiffness,
                                                mod.wheel_primary_damping, mod.static_wheel_loads))
    nq, W = len(M), len(m)

    def delta(t, y):
        return G * (Ps / 2) ** (2 / 3) + y[nq:nq + W] - sc.irregularity.profile(tr.x0 + tr.speed * t)[0]

    def rhs(t, y):
        q, z, qd, zd = np.split(y, [nq, nq + W, 2 * nq + W])
        P = 2 * (np.maximum(delta(t, y), 0) / G) ** 1.5
        return np.concatenate([qd, zd, np.linalg.solve(M, Kc @ z + Cc @ zd - C @ qd - K @ q),
                               (Ps - P - k1 * z - c1 * zd + Kc.T @ q + Cc.T @ qd) / m])

    events = [lambda t, y, w=w: delta(t, y)[w] for w in range(W)]
    for event in events:
        event.terminal = True
    t, y, changes, peak = 0.0, np.zeros(2 * (nq + W)), [], 0.0
    while True:
        sol = solve_ivp(rhs, (t, sc.duration), y, method="DOP853", rtol=1e-11, atol=1e-14, events=events,
                        max_step=2e-5, dense_output=True)
        fine = np.linspace(t, sol.t[-1], max(2, int((sol.t[-1] - t) / 1e-7)))
        front = (G * (Ps[0] / 2) ** (2 / 3) + sol.sol(fine)[nq]
                 - sc.irregularity.profile(tr.x0[0] + tr.speed * fine)[0])
        peak = max(peak, float(np.max(2 * (np.maximum(front, 0) / G) ** 1.5)))
        if sol.status != 1:
            return peak, np.array(changes)
        t, w = min((te[0], w) for w, te in enumerate(sol.t_events) if len(te))
        if w == 0:
            changes.append(t)
        y = sol.sol(t)
        nudge = solve_ivp(rhs, (t, t + 1e-8), y, method="DOP853", rtol=1e-12, atol=1e-15)  # past the event
        t, y = nudge.t[-1], nudge.y[:, -1]


def test_a_wheelset_jumping_a_dip_on_rigid_rail_against_solve_ivp_with_events():
    """The front wheel leaves the rail in the dip, lands, and bounces: the peak force, and the time of every
    loss of contact and landing (so the flight times), converge to the reference at second order in dt;
    the first flight is within dt / 20 of it."""
    sc = scenario.load(DIP)
    peak, changes = reference(sc)
    assert len(changes) >= 4  # at least two flights
    force, times = [], []
    for dt in (4e-5, 2e-5, 1e-5):
        ds = simulate(sc.replaced({"solver.dt": dt}))
        force.append(abs(ds.wheel_load.values[:, 0].max() - peak) / peak)
        found = crossings(ds.time.values, ds.contact_compression.values[:, 0])
        assert found.shape == changes.shape
        assert np.abs(found[:2] - changes[:2]).max() < dt / 20
        times.append(np.abs(found - changes).max())
        assert ds.wheel_load.values.min() >= 0.0
    for errors in (force, times):
        order = np.polyfit(np.log([4, 2, 1]), np.log(errors), 1)[0]
        assert 1.6 < order < 2.5, (errors, order)  # 2, and the sampled peak's own O(dt^2)
    assert force[-1] < 1e-4 and times[-1] < 1e-6


def gentle(**changes):
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 120.0, "start": 30.0},
            "track": {**BEAM, "static_correction": False},
            "irregularity": {"kind": "harmonic", "amplitude": 0.0005, "wavelength": 30.0},
            "contact": {"model": "hertz"}, "solver": {"dt": 2.5e-5, "duration": 1.0}}
    return scenario.load(data).replaced(changes)


def test_on_gentle_track_hertz_agrees_with_compatibility_and_tends_to_it_as_G_goes_to_zero():
    """Over the window, the Hertz wheel loads are within 1 % of the peak of the compatibility ones, and
    the difference falls as the contact stiffens (G / 4, G / 16). Without the static correction: with it,
    the wheel's inertia on the residual deflection, which compatibility neglects, is in the Hertz model."""
    sc = gentle()
    compatible = simulate(sc.replaced({"contact.model": "compatibility"}))
    counted = compatible.in_window_wheel.values == 1
    P = compatible.wheel_load.values
    differences = []
    for factor in (1, 4, 16):
        ds = simulate(sc.replaced({"contact.hertz_constant": sc.contact.constant / factor}))
        differences.append(np.abs(ds.wheel_load.values - P)[counted].max())
    assert differences[0] < 0.01 * P[counted].max()
    order = np.polyfit(np.log([1, 4, 16]), -np.log(differences), 1)[0]  # difference ~ G^order
    assert differences[0] > differences[1] > differences[2] and order > 0.4, (differences, order)


def test_rough_short_wave_track_at_300_kmh_loses_contact_without_negative_loads(tmp_path):
    """A rough sample with wavelengths down to 0.1 m: the wheels leave the rail, the summary says for how
    long (contact_loss, the key the compatibility model's tension flag uses) and the table names the wheels;
    the rows are not INVALID (the contact model holds)."""
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 300.0, "start": 30.0},
            "track": {**BEAM, "modes": 120},
            "irregularity": {"kind": "psd", "spectrum": "fra4", "wavelength_min": 0.1,
                             "wavelength_max": 30.0, "seed": 3},
            "contact": {"model": "hertz"}, "solver": {"dt": 2.5e-5}}
    ds = simulate(data)
    assert ds.wheel_load.values.min() >= 0.0
    summary = results.summary(ds)
    lost = {w: s for w, s in summary["contact_loss"].items() if s > 0}
    assert lost and summary["contact"] == "hertz"
    counted = ds.in_window_wheel.values == 1
    for w, seconds in lost.items():
        k = list(ds.wheel.values).index(w)
        flying = (ds.contact_compression.values[:, k] <= 0) & counted[:, k]
        assert seconds == pytest.approx(flying.sum() * float(ds.time[1] - ds.time[0]))
        assert np.all(ds.wheel_load.values[flying, k] == 0.0)
    table = results.format_summary(summary)
    assert all(f"wheel {w} leaves the rail" in table for w in lost) and "INVALID" not in table


def energy(coupling, u, v):
    """Kinetic + strain + gravity (the constant loads F) + contact energy, over [q; A; z] with delta."""
    M, _, K, F, _ = coupling.hertz_dense(coupling.kinematics(0.0))
    n = coupling.dynamic
    x, delta = u[:n], u[n:]
    return 0.5 * v[:n] @ M @ v[:n] + 0.5 * x @ K @ x - F @ x + coupling.contact.energy(delta).sum()


def test_a_conservative_case_keeps_its_energy_through_flights_and_landings_to_second_order():
    """No dampers, no track damping, the wagon standing (1e-6 km/h) with its front wheel over a dip
    deeper than the static compression, started at rest: the wheel falls, lands and bounces; the largest
    energy error over the run falls at the scheme's order (2) in dt."""
    overrides = {f"two_axle_wagon.wheelsets[{i}].primary.damping": 0.0 for i in (0, 1)}
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 1e-6, "start": 10.0},
            "track": {**BEAM, "length": 20.0, "modes": 10, "damping_ratio": 0.0, "static_correction": False},
            "irregularity": {"kind": "dip", "depth": 0.0004, "length": 2.0, "position": 8.5},
            "contact": {"model": "hertz"}, "solver": {"dt": 4e-5, "duration": 0.05, "initial": "rest"},
            "parameters": overrides}
    errors = []
    for dt in (4e-5, 2e-5, 1e-5):
        coupling, newmark = build(scenario.load(data).replaced({"solver.dt": dt}))
        step = StructuredStepper(coupling, newmark)
        u, v, a = coupling.initial_state("rest")
        assert u[coupling.dynamic] < 0  # the front wheel starts off the rail
        E0, landed, worst = energy(coupling, u, v), 0, 0.0
        for i in range(1, int(round(0.05 / dt)) + 1):
            u, v, a, _ = step.step(i * dt, u, v, a)
            worst = max(worst, abs(energy(coupling, u, v) - E0))
            landed += u[coupling.dynamic] > 0
        assert landed > 0
        errors.append(worst / abs(E0))
    order = np.polyfit(np.log([4, 2, 1]), np.log(errors), 1)[0]
    assert 1.7 < order < 2.3, (errors, order)


FE = {"model": "fe", "length": 12.0, "element_size": 0.3, "width": 3.0, "modes": 6, "damping_ratio": 0.05,
      "ends": "rollers", "rail": {"bending_stiffness": 1.33e7, "mass_per_length": 121.3},
      "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
      "layers": [{"name": name, "thickness": h, "youngs_modulus": e, "poisson_ratio": nu, "density": rho}
                 for name, h, e, nu, rho in (("ballast", 0.3, 1.5e8, 0.27, 1800.0), ("bed", 0.6, 1.2e8, 0.28, 1950.0))]}


@pytest.mark.parametrize("track", ["beam", "fe"])
def test_compiled_structured_and_dense_steps_agree(track, tmp_path, monkeypatch):
    """Beam and FE tracks with the static correction, a wheel leaving the rail: the compiled step, the
    NumPy structured step and the whole nonlinear system solved by Newton every step agree to 1e-9."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 150.0, "start": 9.0},
            "track": {**BEAM, "length": 30.0, "modes": 30} if track == "beam" else FE,
            "irregularity": {"kind": "dip", "depth": 0.006, "length": 1.0, "position": 8.5},
            "contact": {"model": "hertz"}, "solver": {"dt": 2e-5, "duration": 0.04}}
    sc = scenario.load(data)
    runs = {name: simulate(sc, stepper=s) for name, s in (("compiled", default_stepper),
                                                           ("structured", StructuredStepper), ("dense", DenseStepper))}
    assert (runs["dense"].contact_compression.values[:, 0] <= 0).any()
    for name in ("compiled", "structured"):
        for signal in ("wheel_load", "wheel_displacement", "contact_compression", "displacement", "modal_coordinate"):
            a, b = runs[name][signal].values, runs["dense"][signal].values
            assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), (name, signal)


def test_the_contact_equation_of_a_step():
    """solve_compression: delta + T P(delta) = c to rounding, from a guess far off, with wheels in and out
    of contact; the iterations converge quadratically (few of them)."""
    G = contact.zhai_constant(0.43)
    h = contact.Hertz(G, 0.43)
    rng = np.random.default_rng(1)
    for trial in range(20):
        W = 1 + trial % 8
        B = rng.normal(size=(W, W)) * 1e-5
        T = B @ B.T + np.eye(W) * 2e-9
        delta_s = h.compression(np.full(W, 1.2e5))
        c = delta_s + T @ np.full(W, 1.2e5) + rng.normal(size=W) * 2e-4
        delta = np.zeros(W)
        iterations = contact.solve_compression(T, c, G, delta, 1e-10 * delta_s[0], 60)
        assert 0 < iterations <= 25
        assert np.abs(delta + T @ h.force(delta) - c).max() <= 1e-12 * np.abs(c).max()
    assert contact.zhai_constant(0.43) == pytest.approx(4.57e-8 * 0.43**-0.149)
    assert h.stiffness(1e-4) == pytest.approx((h.force(1e-4 + 1e-10) - h.force(1e-4 - 1e-10)) / 2e-10, rel=1e-6)


def test_a_car_creeping_on_smooth_rail_starts_in_equilibrium():
    """Static start with Hertz contact: at 1 km/h on smooth rail the loads hold to 5e-4 of the static load."""
    data = {"train": {"vehicles": ["china_star_power_car"], "speed_kmh": 1.0, "start": 70.0}, "track": BEAM,
            "contact": {"model": "hertz"}, "solver": {"dt": 2e-4, "duration": 0.5}}
    ds = simulate(data)
    assert np.abs(ds.wheel_load.values / ds.static_wheel_load.values - 1).max() < 5e-4
    assert ds.attrs["contact"] == "hertz" and ds.contact_compression.attrs["units"] == "m"


BAD = [
    ({"model": "hertz", "hertz_constant": 0.0}, "contact.hertz_constant", "m/N^(2/3)"),
    ({"model": "hertz", "hertz_constant": -1e-8}, "contact.hertz_constant", "m/N^(2/3)"),
    ({"model": "hertz", "wheel_radius": 0.0}, "contact.wheel_radius", "in m"),
    ({"model": "hertz", "wheel_radius": -0.4}, "contact.wheel_radius", "in m"),
    ({"model": "herz"}, "contact.model", 'model = "compatibility"'),
    ({"model": "compatibility", "hertz_constant": -5e-8}, "contact.hertz_constant", "m/N^(2/3)"),
    ({"model": "hertz", "stiffness": 1e9}, "contact.stiffness", "hertz_constant"),
]


@pytest.mark.parametrize("table, where, fix", BAD)
def test_bad_contact_input_exits_2_with_key_and_fix(table, where, fix, tmp_path, capsys):
    path = tmp_path / "case.toml"
    path.write_text(as_toml({**DIP, "contact": table}))
    out = tmp_path / "r.nc"
    assert main(["simulate", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert where in err and fix in err and "Traceback" not in err
    assert not out.exists()


def test_the_paper_formulation_is_refused_with_hertz_contact():
    with pytest.raises(scenario.InputError, match="solver.formulation.*compatibility contact only"):
        scenario.load({**DIP, "solver": {**DIP["solver"], "formulation": "paper"}})
    # the default G from the default wheel radius, 0.43 m, by Zhai's G = 4.57e-8 R^-0.149 (docs/validation.md sec. 10)
    assert scenario.load(DIP).contact.constant == pytest.approx(4.57e-8 * 0.43**-0.149, rel=1e-15)


def test_a_contact_solve_that_does_not_converge_ends_with_exit_1_naming_the_step(tmp_path, capsys, monkeypatch):
    """The compiled step's Newton iterations cut to one: the contact solve cannot converge once the wheels meet
    the dip; the command ends with exit 1, names the file, the step and its time, and leaves no output."""
    from runtime.step import compiled

    monkeypatch.setattr(compiled, "MAX_ITERATIONS", 1)
    path = tmp_path / "dip.toml"
    path.write_text(as_toml(DIP))
    out = tmp_path / "r.nc"
    assert main(["simulate", str(path), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    import re

    found = re.search(rf"{re.escape(str(path))}: the Hertz contact did not converge at step (\d+) \(t = ([0-9.e-]+) s\)", err)
    assert found and "Traceback" not in err, err
    step, time = int(found.group(1)), float(found.group(2))
    assert time == pytest.approx(step * 2e-5, rel=1e-5) and 1 < step < 0.1 / 2e-5
    assert not out.exists()
