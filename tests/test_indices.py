"""Ride and safety indices: Sperling single tones of docs/validation.md sec. 5, the Wk weighting of
ISO 2631-1 against the standard's table, and the limits with their sources."""

import math

import numpy as np
import pytest
from scipy.signal import freqs

from runtime.outputs import indices as ix

FS = 200.0
T = np.arange(0.0, 20.0, 1.0 / FS)


@pytest.mark.parametrize("amplitude, f, w", [(0.5, 1.0, 2.589), (0.3, 2.0, 2.381), (0.2, 5.0, 2.310), (0.5, 10.0, 2.644)])
def test_sperling_single_tones(amplitude, f, w):
    result = ix.sperling(amplitude * np.sin(2 * np.pi * f * T + 0.4), FS)
    assert result.value == pytest.approx(w, abs=6e-4)
    assert (result.window, result.resolution, result.records.size) == (5.0, 0.2, 4)


def test_sperling_of_two_tones_is_the_tenth_power_sum():
    one, two = (0.4 * np.sin(2 * np.pi * 1.4 * T), 0.25 * np.cos(2 * np.pi * 8.2 * T))
    w1, w2, both = (ix.sperling(a, FS).value for a in (one, two, one + two))
    assert both == pytest.approx((w1**10 + w2**10) ** 0.1, rel=1e-12)


def test_sperling_record_length_is_settable_and_matters():
    a = 0.3 * np.sin(2 * np.pi * 1.3 * T)  # on a bin of 10 s records (0.1 Hz), between bins of 5 s ones
    long = ix.sperling(a, FS, window=10.0)
    whole = ix.sperling(a, FS, window=None)
    assert (long.resolution, long.records.size, whole.window) == (0.1, 2, 20.0)
    assert long.value == pytest.approx(0.896 * (30.0**3 * 0.325 * 1.3) ** 0.1, rel=1e-12)
    assert ix.sperling(a, FS).value < long.value - 0.05  # leakage over 5 s records lowers W
    with pytest.raises(ValueError, match="shorter than one Sperling record"):
        ix.sperling(a[:500], FS)


# ISO 2631-1:1997 Table 3, Wk weighting factors x 1000 at the nominal one-third-octave frequencies.
ISO_WK = {0.1: 31.2, 0.125: 48.6, 0.16: 79.0, 0.2: 121, 0.25: 182, 0.315: 263, 0.4: 352, 0.5: 418, 0.63: 459,
          0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631, 3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054,
          8.0: 1036, 10.0: 988, 12.5: 902, 16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314, 50.0: 246,
          63.0: 186, 80.0: 132, 100.0: 88.7}


@pytest.mark.parametrize("f", sorted(ISO_WK))
def test_wk_magnitude_matches_iso_table(f):
    value = ISO_WK[f]
    last_figure = 10.0 ** (math.floor(math.log10(value)) - 2)  # the table gives three figures
    assert abs(1000 * abs(ix.wk_response(f)) - value) <= last_figure


def test_wk_equals_polynomial_form():
    # The same cascade multiplied out into numerator and denominator polynomials, evaluated by scipy.
    w = {k: 2 * math.pi * v for k, v in ix.WK.items() if k.startswith("f")}
    q1, q4, q5, q6 = 1 / math.sqrt(2), ix.WK["q4"], ix.WK["q5"], ix.WK["q6"]
    num = np.polymul(np.polymul([1, 0, 0], [w["f2"] ** 2]),
                     np.polymul([1 / w["f3"], 1], [1 / w["f5"] ** 2, 1 / (q5 * w["f5"]), 1]))
    num = num * (w["f5"] / w["f6"]) ** 2
    den = np.polymul(np.polymul([1, w["f1"] / q1, w["f1"] ** 2], [1, w["f2"] / q1, w["f2"] ** 2]),
                     np.polymul([1 / w["f4"] ** 2, 1 / (q4 * w["f4"]), 1], [1 / w["f6"] ** 2, 1 / (q6 * w["f6"]), 1]))
    f = np.geomspace(0.05, 400.0, 60)
    _, h = freqs(num, den, worN=2 * np.pi * f)
    np.testing.assert_allclose(ix.wk_response(f), h, rtol=1e-10)


def test_wk_rms_of_tones():
    a = 0.8 * np.sin(2 * np.pi * 1.0 * T) + 0.5 * np.cos(2 * np.pi * 6.3 * T)  # whole cycles in the record
    expected = math.sqrt((0.8 * abs(ix.wk_response(1.0))) ** 2 / 2 + (0.5 * abs(ix.wk_response(6.3))) ** 2 / 2)
    assert ix.wk_rms(a, FS) == pytest.approx(expected, rel=1e-10)
    assert ix.wk_rms(np.full(T.size, 3.0), FS) == pytest.approx(0.0, abs=1e-12)  # gravity offset removed


def test_point_acceleration_is_the_second_derivative_of_z_plus_offset_phi():
    t = np.linspace(0.0, 2.0, 2001)
    offset = 8.5
    point = lambda t: 0.01 * np.sin(3 * t) + offset * 0.002 * np.cos(5 * t)  # noqa: E731
    a = ix.carbody_point_acceleration(-0.09 * np.sin(3 * t), -0.05 * np.cos(5 * t), offset)
    h = 1e-4
    np.testing.assert_allclose(a, (point(t + h) - 2 * point(t) + point(t - h)) / h**2, atol=1e-6)


def test_limits_rows_with_sources_and_pass_fail():
    assert all(lim.index in ix.INDICES and lim.source for lim in ix.LIMITS)
    rows = ix.assess({"wheel_unloading_rate_peak": 0.62, "wk_rms": 0.3, "sperling_w": 2.6})
    assert [r["index"] for r in rows] == ["sperling_w"] + ["wk_rms"] + ["wheel_unloading_rate_peak"] * 4
    unloading = {(r["limit"], r["source"]): r["pass"] for r in rows if r["index"] == "wheel_unloading_rate_peak"}
    assert unloading == {(0.6, "TB 10621-2014"): False, (0.6, "GB 5599-85"): False, (0.65, "GB 5599-85"): True,
                         (0.8, "TB 10761-2013"): True}
    assert rows[1] == {"index": "wk_rms", "value": 0.3, "unit": "m/s^2", "limit": None, "level": None,
                       "source": None, "pass": None, "graded": False, "grade": None}
    with pytest.raises(KeyError, match="unknown indices"):
        ix.assess({"sperling": 2.0})


@pytest.mark.parametrize("w, grade, text, passes", [
    (2.4, "excellent", "excellent (W <= 2.5, GB 5599-85)", True),
    (2.734, "good", "good (2.5 < W <= 2.75, GB 5599-85)", True),  # the coach of the issue: good, not a failure
    (2.75, "good", "good (2.5 < W <= 2.75, GB 5599-85)", True),
    (2.9, "acceptable", "acceptable (2.75 < W <= 3, GB 5599-85)", True),
    (3.2, None, "beyond acceptable (W > 3, GB 5599-85)", False),
])
def test_a_graded_index_reads_as_its_grade_and_fails_only_beyond_the_last(w, grade, text, passes):
    row, = ix.assess({"sperling_w": w})
    assert (row["grade"], row["level"], row["pass"], row["limit"]) == (grade, text, passes, 3.0)
    comfort = {r["source"]: r for r in ix.assess({"carbody_acceleration_peak": 1.1})}
    assert comfort["EN 1990 Annex A2 (A2.4.4.3)"]["level"] == "good comfort (1 < a <= 1.3, EN 1990 Annex A2 (A2.4.4.3))"
    assert comfort["TB 10621-2014"]["pass"] and comfort["TB 10621-2014"]["grade"] is None  # a limit, not a grade
    assert not next(r for r in ix.assess({"carbody_acceleration_peak": 1.4}) if r["source"] == "TB 10621-2014")["pass"]


def test_psd_plot_is_written(tmp_path):
    a = 0.3 * np.sin(2 * np.pi * 1.2 * T) + 0.01 * np.random.default_rng(0).standard_normal(T.size)
    ix.plot_acceleration_psd({"car 1, centre": a}, FS, tmp_path / "psd.png")
    assert (tmp_path / "psd.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
