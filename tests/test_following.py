"""A track without ends (runtime/tracks/following.py): the endless beam against the closed-form steady state,
the following track against one long section (beam over a random profile, FE line with a soft zone), the
energy carried across the shifts, 5 s Sperling records over a long run, sensitivities and sweeps, bad input."""

import numpy as np
import pytest

import runtime
from modelgen.errors import InputError
from runtime import scenario
from runtime.outputs import results
from runtime.simulation import segments

EI, MASS, K = 1.33e7, 1500.0, 9.4e7
BEAM = {"model": "beam", "bending_stiffness": EI, "mass_per_length": MASS, "foundation_stiffness": K,
        "damping_ratio": 0.05}
ENDLESS = {**BEAM, "extent": "following"}


def moving_load(s, speed):
    """Steady-state deflection per unit load moving at ``speed`` on an infinite undamped beam on a Winkler
    foundation, s = x - x_load (docs/validation.md sec. 3)."""
    beta, alpha = (K / (4 * EI)) ** 0.25, speed / (4 * K * EI / MASS**2) ** 0.25
    a, b = np.sqrt(1 - alpha**2), np.sqrt(1 + alpha**2)
    return beta / (2 * K * a) * np.exp(-beta * a * np.abs(s)) * (np.cos(beta * b * s) + a / b * np.sin(beta * b * np.abs(s)))


def test_an_endless_beam_reaches_the_closed_form_steady_state_far_down_the_line():
    """A wagon at 300 km/h on smooth rail, 2% modal damping: once the start has passed its wheel loads hold
    their static values to 0.5 % (found: 0.035 %), the peak deflection at a probe 2.5 km down the line is within
    1 % of the steady state of its static loads moving on an infinite beam (found: 0.18 % below it), and each
    shift keeps the track's modal energy to 0.1 % (found: 0.06 % at the first, 3e-6 later)."""
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 300.0, "start": 0.0},
            "track": {**ENDLESS, "damping_ratio": 0.02}, "solver": {"dt": 5e-4, "duration": 31.0},
            "output": {"probes": [2500.0], "every": 4}}
    sc = scenario.load(data)
    ds = runtime.simulate(sc)
    after = ds.time.values > 1.0
    assert np.abs(ds.wheel_load.values[after] / ds.static_wheel_load.values - 1).max() < 0.005
    offsets = sc.train.x0 - sc.train.x0[0]
    s = np.linspace(-30, 30, 60001)
    expected = np.max(np.sum(sc.train.static_load * moving_load(s - offsets[:, None], sc.speed).T, axis=1))
    assert ds.rail_deflection.max().item() == pytest.approx(expected, rel=0.01)
    assert ds.sizes["shift"] > 2500 / sc.following.shift - 2
    ratio = ds.shift_energy_after.values / ds.shift_energy_before.values
    assert np.all(np.abs(ratio - 1) < 1e-3)
    assert np.all(np.diff(ds.shift_segment_start.values) == sc.following.shift)
    # every wheel keeps the margin from the segment's ends at every sample
    x = ds.wheel_position.values - ds.segment_start.values[:, None]
    margin = sc.following.margin
    assert x.min() >= margin - 1e-9 and x.max() <= sc.following.length - margin + 1e-9


@pytest.mark.parametrize("speed", [200.0, 400.0])
def test_the_following_beam_is_one_long_section_in_its_interior(speed):
    """The same train over the same random profile on a 500 m section (one mode a metre) and on the following
    beam: in the section's interior the wheel loads agree to 1 % of their dynamic part (found: 0.058 % and 0.29 %)
    and the rail deflection at a probe to 0.1 % of its peak (found: 0.005 % and 0.019 %)."""
    base = {"train": {"vehicles": ["china_star_power_car"], "speed_kmh": speed, "start": 100.0},
            "irregularity": {"kind": "psd", "spectrum": "german_high", "seed": 5, "wavelength_min": 2.0,
                             "wavelength_max": 50.0},
            "solver": {"dt": 1e-4, "duration": 250.0 / (speed / 3.6)}, "output": {"probes": [250.0], "every": 4}}
    section = runtime.simulate({**base, "track": {**BEAM, "length": 500.0, "modes": 500}})
    endless = runtime.simulate({**base, "track": ENDLESS})
    x = section.wheel_position.values
    interior = (x > 120.0) & (x < 380.0)
    dynamic = np.abs(section.wheel_load.values - section.static_wheel_load.values)[interior].max()
    assert np.abs(section.wheel_load.values - endless.wheel_load.values)[interior].max() < 0.01 * dynamic
    rail = section.rail_deflection.values[:, 0]
    assert np.abs(rail - endless.rail_deflection.values[:, 0]).max() < 1e-3 * np.abs(rail).max()


FE = {"model": "fe", "element_size": 0.6, "width": 3.0, "damping_ratio": 0.05, "ends": "rollers", "max_frequency": 80.0,
      "rail": {"bending_stiffness": 1.3248e7, "mass_per_length": 121.28},
      "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
      "layers": [{"name": "ballast", "thickness": 0.6, "youngs_modulus": 1.5e8, "poisson_ratio": 0.27, "density": 1800.0},
                 {"name": "subgrade", "thickness": 1.8, "youngs_modulus": 6.0e7, "poisson_ratio": 0.3, "density": 1900.0}],
      "zones": [{"layer": "subgrade", "start": 70.2, "end": 75.0, "youngs_modulus": 2.0e7}]}


def test_the_following_fe_line_is_one_section_that_holds_the_run(tmp_path, monkeypatch):
    """A wagon over a soft zone at 150 km/h: one 150 m FE section holding the whole run against the following
    FE line (the default margin and shift; its segments share the section's mesh, the zone in line coordinates,
    the modes below the same 80 Hz): after the first 0.1 s (the starts differ) the wheel loads agree to 1 % of
    their dynamic part (found: 0.64 %, the largest just after a crossing), the rail deflection and the subgrade
    stress in the zone to 0.1 % of their peaks (found: 0.027 % and 0.073 %)."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    base = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 150.0, "start": 50.0},
            "irregularity": {"kind": "harmonic", "amplitude": 0.0005, "wavelength": 5.0},
            "solver": {"dt": 2e-4, "duration": 50.0 / (150.0 / 3.6)},
            "output": {"probes": [72.6], "subgrade_points": [[72.9, 0.9]], "every": 2}}  # inside an element: sigma jumps across them
    section = runtime.simulate({**base, "track": {**FE, "length": 150.0}})
    sc = scenario.load({**base, "track": {**FE, "extent": "following"}})
    assert len({id(s.track) for s in segments(sc)}) == 2  # two segments, each with the zone somewhere else
    endless = runtime.simulate(sc)
    later = section.time.values > 0.1
    dynamic = np.abs(section.wheel_load.values - section.static_wheel_load.values).max()
    assert np.abs(section.wheel_load.values - endless.wheel_load.values)[later].max() < 0.01 * dynamic
    for name in ("rail_deflection", "subgrade_stress"):
        a, b = section[name].values[:, 0], endless[name].values[:, 0]
        assert np.abs(a - b).max() < 1e-3 * np.abs(a).max(), name


def test_a_long_run_counts_whole_five_second_sperling_records():
    """48 s (4 km at 300 km/h): after the wagon's 1 s start-up, 9 whole 5 s records; a shorter run's Sperling
    index is not counted, with a warning, while its Wk rms is."""
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 300.0},
            "track": ENDLESS, "irregularity": {"kind": "psd", "spectrum": "german_low", "seed": 2},
            "solver": {"dt": 5e-4, "duration": 48.0}, "output": {"every": 4}}
    summary = results.summary(runtime.simulate(data))
    assert summary["sperling"]["record_s"] == 5.0 and summary["sperling"]["records"] == 9
    assert summary["ride"]["0:two_axle_wagon"]["sperling_records"] == 9
    assert summary["ride"]["0:two_axle_wagon"]["sperling_w"] > 0 and not summary["warnings"]
    short = results.summary(runtime.simulate({**data, "solver": {"dt": 5e-4, "duration": 4.0}}))
    assert short["ride"]["0:two_axle_wagon"]["sperling_w"] is None and short["ride"]["0:two_axle_wagon"]["wk_rms"] > 0
    assert any("shorter than one 5 s record" in w for w in short["warnings"])
    row = next(r for r in short["assessment"] if r["item"] == "0:two_axle_wagon" and r["index"] == "sperling_w")
    assert row["status"] == "not counted" and "shorter than one Sperling record" in row["reason"]


def test_sensitivities_on_a_following_track():
    """Forward equals reverse across the crossings, and both equal central differences of the simulation."""
    from test_sensitivity import KINDS, OUTPUTS, TRACK, base, check_against_differences, flat

    data = base(track={k: v for k, v in TRACK.items() if k != "length"} | {"extent": "following", "margin": 12.0,
                                                                          "shift": 4.0, "modes": 40},
                output={"probes": [40.0, 45.0], "every": 2, "window": [-100.0, 200.0]})
    data["solver"]["duration"] = 0.12
    sc = scenario.load(data)
    assert len(segments(sc)) == 3
    names = [KINDS["mass"], KINDS["speed"], "track.foundation_stiffness", "track.damping_ratio"]
    forward = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="forward")
    reverse = runtime.sensitivity(sc, wrt=names, of=OUTPUTS, mode="reverse")
    for name in names:
        f, r = flat(forward, "gradient", name), flat(reverse, "gradient", name)
        assert np.abs(f - r).max() <= 1e-8 * np.abs(f).max(), name
    check_against_differences(sc, forward, names)
    with pytest.raises(InputError, match="track.length.*segment"):
        runtime.sensitivity(sc, wrt=["track.length"], of=OUTPUTS)


@pytest.mark.parametrize("change, words", [
    ({"track": {**BEAM, "length": 100.0, "modes": 100, "margin": 10.0}}, "track.margin: belongs to a following track"),
    ({"track": {**ENDLESS, "extent": "sliding"}}, "track.extent"),
    ({"track": {**ENDLESS, "length": 50.0}}, "track.length: 50 m is too short"),
    ({"solver": {"dt": 5e-4}}, "solver.duration: is needed on a following track"),
])
def test_bad_input(change, words):
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 200.0}, "track": ENDLESS,
            "solver": {"dt": 5e-4, "duration": 1.0}}
    with pytest.raises(InputError, match=words.replace("[", r"\[")):
        scenario.load({**data, **change})


def test_no_silent_emptiness():
    """A run shorter than the start-up: nothing counts. The summary says why for each item, and the sensitivities
    warn, naming the entry, the window and the fix, and give the reasons under "notes"."""
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 200.0}, "track": ENDLESS,
            "solver": {"dt": 5e-4, "duration": 0.3}, "output": {"probes": [20.0]}}
    summary = results.summary(runtime.simulate(data))
    counted = [r for r in summary["assessment"] if r["status"] != "not counted"]
    assert not counted and all("window" in r["reason"] for r in summary["assessment"])
    with pytest.warns(UserWarning, match=r"carbody_acceleration_rms of 0:double_deck_coach: .*window .* from t = 0.569 s"):
        result = runtime.sensitivity(data, wrt=["track.damping_ratio"], of=["carbody_acceleration_rms"])
    assert result["value"]["carbody_acceleration_rms"] == [None]
    assert "give [output] window" in result["notes"]["carbody_acceleration_rms"]["0:double_deck_coach"]
