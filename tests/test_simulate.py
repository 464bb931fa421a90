"""The coupled simulation: against an independent solution, convergence, statics, the file format, bad input."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import solve_ivp

import runtime
from modelgen.errors import InputError
from runtime import scenario
from runtime.simulation import simulate
from runtime.step.coupling import DenseStepper
from scenarios import cli

ROOT = Path(__file__).parent.parent
TRACK = {"model": "beam", "length": 60.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
         "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 30}


def base(**tables):
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 250.0, "start": -2.0},
            "track": dict(TRACK), "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 12.0},
            "solver": {"dt": 5e-4, "duration": 0.4}, "output": {"probes": [20.0, 30.0]}}
    for name, table in tables.items():
        data[name] = {**data.get(name, {}), **table}
    return data


@pytest.mark.parametrize("formulation", ["paper", "full"])
def test_two_axle_wagon_against_an_independent_solution(formulation):
    """The wagon's body, its two wheels and the beam modes written out by hand from the physics
    (nothing from runtime/ or generated/), integrated by an explicit Runge-Kutta method. The static
    correction comes from a different closed form than the code's: the pinned beam's static Green's
    function by images of the infinite beam's (Hetenyi 1946), G(x, xi) = sum_j g(x - xi - 2jL) - g(x + xi - 2jL),
    less the modal sum; the full formulation adds the convective terms of docs/validation.md sec. 4."""
    wagon = tomllib.loads((ROOT / "modelgen/vehicles/two_axle_wagon.toml").read_text())
    Mc, Jc = wagon["carbody"]["mass"], wagon["carbody"]["pitch_inertia"]
    axles = wagon["wheelsets"]
    l = np.array([w["offset"] for w in axles])
    mw = np.array([w["mass"] for w in axles])
    k1 = np.array([w["primary"]["stiffness"] for w in axles])
    c1 = np.array([w["primary"]["damping"] for w in axles])
    g = 9.81
    Ps = Mc * g / 2 + mw * g  # symmetric wagon: half the body on each axle
    e = {"paper": 0.0, "full": 1.0}[formulation]

    L, EI, m, k, xi, N = 40.0, 1.33e7, 1500.0, 9.4e7, 0.05, 25
    V, start, amp, lam = 160 / 3.6, -1.0, 0.001, 8.0
    n = np.arange(1, N + 1)
    kn = n * np.pi / L
    omega = np.sqrt((EI * kn**4 + k) / m)
    x0 = start - wagon["vehicle"]["length"] / 2 + l  # wheel positions at t = 0
    beta = (k / (4 * EI)) ** 0.25

    def modes(x):
        inside = (x >= 0) & (x <= L)
        a = np.sqrt(2 / (m * L)) * inside
        sine, cosine = np.sin(np.outer(kn, x)), np.cos(np.outer(kn, x))
        return a * sine, a * kn[:, None] * cosine, -a * kn[:, None] ** 2 * sine

    images = 2 * L * np.array([-1.0, 0.0, 1.0])[:, None, None]

    def residual(x, xi_, Phi_x, Phi_xi):
        """R(x, xi) = G - sum_n Phi_n(x) Phi_n(xi) / omega_n^2, G by images; Phi_x, Phi_xi the modes there."""
        x, xi_ = x[:, None], xi_[None, :]
        s = np.concatenate([x - xi_ - images, -(x + xi_ - images)])  # the second set enters with a minus sign
        a = np.abs(s)
        inf = beta / (2 * k) * np.exp(-beta * a) * (np.cos(beta * s) + np.sin(beta * a))
        G = inf[:3].sum(axis=0) - inf[3:].sum(axis=0)
        R = G - Phi_x.T @ (Phi_xi / omega[:, None] ** 2)
        return R * ((x >= 0) & (x <= L) & (xi_ >= 0) & (xi_ <= L))

    def solve(t, y):
        """(accelerations, wheel loads P, residual deflections d) from the state."""
        zc, pc, A = y[0], y[1], y[2:N + 2]
        vzc, vpc, vA = y[N + 2], y[N + 3], y[N + 4:]
        x = x0 + V * t
        Phi, dPhi, ddPhi = modes(x)
        psi = 2 * np.pi * x / lam
        r, dr, ddr = amp * np.sin(psi), amp * 2 * np.pi / lam * np.cos(psi), -amp * (2 * np.pi / lam) ** 2 * np.sin(psi)
        z0 = Phi.T @ A + r  # z = z0 + d with d = R P
        vz = Phi.T @ vA + e * V * (dPhi.T @ A) + V * dr
        known_acc = e * (2 * V * (dPhi.T @ vA) + V**2 * (ddPhi.T @ A)) + V**2 * ddr
        modal_free = -2 * xi * omega * vA - omega**2 * A  # A'' = modal_free + Phi P
        # P = Ps + k1 (zc + l pc - z0 - d) + c1 (vzc + l vpc - vz) - mw (Phi^T A'' + known_acc), d = R P
        R = residual(x, x, Phi, Phi)
        P1 = Ps + k1 * (zc + l * pc - z0) + c1 * (vzc + l * vpc - vz) - mw * (Phi.T @ modal_free + known_acc)
        P = np.linalg.solve(np.eye(2) + k1[:, None] * R + mw[:, None] * (Phi.T @ Phi), P1)
        d = R @ P
        spring = k1 * (zc + l * pc - z0 - d) + c1 * (vzc + l * vpc - vz)  # on the body upward, on the wheel downward
        acc = np.concatenate([[-spring.sum() / Mc, -(l * spring).sum() / Jc], modal_free + Phi @ P])
        return acc, P, d

    def rhs(t, y):
        return np.concatenate([y[N + 2:], solve(t, y)[0]])

    duration, probe = 0.8, 15.0
    times = np.linspace(0, duration, 161)
    ref = solve_ivp(rhs, (0, duration), np.zeros(2 * N + 4), method="DOP853", t_eval=times, rtol=1e-10, atol=1e-13,
                    max_step=2e-4)
    # at rest, but for the massless residual deflection d = R P, which the equations fix at t = 0
    at_probe = modes(np.array([probe]))[0]
    ref_rail = np.array([at_probe[:, 0] @ y[2:N + 2] + residual(np.array([probe]), x0 + V * t, at_probe,
                                                               modes(x0 + V * t)[0])[0] @ solve(t, y)[1]
                         for t, y in zip(ref.t, ref.y.T)])
    ref_acc = np.array([solve(t, y)[0][0] for t, y in zip(ref.t, ref.y.T)])

    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 160.0, "start": start},
            "track": {**TRACK, "length": L, "modes": N, "damping_ratio": xi},
            "irregularity": {"kind": "harmonic", "amplitude": amp, "wavelength": lam},
            "solver": {"dt": 1e-4, "duration": duration, "formulation": formulation, "initial": "rest"},
            "output": {"probes": [probe], "every": 50}}
    ds = simulate(data)
    assert np.allclose(ds.time, times)
    rail, acc = ds.rail_deflection[:, 0].values, ds.carbody_acceleration[:, 0].values
    # found: 2.5e-5 and 6e-5 of the peaks (Newmark's period error at dt = 1e-4 against DOP853 at 1e-10)
    assert np.abs(rail - ref_rail).max() < 1e-4 * np.abs(ref_rail).max()
    assert np.abs(acc - ref_acc).max() < 2.5e-4 * np.abs(ref_acc).max()


def test_newmark_order_is_two():
    """Differences of runs at dt, dt/2, dt/4, dt/8 against dt/32, read at common times: the fitted slope."""
    data = base(solver={"duration": 0.2})
    steps = [8e-4, 4e-4, 2e-4, 1e-4]
    fine = 2.5e-5

    def rail(dt):
        run = {**data, "solver": {"dt": dt, "duration": 0.2}, "output": {"probes": [20.0], "every": int(round(8e-4 / dt))}}
        return simulate(run).rail_deflection[:, 0].values

    reference = rail(fine)
    errors = [np.abs(rail(dt) - reference).max() for dt in steps]
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert abs(slope - 2) < 0.15, (slope, errors)  # average acceleration (beta = 1/4, gamma = 1/2) is second order


def test_quasi_static_deflection_equals_the_static_solution():
    """At 1 km/h, from the static start, the rail deflection at every probe equals the static
    deflection of the pinned beam on its foundation under the wheel loads, by the closed form of
    tests/beams.py (images of the infinite beam), both at the start and after 3 s: the modes and the
    static correction together carry the whole static flexibility."""
    from beams import pinned_flexibility

    data = {"train": {"vehicles": ["manchester_benchmark"], "speed_kmh": 1.0, "start": 42.5},
            "track": TRACK, "solver": {"dt": 1e-3, "duration": 3.0},
            "output": {"probes": list(np.linspace(20, 40, 11))}}
    sc = scenario.load(data)
    ds = simulate(sc)
    for i in (0, -1):
        x_w = ds.wheel_start_position.values + sc.speed * float(ds.time[i])
        G = pinned_flexibility(np.array(sc.probes), x_w, TRACK["length"], TRACK["foundation_stiffness"],
                               TRACK["bending_stiffness"])
        static = G @ ds.wheel_load[i].values
        assert np.allclose(ds.rail_deflection[i].values, static, rtol=1e-3, atol=1e-4 * static.max())


@pytest.mark.parametrize("formulation, correction", [("paper", True), ("full", True), ("paper", False)])
def test_structured_step_equals_the_dense_baseline(formulation, correction):
    """Three vehicle kinds, both formulations; ("paper", False) is the paper's own model (no static
    correction), whose compiled step takes the symmetric (Cholesky) form: found within 4e-12."""
    data = base(train={"vehicles": ["china_star_power_car", "six_axle_locomotive", "articulated_pair"], "start": 30.0},
                solver={"formulation": formulation, "duration": 0.1}, track={"static_correction": correction})
    structured, dense = simulate(data), simulate(data, stepper=DenseStepper)
    for name in ("displacement", "modal_coordinate", "wheel_load"):
        scale = np.abs(dense[name].values).max()
        assert np.abs(structured[name].values - dense[name].values).max() < (1e-9 if correction else 1e-10) * scale


@pytest.mark.parametrize("rows", [1, 2, 5])
def test_the_lu_solves_of_several_right_hand_sides_solve_the_system_and_its_transpose(rows):
    """The compiled step's LU (partial pivoting) and its solves for rows of right-hand sides, A x = b and
    A^T x = b, on a matrix that needs its rows swapped (the step's own W x W systems seldom do), against the
    residual of the system itself."""
    from runtime.step.compiled import _lu_factor, _lu_solve_rows, _lu_solve_rows_transposed

    rng = np.random.default_rng(3)
    A = rng.normal(size=(32, 32))
    factors, pivots = A.copy(), np.zeros(32, dtype=np.int64)
    _lu_factor(factors, pivots)
    assert np.count_nonzero(pivots != np.arange(32)) > 10
    b = rng.normal(size=(rows, 32))
    for solve, matrix in ((_lu_solve_rows, A), (_lu_solve_rows_transposed, A.T)):
        x = b.copy()
        solve(factors, pivots, x)
        assert np.abs(x @ matrix.T - b).max() <= 1e-12 * np.abs(b).max() * np.linalg.cond(A)


def test_vehicles_are_placed_nose_to_tail_by_length_and_front():
    """Wheel w of vehicle k starts at start - (lengths of the vehicles ahead) - FRONT_k + offset_w, with the
    lengths, fronts and offsets read from the topology files here (not from the generated modules)."""
    import tomllib

    names = ["china_star_power_car", "articulated_pair", "double_deck_coach"]
    sc = scenario.load(base(train={"vehicles": names, "start": 55.0}, solver={"duration": 0.01}))
    expected, front = [], 55.0
    for name in names:
        top = tomllib.loads((ROOT / f"modelgen/vehicles/{name}.toml").read_text())
        length = top["vehicle"]["length"]
        reference = front - top["vehicle"].get("front", length / 2)
        bogies = top.get("bogies", [])
        expected += [reference + b["offset"] + w["offset"] for b in bogies for w in b["wheelsets"]]
        front -= length
    assert np.allclose(sc.train.x0, expected, rtol=0, atol=1e-12)
    assert np.all(np.diff(sc.train.x0) < 0)  # front to back


def test_overrides_apply_to_every_car_of_the_type():
    data = base(train={"vehicles": ["double_deck_coach", "china_star_power_car", "double_deck_coach"], "start": 55.0},
                parameters={"double_deck_coach.carbody.mass": 31000.0}, solver={"duration": 0.01})
    sc = scenario.load(data)
    mass = [p[list(m.PARAMETERS).index("carbody.mass")] for m, p in zip(sc.modules, sc.parameters)]
    assert mass == [31000.0, 59364.2, 31000.0]


@pytest.mark.parametrize("initial, order", [("rest", 1), ("static", 2)])
def test_formulations_differ_by_terms_in_speed(initial, order):
    """The full formulation adds V Phi'^T A to z_w' and 2 V Phi'^T A' + V^2 Phi''^T A to z_w''. On smooth
    rail at low speed, starting at rest (the loads applied as a step) the difference in wheel load grows
    in proportion to V, through the damper term c1 V Phi'^T A of the load-up transient. From the static
    start there is no transient, and under the wheel the quasi-static basin has no slope, so the first
    order term vanishes and the difference (the wheel's inertia in following the basin) grows as V^2."""
    def difference(speed_kmh):
        runs = [simulate({**base(train={"speed_kmh": speed_kmh, "start": 10.0},
                                 solver={"formulation": f, "duration": 0.5, "initial": initial}),
                          "irregularity": {"kind": "none"}})
                for f in ("paper", "full")]
        return float(np.abs(runs[0].wheel_load - runs[1].wheel_load).max())

    speeds = [10.0, 20.0, 40.0]
    slope = np.polyfit(np.log(speeds), np.log([difference(v) for v in speeds]), 1)[0]
    assert abs(slope - order) < 0.1, slope


def test_result_file_and_summary(tmp_path):
    path = ROOT / "examples" / "harmonic_beam.toml"
    out, summary = tmp_path / "run.nc", tmp_path / "summary.json"
    run = subprocess.run([sys.executable, "-m", "runtime.cli", "simulate", str(path), "--out", str(out),
                          "--summary", str(summary), "--plot", str(tmp_path / "plots"), "--quiet"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.carbody_acceleration.dims == ("time", "carbody")
    assert ds.wheel_load.dims == ("time", "wheel") and ds.wheel[0].item() == "0:bogies[0].wheelsets[0]"
    assert ds.rail_deflection.dims == ("time", "probe") and ds.displacement.dims == ("time", "dof")
    assert ds.modal_coordinate.dims == ("time", "mode")
    assert "speed_kmh = 300.0" in ds.attrs["scenario"]
    from modelgen import version

    assert ds.attrs["vtsgen_version"] == version()
    # the pitch acceleration of the first car body is the second time derivative of its pitch (central differences)
    pitch = ds.displacement.sel(dof="0:carbody.pitch").values
    dt = float(ds.time[1] - ds.time[0])
    second = (pitch[2:] - 2 * pitch[1:-1] + pitch[:-2]) / dt**2
    recorded = ds.carbody_pitch_acceleration.values[1:-1, 0]
    assert ds.carbody_pitch_acceleration.dims == ("time", "carbody") and ds.carbody_pitch_acceleration.attrs["units"] == "rad/s^2"
    assert np.abs(second - recorded).max() < 0.01 * np.abs(recorded).max()
    assert set(json.loads(ds.attrs["vehicle_models"])) == {"china_star_power_car", "double_deck_coach"}
    # the unloading rate is (P_static - P) / P_static, Eq. (20) with the codes' sign
    rate = (ds.static_wheel_load - ds.wheel_load) / ds.static_wheel_load
    assert np.allclose(rate.transpose("time", "wheel"), ds.wheel_unloading_rate)
    peaks = json.loads(summary.read_text())
    assert (ds.attrs["window_start"], ds.attrs["window_end"]) == (peaks["window"]["start"], peaks["window"]["end"])
    assert ds.attrs["window"] == peaks["window"]["label"]
    statuses = {(r["item"], r["index"]): r["status"] for r in peaks["assessment"]}
    assert statuses[("probe 100.0 m", "rail_deflection_peak")] == "no limit"  # no limit is quoted for it
    # a probe's sample counts while any wheel, at x0 + V t, is inside the window the summary states
    x = ds.wheel_start_position.values[None, :] + float(ds.attrs["speed"]) * ds.time.values[:, None]
    any_inside = ((x >= peaks["window"]["start"]) & (x <= peaks["window"]["end"])).any(axis=1)
    assert peaks["peak_rail_deflection"]["100.0"] == pytest.approx(float(ds.rail_deflection.values[any_inside, 0].max()),
                                                                   rel=1e-12)
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "carbody_acceleration.png", "carbody_acceleration_psd.png", "rail_deflection.png", "wheel_load.png",
        "wheel_unloading_rate.png"]
    # the Python API gives the same Dataset from the path, the text and a dict
    api = runtime.simulate(path)
    assert np.array_equal(api.wheel_load.values, ds.wheel_load.values)
    assert np.array_equal(runtime.simulate(path.read_text()).wheel_load.values, ds.wheel_load.values)
    assert np.array_equal(runtime.simulate(tomllib.loads(path.read_text())).wheel_load.values, ds.wheel_load.values)


BAD = [
    ({"train": {"vehicles": ["no_such_car"]}}, "train.vehicles[0]"),
    ({"train": {"speed_kmh": 0.0}}, "train.speed_kmh"),
    ({"solver": {"dt": -1e-4}}, "solver.dt"),
    ({"solver": {"dt": 5e-3}}, "use dt <="),
    ({"track": {"modes": 0}}, "track.modes"),
    ({"output": {"probes": [70.0]}}, "output.probes[0]"),
    ({"solver": {"dtt": 1e-4}}, "did you mean 'dt'"),
    ({"solver": {"initial": "moving"}}, "solver.initial"),
    ({"solver": {"formulation": "exact"}}, "solver.formulation"),
    ({"track": {"static_correction": "yes"}}, "track.static_correction"),
]


@pytest.mark.parametrize("change, words", BAD)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, change, words):
    data = base(**change)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    out = tmp_path / "out.nc"
    run = cli("simulate", str(path), "--out", str(out))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert words in run.stderr and str(path) in run.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [path]


def test_non_finite_state_stops_with_step_and_time(tmp_path, monkeypatch):
    """A state that turns non-finite inside the compiled step (a NaN put into the first chunk's state, as an
    overflow would) stops the run with exit 1, the scenario, the step and its time; nothing is written."""
    from runtime.step.compiled import CompiledStepper

    advance = CompiledStepper.advance

    def poisoned(self, i0, n, u, v, a, *rest):
        u = u.copy()
        u[0] = np.nan
        return advance(self, i0, n, u, v, a, *rest)

    monkeypatch.setattr(CompiledStepper, "advance", poisoned)
    path = tmp_path / "blowup.toml"
    path.write_text(_toml(base()))
    run = cli("simulate", str(path), "--out", str(tmp_path / "out.nc"), "--summary", str(tmp_path / "s.json"))
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert f"{path}: the state became non-finite at step 1 (t = 0.0005 s)" in run.stderr
    assert list(tmp_path.iterdir()) == [path]


def _toml(data):
    """A tiny TOML writer for the flat tables used here."""
    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    return "\n".join(f"[{name}]\n" + "\n".join(f"{k} = {value(v)}" for k, v in table.items()) + "\n"
                     for name, table in data.items())


def test_irregularity_command_and_indices_in_the_summary(tmp_path):
    data = base(irregularity={"kind": "psd", "spectrum": "german_low", "wavelength_min": 2.0, "wavelength_max": 60.0,
                              "components": 400, "seed": 3, "amplitude": None, "wavelength": None},
                output={"carbody_points": [9.0]})
    data["irregularity"] = {k: v for k, v in data["irregularity"].items() if v is not None}
    path = tmp_path / "psd.toml"
    path.write_text(_toml(data))
    csv_path = tmp_path / "sample.csv"
    run = cli("irregularity", str(path), "--csv", str(csv_path),
                          "--plot", str(tmp_path / "sample.png"))
    assert run.returncode == 0, run.stderr
    header, *lines = csv_path.read_text().splitlines()
    assert header == "x,z,dz_dx,d2z_dx2"
    x = np.array([float(line.split(",")[0]) for line in lines])
    sc = scenario.load(path)
    assert x[0] == pytest.approx(sc.run_positions()[0]) and x[-1] >= sc.run_positions()[-1] - 1e-9
    columns = np.array([[float(v) for v in line.split(",")] for line in lines])
    for column, exact in zip(columns.T[1:], sc.irregularity.profile(x)):  # the sample and its derivatives
        assert np.allclose(column, exact, rtol=1e-9, atol=1e-12 * np.abs(exact).max())
    png = (tmp_path / "sample.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and int.from_bytes(png[16:20], "big") > 500  # a picture, some 1000 px wide
    from runtime.outputs import results

    summary = results.summary(simulate(sc))
    items = {(r["item"], r["index"]) for r in summary["assessment"]}
    assert ("0:double_deck_coach", "sperling_w") in items and ("0:double_deck_coach at 9 m", "carbody_acceleration_peak") in items
    sources = {r["source"] for r in summary["assessment"] if r["index"] == "wheel_unloading_rate_peak"}
    assert {"TB 10621-2014", "GB 5599-85", "TB 10761-2013"} <= sources
    assert all(r["pass"] == (r["value"] <= r["limit"]) for r in summary["assessment"] if r["limit"] is not None)


class Poisoned:
    """An irregularity that turns non-finite from a given position on."""

    def __init__(self, x_bad):
        self.x_bad, self.warnings = x_bad, ()

    def profile(self, x):
        x = np.asarray(x, dtype=float)
        z = np.where(x < self.x_bad, 0.0, np.nan)
        return z, z, z


@pytest.mark.parametrize("stepper", ["default", "numpy"])
def test_a_state_turning_non_finite_mid_run_names_its_step(stepper):
    import dataclasses

    from modelgen.errors import SimulationError
    from runtime.simulation import default_stepper
    from runtime.step.coupling import StructuredStepper

    sc = scenario.from_dict(base(), "poisoned", ROOT)
    sc = dataclasses.replace(sc, irregularity=Poisoned(5.0))  # the front wheel reaches x = 5 m at step 64
    first = int(np.ceil((5.0 - sc.start + sc.modules[0].FRONT - sc.modules[0].wheel_offsets(sc.parameters[0])[0])
                        / (sc.speed * sc.dt)))
    with pytest.raises(SimulationError, match=rf"non-finite at step {first} \(t = "):
        simulate(sc, stepper={"default": default_stepper, "numpy": StructuredStepper}[stepper])


def test_a_physically_impossible_override_is_bad_input():
    data = base(parameters={"double_deck_coach.carbody.mass": -1.0, "double_deck_coach.bogies[0].primary.damping": -5.0,
                            "double_deck_coach.bogies[0].offset": -9.0})
    with pytest.raises(InputError) as info:
        scenario.from_dict(data, "bad", ROOT)
    assert {p.path for p in info.value.problems} == {'parameters."double_deck_coach.carbody.mass"',
                                                      'parameters."double_deck_coach.bogies[0].primary.damping"'}


def test_streaming_to_disk_in_blocks_gives_the_in_memory_result(tmp_path, monkeypatch):
    from runtime import simulation

    data = base(output={"every": 3})
    memory = simulate(data)
    monkeypatch.setattr(simulation, "BLOCK_BYTES", 20_000)  # many blocks
    monkeypatch.setattr(simulation, "CHUNK", 50)
    streamed = simulate(data, out=tmp_path / "run.nc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.nc"]  # the blocks are gone
    for name in ("wheel_load", "displacement", "modal_coordinate", "carbody_acceleration"):
        assert np.array_equal(streamed[name].values, memory[name].values), name
    # a product over a block of rows may round differently from one over all rows
    scale = float(np.abs(memory.rail_deflection).max())
    assert np.allclose(streamed.rail_deflection, memory.rail_deflection, rtol=1e-13, atol=1e-13 * scale)
    assert np.allclose(streamed.time, memory.time) and streamed.time.size == 800 // 3 + 1
    assert streamed.attrs["scenario"] == memory.attrs["scenario"]
    streamed.close()


def test_moving_sprung_mass_against_an_independent_integration(tmp_path):
    """Biggs' sprung mass on a simply supported beam in Yang & Yau's (1997) set-up: max midspan deflection
    2.407 mm, max vehicle acceleration 0.148 m/s^2, figures computed for this project by an independent
    integration (docs/validation.md sec. 2), not read in the papers. The single sprung mass
    is a body on two light wheelsets 0.2 m apart, each with half the spring."""
    (tmp_path / "sprung.toml").write_text("""
[vehicle]
name = "sprung_mass"
length = 2.0
[carbody]
mass = 5750.0
pitch_inertia = 5750.0
[[wheelsets]]
offset = 0.1
mass = 1.0
primary = { stiffness = 797.5e3, damping = 0.0 }
[[wheelsets]]
offset = -0.1
mass = 1.0
primary = { stiffness = 797.5e3, damping = 0.0 }
""")
    data = {"train": {"vehicles": ["sprung.toml"], "speed_kmh": 100.0, "start": 0.9},
            "track": {"model": "beam", "length": 25.0, "bending_stiffness": 2.87e9 * 2.9, "mass_per_length": 2303.0,
                      "foundation_stiffness": 0.0, "damping_ratio": 0.0, "modes": 20},
            "solver": {"dt": 5e-5, "duration": 0.9}, "output": {"probes": [12.5]}}
    sc = scenario.from_dict(data, "sprung mass", tmp_path)
    assert sc.track.omega[0] == pytest.approx(30.02, abs=0.005)
    ds = simulate(sc)
    assert float(ds.rail_deflection.max()) == pytest.approx(2.407e-3, rel=2e-3)
    assert float(np.abs(ds.carbody_acceleration).max()) == pytest.approx(0.148, rel=5e-3)


def test_the_step_flushes_subnormal_numbers_to_zero():
    """A free vibration left behind decays toward subnormal numbers, whose arithmetic is many times slower:
    the Newmark update sets every dynamic value below 1e-200 in magnitude to zero, and keeps the rest."""
    from runtime.step import compiled
    from runtime.step.newmark import Newmark

    nm = Newmark(1e-3)
    s = compiled.Step(0.0, 0.0, *nm.coefficients, nm.dt, nm.gamma, 0.0, 0.0)
    u, v, a = np.array([1e-250, 1e-3, 0.0]), np.array([1e-250, 2e-3, 0.0]), np.zeros(3)
    new = np.array([1e-260, 1.5e-3, 7.0])
    compiled._newmark_update(u, v, a, new, 2, s)
    assert u[0] == 0.0 and v[0] == 0.0 and a[0] == 0.0  # flushed
    assert u[1] == 1.5e-3 and v[1] != 0.0 and a[1] != 0.0  # kept
    assert (u[2], v[2], a[2]) == (7.0, 0.0, 0.0)  # algebraic: set, rates zero


def test_a_plain_simulate_imports_neither_dask_distributed_nor_matplotlib(tmp_path):
    """What a command loads is what it needs: no cluster client for a run, no plotting without --plot."""
    code = ("import sys; from runtime.cli import main; "
            f"main(['simulate', {str(ROOT / 'examples/harmonic_beam.toml')!r}, '--out', {str(tmp_path / 'r.nc')!r}, "
            f"'--summary', {str(tmp_path / 's.json')!r}, '--quiet']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'distributed', 'matplotlib'}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("length, modes", [(60.0, 30), (400.0, 400)])
def test_gram_matrices_from_the_table_equal_the_modal_sums(length, modes):
    """The compiled step reads G_k = (d^k Phi/dx^k)^T Lambda^-1 Phi at the wheels from a table (O(W^2) a step);
    they equal the sums over the modes to 1e-10 of their largest entries, wheels off the section (zero) and at
    its ends included."""
    from runtime.simulation import build
    from runtime.step import compiled

    sc = scenario.load(base(train={"vehicles": ["china_star_power_car", "double_deck_coach"]},
                            track={"length": length, "modes": modes}))
    coupling, newmark = build(sc)
    stepper = compiled.CompiledStepper(coupling, newmark)
    x0 = stepper.vehicle.x0
    wk = compiled.work(stepper.track, x0)
    errors, scales = np.zeros(3), np.zeros(3)
    for shift in np.concatenate([np.linspace(-40.0, length + 10.0, 23), -x0, length - x0]):
        # the wheels move together (the difference terms are constants of the run)
        compiled._at_positions(shift, stepper.track, stepper.step_constants, wk, True, False,
                                *compiled.shapes_only(*wk.Phi.T.shape))
        for k, shapes in enumerate((wk.Phi, wk.dPhi, wk.ddPhi)):
            exact = shapes @ (wk.Phi * stepper.track.inv_lam).T
            errors[k] = max(errors[k], np.abs(wk.gram[k] - exact).max())
            scales[k] = max(scales[k], np.abs(exact).max())
    assert np.all(errors <= 1e-10 * scales), errors / scales
