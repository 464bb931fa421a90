"""Track irregularity: spectra against the rms values of docs/validation.md sec. 6, samples against the
integral of their spectrum, exact derivatives, measured profiles, and every bad input with its fix."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from modelgen.errors import Collector, InputError
from runtime import irregularity as ir
from runtime import scenario

ROOT = Path(__file__).parent.parent


def check(table, tmp_path=None):
    c = Collector("scenario.toml")
    result = ir.from_table(table, c, base_dir=tmp_path or ".")
    return result, c.problems


def messages(table, tmp_path=None):
    result, problems = check(table, tmp_path)
    assert result is None and problems
    return [f"{p.path}: {p.message}. Fix: {p.fix}" for p in problems]


# --- spectra and samples ------------------------------------------------------------------------

@pytest.mark.parametrize("name, band, rms_mm", [
    ("german_low", (1.0, 80.0), 2.07), ("german_high", (1.0, 80.0), 3.39), ("china_hsr", (2.0, 200.0), 1.22)])
def test_band_rms_matches_validation_md(name, band, rms_mm):
    assert ir.band_rms(ir.SPECTRA[name], *band) * 1e3 == pytest.approx(rms_mm, abs=0.005)


def test_fra_classes_scale_with_av_and_fall_as_omega_to_the_fourth():
    # Independent of the coded formula's shape: S(Omega) -> 0.25 Av / Omega^2 ... / Omega^4 regimes
    # of the published form, checked through their limits (cm^2 -> m^2).
    published = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339}  # Av, cm^2 rad/m (FRA classes)
    for k, av in published.items():
        s = ir.SPECTRA[f"fra{k}"]
        assert s(1e-3) * 1e-6 == pytest.approx(1e-4 * 0.25 * av, rel=1e-5)  # Omega << Omega_c: 0.25 Av / Omega^2
        assert s(1e3) * 1e12 == pytest.approx(1e-4 * 0.25 * av * 0.8245**2, rel=1e-5)  # >>: 0.25 Av Oc^2 / Omega^4


POWER_LAW = {"spatial_frequency": [0.01, 0.1, 0.5], "psd": [1e-6 * 0.01**-2, 1e-6 * 0.1**-2, 1e-6 * 0.5**-2]}


def test_user_table_is_log_log_interpolated():
    # psd = C f^-2 is exact under log-log interpolation: variance = C (1/f1 - 1/f2) over f1..f2.
    sample, problems = check({"kind": "psd", "spectrum": POWER_LAW, "seed": 0})
    assert not problems and (sample.wavelength_min, sample.wavelength_max) == pytest.approx((2.0, 100.0))
    assert ir.band_rms(sample.spectrum, 4.0, 50.0) == pytest.approx(math.sqrt(1e-6 * (50.0 - 4.0)), rel=1e-7)


def sample_rms(sample):
    """rms over one period of the sample, at enough evenly spaced points to resolve every component."""
    x = np.linspace(0.0, sample.period, 4 * sample.components, endpoint=False)
    return float(np.sqrt(np.mean(sample.profile(x)[0] ** 2)))


@pytest.mark.parametrize("name", sorted(ir.SPECTRA))
def test_sample_rms_matches_integral_of_spectrum(name):
    spectrum = ir.SPECTRA[name]
    sample = ir.SpectralIrregularity(spectrum, *spectrum.valid, components=2000, seed=11)
    assert sample_rms(sample) == pytest.approx(ir.band_rms(spectrum, *spectrum.valid), rel=0.02)


def test_user_table_sample_rms():
    sample, _ = check({"kind": "psd", "spectrum": POWER_LAW, "seed": 3, "components": 1500})
    assert sample_rms(sample) == pytest.approx(math.sqrt(1e-6 * (100.0 - 2.0)), rel=0.02)


def test_few_components_miss_the_integral():
    # The 2 % is earned by the number of components, not given: 20 midpoints are off for FRA's 1/Omega^4.
    spectrum = ir.SPECTRA["fra4"]
    sample = ir.SpectralIrregularity(spectrum, *spectrum.valid, components=20, seed=11)
    assert abs(sample_rms(sample) / ir.band_rms(spectrum, *spectrum.valid) - 1) > 0.05


def test_same_seed_same_sample_other_seed_other_sample():
    table = {"kind": "psd", "spectrum": "china_hsr", "seed": 5, "components": 300}
    x = np.linspace(0.0, 500.0, 2001)
    first, second = (check(table)[0].profile(x) for _ in range(2))
    other = check({**table, "seed": 6})[0].profile(x)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    assert not np.allclose(first[0], other[0])


def direct_sum(sample, x):
    """The harmonic sum of a sample and its first three derivatives, term by term (the definition)."""
    psi = np.multiply.outer(x, sample.omega) + sample.phase
    a, w = sample.amplitude, sample.omega
    return ((a * np.cos(psi)).sum(-1), -(a * w * np.sin(psi)).sum(-1), -(a * w**2 * np.cos(psi)).sum(-1),
            (a * w**3 * np.sin(psi)).sum(-1))


def test_the_grid_sample_is_the_harmonic_sum():
    """At the nodes of its FFT grid the sample is the sum to rounding; between them its quintic interpolant is
    within 1e-10, 1e-8, 1e-6 and 2e-4 of the largest value of z and its first three derivatives (found: 6e-12,
    2e-9, 2e-7 and 2.4e-5 for this band, 32 nodes per shortest wavelength)."""
    sample = ir.SpectralIrregularity(ir.SPECTRA["german_high"], 1.0, 80.0, components=777, seed=2)
    h = sample.period / sample.grid
    nodes = np.arange(-3, 2000) * h
    for got, want in zip(sample.profile(nodes), direct_sum(sample, nodes)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    x = np.random.default_rng(0).uniform(-50.0, 3000.0, size=(400, 3))
    got = (*sample.profile(x), sample.third_derivative(x))
    for order, (value, want, bound) in enumerate(zip(got, direct_sum(sample, x), (1e-10, 1e-8, 1e-6, 2e-4))):
        assert value.shape == x.shape
        assert np.abs(value - want).max() < bound * np.abs(want).max(), order


def test_a_random_sample_covers_the_run_without_repeating():
    """Without ``components`` a scenario takes as many as make the period longer than the run; with them, a
    period shorter than the run is refused."""
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 300.0},
            "track": {"model": "beam", "extent": "following", "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
                      "foundation_stiffness": 9.4e7, "damping_ratio": 0.05},
            "irregularity": {"kind": "psd", "spectrum": "german_low", "seed": 1}, "solver": {"dt": 2e-4, "duration": 60.0}}
    sc = scenario.load(data)
    assert sc.irregularity.components > 2000 and sc.irregularity.period > 5000.0 + 9.0
    with pytest.raises(InputError, match="irregularity.components.*repeats every"):
        scenario.load({**data, "irregularity": {**data["irregularity"], "components": 2000}})


def test_derivatives_are_exact_central_differences_converge_at_order_two():
    sample = ir.SpectralIrregularity(ir.SPECTRA["german_high"], 1.0, 80.0, components=400, seed=4)
    x = np.linspace(10.0, 200.0, 50)
    z, dz, d2z = sample.profile(x)
    steps = np.array([0.08, 0.04, 0.02, 0.01])
    errors = []
    for h in steps:
        (zp, dzp, _), (zm, dzm, _) = sample.profile(x + h), sample.profile(x - h)
        errors.append([np.abs((zp - zm) / (2 * h) - dz).max(), np.abs((dzp - dzm) / (2 * h) - d2z).max()])
    slopes = np.polyfit(np.log(steps), np.log(np.array(errors)), 1)[0]
    assert slopes == pytest.approx([2.0, 2.0], abs=0.1)


def test_harmonic_is_exact():
    sample, problems = check({"kind": "harmonic", "amplitude": 2e-3, "wavelength": 25.0, "phase": 0.3})
    assert not problems
    x = np.linspace(-40.0, 90.0, 17)
    k = 2 * math.pi / 25.0
    z, dz, d2z = sample.profile(x)
    np.testing.assert_allclose(z, 2e-3 * np.sin(k * x + 0.3), rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(dz, 2e-3 * k * np.cos(k * x + 0.3), rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(d2z, -2e-3 * k**2 * np.sin(k * x + 0.3), rtol=1e-13, atol=1e-18)


def test_dip_is_a_cosine_bowl_with_its_derivatives():
    """depth at the centre, zero with zero slope at both ends and outside; z' and z'' are the central
    differences of z and z' (second order) inside the dip."""
    sample, problems = check({"kind": "dip", "depth": 1e-3, "length": 2.0, "position": 5.0})
    assert not problems and sample.shortest_wavelength == 2.0
    z, dz, d2z = sample.profile(np.array([5.0, 4.0, 6.0, 3.0, 7.0, -1.0]))
    np.testing.assert_allclose(z, [1e-3, 0, 0, 0, 0, 0], atol=1e-18)
    np.testing.assert_allclose(dz, 0.0, atol=1e-18)
    x, h = np.linspace(4.05, 5.95, 39), 1e-4
    (zp, dzp, _), (zm, dzm, _), (_, dz, d2z) = sample.profile(x + h), sample.profile(x - h), sample.profile(x)
    np.testing.assert_allclose((zp - zm) / (2 * h), dz, atol=1e-9)
    np.testing.assert_allclose((dzp - dzm) / (2 * h), d2z, atol=1e-8)


def test_none_is_zero():
    sample, problems = check({"kind": "none"})
    assert not problems and all(not v.any() for v in sample.profile(np.arange(5.0)))


# --- measured profiles --------------------------------------------------------------------------

def write_profile(path, x, z, header="x,z"):
    path.write_text(header + "\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, z)))


def test_measured_sine_gives_back_its_derivatives(tmp_path):
    amplitude, wavelength = 2e-3, 10.0
    k = 2 * math.pi / wavelength
    x = np.arange(0.0, 100.0 + 1e-9, 0.1)
    write_profile(tmp_path / "sine.csv", x, amplitude * np.sin(k * x))
    sample, problems = check({"kind": "file", "file": "sine.csv"}, tmp_path)
    assert not problems and sample.span == (0.0, 100.0) and sample.smoothing_wavelength == 1.0
    xi = np.linspace(15.0, 85.0, 301)  # away from the spline's natural ends
    z, dz, d2z = sample.profile(xi)
    # the 1 m smoothing wavelength costs 1 / (1 + (1/10)^4) of the amplitude, 1e-4
    np.testing.assert_allclose(z, amplitude * np.sin(k * xi), atol=3e-4 * amplitude)
    np.testing.assert_allclose(dz, amplitude * k * np.cos(k * xi), atol=3e-4 * amplitude * k)
    np.testing.assert_allclose(d2z, -amplitude * k**2 * np.sin(k * xi), atol=3e-4 * amplitude * k**2)


def test_a_profile_with_a_byte_order_mark_reads_as_without(tmp_path):
    """Spreadsheets start a UTF-8 CSV with a byte-order mark: it is not part of the header."""
    x = np.arange(0.0, 50.0 + 1e-9, 0.5)
    write_profile(tmp_path / "plain.csv", x, 1e-3 * np.sin(x))
    (tmp_path / "marked.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "plain.csv").read_bytes())
    (plain, none), (marked, problems) = (check({"kind": "file", "file": f}, tmp_path) for f in ("plain.csv", "marked.csv"))
    assert not none and not problems
    xi = np.linspace(5.0, 45.0, 81)
    assert np.array_equal(plain.profile(xi)[0], marked.profile(xi)[0])


def test_smoothing_wavelength_halves_that_wavelength(tmp_path):
    x = np.arange(0.0, 200.0 + 1e-9, 0.1)
    write_profile(tmp_path / "p.csv", x, np.sin(2 * math.pi * x / 4.0))
    sample, _ = check({"kind": "file", "file": "p.csv", "smoothing_wavelength": 4.0}, tmp_path)
    assert np.abs(sample.profile(np.linspace(50.0, 150.0, 2001))[0]).max() == pytest.approx(0.5, rel=0.01)


def test_written_csv_reads_back_as_a_profile(tmp_path):
    harmonic = ir.HarmonicIrregularity(1e-3, 8.0)
    x = np.arange(0.0, 80.0 + 1e-9, 0.05)
    ir.write_csv(harmonic, x, tmp_path / "sample.csv")
    assert (tmp_path / "sample.csv").read_text().splitlines()[0] == "x,z,dz_dx,d2z_dx2"
    assert [p.name for p in tmp_path.iterdir()] == ["sample.csv"]  # no temporary left behind
    data = np.loadtxt(tmp_path / "sample.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1:].T, harmonic.profile(x), rtol=1e-10, atol=1e-15)
    measured, problems = check({"kind": "file", "file": "sample.csv", "smoothing_wavelength": 0.5}, tmp_path)
    assert not problems
    xi = np.linspace(20.0, 60.0, 101)
    for got, want, scale in zip(measured.profile(xi), harmonic.profile(xi), (1, 2 * math.pi / 8, (2 * math.pi / 8) ** 2)):
        np.testing.assert_allclose(got, want, atol=1e-3 * 1e-3 * scale)


def test_plots_are_written(tmp_path):
    x = np.arange(0.0, 1000.0, 0.25)
    for name, sample in (("psd", check({"kind": "psd", "spectrum": "china_hsr", "seed": 1, "components": 600})[0]),
                         ("none", ir.NoIrregularity()), ("harmonic", ir.HarmonicIrregularity(1e-3, 20.0))):
        ir.plot_sample(sample, x, tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="evenly spaced"):
        ir.plot_sample(ir.NoIrregularity(), np.array([0.0, 1.0, 3.0] * 10), tmp_path / "bad.png")


# --- bad input ----------------------------------------------------------------------------------

def test_unknown_spectrum_suggests_the_closest():
    (text,) = messages({"kind": "psd", "spectrum": "china_hrs", "seed": 1})
    assert text.startswith("irregularity.spectrum: 'china_hrs' is not a known spectrum") and "did you mean 'china_hsr'" in text


def test_negative_seed():
    (text,) = messages({"kind": "psd", "spectrum": "fra4", "seed": -3})
    assert text.startswith("irregularity.seed: must be a whole number from 0 to 9223372036854775807, got -3")


def test_all_problems_at_once():
    texts = messages({"kind": "psd", "spectrum": "fra7", "seed": 1.5, "components": 0, "wavelength_max": -2.0,
                      "wavelenght_min": 1.0})
    assert [t.split(":")[0] for t in texts] == ["irregularity.wavelenght_min", "irregularity.spectrum",
                                                "irregularity.wavelength_max", "irregularity.components",
                                                "irregularity.seed"]
    assert "did you mean 'wavelength_min'" in texts[0]
    with pytest.raises(InputError, match=r"^scenario.toml: irregularity.wavelenght_min"):
        c = Collector("scenario.toml")
        ir.from_table({"kind": "psd", "spectrum": "fra7", "seed": 1.5, "wavelenght_min": 1.0}, c)
        c.raise_if_any()


def test_band_outside_the_spectrum_warns_and_says_which():
    sample, problems = check({"kind": "psd", "spectrum": "china_hsr", "seed": 1, "wavelength_min": 1.0})
    assert not problems
    (warning,) = sample.warnings
    assert warning.startswith("irregularity.wavelength_min = 1 m: outside the wavelengths 2-200 m that china_hsr")
    assert not check({"kind": "psd", "spectrum": "china_hsr", "seed": 1})[0].warnings


def test_band_outside_a_user_table_is_an_error():
    (text,) = messages({"kind": "psd", "spectrum": POWER_LAW, "seed": 1, "wavelength_max": 500.0})
    assert "the table covers wavelengths 2-100 m" in text and "wavelength_max = 500 m" in text


def test_bad_user_tables():
    assert len(messages({"kind": "psd", "seed": 1, "spectrum": {"spatial_frequency": [0.1, 0.05], "psd": [1, 2]}})) == 1
    assert len(messages({"kind": "psd", "seed": 1, "spectrum": {"spatial_frequency": [0.1, 0.2], "psd": [1]}})) == 1
    assert len(messages({"kind": "psd", "seed": 1, "spectrum": {"spatial_frequency": [0.1, 0.2], "psd": [1, 2, 3]}})) == 1
    assert len(messages({"kind": "psd", "seed": 1, "spectrum": {"frequency": [0.1, 0.2], "psd": [1, 2]}})) == 2


def test_unsorted_and_repeated_positions_are_both_reported_with_lines(tmp_path):
    write_profile(tmp_path / "p.csv", [0.0, 1.0, 2.0, 1.5, 3.0, 3.0, 4.0], [0.0] * 7)
    texts = messages({"kind": "file", "file": "p.csv"}, tmp_path)
    assert len(texts) == 2
    assert "positions decrease at line 5" in texts[0] and "sort the rows" in texts[0]
    assert "positions repeat at line 7" in texts[1]


def test_bad_profile_files(tmp_path):
    write_profile(tmp_path / "h.csv", range(6), range(6), header="pos,height")
    assert "the header must name the columns x and z" in messages({"kind": "file", "file": "h.csv"}, tmp_path)[0]
    (tmp_path / "n.csv").write_text("x,z\n0,0\n1,abc\n2,0\n3\n4,0\n5,0\n6,0\n")
    assert "lines 3, 5 do not hold finite numbers" in messages({"kind": "file", "file": "n.csv"}, tmp_path)[0]
    assert "cannot read" in messages({"kind": "file", "file": "missing.csv"}, tmp_path)[0]


def test_too_short_for_the_run(tmp_path):
    write_profile(tmp_path / "p.csv", np.arange(0.0, 101.0), np.zeros(101))
    sample, _ = check({"kind": "file", "file": "p.csv"}, tmp_path)
    c = Collector("scenario.toml")
    ir.check_covers(sample, -20.0, 350.0, c)
    (problem,) = c.problems
    assert problem.path == "irregularity.file"
    assert "covers x = 0 to 100 m, too short for the run, which needs x = -20 to 350 m" in problem.message
    with pytest.raises(ValueError, match="outside the measured profile"):
        sample.profile([150.0])
    c = Collector("scenario.toml")
    ir.check_covers(sample, 10.0, 90.0, c)
    assert not c.problems


def test_sample_period_shorter_than_the_run():
    sample, _ = check({"kind": "psd", "spectrum": "china_hsr", "seed": 1, "components": 100})
    c = Collector("scenario.toml")
    ir.check_covers(sample, 0.0, 1000.0, c)
    (problem,) = c.problems
    assert problem.path == "irregularity.components" and "repeats every 202.02 m" in problem.message
    needed = int(re.search(r"components >= (\d+)", problem.fix).group(1))
    assert check({"kind": "psd", "spectrum": "china_hsr", "seed": 1, "components": needed})[0].period >= 1000.0


def test_unknown_kind_and_keys():
    assert messages({"kind": "sine"})[0].startswith("irregularity.kind: must be one of 'none', 'harmonic', 'dip', 'psd', 'file'")
    assert len(messages({"kind": "dip", "depth": 0.0, "length": -1.0})) == 3  # and position is missing
    assert messages({"amplitude": 1.0})[0].startswith("irregularity.kind: is missing")
    assert len(messages({"kind": "harmonic", "amplitude": -1.0, "wavelength": 0.0, "phase": "0"})) == 3


def test_the_csv_of_vtsgen_irregularity_reads_back(tmp_path):
    """vtsgen irregularity --csv, then kind = "file" with that CSV for the same scenario: the run is
    covered (the positions are written as exact doubles; rounding at the ends is accepted) and the
    profile read back is the sample's to the spline's filtering."""
    from runtime.cli import main

    base = (ROOT / "examples" / "harmonic_beam.toml").read_text().replace("dt = 2e-4", "dt = 2e-4\nduration = 0.5")
    psd = base.replace('kind = "harmonic"\namplitude = 0.002\nwavelength = 20.0\nphase = 0.0',
                       'kind = "psd"\nspectrum = "german_low"\nseed = 4')
    (tmp_path / "psd.toml").write_text(psd)
    assert main(["irregularity", str(tmp_path / "psd.toml"), "--csv", str(tmp_path / "profile.csv"), "--quiet"]) == 0
    measured = psd.replace('kind = "psd"\nspectrum = "german_low"\nseed = 4',
                           'kind = "file"\nfile = "profile.csv"\nsmoothing_wavelength = 0.5')
    (tmp_path / "file.toml").write_text(measured)
    sc = scenario.load(tmp_path / "file.toml")
    x = sc.run_positions()
    original = scenario.load(tmp_path / "psd.toml").irregularity.profile(x)[0]
    assert np.abs(sc.irregularity.profile(x)[0] - original).max() < 0.02 * np.abs(original).max()
    assert main(["simulate", str(tmp_path / "file.toml"), "--quiet"]) == 0
