"""Results free of set-up artefacts (docs/artefacts.md): the static start, the complete formulation
by default against a closed form, the interior window, the tension flag, and bad windows."""

import json
from pathlib import Path

import numpy as np
import pytest

from beams import winkler_green
from runtime import scenario
from runtime.outputs import results
from runtime.simulation import simulate
from scenarios import cli

ROOT = Path(__file__).parent.parent
BEAM = {"model": "beam", "length": 120.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
        "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 120}


def test_a_car_standing_on_the_section_starts_in_equilibrium():
    """Smooth rail, 10 km/h: the wheel loads hold to 0.3 % of the static load from the first step (found:
    0.15 %; the step loading of initial = "rest" swings them by over half of it)."""
    data = {"train": {"vehicles": ["china_star_power_car"], "speed_kmh": 10.0, "start": 70.0}, "track": BEAM,
            "solver": {"dt": 2e-4, "duration": 1.0}, "output": {"probes": [60.0]}}
    for initial, bound in (("static", 0.003), ("rest", None)):
        ds = simulate({**data, "solver": {**data["solver"], "initial": initial}})
        deviation = np.abs(ds.wheel_load.values / ds.static_wheel_load.values - 1).max()
        if bound is None:
            assert deviation > 0.3
        else:
            assert deviation < bound


def test_default_formulation_at_400_kmh_against_the_moving_load_closed_form():
    """A four-axle car at 400 km/h on a long beam (alpha = V / c_cr = 0.51), smooth rail: the peak rail
    deflection at probes in the middle of the section is within 0.4 % (found: 0.11 %) of the steady state of its static
    wheel loads moving on an infinite beam (docs/validation.md sec. 3, superposed); the paper's formulation
    is far off. The modes reach wavenumbers of 3.6 beta; the static correction carries the rest."""
    EI, m, k = 1.33e7, 1500.0, 9.4e7
    track = {**BEAM, "length": 300.0, "modes": 330, "damping_ratio": 0.02}
    probes = [140.0, 150.0, 160.0]
    data = {"train": {"vehicles": ["china_star_power_car"], "speed_kmh": 400.0, "start": 60.0}, "track": track,
            "solver": {"dt": 2e-4, "duration": 1.1}, "output": {"probes": probes}}
    sc = scenario.load(data)
    V = sc.speed
    beta, alpha = (k / (4 * EI)) ** 0.25, V / (4 * k * EI / m**2) ** 0.25
    a, b = np.sqrt(1 - alpha**2), np.sqrt(1 + alpha**2)

    def moving(s):  # steady state under a unit load moving at V, undamped, s = x - x_load
        return (beta / (2 * k * a) * np.exp(-beta * a * np.abs(s))
                * (np.cos(beta * b * s) + a / b * np.sin(beta * b * np.abs(s))))

    assert moving(0.0) == pytest.approx(winkler_green(0.0, k, EI) / a)
    offsets = sc.train.x0 - sc.train.x0[0]
    s = np.linspace(-30, 30, 6001)
    expected = max(np.sum(sc.train.static_load * moving(s - offsets[None, :].T).T, axis=1))
    peak = {f: simulate(sc.replaced({"solver.formulation": f})).rail_deflection.max(dim="time").values
            for f in ("full", "paper")}
    assert np.allclose(peak["full"], expected, rtol=4e-3), (peak["full"], expected)
    assert np.all(peak["paper"] > 1.2 * expected)


def _peak_unloading(sc):
    return max(v for v in results.summary(simulate(sc))["peak_wheel_unloading_rate"].values() if v is not None)


def test_harmonic_example_is_free_of_end_spikes_and_converged_in_modes():
    """The README's example with 120 m of section: the peak unloading over the default window agrees
    between 120 and 480 modes (10 %), and with the same window on a section twice as long, whose ends
    are far away (5 %); over the whole section it is the end spikes, many times larger."""
    base = scenario.load(ROOT / "examples" / "harmonic_beam.toml").replaced({"track.length": 120.0, "track.modes": 120,
                                                                              "output.probes": [60.0]})
    window = [base.window.start, base.window.end]
    peaks = {}
    for modes, dt in ((120, 2e-4), (480, 4e-5)):
        peaks[modes] = _peak_unloading(base.replaced({"track.modes": modes, "solver.dt": dt}))
    assert peaks[480] == pytest.approx(peaks[120], rel=0.1)
    longer = base.replaced({"track.length": 240.0, "track.modes": 240, "solver.dt": 1.5e-4, "output.window": window,
                            "solver.duration": base.duration})
    assert _peak_unloading(longer) == pytest.approx(peaks[120], rel=0.05)
    whole = _peak_unloading(base.replaced({"output.window": [0.0, 120.0]}))
    assert whole > 5 * peaks[120]


def test_short_wave_track_at_300_kmh_flags_the_wheels_in_tension(tmp_path):
    """1 mm at 1 m wavelength, 300 km/h (V^2 r'' m_w is 2.6 times the static load): the compatibility model
    pulls the wheels in tension. The summary gives the seconds each wheel spends with P < 0 inside the
    window and outside it (every wheel listed), the table warns with wheel, time and position, and the rows of those
    wheels and their vehicle are invalid, neither pass nor fail."""
    import xarray as xr

    path = tmp_path / "rough.toml"
    path.write_text("""
[train]
vehicles = ["china_star_power_car"]
speed_kmh = 300.0
start = -1.0
[track]
model = "beam"
length = 120.0
bending_stiffness = 1.33e7
mass_per_length = 1500.0
foundation_stiffness = 9.4e7
damping_ratio = 0.05
modes = 120
[irregularity]
kind = "harmonic"
amplitude = 0.001
wavelength = 1.0
[solver]
dt = 1e-4
duration = 1.0
""")
    out, nc = tmp_path / "summary.json", tmp_path / "run.nc"
    run = cli("simulate", str(path), "--summary", str(out),
                          "--out", str(nc))
    assert run.returncode == 0, run.stderr
    summary = json.loads(out.read_text())
    with xr.open_dataset(nc, engine="h5netcdf") as ds:
        # a wheel's sample counts while the wheel, at x0 + V t, is inside the window the summary states
        x = ds.wheel_start_position.values[None, :] + float(ds.attrs["speed"]) * ds.time.values[:, None]
        inside = (x >= summary["window"]["start"]) & (x <= summary["window"]["end"])
        tension = ((ds.wheel_load.values < 0) & inside).sum(axis=0) * float(ds.time[1])
        outside = ((ds.wheel_load.values < 0) & ~inside).sum(axis=0) * float(ds.time[1])
        wheels = [str(w) for w in ds.wheel.values]
    assert list(summary["contact_loss"]) == wheels
    assert np.allclose([summary["contact_loss"][w] for w in wheels], tension) and tension.min() > 0
    assert np.allclose([summary["contact_loss_outside_window"][w] for w in wheels], outside)  # records of every step
    rows = [r for r in summary["assessment"] if r["item"].startswith("0:")]
    assert rows and all(r["status"] == "invalid" and r["pass"] is None for r in rows)
    assert "WARNING: wheel 0:bogies[0].wheelsets[0] is in tension" in run.stdout and "INVALID" in run.stdout
    first = summary["contact_loss_onset"]["0:bogies[0].wheelsets[0]"]
    window = summary["window"]["start"] <= first["position"] <= summary["window"]["end"]
    assert first["inside_window"] == window and f"{'inside' if window else 'outside'} the window" in run.stdout


def test_the_default_window_and_which_samples_count():
    """The default window is the section less 20 m at each end; when the run carries the head of the train
    into the far margin, its far edge moves back by the train's wheel span. A wheel's sample counts while it
    is inside, a vehicle's while all its wheels are, a probe's while any wheel is (positions x0 + V t)."""
    data = {"train": {"vehicles": ["china_star_power_car", "double_deck_coach"], "speed_kmh": 100.0, "start": 30.0},
            "track": {**BEAM, "length": 200.0, "modes": 40}, "solver": {"dt": 5e-4, "duration": 2.0},
            "output": {"probes": [100.0], "every": 20}}
    short = scenario.load(data)  # the head reaches 30 + 55.6 m: far from the exit
    assert (short.window.start, short.window.end) == (20.0, 180.0)
    to_the_end = scenario.load({**data, "solver": {"dt": 5e-4, "duration": 6.0}})  # the head reaches 196.7 m
    span = float(to_the_end.train.x0.max() - to_the_end.train.x0.min())
    assert to_the_end.window.start == 20.0 and to_the_end.window.end == pytest.approx(180.0 - span, abs=1e-12)
    ds = simulate(to_the_end)
    x = to_the_end.train.x0[None, :] + to_the_end.speed * ds.time.values[:, None]
    wheel = (x >= 20.0) & (x <= 180.0 - span)
    owner = np.array([int(w.split(":")[0]) for w in ds.wheel.values])
    vehicle = np.stack([wheel[:, owner == k].all(axis=1) for k in range(2)], axis=1)
    assert np.array_equal(ds.in_window_wheel.values == 1, wheel)
    assert np.array_equal(ds.in_window_carbody.values == 1, vehicle)  # one car body each
    assert np.array_equal(ds.in_window_probe.values == 1, wheel.any(axis=1))
    assert wheel.any() and not wheel.all() and vehicle[:, 1].any()
    # in half a second the coach never has all its wheels inside: its indices are "not counted", not 0 or pass
    summary = results.summary(simulate(scenario.load({**data, "solver": {"dt": 5e-4, "duration": 0.5}})))
    coach = {r["index"]: r["status"] for r in summary["assessment"] if r["item"] == "1:double_deck_coach"}
    assert coach == {"sperling_w": "not counted", "wk_rms": "not counted", "carbody_acceleration_peak": "not counted"}
    assert summary["peak_carbody_acceleration"]["1:double_deck_coach"] is None


BAD_WINDOWS = [([30.0, 20.0], "empty or reversed"), ([10.0, 10.0], "empty or reversed"),
               ([-5.0, 50.0], "leaves the track section"), ([10.0, 500.0], "leaves the track section"),
               (["a", 50.0], "two finite numbers"), ([10.0], "two finite numbers"), (40.0, "two finite numbers"),
               ([100.0, 110.0], "no wheel is inside it")]


@pytest.mark.parametrize("window, words", BAD_WINDOWS)
def test_bad_window_exits_2_with_key_and_fix(tmp_path, window, words):
    text = (ROOT / "examples" / "harmonic_beam.toml").read_text().replace(
        "[output]", f"[solver.x]\n[output]\nwindow = {json.dumps(window)}").replace("[solver.x]\n", "")
    text = text.replace("[solver]", "[solver]\nduration = 0.4")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out.nc"
    run = cli("simulate", str(path), "--out", str(out))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "output.window" in run.stderr and words in run.stderr and "Fix:" in run.stderr
    assert not out.exists()
