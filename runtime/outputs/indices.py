"""Ride-quality and safety indices of a run (paper Eqs. 19-21, docs/validation.md sec. 5), and their limits.

Signals are SI and downward positive, sampled at ``fs`` (Hz), time along the first axis:

- car-body acceleration at offset l_p from the car-body centre (positive toward the front), the
  paper's Eq. 19 read so that its dimensions agree (a point at offset s moves z_c + s phi_c):
      a_p = zddot_c + l_p phiddot_c                                   (m/s^2)
  (printed as zddot_c + (l_p / l_u) phiddot_c, which adds 1/s^2 to m/s^2);
- Sperling ride index W, vertical, from the DFT of records of ``window`` seconds, so with the
  frequency resolution 1/window (no zero padding, no taper; the default 5 s and 0.2 Hz follow the
  5 s records of GB/T 5599-2019):
      W = 0.896 (sum_i A_i^3 F(f_i) / f_i)^(1/10),  A_i the amplitude of bin i in cm/s^2,
  over the bins in ``band`` (default 0.5-40 Hz: F is defined from 0.5 Hz, the upper end is this
  tool's choice), reported as the largest W over the records (also this tool's choice);
- ISO 2631-1 Wk-weighted rms acceleration, the weighting applied in the frequency domain with the
  analogue filter of :func:`wk_response` (the record is treated as periodic);
- the safety indices are peaks of signals that a run records (runtime.simulation, their peaks in
  runtime.outputs.results.Peaks), with the limits below: the wheel unloading rate (P_static - P) /
  P_static, P the downward wheel-rail contact force (the paper's Eq. 20 gives D = P / P_static - 1, its
  negative), and the rail deflection z_r(x_p, t) = sum_n A_n(t) Phi_n(x_p) (Eq. 21, downward) plus the
  static correction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

RIDE_SAMPLING = 200.0  # Hz: the coarsest records the ride indices are taken from (coarser: not counted). Wk's band-limiting low pass is
# at f2 = 100 Hz, Sperling's band ends at 40 Hz; on examples/line_beam.toml (13 s) W and a_w at 200 Hz agree with
# those of every step (5 kHz) to 0.07 % and 0.01 %, at 100 Hz to 0.15 % and 0.03 % (docs/validation.md sec. 5).

# --- car-body acceleration at a point -------------------------------------------------------------


def carbody_point_acceleration(z_dd, phi_dd, offset: float):
    """a_p = zddot_c + l_p phiddot_c (m/s^2) at ``offset`` l_p (m, positive toward the front) of the centre."""
    return np.asarray(z_dd, dtype=float) + offset * np.asarray(phi_dd, dtype=float)


# --- Sperling -------------------------------------------------------------------------------------


def sperling_weighting(f):
    """Vertical weighting F(f): 0.325 f^2 up to 5.9 Hz (defined from 0.5 Hz), 400 / f^2 to 20 Hz, 1 above."""
    f = np.asarray(f, dtype=float)
    return np.piecewise(f, [f < 5.9, (f >= 5.9) & (f < 20.0)], [lambda f: 0.325 * f**2, lambda f: 400.0 / f**2, 1.0])


@dataclass(frozen=True, eq=False)
class Sperling:
    value: float  # W, the largest over the records
    records: np.ndarray  # W of each record
    window: float  # s, record length
    resolution: float  # Hz, 1 / window
    band: tuple[float, float]  # Hz


def sperling(a, fs: float, *, window: float | None = 5.0, band: tuple[float, float] = (0.5, 40.0)) -> Sperling:
    """Sperling W of the acceleration ``a`` (m/s^2) in consecutive records of ``window`` s (None: the
    whole signal as one record); a shorter tail is left out."""
    a = np.asarray(a, dtype=float).ravel()
    n = a.size if window is None else int(round(window * fs))
    if n < 2 or a.size < n:
        raise ValueError(f"the signal ({a.size / fs:g} s) is shorter than one Sperling record ({n / fs:g} s)")
    records = a[: (a.size // n) * n].reshape(-1, n)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    keep = (f >= band[0]) & (f <= band[1]) & (f > 0) & (f < fs / 2)
    amplitude = 100.0 * 2.0 * np.abs(np.fft.rfft(records, axis=1)[:, keep]) / n  # cm/s^2
    total = (amplitude**3 * (sperling_weighting(f[keep]) / f[keep])).sum(axis=1)
    w = 0.896 * total**0.1
    return Sperling(float(w.max()), w, n / fs, fs / n, (float(band[0]), float(band[1])))


# --- ISO 2631-1 Wk --------------------------------------------------------------------------------

WK = {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "q4": 0.63, "f5": 2.37, "q5": 0.91, "f6": 3.35, "q6": 0.91}


def wk_response(f):
    """ISO 2631-1 Wk as H(s) at s = 2 pi i f (f in Hz), the cascade of docs/validation.md sec. 5:

        Hh = s^2 / (s^2 + w1 s / Q1 + w1^2),   Hl = w2^2 / (s^2 + w2 s / Q1 + w2^2),   Q1 = 1/sqrt(2)
        Ht = (1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2)
        Hs = (w5 / w6)^2 (1 + s / (Q5 w5) + s^2 / w5^2) / (1 + s / (Q6 w6) + s^2 / w6^2)
    """
    s = 2j * math.pi * np.asarray(f, dtype=float)
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * WK[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    q1 = 1 / math.sqrt(2)
    high_pass = s**2 / (s**2 + w1 * s / q1 + w1**2)
    low_pass = w2**2 / (s**2 + w2 * s / q1 + w2**2)
    transition = (1 + s / w3) / (1 + s / (WK["q4"] * w4) + s**2 / w4**2)
    step = (w5 / w6) ** 2 * (1 + s / (WK["q5"] * w5) + s**2 / w5**2) / (1 + s / (WK["q6"] * w6) + s**2 / w6**2)
    return high_pass * low_pass * transition * step


def wk_weighted(a, fs: float) -> np.ndarray:
    """The Wk-weighted acceleration (m/s^2): the DFT of ``a`` times wk_response, transformed back."""
    a = np.asarray(a, dtype=float).ravel()
    return np.fft.irfft(np.fft.rfft(a) * wk_response(np.fft.rfftfreq(a.size, 1.0 / fs)), a.size)


def wk_rms(a, fs: float) -> float:
    """ISO 2631-1 frequency-weighted rms acceleration a_w (m/s^2), vertical (Wk)."""
    return float(np.sqrt(np.mean(wk_weighted(a, fs) ** 2)))


# --- limits ---------------------------------------------------------------------------------------

INDICES = {  # name: (unit, what the value is)
    "sperling_w": ("1", "Sperling ride index W, vertical, largest over the records"),
    "wk_rms": ("m/s^2", "ISO 2631-1 Wk-weighted rms car-body acceleration"),
    "carbody_acceleration_peak": ("m/s^2", "peak |vertical car-body acceleration|"),
    "wheel_unloading_rate_peak": ("1", "peak wheel unloading rate (P_static - P) / P_static"),
    "rail_deflection_peak": ("m", "peak downward rail deflection"),
    "subgrade_deflection_peak": ("m", "peak downward deflection at a subgrade point"),
    "subgrade_stress_peak": ("Pa", "peak vertical stress at a subgrade point, compression positive"),
    "sleeper_displacement_peak": ("m", "peak downward displacement of a sleeper"),
    "ballast_acceleration_peak": ("m/s^2", "peak |acceleration| of the ballast under a sleeper"),
    "subgrade_force_peak": ("N", "peak force on the subgrade under a sleeper, compression positive"),
}


@dataclass(frozen=True)
class Limit:
    index: str  # a key of INDICES; the value passes when it is <= limit
    limit: float
    level: str
    source: str
    graded: bool = False  # a level of a graded scale (the levels of one source, in increasing order)


LIMITS = (
    Limit("sperling_w", 2.5, "excellent", "GB 5599-85 grades for passenger cars", graded=True),
    Limit("sperling_w", 2.75, "good", "GB 5599-85 grades for passenger cars", graded=True),
    Limit("sperling_w", 3.0, "acceptable", "GB 5599-85 grades for passenger cars", graded=True),
    Limit("carbody_acceleration_peak", 1.3, "limit", "TB 10621-2014"),
    Limit("carbody_acceleration_peak", 1.0, "very good comfort", "EN 1990 Annex A2 (A2.4.4.3)", graded=True),
    Limit("carbody_acceleration_peak", 1.3, "good comfort", "EN 1990 Annex A2 (A2.4.4.3)", graded=True),
    Limit("carbody_acceleration_peak", 2.0, "acceptable comfort", "EN 1990 Annex A2 (A2.4.4.3)", graded=True),
    Limit("wheel_unloading_rate_peak", 0.6, "limit", "TB 10621-2014"),
    Limit("wheel_unloading_rate_peak", 0.6, "allowable", "GB 5599-85"),
    Limit("wheel_unloading_rate_peak", 0.65, "danger", "GB 5599-85"),
    Limit("wheel_unloading_rate_peak", 0.8, "limit", "TB 10761-2013"),
)
SYMBOLS = {"sperling_w": "W", "carbody_acceleration_peak": "a"}  # in the text of a grade


def assess(values: Mapping[str, float]) -> list[dict]:
    """Rows {index, value, unit, limit, level, source, pass, graded, grade} for a summary, in the order of INDICES:

    - one per limit (``graded`` false): pass when value <= limit;
    - one per graded scale (``graded`` true): ``grade`` the level reached (None beyond the last), ``level`` its text ("good (2.5 < W <= 2.75, GB 5599-85
      ...)"), ``limit`` the scale's last level, so that only a value beyond every grade fails;
    - one with limit, level, source and pass None for an index without a quoted limit (docs/validation.md
      sec. 5 quotes none for wk_rms and rail_deflection_peak)."""
    unknown = set(values) - set(INDICES)
    if unknown:
        raise KeyError(f"unknown indices {sorted(unknown)}; known: {', '.join(INDICES)}")
    rows = []
    for name, (unit, _) in INDICES.items():
        if name not in values:
            continue
        value = float(values[name])
        row = {"index": name, "value": value, "unit": unit}
        limits = [lim for lim in LIMITS if lim.index == name]
        scales = {}
        for lim in limits:
            if lim.graded:
                scales.setdefault(lim.source, []).append(lim)
            else:
                rows.append({**row, "limit": lim.limit, "level": lim.level, "source": lim.source,
                             "pass": bool(value <= lim.limit), "graded": False, "grade": None})
        for source, levels in scales.items():
            rows.append({**row, **_grade(name, value, sorted(levels, key=lambda lim: lim.limit), source)})
        if not limits:
            rows.append({**row, "limit": None, "level": None, "source": None, "pass": None, "graded": False, "grade": None})
    return rows


def _grade(name: str, value: float, levels: list[Limit], source: str) -> dict:
    """The level of a graded scale that ``value`` reaches, as the fields of an assessment row."""
    symbol, short = SYMBOLS.get(name, name), source.split(" grades", 1)[0]
    last = levels[-1]
    lower = None
    for lim in levels:
        if value <= lim.limit:
            bounds = f"{symbol} <= {lim.limit:g}" if lower is None else f"{lower:g} < {symbol} <= {lim.limit:g}"
            return {"limit": last.limit, "level": f"{lim.level} ({bounds}, {short})", "source": source, "pass": True,
                    "graded": True, "grade": lim.level}
        lower = lim.limit
    return {"limit": last.limit, "level": f"beyond {last.level} ({symbol} > {last.limit:g}, {short})", "source": source,
            "pass": False, "graded": True, "grade": None}


# --- plot -----------------------------------------------------------------------------------------


def plot_acceleration_psd(signals: Mapping[str, np.ndarray], fs: float, path_png, *, segment: float = 5.0,
                          band: tuple[float, float] = (0.5, 40.0)) -> None:
    """Welch PSD ((m/s^2)^2/Hz against Hz, ``segment`` s a segment) of each car-body acceleration signal, raw
    and Wk-weighted, from the estimate's resolution 1/segment (or a fifth of the indices' ``band``, shaded) to
    the Nyquist frequency (or five times the band), to a PNG, atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy.signal import welch

    from modelgen.atomic import atomic_path

    fig = Figure(figsize=(8, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    shown = (max(band[0] / 5, 1.0 / segment), min(band[1] * 5, fs / 2))  # from the resolution to the Nyquist limit
    top = 0.0
    for label, a in signals.items():
        a = np.asarray(a, dtype=float).ravel()
        n = min(a.size, int(round(segment * fs)))
        f, p = welch(a, fs=fs, nperseg=n)
        _, pw = welch(wk_weighted(a, fs), fs=fs, nperseg=n)
        keep = (f >= shown[0]) & (f <= shown[1])
        line, = ax.loglog(f[keep], p[keep], lw=0.9, label=label)
        ax.loglog(f[keep], pw[keep], lw=0.7, ls="--", color=line.get_color(), label=f"{label}, Wk-weighted")
        top = max(top, float(p[keep].max(initial=0.0)), float(pw[keep].max(initial=0.0)))
    ax.axvspan(*band, color="0.93", zorder=0, label=f"band of the indices ({band[0]:g}-{band[1]:g} Hz)")
    ax.set_xlim(*shown)
    if top > 0:
        ax.set_ylim(top * 1e-6, top * 3)
    ax.set(xlabel="frequency (Hz)", ylabel="PSD of car-body acceleration ((m/s$^2$)$^2$/Hz)")
    ax.set_title(f"car-body acceleration while in the window: Welch estimate, {segment:.3g} s segments "
                 f"({1 / segment:.2g} Hz resolution)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="lower left")
    with atomic_path(path_png) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
