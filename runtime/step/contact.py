"""Wheel-rail contact: displacement compatibility (the paper, the default) or a nonlinear Hertz spring.

Hertz (docs/validation.md sec. 10): each of the two wheel-rail contacts of a wheelset carries
p = (delta / G)^(3/2) for a compression delta > 0, nothing for delta <= 0 (the wheel flies), so the
wheelset of the vertical-plane model carries

    P(delta) = 2 (delta_+ / G)^(3/2),      delta = delta_s + z_w - z_rail(x_w) - r(x_w)

all downward positive: z_w is the wheel's displacement from its static equilibrium on rigid smooth
rail, where the contacts are compressed by delta_s = G (P_s / 2)^(2/3) under the static load P_s,
z_rail the rail deflection under the wheel and r the irregularity. G (m/N^(2/3)) defaults to
Zhai's G = 4.57e-8 R^-0.149 for a conical tread, R the wheel radius (m).

      wheel (mass m_w, displacement z_w, down +)
        |
       ( ) delta: compression of the contact spring, P = 2 (delta_+ / G)^1.5
    ===+=== rail at z_rail + r
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

MODELS = ("compatibility", "hertz")
DEFAULT_WHEEL_RADIUS = 0.43  # m
TOLERANCE = 1e-10  # the Newton iterations stop when the compression changes by less than this times delta_s
MAX_ITERATIONS = 60


def zhai_constant(radius: float) -> float:
    """G = 4.57e-8 R^-0.149 m/N^(2/3), R in m: a conical tread (Zhai; docs/validation.md sec. 10)."""
    return 4.57e-8 * radius**-0.149


@dataclass(frozen=True)
class Hertz:
    """The Hertz contact of every wheelset: P = 2 (delta_+ / G)^(3/2)."""

    constant: float  # G, m/N^(2/3)
    wheel_radius: float  # m (what G came from, when it was not given)

    def force(self, delta) -> np.ndarray:
        """P (N) of a wheelset at compression delta (m)."""
        return 2.0 * (np.maximum(delta, 0.0) / self.constant) ** 1.5

    def stiffness(self, delta) -> np.ndarray:
        """dP/d delta (N/m)."""
        return 3.0 * np.sqrt(np.maximum(delta, 0.0)) / self.constant**1.5

    def compression(self, load) -> np.ndarray:
        """delta (m) under a wheelset load P > 0 (N): G (P / 2)^(2/3)."""
        return self.constant * (np.asarray(load, dtype=float) / 2.0) ** (2.0 / 3.0)

    def energy(self, delta) -> np.ndarray:
        """The strain energy of a wheelset's two contacts, int_0^delta P = 4/5 G^-3/2 delta_+^(5/2) (J)."""
        return 0.8 * np.maximum(delta, 0.0) ** 2.5 / self.constant**1.5


RADII = (0.1, 1.0)  # m: the wheel radii a scenario may give


def from_table(table, c, path: str = "contact") -> Hertz | None:
    """Check a scenario's ``[contact]`` table; None for the compatibility model (the default) or on a problem."""
    from modelgen.checks import known_keys, number

    if not isinstance(table, dict):
        c.add(path, f"must be a table, got {type(table).__name__}", 'write [contact] with model = "hertz" or "compatibility"')
        return None
    if not known_keys(c, table, path, {"model": "", "wheel_radius": "m", "hertz_constant": "m/N^(2/3)"}):
        return None
    model = table.get("model", "compatibility")
    if model not in MODELS:
        c.add(f"{path}.model", f'must be "compatibility" or "hertz", got {model!r}',
              'write model = "compatibility" (the paper: the wheels follow the rail) or "hertz" (a contact spring, '
              'the wheels may leave the rail)')
        return None
    radius = number(c, table, path, "wheel_radius", "m", positive=True, default=DEFAULT_WHEEL_RADIUS)
    constant = number(c, table, path, "hertz_constant", "m/N^(2/3)", positive=True,
                      default=None if radius is None else zhai_constant(radius))
    if model == "compatibility" or radius is None or constant is None:  # the wheel's keys may stay: one switch
        return None
    if "hertz_constant" not in table and not RADII[0] <= radius <= RADII[1]:  # G comes from the radius: name it
        c.add(f"{path}.wheel_radius", f"{radius:g} m is not the rolling radius of a railway wheel",
              f"give it in m, from {RADII[0]:g} to {RADII[1]:g} (0.43 for a new high-speed wheel)")
        return None
    if not 1e-12 < constant < 1e-4:
        c.add(f"{path}.hertz_constant", f"{constant:g} m/N^(2/3) is not a Hertz constant of a wheel on a rail",
              "give G in m/N^(2/3), about 5e-8 for steel wheels (leave it out: G = 4.57e-8 R^-0.149)")
        return None
    return Hertz(float(constant), float(radius))


def contact_frequency(hertz: Hertz, static_load: np.ndarray, wheel_mass: np.ndarray) -> float:
    """The highest frequency (rad/s) of a wheel on its linearised contact spring over rigid rail,
    sqrt(k_H / m_w) with k_H = dP/d delta at the static load = 3 P_s / (2 delta_s)."""
    k = 1.5 * static_load / hertz.compression(static_load)
    return float(np.max(np.sqrt(k / wheel_mass)))


# --- the contact equation of a step ------------------------------------------------------------


@numba.njit(cache=True)
def cholesky(A):
    """A = L L^T in place: the lower triangle of A becomes L (A symmetric positive definite). False if not."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    return True


@numba.njit(cache=True)
def forward(L, b, x):
    """x = L^-1 b, L lower triangular."""
    for i in range(b.size):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]


@numba.njit(cache=True)
def backward(L, b, x):
    """x = L^-T b, L lower triangular."""
    for i in range(b.size - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, b.size):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]


@numba.njit(cache=True)
def _potential(L, c, delta, k, y):
    """Psi = 1/2 (delta - c)^T T^-1 (delta - c) + sum 4/5 G^-3/2 delta_+^(5/2), with y = L^-1 (delta - c)."""
    forward(L, delta - c, y)
    psi = 0.5 * np.dot(y, y)
    for w in range(delta.size):
        if delta[w] > 0.0:
            psi += 0.4 * k * delta[w] ** 2.5
    return psi


@numba.njit(cache=True)
def solve_compression(T, c, G, delta, tolerance, max_iterations):
    """The wheelsets' compressions in one implicit step: delta + T P(delta) = c, P = 2 (delta_+ / G)^(3/2),
    T symmetric positive definite (the flexibility that the wheels and the rail under them show to the
    contact forces in the step). In place on ``delta`` (the first guess); returns the iterations, -1 when
    the iterations do not converge.

    It is the minimum of the strictly convex Psi = 1/2 (delta - c)^T T^-1 (delta - c) + sum int P, found by
    Newton's method with backtracking: with T = L L^T and the Hessian T^-1 + D, D = diag(dP/d delta) >= 0,
    the step is L w with (I + L^T D L) w = -(L^-1 (delta - c) + L^T P), a system whose eigenvalues are >= 1.
    Converged when the Newton step is at most ``tolerance`` (m) at every wheel."""
    W = c.size
    k = 2.0 / G**1.5
    L = T.copy()
    if not cholesky(L):
        return -1
    y, g, w, step, trial = np.empty(W), np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    H = np.empty((W, W))
    psi = _potential(L, c, delta, k, y)
    for iteration in range(1, max_iterations + 1):
        root = np.sqrt(np.maximum(delta, 0.0))
        for i in range(W):  # g = y + L^T P, H = I + L^T D L
            t = y[i]
            for m in range(i, W):
                t += L[m, i] * k * root[m] ** 3
            g[i] = -t
            for j in range(i + 1):
                s = 1.0 if i == j else 0.0
                for m in range(i, W):
                    s += L[m, i] * 1.5 * k * root[m] * L[m, j]
                H[i, j] = s
        if not cholesky(H):
            return -1
        forward(H, g, trial)
        backward(H, trial, w)
        for i in range(W):  # step = L w
            t = 0.0
            for m in range(i + 1):
                t += L[i, m] * w[m]
            step[i] = t
        size = np.max(np.abs(step))
        slope = -np.dot(g, w)  # the derivative of Psi along the step, < 0
        alpha, roundoff = 1.0, 1e-12 * abs(psi)  # Psi is known to about 1e-12 of itself
        while True:
            for i in range(W):  # loops, not assignments of arrays to slices (compiled.py's note)
                trial[i] = delta[i] + alpha * step[i]
            psi_trial = _potential(L, c, trial, k, y)
            if psi_trial <= psi + 1e-4 * alpha * slope + roundoff:
                break
            alpha *= 0.5
            if alpha < 1e-12:
                return -1
        for i in range(W):
            delta[i] = trial[i]
        psi = psi_trial
        if size <= tolerance:
            return iteration
    return -1
