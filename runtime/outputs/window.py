"""Where the indices of a run count: an interior window of the track section, [x_start, x_end].

A modal section is simply supported between rigid rail. Where a wheel enters it, the wheel and
the track ring for some metres; where it leaves, the wheel rides up to the pinned support and its
load plunges, spikes that grow without limit with the number of modes, and the impulse travels
back along the track to the wheels behind (docs/artefacts.md). Those are set-up, not vehicle or
track, so every index (peaks, the assessment, Sperling and Wk, the sweep's columns, the
sensitivities' rms values) is taken over the samples inside the window:

- a wheel's values count while that wheel is inside the window;
- a vehicle's car-body values while all of its wheels are inside;
- a probe's values while any wheel is inside.

The default window is the section less :data:`MARGIN` at each end (at most a quarter of the
section), and, when the run carries the train's front wheel within that margin of the far end,
its far edge moves back by the train's wheel span (front to last wheel), so that nothing counts
once the head of the train nears the exit. On a following track (runtime/tracks/following.py) there
are no ends: the default is the whole run once the start-up has passed (:func:`default_following`).
A wheel or vehicle with no sample inside counts as
not assessed (the summary says so); a window where no wheel, or no whole vehicle, is ever inside
is bad input. The time series keep every sample; the Dataset marks the window (``in_window_*``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MARGIN = 20.0  # m at each end of the section, at most a quarter of it (docs/artefacts.md: why)


@dataclass(frozen=True)
class Window:
    start: float  # m
    end: float  # m
    margin: float | None  # m at the near end when it is the default, else None
    far_margin: float | None = None  # m at the far end when it is the default
    after: float = 0.0  # s: nothing counts before (the start-up of a following track)
    why: str = ""  # how ``after`` was chosen

    @property
    def label(self) -> str:
        if self.after > 0:
            return f"{self.start:g} to {self.end:g} m from t = {self.after:.3g} s (default: the whole run after the " \
                   f"start-up, {self.why})"
        if self.margin is None:
            return f"{self.start:g}-{self.end:g} m (given)"
        return f"{self.start:g}-{self.end:g} m (default: the section less {self.margin:g} m at the near end and " \
               f"{self.far_margin:g} m at the far end)"


def default(length: float, x0: np.ndarray, speed: float, duration: float) -> Window:
    """The default window of a run: wheels at x0 + speed t, 0 <= t <= duration (module docstring)."""
    margin = min(MARGIN, 0.25 * length)
    far = margin
    if float(x0.max()) + speed * duration > length - margin:  # the head of the train nears the exit
        far += float(x0.max() - x0.min())
    return Window(margin, max(margin, length - far), margin, far)


STARTUP_DECAYS = 3.0  # a following track's start-up: this many decay times of the slowest vehicle mode


def default_following(x0: np.ndarray, speed: float, duration: float, train) -> Window:
    """The default window of a run on a following track: the whole run once the start-up has passed, which is
    STARTUP_DECAYS decay times 1/sigma of the slowest-decaying mode of any vehicle on rigid track (eigenvalues
    -sigma +- i omega of M q'' + C q' + K q = 0, the wheels held): the static start at rest does not hold the
    train's steady response at speed, and that transient dies with the vehicle's modes (the track's ring
    within about 0.1 s)."""
    slowest, frequency = 0.0, 0.0
    for k, (module, p) in enumerate(zip(train.modules, train.parameters)):
        M, C, K = (np.asarray(f(p), dtype=float) for f in (module.mass_matrix, module.damping_matrix,
                                                           module.stiffness_matrix))
        n = len(M)
        system = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
        lam = np.linalg.eigvals(system)
        i = int(np.argmin(-lam.real))
        if 1.0 / -lam[i].real > slowest:
            slowest, frequency = 1.0 / -lam[i].real, abs(lam[i].imag) / (2 * math.pi)
    after = STARTUP_DECAYS * slowest
    mode = f"{frequency:.3g} Hz" if frequency > 0 else "not oscillating"
    why = f"{STARTUP_DECAYS:g} decay times of the slowest vehicle mode, {slowest:.3g} s ({mode})"
    return Window(float(x0.min()), float(x0.max()) + speed * duration, None, None, after, why)


def from_table(c, table: dict, track) -> Window | None:
    """The ``[output] window`` of a scenario; None for the default (made once the run is known, :func:`default`);
    problems go to the collector ``c``. ``track`` is the section, or None on a following track (line positions)."""
    if "window" not in table:
        return None
    value = table["window"]
    fix = "write window = [x_start, x_end] with x_start < x_end (m, line positions)" if track is None else \
        f"write window = [x_start, x_end] with 0 <= x_start < x_end <= {track.length:g} (m, track positions)"
    if not (isinstance(value, list) and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        c.add("output.window", f"must be two finite numbers [x_start, x_end] (m), got {value!r}", fix)
        return None
    start, end = float(value[0]), float(value[1])
    if not start < end:
        c.add("output.window", f"is empty or reversed ({start:g} m to {end:g} m)", fix)
    elif track is not None and (start < 0 or end > track.length):
        c.add("output.window", f"{start:g}-{end:g} m leaves the track section 0-{track.length:g} m", fix)
    return Window(start, end, None)


@dataclass(frozen=True)
class Masks:
    """Which samples count: wheel (T, W), vehicle (T, vehicles), probe (T,) booleans."""

    wheel: np.ndarray
    vehicle: np.ndarray
    probe: np.ndarray


def masks(window: Window, x0: np.ndarray, speed: float, time: np.ndarray, wheel_vehicle: np.ndarray,
          vehicles: int) -> Masks:
    """The masks at the sample times; ``wheel_vehicle`` is the vehicle index of each wheel."""
    time = np.asarray(time, dtype=float)
    x = x0[None, :] + speed * time[:, None]
    inside = (x >= window.start) & (x <= window.end) & (time[:, None] >= window.after)
    vehicle = np.stack([inside[:, wheel_vehicle == k].all(axis=1) for k in range(vehicles)], axis=1)
    return Masks(inside, vehicle, inside.any(axis=1))


def check(c, window: Window, x0, speed, time, wheel_names, vehicle_names) -> None:
    """Report to ``c`` when the window leaves nothing to count: no wheel inside it at any sample, or no
    vehicle with all of its wheels inside at once. (A single wheel or vehicle that never counts while
    others do is reported as not counted in the summary.)"""
    owner = np.array([int(w.split(":", 1)[0]) for w in wheel_names])
    m = masks(window, x0, speed, time, owner, len(vehicle_names)) if window.start < window.end else None
    span = f"the wheels pass x = {x0.min():g} to {x0.max() + speed * time[-1]:g} m during the run"
    fix = ("give a window the train crosses, longer than a vehicle's wheelbase (output.window = [x_start, x_end]), "
           "a longer section, or a [solver] duration that ends before the train nears the far end")
    if m is None or not m.wheel.any():
        c.add("output.window", f"{window.label}: no wheel is inside it at any recorded time ({span})", fix)
    elif not m.vehicle.any():
        c.add("output.window", f"{window.label}: no vehicle has all of its wheels inside it at once ({span})", fix)
