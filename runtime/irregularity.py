"""Vertical track irregularity z_s(x): the rail-top profile the wheels follow (paper Eqs. 11, 15-18).

    z_w(t) = z_r(x_w, t) + z_s(x_w),   x_w = x_w0 + V t        (Eq. 11; z positive downward, x in m)

The coupling is forced by z_s, dz_s/dx and d2z_s/dx2 at the wheels (dz_s/dt = V z_s',
d2z_s/dt2 = V^2 z_s'' at constant speed), so every kind gives all three, exactly where it can.
Kinds of the scenario's ``[irregularity]`` table (keys in :data:`KEYS`):

- ``"none"``: z_s = 0.
- ``"harmonic"``: z_s = amplitude sin(2 pi x / wavelength + phase)       (Eq. 16 with x = V t).
- ``"dip"``: a local cosine dip (a dipped weld or joint, a settled spot), centred at ``position``:
  z_s = depth/2 (1 + cos(2 pi (x - position) / length)) for |x - position| <= length/2, else 0
  (downward positive: the rail is lower there). z_s and z_s' are continuous; z_s'' jumps at the ends.
- ``"psd"``: harmonic superposition of a one-sided spectrum S(Omega) (docs/validation.md sec. 6)
  over the band 2 pi / wavelength_max <= Omega <= 2 pi / wavelength_min, cut into
  N = ``components`` equal steps dOmega with midpoints Omega_k:

      z_s(x) = sum_k a_k cos(Omega_k x + theta_k),   a_k = sqrt(2 S(Omega_k) dOmega),

  theta_k uniform on [0, 2 pi) from ``numpy.random.default_rng(seed)`` (same seed, same sample).
  The sample variance sum a_k^2 / 2 is the midpoint rule for the integral of S over the band;
  the sample repeats (but for a turn of its phase) every 2 pi / dOmega: without ``components`` as many are taken (at least
  2000) as make it longer than the run (:meth:`SpectralIrregularity.covering`), with them
  :func:`check_covers` asks it to exceed the run. The sum is evaluated once, by an FFT on a grid
  over the period, and read between its nodes by quintic Hermite interpolation (SpectralIrregularity).
- ``"file"``: a measured profile, a CSV whose header names the columns ``x`` and ``z`` (m; other
  columns are ignored, so a file written by :func:`write_csv` reads back), through the cubic
  smoothing spline g minimising sum_i (z_i - g(x_i))^2 + lam int g''^2 dx
  (``scipy.interpolate.make_smoothing_spline``). For samples at spacing h this is the low-pass
  filter 1 / (1 + (lambda_c / lambda)^4) in the wavelength lambda, with
  lam = (lambda_c / (2 pi))^4 / h: the key ``smoothing_wavelength`` sets lambda_c, the wavelength
  whose amplitude is halved (default 1 m: 6 % lost at 2 m, 0.2 % at 5 m); h is the mean spacing.
  The spline's natural ends make g'' = 0 at both ends of the file: let it reach beyond the run.

Spectra are one-sided, Omega in rad/m, S in m^2/(rad/m), so the integral of S over Omega is the
variance in m^2 (:func:`band_rms`). A user table gives S against the spatial frequency f = 1/lambda:
``spectrum = { spatial_frequency = [...], psd = [...] }`` in 1/m and m^2/(1/m) (one-sided, so the
integral of psd over f is the variance), interpolated linearly in log-log; S(Omega) = psd(f) / (2 pi).
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from functools import cached_property
from functools import partial
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from modelgen.checks import join, known_keys, number, read_text, whole

TWO_PI = 2.0 * math.pi


# --- spectra ----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Spectrum:
    """A one-sided vertical irregularity spectrum: ``spectrum(Omega)`` is S in m^2/(rad/m), Omega in rad/m."""

    name: str
    density: Callable[[np.ndarray], np.ndarray]
    valid: tuple[float, float]  # wavelengths (m) the source defines it for
    source: str
    breaks: tuple[float, ...] = ()  # Omega (rad/m) where S has a kink, for quadrature

    def __call__(self, omega) -> np.ndarray:
        return self.density(np.asarray(omega, dtype=float))


def _fra(omega, av):
    """US FRA: 0.25 Av Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2)) in cm^2/(rad/m), Av in cm^2 rad/m."""
    oc = 0.8245
    return 1e-4 * 0.25 * av * oc**2 / (omega**2 * (omega**2 + oc**2))


def _german(omega, av):
    """German high-speed: Av Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)) in m^2/(rad/m), Av in m rad."""
    oc, o_r = 0.8246, 0.0206
    return av * oc**2 / ((omega**2 + o_r**2) * (omega**2 + oc**2))


CHINA_BREAKS = (0.0187, 0.0474, 0.1533)  # 1/m
CHINA_A = np.array([1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4])
CHINA_N = np.array([3.3891, 1.9271, 1.3643, 3.4516])


def _china(omega):
    """TB/T 3352-2014 vertical: A / f^n piecewise in mm^2/(1/m), f = Omega / (2 pi) in 1/m."""
    f = omega / TWO_PI
    i = np.searchsorted(CHINA_BREAKS, f)
    return 1e-6 * CHINA_A[i] / f ** CHINA_N[i] / TWO_PI


def _table(omega, log_f, log_psd):
    """User table: psd(f) in m^2/(1/m), log-log interpolation; S(Omega) = psd(Omega / (2 pi)) / (2 pi)."""
    return np.exp(np.interp(np.log(omega / TWO_PI), log_f, log_psd)) / TWO_PI


FRA_AV = (1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339)  # cm^2 rad/m, classes 1..6

SPECTRA: dict[str, Spectrum] = {
    **{f"fra{k}": Spectrum(f"fra{k}", partial(_fra, av=av), (1.524, 304.8),
                           f"US FRA class {k} (Av = {av} cm^2 rad/m, Omega_c = 0.8245 rad/m)")
       for k, av in enumerate(FRA_AV, start=1)},
    "german_low": Spectrum("german_low", partial(_german, av=4.032e-7), (1.0, 80.0),
                           "German high-speed, low interference (Av = 4.032e-7 m rad); 1-80 m is the band "
                           "docs/validation.md quotes its rms for, no validity range is given there"),
    "german_high": Spectrum("german_high", partial(_german, av=1.080e-6), (1.0, 80.0),
                            "German high-speed, high interference (Av = 1.080e-6 m rad); 1-80 m is the band "
                            "docs/validation.md quotes its rms for, no validity range is given there"),
    "china_hsr": Spectrum("china_hsr", _china, (2.0, 200.0), "China high-speed ballastless, TB/T 3352-2014",
                          breaks=tuple(TWO_PI * f for f in CHINA_BREAKS)),
}


def band_rms(spectrum: Spectrum, wavelength_min: float, wavelength_max: float) -> float:
    """rms (m) over the band: sqrt of the integral of S(Omega) from 2 pi / wavelength_max to 2 pi / wavelength_min."""
    from scipy.integrate import quad

    lo, hi = TWO_PI / wavelength_max, TWO_PI / wavelength_min
    points = [b for b in spectrum.breaks if lo < b < hi]
    variance, _ = quad(spectrum, lo, hi, points=points or None, limit=200 + 2 * len(points))
    return math.sqrt(variance)


# --- the kinds ----------------------------------------------------------------------------------

class Irregularity(Protocol):
    kind: str
    warnings: tuple[str, ...]  # input that is allowed but doubtful (the key path is in the text)

    @property
    def span(self) -> tuple[float, float]:
        """Positions x (m) where :meth:`profile` is defined."""
        ...

    @property
    def label(self) -> str:
        """One line describing the irregularity, for plots and summaries."""
        ...

    def profile(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """z (m), dz/dx (1), d2z/dx2 (1/m) at positions x (m, any shape), downward positive."""
        ...


EVERYWHERE = (-math.inf, math.inf)


@dataclass(frozen=True)
class NoIrregularity:
    kind: str = field(default="none", init=False)
    warnings: tuple[str, ...] = ()
    span = EVERYWHERE
    label = "no irregularity"

    def profile(self, x):
        zero = np.zeros(np.shape(x))
        return zero, zero.copy(), zero.copy()


@dataclass(frozen=True)
class HarmonicIrregularity:
    amplitude: float  # m
    wavelength: float  # m
    phase: float = 0.0  # rad
    kind: str = field(default="harmonic", init=False)
    warnings: tuple[str, ...] = ()
    span = EVERYWHERE

    @property
    def shortest_wavelength(self) -> float:
        return self.wavelength

    @property
    def label(self) -> str:
        return f"harmonic, amplitude {self.amplitude:g} m, wavelength {self.wavelength:g} m, phase {self.phase:g} rad"

    def profile(self, x):
        k = TWO_PI / self.wavelength
        psi = k * np.asarray(x, dtype=float) + self.phase
        s, c = np.sin(psi), np.cos(psi)
        return self.amplitude * s, self.amplitude * k * c, -self.amplitude * k**2 * s


@dataclass(frozen=True)
class DipIrregularity:
    depth: float  # m
    length: float  # m
    position: float  # m, the centre
    kind: str = field(default="dip", init=False)
    warnings: tuple[str, ...] = ()
    span = EVERYWHERE

    @property
    def shortest_wavelength(self) -> float:
        return self.length

    @property
    def label(self) -> str:
        return f"cosine dip, depth {self.depth:g} m, length {self.length:g} m, at {self.position:g} m"

    def profile(self, x):
        k = TWO_PI / self.length
        s = np.asarray(x, dtype=float) - self.position
        inside = np.abs(s) <= self.length / 2
        half = 0.5 * self.depth * inside
        return half * (1 + np.cos(k * s)), -half * k * np.sin(k * s), -half * k**2 * np.cos(k * s)


ROUNDING = 1e-9  # relative: a measured profile may fall short of the run's positions by this much
GRID_PER_WAVELENGTH = 32  # nodes of a random sample's grid per shortest wavelength
MAX_GRID = 2**22  # nodes of that grid at most (4 x 64 MiB of complex tables): a longer period is bad input


def _quintic(t, order: int):
    """The six quintic Hermite functions on 0 <= t <= 1 (or their ``order``-th derivative in t) that take the
    value, slope and curvature of both ends: coefficients of (z_0, h z'_0, h^2 z''_0, h^2 z''_1, h z'_1, z_1)."""
    t2 = t * t
    t3 = t2 * t
    if order == 0:
        t4, t5 = t3 * t, t3 * t2
        return (1 - 10 * t3 + 15 * t4 - 6 * t5, t - 6 * t3 + 8 * t4 - 3 * t5, 0.5 * (t2 - 3 * t3 + 3 * t4 - t5),
                0.5 * (t3 - 2 * t4 + t5), -4 * t3 + 7 * t4 - 3 * t5, 10 * t3 - 15 * t4 + 6 * t5)
    if order == 1:
        t4 = t3 * t
        return (-30 * t2 + 60 * t3 - 30 * t4, 1 - 18 * t2 + 32 * t3 - 15 * t4, t - 4.5 * t2 + 6 * t3 - 2.5 * t4,
                1.5 * t2 - 4 * t3 + 2.5 * t4, -12 * t2 + 28 * t3 - 15 * t4, 30 * t2 - 60 * t3 + 30 * t4)
    if order == 2:
        return (-60 * t + 180 * t2 - 120 * t3, -36 * t + 96 * t2 - 60 * t3, 1 - 9 * t + 18 * t2 - 10 * t3,
                3 * t - 12 * t2 + 10 * t3, -24 * t + 84 * t2 - 60 * t3, 60 * t - 180 * t2 + 120 * t3)
    return (-60 + 360 * t - 360 * t2, -36 + 192 * t - 180 * t2, -9 + 36 * t - 30 * t2, 3 - 24 * t + 30 * t2,
            -24 + 168 * t - 180 * t2, 60 - 360 * t + 360 * t2)


@dataclass(frozen=True, eq=False)
class SpectralIrregularity:
    """Harmonic superposition of ``spectrum``; sets ``omega`` (rad/m), ``amplitude`` (m), ``phase`` (rad)
    of the components, the sample's ``period`` (m) and the size of its ``grid``.

    The sum is evaluated once, on a grid of M nodes x_j = j h over one period (h = period / M, at least
    GRID_PER_WAVELENGTH nodes per shortest wavelength), by one FFT: with Omega_k = Omega_0 + k dOmega and
    M h dOmega = 2 pi, sum_k c_k e^{i Omega_k x_j} = e^{i Omega_0 x_j} M ifft(c)_j, c_k = a_k e^{i theta_k} (times
    1, i Omega_k, -Omega_k^2 for z, z', z''). Between the nodes the profile is the quintic Hermite interpolant of
    z, z' and z'' there: exact at the nodes, close to the sum between them (tests/test_irregularity.py measures
    it), and its derivatives are exactly those of the profile the wheels follow. A run of any length costs a
    few arithmetic operations a wheel a step."""

    spectrum: Spectrum
    wavelength_min: float  # m
    wavelength_max: float  # m
    components: int
    seed: int
    kind: str = field(default="psd", init=False)
    warnings: tuple[str, ...] = ()
    given: bool = True  # the scenario gave ``components``; else :meth:`covering` may add some
    span = EVERYWHERE

    def __post_init__(self):
        n = self.components
        lo, hi = TWO_PI / self.wavelength_max, TWO_PI / self.wavelength_min
        step = (hi - lo) / n
        omega = lo + (np.arange(n) + 0.5) * step
        amplitude = np.sqrt(2.0 * self.spectrum(omega) * step)
        phase = np.random.default_rng(self.seed).uniform(0.0, TWO_PI, n)
        for name, value in (("omega", omega), ("amplitude", amplitude), ("phase", phase), ("period", TWO_PI / step),
                            ("grid", grid_size(self.components, self.wavelength_min, self.wavelength_max))):
            object.__setattr__(self, name, value)

    @property
    def shortest_wavelength(self) -> float:
        return self.wavelength_min

    @property
    def label(self) -> str:
        return (f"psd {self.spectrum.name}, wavelengths {self.wavelength_min:g}-{self.wavelength_max:g} m, "
                f"{self.components} components, seed {self.seed}")

    @cached_property
    def _tables(self) -> tuple[float, np.ndarray]:
        """(h, (3, M + 1) complex): the complex sum Z(x) = sum_k c_k e^{i Omega_k x} and its first two derivatives,
        times h and h^2, at the nodes j h, 0 <= j <= M; z = Re Z. Z(x + P) = e^{i Omega_0 P} Z(x) over the period P."""
        import scipy.fft

        M = self.grid
        h = self.period / M
        c = self.amplitude * np.exp(1j * self.phase)
        carrier = np.exp(1j * self.omega[0] * np.arange(M + 1) * h)
        tables = np.empty((3, M + 1), dtype=complex)
        for order, factor in enumerate((1.0, 1j * self.omega, -self.omega**2)):
            padded = np.zeros(M, dtype=complex)
            padded[:c.size] = c * factor
            periodic = scipy.fft.ifft(padded) * M
            tables[order] = carrier * np.append(periodic, periodic[0])
        return h, np.stack([tables[0], tables[1] * h, tables[2] * h * h])

    def _interpolate(self, x, orders) -> tuple[np.ndarray, ...]:
        """The ``orders``-th derivatives of Re Z at x: the quintic Hermite interpolant on the node interval, turned
        by e^{i Omega_0 n P} for x in the n-th period."""
        h, (z, z1, z2) = self._tables
        x = np.asarray(x, dtype=float)
        n = np.floor(x / self.period)
        s = (x - n * self.period) / h
        j = np.minimum(s.astype(np.int64), self.grid - 1)
        t = s - j
        turn = np.exp(1j * self.omega[0] * self.period * n)
        ends = (z[j], z1[j], z2[j], z2[j + 1], z1[j + 1], z[j + 1])
        out = []
        for order in orders:
            basis = _quintic(t, order)
            value = (basis[0] * ends[0] + basis[1] * ends[1] + basis[2] * ends[2] + basis[3] * ends[3]
                     + basis[4] * ends[4] + basis[5] * ends[5])
            out.append((turn * value).real / h**order)
        return tuple(out)

    def profile(self, x):
        return self._interpolate(x, range(3))

    def third_derivative(self, x) -> np.ndarray:
        """d3z/dx3 of the profile the wheels follow (the interpolant's), for the tangent of a moving wheel."""
        return self._interpolate(x, (3,))[0]

    def covering(self, length: float) -> "SpectralIrregularity":
        """This sample, or (when the scenario did not give ``components``) one with as many more components as make
        its period longer than ``length`` (m): a sample that covers the run without repeating."""
        if self.period > length or self.given:
            return self
        return dataclasses.replace(self, components=math.ceil(self.components * length / self.period * 1.001) + 1)


def grid_size(components: int, wavelength_min: float, wavelength_max: float) -> int:
    """Nodes of a random sample's grid over its period: at least GRID_PER_WAVELENGTH per shortest wavelength and
    one per component, a size the FFT is fast for."""
    import scipy.fft

    step = (TWO_PI / wavelength_min - TWO_PI / wavelength_max) / components
    return scipy.fft.next_fast_len(max(math.ceil(TWO_PI / step / wavelength_min * GRID_PER_WAVELENGTH), components + 1))


@dataclass(frozen=True, eq=False)
class MeasuredIrregularity:
    file: Path
    points: int
    spacing: float  # m, mean
    smoothing_wavelength: float  # m, amplitude halved there
    lam: float  # m^3, the spline's smoothing parameter (smoothing_wavelength / (2 pi))^4 / spacing
    spline: object  # scipy BSpline of z(x)
    span: tuple[float, float]
    kind: str = field(default="file", init=False)
    warnings: tuple[str, ...] = ()

    @property
    def shortest_wavelength(self) -> float:
        """The smoothing spline halves this wavelength's amplitude and filters shorter ones."""
        return self.smoothing_wavelength

    @property
    def label(self) -> str:
        return (f"measured profile {self.file.name} ({self.points} points, {self.span[0]:g}-{self.span[1]:g} m), "
                f"smoothing spline halving {self.smoothing_wavelength:g} m wavelengths (lam = {self.lam:.4g} m^3)")

    def profile(self, x):
        x = np.asarray(x, dtype=float)
        low, high = self.span
        tol = ROUNDING * max(1.0, abs(low), abs(high))
        if np.any((x < low - tol) | (x > high + tol)):
            raise ValueError(f"positions outside the measured profile ({low:g}-{high:g} m); "
                             "call check_covers on the run first")
        x = np.clip(x, low, high)  # a position past an end by rounding reads the end
        return self.spline(x), self.spline(x, 1), self.spline(x, 2)


# --- the [irregularity] table -------------------------------------------------------------------

KEYS = {
    "none": {"kind": ""},
    "harmonic": {"kind": "", "amplitude": "m", "wavelength": "m", "phase": "rad"},
    "dip": {"kind": "", "depth": "m", "length": "m", "position": "m"},
    "psd": {"kind": "", "spectrum": "", "wavelength_min": "m", "wavelength_max": "m", "components": "1", "seed": "1"},
    "file": {"kind": "", "file": "", "smoothing_wavelength": "m"},
}
REQUIRED = {"none": (), "harmonic": ("amplitude", "wavelength"), "dip": ("depth", "length", "position"), "psd": ("spectrum", "seed"), "file": ("file",)}
DEFAULT_COMPONENTS = 2000
DEFAULT_SMOOTHING_WAVELENGTH = 1.0  # m


def from_table(table: dict, c, path: str = "irregularity", base_dir: Path = Path(".")) -> Irregularity | None:
    """Check a scenario's ``[irregularity]`` table; problems go to the collector ``c`` (all of them),
    doubtful but allowed input to the returned object's ``warnings``. ``base_dir`` is the scenario's
    folder, which a profile ``file`` is relative to. Returns None when there was a problem."""
    if not isinstance(table, dict):
        c.add(path, f"must be a table, got {type(table).__name__}", f"write [{path}] with kind = ... and its keys")
        return None
    kind = table.get("kind")
    if kind not in KEYS:
        got = "is missing" if kind is None else f"must be one of {', '.join(map(repr, KEYS))}, got {kind!r}"
        c.add(join(path, "kind"), got, 'write kind = "none", "harmonic", "dip", "psd" or "file"')
        return None
    known_keys(c, table, path, KEYS[kind], required=REQUIRED[kind])
    if kind == "none":
        return NoIrregularity()
    if kind == "harmonic":
        values = (_height(c, table, path, "amplitude"),
                  number(c, table, path, "wavelength", "m", positive=True),
                  number(c, table, path, "phase", "rad", default=0.0))
        return None if None in values else HarmonicIrregularity(*values)
    if kind == "dip":
        values = (_height(c, table, path, "depth", allow_zero=False),
                  number(c, table, path, "length", "m", positive=True),
                  number(c, table, path, "position", "m"))
        return None if None in values else DipIrregularity(*values)
    if kind == "psd":
        return _psd(table, c, path)
    return _file(table, c, path, Path(base_dir))


MAX_HEIGHT = 0.1  # m: an irregularity's amplitude or depth at most


def _height(c, table, path, key, allow_zero=True):
    """An amplitude or a depth (m), from 0 to MAX_HEIGHT."""
    value = number(c, table, path, key, "m", positive=True, allow_zero=allow_zero)
    if value is not None and value > MAX_HEIGHT:
        c.add(join(path, key), f"is {value:g} m, more than a rail's irregularity can be ({MAX_HEIGHT:g} m)",
              "give it in m (an irregularity of a few mm is 0.002 to 0.005)")
        return None
    return value


def _psd(table, c, path):
    spectrum = _spectrum(c, table.get("spectrum"), join(path, "spectrum")) if "spectrum" in table else None
    valid = spectrum.valid if spectrum else (None, None)
    lmin = number(c, table, path, "wavelength_min", "m", positive=True, default=valid[0])
    lmax = number(c, table, path, "wavelength_max", "m", positive=True, default=valid[1])
    components = whole(c, table, path, "components", minimum=1, maximum=10**7, default=DEFAULT_COMPONENTS,
                       fix="give the number of harmonics, e.g. components = 2000, or leave it out (enough for the run)")
    seed = whole(c, table, path, "seed", minimum=0, maximum=2**63 - 1,
                 fix="give a whole number >= 0, e.g. seed = 1 (same seed, same sample)")
    if lmin is not None and lmax is not None and lmin >= lmax:
        c.add(join(path, "wavelength_min"), f"must be below wavelength_max ({lmax:g} m), got {lmin:g} m",
              "give the band's shortest wavelength in wavelength_min and its longest in wavelength_max")
        return None
    if None in (spectrum, lmin, lmax, components, seed):
        return None
    low, high = spectrum.valid
    outside = []
    if lmin < low * (1 - 1e-9):
        outside.append(f"{join(path, 'wavelength_min')} = {lmin:g} m")
    if lmax > high * (1 + 1e-9):
        outside.append(f"{join(path, 'wavelength_max')} = {lmax:g} m")
    if outside and spectrum.name == "table":
        c.add(join(path, "spectrum"), f"the table covers wavelengths {low:g}-{high:g} m, the band does not fit "
              f"({', '.join(outside)})", "extend the table or narrow the band to the wavelengths it covers")
        return None
    warnings = ()
    if outside:
        warnings = (f"{', '.join(outside)}: outside the wavelengths {low:g}-{high:g} m that {spectrum.name} is "
                    f"defined for ({spectrum.source}); the sample extrapolates the formula there",)
    return SpectralIrregularity(spectrum, lmin, lmax, components, seed, warnings=warnings, given="components" in table)


def _spectrum(c, value, where) -> Spectrum | None:
    names = ", ".join(SPECTRA)
    if isinstance(value, str):
        if value in SPECTRA:
            return SPECTRA[value]
        close = difflib.get_close_matches(value, list(SPECTRA), n=1, cutoff=0.6)
        hint = f"did you mean '{close[0]}'? " if close else ""
        c.add(where, f"{value!r} is not a known spectrum", f"{hint}use one of {names}, or a table "
              "{ spatial_frequency = [...], psd = [...] }")
        return None
    if not isinstance(value, dict):
        c.add(where, f"must be a spectrum name or a table, got {value!r}",
              f"use one of {names}, or {{ spatial_frequency = [...] (1/m), psd = [...] (m^2/(1/m)) }}")
        return None
    known_keys(c, value, where, {"spatial_frequency": "1/m", "psd": "m^2/(1/m)"}, required=("spatial_frequency", "psd"))
    arrays = {}
    for key, unit in (("spatial_frequency", "1/m"), ("psd", "m^2/(1/m)")):
        column = value.get(key)
        if column is None:
            continue
        ok = isinstance(column, list) and len(column) >= 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in column)
        if not ok:
            c.add(join(where, key), f"must be an array of at least two positive numbers, got {column!r}",
                  f"give the values in {unit}")
            continue
        arrays[key] = np.array(column, dtype=float)
    if len(arrays) < 2:
        return None
    f, psd = arrays["spatial_frequency"], arrays["psd"]
    if f.size != psd.size:
        c.add(join(where, "psd"), f"has {psd.size} values for {f.size} spatial frequencies",
              "give one psd value per spatial frequency")
        return None
    if np.any(np.diff(f) <= 0):
        c.add(join(where, "spatial_frequency"), "must increase strictly", "sort the rows by spatial frequency, each once")
        return None
    return Spectrum("table", partial(_table, log_f=np.log(f), log_psd=np.log(psd)), (1 / f[-1], 1 / f[0]),
                    "user table in the scenario", breaks=tuple(TWO_PI * f[1:-1]))


def _file(table, c, path, base_dir):
    where = join(path, "file")
    name = table.get("file")
    smoothing = number(c, table, path, "smoothing_wavelength", "m", positive=True, default=DEFAULT_SMOOTHING_WAVELENGTH)
    if name is None:
        return None
    if not isinstance(name, str) or not name:
        c.add(where, f"must be the path of a CSV file, got {name!r}", 'write file = "profile.csv" (relative to the scenario)')
        return None
    data = _read_profile(c, base_dir / name, where)
    if data is None or smoothing is None:
        return None
    from scipy.interpolate import make_smoothing_spline

    x, z = data
    spacing = (x[-1] - x[0]) / (x.size - 1)
    lam = (smoothing / TWO_PI) ** 4 / spacing
    return MeasuredIrregularity(base_dir / name, x.size, spacing, smoothing, lam, make_smoothing_spline(x, z, lam=lam),
                                (float(x[0]), float(x[-1])))


def _read_profile(c, file: Path, where: str):
    """Positions and heights (m) from a CSV with a header naming ``x`` and ``z``; every bad line is reported."""
    fix_header = "start the file with the header line x,z (position and height in m, downward positive)"
    text = read_text(c, file, "profile CSV", where)
    if text is None:
        return None
    text = text.removeprefix("\ufeff")  # the byte-order mark spreadsheets write
    lines = [(n, row) for n, row in enumerate(csv.reader(text.splitlines()), start=1)
             if row and "".join(row).strip() and not row[0].lstrip().startswith("#")]
    header = [h.strip().lower() for h in lines[0][1]] if lines else []
    if "x" not in header or "z" not in header:
        c.add(where, f"{file}: the header must name the columns x and z, got {','.join(header) or 'nothing'}", fix_header)
        return None
    ix, iz = header.index("x"), header.index("z")
    numbers, bad = [], []
    for n, row in lines[1:]:
        try:
            pair = (float(row[ix]), float(row[iz]))
        except (ValueError, IndexError):
            pair = (math.nan, math.nan)
        if all(map(math.isfinite, pair)):
            numbers.append((n, *pair))
        else:
            bad.append(n)
    if bad:
        c.add(where, f"{file}: {_lines(bad)} do not hold finite numbers in the columns x and z",
              "give position and height in m on every data line")
    if len(numbers) < 5:
        c.add(where, f"{file}: has {len(numbers)} data lines", "give at least 5 points of the profile")
        return None
    line, x, z = (np.array(col) for col in zip(*numbers))
    step = np.diff(x)
    problems = [(step < 0, "positions decrease", "sort the rows by increasing x"),
                (step == 0, "positions repeat", "keep one height per position (average the repeated ones)")]
    for mask, what, fix in problems:
        if mask.any():
            c.add(where, f"{file}: {what} at {_lines(line[1:][mask])}", fix)
    if bad or (step <= 0).any():
        return None
    return x, z


def _lines(numbers) -> str:
    numbers = [int(n) for n in numbers]
    shown = ", ".join(map(str, numbers[:5]))
    more = f" and {len(numbers) - 5} more" if len(numbers) > 5 else ""
    return f"line{'s' if len(numbers) > 1 else ''} {shown}{more}"


def check_covers(irregularity: Irregularity, x_min: float, x_max: float, c, path: str = "irregularity") -> None:
    """Report to ``c`` when the irregularity cannot serve wheel positions x_min..x_max (m): a measured
    profile too short for the run, or a random sample whose period is shorter than the run."""
    low, high = irregularity.span
    tol = ROUNDING * max(1.0, abs(x_min), abs(x_max))  # a profile that covers the run but for rounding will do
    if x_min < low - tol or x_max > high + tol:
        c.add(join(path, "file"), f"the profile covers x = {low:g} to {high:g} m, too short for the run, "
              f"which needs x = {x_min:g} to {x_max:g} m", "give a profile covering the whole run, or shorten the run")
    period = getattr(irregularity, "period", math.inf)
    if x_max - x_min > period:
        needed = math.ceil(irregularity.components * (x_max - x_min) / period)
        c.add(join(path, "components"), f"the sample repeats every {period:.6g} m, within the run of "
              f"{x_max - x_min:.6g} m", f"set components >= {needed}, or leave components out (then enough are taken)")
    if getattr(irregularity, "grid", 0) > MAX_GRID:
        c.add(join(path, "components"), f"{irregularity.components} components make a sample of period {period:.4g} m, "
              f"whose grid of {irregularity.grid:.3g} nodes ({GRID_PER_WAVELENGTH} per shortest wavelength) is more than "
              f"{MAX_GRID:.3g}", "give fewer components, a longer wavelength_min, or a shorter run")


# --- output -------------------------------------------------------------------------------------

COLUMNS = ("x", "z", "dz_dx", "d2z_dx2")  # m, m, 1, 1/m


def write_csv(irregularity: Irregularity, x, path) -> None:
    """Write the profile at positions x (m) to a CSV with the columns x, z, dz_dx, d2z_dx2 (m, m, 1, 1/m), atomically."""
    from modelgen.atomic import atomic_path

    x = np.asarray(x, dtype=float).ravel()
    data = np.column_stack([x, *irregularity.profile(x)])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, fmt="%.17g", delimiter=",", header=",".join(COLUMNS), comments="")  # exact doubles


def plot_sample(irregularity: Irregularity, x, path_png, *, nperseg: int | None = None) -> None:
    """Plot the sample at evenly spaced positions x (m) and its Welch PSD estimate against the target
    spectrum, to a PNG, atomically. ``nperseg`` (points a segment) defaults to four longest wavelengths
    of the band (an eighth of the record for a measured profile), at most a quarter of the record (so that
    at least seven half-overlapping segments are averaged)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy.signal import welch

    from modelgen.atomic import atomic_path

    x = np.asarray(x, dtype=float).ravel()
    dx = np.diff(x)
    if x.size < 16 or not np.allclose(dx, dx[0], rtol=1e-6, atol=0.0) or dx[0] <= 0:
        raise ValueError("plot_sample needs at least 16 increasing, evenly spaced positions")
    z = irregularity.profile(x)[0]
    fig = Figure(figsize=(8, 7), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1)
    top.plot(x, 1e3 * z, lw=0.7)
    top.set(xlabel="position x (m)", ylabel="irregularity z (mm, downward positive)", title=irregularity.label)
    top.title.set_fontsize(9)
    bottom.set(xlabel="spatial frequency f = 1/wavelength (1/m)", ylabel="one-sided PSD (m$^2$/(1/m))")
    if not np.any(z):
        bottom.text(0.5, 0.5, "no irregularity", ha="center", va="center", transform=bottom.transAxes)
    else:
        longest = getattr(irregularity, "wavelength_max", getattr(irregularity, "wavelength", x.size * dx[0] / 32))
        n = nperseg or min(2 ** math.ceil(math.log2(4 * longest / dx[0])), 2 ** int(math.log2(x.size / 4)))
        f, p = welch(z, fs=1.0 / dx[0], nperseg=n)  # Hann segments, half overlapping
        segments = 1 + (x.size - n) // (n - n // 2)
        bottom.loglog(f[1:], p[1:], lw=0.8, label=f"sample, Welch estimate: {segments} half-overlapping segments of "
                      f"{n} points ({1 / (n * dx[0]):.3g} 1/m resolution)")
        bottom.set_ylim(bottom=1e-8 * p.max())
        if isinstance(irregularity, SpectralIrregularity):
            ft = np.geomspace(1.0 / irregularity.wavelength_max, 1.0 / irregularity.wavelength_min, 400)
            bottom.loglog(ft, TWO_PI * irregularity.spectrum(TWO_PI * ft), "k--", lw=1.2,
                          label=f"target: {irregularity.spectrum.name}, PSD(f) = 2 pi S(2 pi f)")
            bottom.set_xlim(f[1], min(f[-1], 2.0 / irregularity.wavelength_min))  # the band, not the empty rest
        elif isinstance(irregularity, HarmonicIrregularity):
            bottom.axvline(1.0 / irregularity.wavelength, color="k", ls="--", lw=1.0, label="1 / wavelength")
        bottom.legend(fontsize=8)
    bottom.grid(True, which="both", lw=0.3)
    with atomic_path(path_png) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
