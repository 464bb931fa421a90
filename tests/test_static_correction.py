"""The static correction (docs/static_correction.md): the wheels feel the track's whole static
flexibility. Against the full static FE solve, converged in modes, consistent in every output, and
what it leaves out: the inertia of the left-out modes."""

import numpy as np
import pytest

from runtime import scenario
from runtime.simulation import simulate


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path_factory.getbasetemp() / "fe-cache"))


def layer(name, thickness, e, nu, rho):
    return {"name": name, "thickness": thickness, "youngs_modulus": e, "poisson_ratio": nu, "density": rho}


CONCRETE = {"youngs_modulus": 3.0e10, "poisson_ratio": 0.2, "density": 2500.0}
# a 36 m embankment with a soft spot in the subgrade bed (12-18 m) and a concrete structure from 24 m on
SECTION = {"model": "fe", "length": 36.0, "element_size": 0.3, "width": 3.0, "modes": 100, "damping_ratio": 0.05,
           "ends": "rollers", "rail": {"bending_stiffness": 1.3248e7, "mass_per_length": 121.28},
           "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
           "layers": [layer("ballast", 0.3, 1.5e8, 0.27, 1800.0), layer("bed", 0.6, 1.2e8, 0.28, 1950.0),
                      layer("fill", 2.1, 6.0e7, 0.3, 1900.0)],
           "zones": [{"layer": "bed", "start": 12.0, "end": 18.0, "youngs_modulus": 3.0e7},
                     {"layer": "bed", "start": 24.0, "end": 36.0, **CONCRETE},
                     {"layer": "fill", "start": 24.0, "end": 36.0, **CONCRETE}]}
PROBES = [8.0, 15.0, 28.0]  # on the embankment, in the soft spot, over the structure


def run(speed_kmh, start, duration, **track):
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": speed_kmh, "start": start},
            "track": SECTION | track, "solver": {"dt": 2e-4 if speed_kmh > 50 else 5e-4, "duration": duration},
            "output": {"probes": PROBES, "window": [0.0, 36.0], "every": 1 if speed_kmh > 50 else 10}}
    sc = scenario.load(data)
    return sc, simulate(sc)


@pytest.mark.parametrize("correction", [True, False])
def test_quasi_static_pass_gives_the_full_static_fe_deflection(correction):
    """10 km/h: at every sample the rail deflection at each probe equals the direct static solve of
    the discrete FE model under the wheel loads at the wheels' positions, within 1 % of the peak
    (found: 0.39 %), and its peak within 0.05 % (found: 0.013 %). With the 100 modes alone the wheels miss 40-50 % of it on the embankment and
    all of it over the structure."""
    sc, ds = run(10.0, 12.0, 25.0 / (10.0 / 3.6), static_correction=correction)
    x = ds.wheel_start_position.values[None, :] + sc.speed * ds.time.values[:, None]
    static = np.array([sc.track.static_rail_deflection(xw, P, PROBES) for xw, P in zip(x, ds.wheel_load.values)])
    error = np.abs(ds.rail_deflection.values - static).max(axis=0) / static.max(axis=0)
    if correction:
        assert np.all(error < 0.01), error
        assert np.allclose(ds.rail_deflection.max("time"), static.max(axis=0), rtol=5e-4)
    else:
        assert np.all(error > 0.35) and error[2] > 0.99, error


def test_converged_in_modes_at_200_kmh():
    """The peak rail deflection at each probe with 100 and with 400 modes (73 and 160 Hz) within 0.3 %
    (found: 0.096 %); without the correction 6-9 % apart, and far below."""
    peaks = {(n, c): run(200.0, 0.0, 33.0 / (200 / 3.6), modes=n, static_correction=c)[1].rail_deflection.max("time")
             for n in (100, 400) for c in (True, False)}
    assert np.allclose(peaks[(100, True)], peaks[(400, True)], rtol=3e-3)
    assert np.all(np.abs(peaks[(100, False)] / peaks[(400, False)] - 1) > 0.03)


BEAM = {"model": "beam", "length": 120.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
        "foundation_stiffness": 9.4e7, "damping_ratio": 0.05}


def wheel_load_rms(modes, wavelength, correction):
    """rms of the leading wheel's load about its mean, 30-90 m, a power car at 300 km/h over 0.2 mm of
    harmonic irregularity, on the beam with ``modes`` modes."""
    from runtime.tracks.beam import BeamTrack

    highest = BeamTrack(120.0, 1.33e7, 1500.0, 9.4e7, 0.05, modes).omega.max()
    data = {"train": {"vehicles": ["china_star_power_car"], "speed_kmh": 300.0, "start": 0.0},
            "track": BEAM | {"modes": modes, "static_correction": correction},
            "irregularity": {"kind": "harmonic", "amplitude": 2e-4, "wavelength": wavelength},
            "solver": {"dt": min(1e-4, 0.099 * 2 * np.pi / highest), "duration": 1.2}, "output": {"window": [30.0, 90.0]}}
    ds = simulate(data)
    P = ds.wheel_load.values[ds.in_window_wheel.values[:, 0] == 1, 0]
    return float(P.std())


def test_what_the_quasi_static_correction_neglects():
    """The correction adds the left-out modes' static flexibility, not their inertia. With 40 modes (the
    highest at 43 Hz) against 480: excited slowly (20 m at 300 km/h: 4 Hz) the corrected wheel load is
    within 2 % (found 0.9 %), the uncorrected 20 % off; excited above the retained modes (1 m: 83 Hz)
    the correction cannot stand in for the dynamics of the left-out modes: both are about 30 % off,
    within 3 % of each other."""
    slow = {c: wheel_load_rms(40, 20.0, c) for c in (True, False)}
    fast = {c: wheel_load_rms(40, 1.0, c) for c in (True, False)}
    slow_ref, fast_ref = wheel_load_rms(480, 20.0, True), wheel_load_rms(480, 1.0, True)
    assert slow[True] == pytest.approx(slow_ref, rel=0.02)
    assert abs(slow[False] / slow_ref - 1) > 0.15
    assert abs(fast[True] / fast_ref - 1) > 0.15
    assert fast[True] == pytest.approx(fast[False], rel=0.03)


def test_subgrade_outputs_follow_the_correction():
    """The subgrade deflection carries the correction like the rail: at 10 km/h the top of the bed under
    a wheel, and the rail there, equal the direct static solve. Without the correction the bed is still
    within 1 % (the soil's modes carry its deflection) while the rail is 30 % short: what the modes miss
    is the compression of the pads and the ballast."""
    from runtime.tracks.fe.reduction import continuum_rows

    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 10.0, "start": 24.0}, "track": SECTION,
            "solver": {"dt": 5e-4, "duration": 0.5}, "output": {"window": [0.0, 36.0], "every": 100}}
    sc = scenario.load(data)
    under = float(sc.train.x0[-1] + sc.speed * sc.duration)  # the rear wheel at the end, on the soft spot
    assert 12.0 < under < 18.0
    for correction in (True, False):
        sc = scenario.load(data | {"track": SECTION | {"static_correction": correction},
                                   "output": data["output"] | {"subgrade_points": [[under, 0.3]], "probes": [under]}})
        ds = simulate(sc)
        track, mesh = sc.track, sc.track.mesh
        x = ds.wheel_start_position.values + sc.speed * float(ds.time[-1])
        f = mesh.rail_interpolation(x).T @ ds.wheel_load[-1].values
        u = np.zeros(mesh.ndof)
        u[mesh.free] = track.factor.solve(f[mesh.free])
        bed = float((continuum_rows(track, [under], [0.3])[0] @ u)[0])
        rail = float((mesh.rail_interpolation([under]) @ u)[0])
        assert float(ds.subgrade_deflection[-1, 0]) == pytest.approx(bed, rel=5e-3 if correction else 1e-2)
        if correction:
            assert float(ds.rail_deflection[-1, 0]) == pytest.approx(rail, rel=5e-3)
        else:
            assert float(ds.rail_deflection[-1, 0]) < 0.7 * rail
