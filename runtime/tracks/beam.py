"""Simply supported Euler-Bernoulli beam on a Winkler foundation, in its analytic modes.

    EI w'''' + m w_tt + k w = sum_w P_w delta(x - x_w),  w(0) = w(L) = w''(0) = w''(L) = 0

    Phi_n(x) = sqrt(2 / (m L)) sin(n pi x / L),   omega_n^2 = (EI (n pi / L)^4 + k) / m

The modes are mass-normalised (int_0^L m Phi_n^2 dx = 1). The static flexibility the N retained
modes leave out (the residual of the mode-acceleration correction) is, with k_n = n pi / L,

    R(x, xi) = sum_{n > N} Phi_n(x) Phi_n(xi) / omega_n^2 = T(x - xi) - T(x + xi),
    T(s) = (1/L) sum_{n > N} cos(k_n s) / (EI k_n^4 + k),

an even, 2L-periodic function, found in closed form. On a section long against the decay length
1/beta, beta = (k / 4EI)^(1/4), it is the periodic Green's function of the beam, by images of the
infinite beam's, less its mean and the N modal terms. Otherwise, with theta = pi s / L and
1/(EI k^4 + k) = 1/(EI k^4) - k/(EI k^4 (EI k^4 + k)), the first part is a closed form,
sum_{n >= 1} cos(n theta) / n^4 = pi^4/90 - pi^2 theta^2/12 + pi theta^3/12 - theta^4/48 on
0 <= theta <= 2 pi (Abramowitz & Stegun 23.2.16, the Bernoulli polynomial B_4), less its first N
terms; the second converges as n^-8 and is summed. T is tabulated with T' on a grid and read by
cubic Hermite interpolation (docs/static_correction.md states the accuracy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class BeamTrack:
    length: float  # m
    bending_stiffness: float  # N m^2, both rails
    mass_per_length: float  # kg/m
    foundation_stiffness: float  # N/m^2
    damping_ratio_all: float  # every mode
    modes: int

    @property
    def wavenumbers(self) -> np.ndarray:
        return np.arange(1, self.modes + 1) * np.pi / self.length

    @property
    def omega(self) -> np.ndarray:
        k = self.wavenumbers
        return np.sqrt((self.bending_stiffness * k**4 + self.foundation_stiffness) / self.mass_per_length)

    @property
    def damping_ratio(self) -> np.ndarray:
        return np.full(self.modes, self.damping_ratio_all)

    @property
    def shortest_wavelength(self) -> float:
        """m: the wavelength of the highest retained mode, 2L/N."""
        return 2 * self.length / self.modes

    def shapes(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.atleast_1d(np.asarray(x, dtype=float))
        k = self.wavenumbers[:, None]
        inside = (x >= 0.0) & (x <= self.length)
        amp = np.sqrt(2.0 / (self.mass_per_length * self.length)) * inside
        s, c = np.sin(k * x), np.cos(k * x)
        return amp * s, amp * k * c, -amp * k**2 * s

    # --- the static flexibility the modes leave out ------------------------------------------------

    @cached_property
    def residual_table(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(h, T, T') of T(s) on the nodes s_j = j h, 0 <= s_j <= 2L (module docstring): residual_table."""
        h, values, slopes = residual_table(self.length, self.bending_stiffness, self.foundation_stiffness, self.modes)
        return float(h.real), values.real, slopes.real

    def residual(self, x, xi) -> np.ndarray:
        """(len(x), len(xi)) m/N: the static rail deflection at x per unit load at xi that the modes leave
        out, R = T(x - xi) - T(x + xi); zero where x or xi is off the section (rigid rail there)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))[:, None]
        xi = np.atleast_1d(np.asarray(xi, dtype=float))[None, :]
        inside = (x >= 0) & (x <= self.length) & (xi >= 0) & (xi <= self.length)
        h, values, slopes = self.residual_table
        table = lambda s: periodic_hermite(s, h, values, slopes, 2 * self.length)  # noqa: E731
        return np.where(inside, table(x - xi) - table(x + xi), 0.0)

    # --- a field carried to another segment (runtime/tracks/following.py) ------------------------------

    def transfer_from(self, old, offset: float) -> np.ndarray:
        """(N_new, N_old) modal coordinates on this beam, whose start is ``offset`` (m) ahead of ``old``'s, of a
        field sum_n A_n phi_n on ``old`` (zero beyond it): T_mn = int m phi_m(xi) phi_old_n(xi + offset) dxi over
        the overlap, in closed form. With theta = a_m xi, psi = b_n (xi + offset), 2 sin theta sin psi =
        cos(theta - psi) - cos(theta + psi), and the integral over [xi0, xi1] of cos(kappa xi + phi) is
        l cos(kappa (xi0 + xi1) / 2 + phi) sinc(kappa l / 2 pi), l = xi1 - xi0 (no cancellation as kappa -> 0)."""
        if not isinstance(old, BeamTrack) or old.mass_per_length != self.mass_per_length:
            raise TypeError("a beam's modes carry a field of a beam of the same mass per length only")
        lo, hi = max(0.0, -offset), min(self.length, old.length - offset)
        if hi <= lo:
            return np.zeros((self.modes, old.modes))
        a, b = self.wavenumbers[:, None], old.wavenumbers[None, :]
        span, mid = hi - lo, 0.5 * (lo + hi)

        def integral(kappa, phi):
            return span * np.cos(kappa * mid + phi) * np.sinc(kappa * span / (2 * np.pi))

        scale = 1.0 / math.sqrt(self.length * old.length)  # m c c_old / 2, c = sqrt(2 / (m L))
        return scale * (integral(a - b, -b * offset) - integral(a + b, b * offset))


def residual_table(L, EI, k, N: int):
    """(h, T, T') of T(s) on the nodes s_j = j h, 0 <= s_j <= 2L. The spacing is at most a quarter of 1/k_N
    and 0.05 m, which bounds the interpolation error by about 1e-4 of T(0). On a section long against the
    decay length 1/beta, T is the periodic Green's function by images of the infinite beam's,
    g(s) = (beta / 2k) e^(-beta|s|) (cos beta s + sin beta|s|) (Hetenyi 1946), less its mean 1/(2Lk) and the
    N modal terms; otherwise (and without a foundation) the series split of the module docstring. The
    cosine series are summed on the grid by FFT.

    Complex L, EI and k (a complex step, for the derivatives of runtime/studies/sensitivities.py) give the table of
    T + i dT: the grid and the choice of method follow the real parts, the nodes scale with L."""
    import scipy.fft

    real = lambda z: float(np.real(z))  # noqa: E731
    beta = (k / (4 * EI)) ** 0.25
    images = real(beta * L) >= 2.0
    highest = N if images else 4 * N + 200  # the series split sums the n^-8 part to 4N + 200
    # nodes: a spacing of at most the bound, half a node more so that a round length is not at a jump of M
    M = scipy.fft.next_fast_len(max(int(math.ceil(2 * real(L) / min(0.25 / (N * math.pi / real(L)), 0.05) + 0.5)),
                                    2 * highest + 2))
    s = np.arange(M + 1) * (2 * L / M)  # theta_j = pi s_j / L = 2 pi j / M

    def series(coefficients, first=1):
        """(sum_n a_n cos(n theta_j), sum_n a_n sin(n theta_j)) over the grid, n from ``first``; linear in a_n."""
        coefficients = np.asarray(coefficients)
        if np.iscomplexobj(coefficients):
            (c_re, s_re), (c_im, s_im) = series(coefficients.real, first), series(coefficients.imag, first)
            return c_re + 1j * c_im, s_re + 1j * s_im
        a = np.zeros(M, dtype=complex)
        a[first:first + len(coefficients)] = coefficients
        z = np.fft.ifft(a) * M
        z = np.append(z, z[0])  # s = 2L is s = 0 again
        return z.real, z.imag

    n = np.arange(1, N + 1)
    if images:
        kn = n * math.pi / L
        cn = 1.0 / (L * (EI * kn**4 + k))
        values, slopes = -1.0 / (2 * L * k) - series(cn)[0], series(kn * cn)[1]
        reach = int(math.ceil(50 / (2 * real(beta * L))))  # every image with |s - 2Lj| < 50/beta, 0 <= s <= 2L
        for j in range(-reach, reach + 2):
            d = s - 2 * L * j
            distance = np.where(np.real(d) >= 0, d, -d)  # |d|, analytic in a complex step
            near = np.real(beta * distance) < 50  # beyond, the image is below e^-50 of its peak
            d, distance = d[near], distance[near]
            decay = np.exp(-beta * distance)
            values[near] += beta / (2 * k) * decay * (np.cos(beta * d) + np.sin(beta * distance))
            slopes[near] -= beta**2 / k * decay * np.sin(beta * d)
        return s[1], values, slopes
    theta = 2 * math.pi * np.arange(M + 1) / M
    bernoulli = math.pi**4 / 90 - math.pi**2 * theta**2 / 12 + math.pi * theta**3 / 12 - theta**4 / 48
    d_bernoulli = -math.pi**2 * theta / 6 + math.pi * theta**2 / 4 - theta**3 / 12
    scale = L**3 / (math.pi**4 * EI)
    head_c = series(1.0 / n**4)[0]
    head_s = series(1.0 / n**3)[1]
    tail = np.arange(N + 1, highest + 1)  # the n^-8 part, to 1e-18 of its first term
    k_tail = tail * math.pi / L
    c_tail = k / (EI * k_tail**4 * (EI * k_tail**4 + k)) / L
    values = scale * (bernoulli - head_c) - series(c_tail, first=N + 1)[0]
    slopes = scale * math.pi / L * (d_bernoulli + head_s) + series(c_tail * k_tail, first=N + 1)[1]
    return s[1], values, slopes


GRAM_SPACING = 0.1  # k_N h of gram_table: its quintic interpolation errs by (k h)^6 / 46080 of a mode, 2e-11


def gram_table(L: float, coefficients: np.ndarray) -> tuple[float, np.ndarray]:
    """(h, polynomials) of T(s) = sum_n c_n cos(k_n s), k_n = n pi / L, n = 1..N (``coefficients`` c_n), on the
    intervals [s_j, s_j + h] of the nodes s_j = j h, 0 <= s_j <= 2L, k_N h <= GRAM_SPACING: T^(d)(s_j + t h) =
    sum_m polynomials[j, 6 d + m] t^m for d = 0, 1, 2 and 0 <= t <= 1, the quintic Hermite interpolant of T^(d)
    from T^(d), T^(d+1), T^(d+2) at the interval's two nodes (the derivatives up to the fourth summed by FFT at
    the nodes), in the powers of t that runtime.step.compiled._grams evaluates by Horner's rule. The compiled step's
    Gram matrices of the beam, sum_n Phi_n^(d)(x_i) Phi_n(x_j) / Lambda_n, are T^(d)(x_i - x_j) - T^(d)(x_i +
    x_j) with c_n = 1 / (m L Lambda_n)."""
    import scipy.fft

    N = len(coefficients)
    M = scipy.fft.next_fast_len(int(math.ceil(2 * N * math.pi / GRAM_SPACING)))  # 2L k_N / (k_N h) intervals
    h, k = 2 * L / M, np.arange(1, N + 1) * math.pi / L
    table = np.empty((M + 1, 5))
    for d in range(5):  # d^d/ds^d cos(k s) = k^d cos(k s + d pi / 2): the real or imaginary part of the sum
        a = np.zeros(M, dtype=complex)
        a[1:N + 1] = coefficients * k**d
        z = np.fft.ifft(a) * M  # sum_n a_n exp(2 pi i n j / M), k_n s_j = 2 pi n j / M
        column = (z.real, -z.imag, -z.real, z.imag, z.real)[d]
        table[:M, d], table[M, d] = column, column[0]  # s = 2L is s = 0 again
    # the quintic Hermite basis in powers of t: value, slope (times h) and curvature (times h^2) at t = 0, then t = 1
    basis = np.array([[1, 0, 0, -10, 15, -6], [0, 1, 0, -6, 8, -3], [0, 0, 0.5, -1.5, 1.5, -0.5],
                      [0, 0, 0, 10, -15, 6], [0, 0, 0, -4, 7, -3], [0, 0, 0, 0.5, -1, 0.5]])
    scale = np.array([1.0, h, h * h, 1.0, h, h * h])
    polynomials = np.empty((M, 18))
    for d in range(3):
        ends = np.concatenate([table[:-1, d:d + 3], table[1:, d:d + 3]], axis=1) * scale  # (M, 6)
        polynomials[:, 6 * d:6 * d + 6] = ends @ basis
    return h, polynomials


def periodic_hermite(s, h, values, slopes, period, derivative: bool = False) -> np.ndarray:
    """An even, ``period``-periodic function T tabulated on [0, period] with its slope, at s (cubic Hermite);
    with ``derivative`` its slope there, T'(|s| mod period) (dT/ds is that times sign(s))."""
    s = np.abs(np.asarray(s, dtype=float)) % period
    j = np.minimum((s / h).astype(np.int64), values.size - 2)
    t = s / h - j
    t2, t3 = t * t, t * t * t
    if derivative:
        return ((6 * t2 - 6 * t) * values[j] / h + (3 * t2 - 4 * t + 1) * slopes[j]
                + (6 * t - 6 * t2) * values[j + 1] / h + (3 * t2 - 2 * t) * slopes[j + 1])
    return ((2 * t3 - 3 * t2 + 1) * values[j] + (t3 - 2 * t2 + t) * h * slopes[j]
            + (3 * t2 - 2 * t3) * values[j + 1] + (t3 - t2) * h * slopes[j + 1])


MAX_MODES = 100_000  # a beam with more is refused as bad input (memory and time per step)
MAX_LENGTH = 100_000.0  # m
KEYS = {"model": "", "length": "m", "bending_stiffness": "N m^2", "mass_per_length": "kg/m",
        "foundation_stiffness": "N/m^2", "damping_ratio": "1", "modes": "1"}


def from_table(table: dict, c, path: str = "track", following: bool = False) -> BeamTrack | None:
    """Check a scenario's ``[track]`` table with ``model = "beam"``; problems go to the collector ``c``. On a
    following track (``following``) ``length`` and ``modes`` are the segment's, both optional: the returned
    beam's length is then the given one or None, its modes the given number or None (made by
    runtime.tracks.following.build once the train is known)."""
    from modelgen.checks import known_keys, number, plausible, whole

    required = {"bending_stiffness", "mass_per_length", "foundation_stiffness", "damping_ratio"}
    known_keys(c, table, path, KEYS, required=required if following else set(KEYS) - {"model"})
    length = number(c, table, path, "length", "m", positive=True)
    if length is not None and length > MAX_LENGTH:
        c.add(f"{path}.length", f"is {length:g} m, longer than a section can be ({MAX_LENGTH:g} m)",
              "give the length of the section in m")
        length = None
    ei = plausible(c, f"{path}.bending_stiffness", number(c, table, path, "bending_stiffness", "N m^2", positive=True),
                   "N m^2")
    m = plausible(c, f"{path}.mass_per_length", number(c, table, path, "mass_per_length", "kg/m", positive=True), "kg/m")
    k = plausible(c, f"{path}.foundation_stiffness", number(c, table, path, "foundation_stiffness", "N/m^2",
                                                           positive=True, allow_zero=True), "N/m^2")
    xi = number(c, table, path, "damping_ratio", "1", positive=True, allow_zero=True)
    modes = whole(c, table, path, "modes", minimum=1, maximum=MAX_MODES,
                  fix="give the number of modes to keep, e.g. modes = 120")
    if None in (ei, m, k, xi) or ((length is None or modes is None) and not following) \
            or any(key in table and value is None for key, value in (("length", length), ("modes", modes))):
        return None
    return BeamTrack(length, ei, m, k, xi, modes)
