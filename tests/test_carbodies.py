"""Every car body of an articulated unit (two car bodies on three bogies, a Jacobs bogie in the middle) in
every output: the Dataset, the summary and its table, the sweep's columns, the car-body points and the
sensitivities."""

import numpy as np
import pytest

import runtime
from modelgen.errors import InputError
from runtime import scenario
from runtime.outputs import results
from runtime.studies import sweep
from runtime.studies.sensitivities import sensitivity

SECOND = "0:articulated_pair.carbodies[1]"
DATA = {"train": {"vehicles": ["articulated_pair", "two_axle_wagon"], "speed_kmh": 200.0, "start": 150.0},
        "track": {"model": "beam", "length": 200.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
                  "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 60},
        "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 15.0},
        "solver": {"dt": 1e-3, "duration": 0.6},
        "output": {"carbody_points": [5.0], "sperling_window": 0.25, "window": [20.0, 195.0]}}


@pytest.fixture(scope="module")
def run():
    sc = scenario.load(DATA)
    return sc, runtime.simulate(sc)


def test_the_second_car_body_has_its_own_signals_and_indices(run):
    sc, ds = run
    assert list(ds.carbody.values) == ["0:articulated_pair.carbodies[0]", SECOND, "1:two_axle_wagon"]
    assert list(ds.carbody_vehicle.values) == [0, 0, 1]
    k = sc.train.dofs.index("0:carbodies[1].bounce")
    z = ds.displacement.sel(dof="0:carbodies[1].bounce").values
    a = ds.carbody_acceleration.sel(carbody=SECOND).values
    dt = float(ds.time[1] - ds.time[0])
    assert np.abs(np.diff(z, 2) / dt**2 - a[1:-1]).max() < 0.05 * np.abs(a).max()  # its own bounce, not body 0's
    assert not np.allclose(a, ds.carbody_acceleration.sel(carbody="0:articulated_pair.carbodies[0]").values)
    assert sc.train.carbody_dof[1] == k
    summary = results.summary(ds)
    assert summary["ride"][SECOND]["wk_rms"] > 0 and summary["ride"][SECOND]["sperling_w"] > 0
    inside = ds.in_window_carbody.sel(carbody=SECOND).values == 1
    assert summary["peak_carbody_acceleration"][SECOND] == pytest.approx(np.abs(a[inside]).max(), rel=1e-12)
    # a point 5 m ahead of the second body's centre: z'' + 5 phi'' of that body (Eq. 19)
    pitch = ds.carbody_pitch_acceleration.sel(carbody=SECOND).values
    assert summary["peak_carbody_point_acceleration"][f"{SECOND} at 5 m"] == pytest.approx(
        np.abs(a + 5.0 * pitch)[inside].max(), rel=1e-12)
    items = {r["item"] for r in summary["assessment"]}
    assert {SECOND, f"{SECOND} at 5 m"} <= items
    assert SECOND in results.format_summary(summary)
    columns = sweep.summary_columns(summary)  # the sweep's summary.csv row of a case
    assert {f"sperling_w[{SECOND}]", f"wk_rms[{SECOND}]", f"peak_carbody_acceleration[{SECOND}]",
            f"peak_carbody_point_acceleration[{SECOND} at 5 m]"} <= set(columns)


def test_the_second_car_body_in_the_sensitivities(run):
    sc, ds = run
    out = sensitivity(sc, ["train.speed_kmh"], ["carbody_acceleration_rms"])
    values = out["value"]["carbody_acceleration_rms"]
    assert len(values) == 3
    for k, body in enumerate(ds.carbody.values):  # each the rms of its own car body over the window
        inside = ds.in_window_carbody.values[:, k] == 1
        a = ds.carbody_acceleration.values[inside, k]
        assert values[k] == pytest.approx(np.sqrt(np.mean(a**2)), rel=1e-10), body


def test_a_car_body_point_must_lie_on_every_car_body():
    with pytest.raises(InputError) as err:
        scenario.load({**DATA, "output": {**DATA["output"], "carbody_points": [15.0]}})
    text = str(err.value)
    assert "output.carbody_points[0]" in text and "articulated_pair.carbodies[0]" in text and "two_axle_wagon -6 to 6 m" in text
