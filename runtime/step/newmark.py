"""Newmark-beta for M(t) u'' + C(t) u' + K(t) u = F(t), matrices evaluated at the new time.

With a0 = 1/(beta dt^2), a1 = gamma/(beta dt), a2 = 1/(beta dt), a3 = 1/(2 beta) - 1,
a4 = gamma/beta - 1, a5 = dt (gamma/(2 beta) - 1), one step from (u, v, a) at t_n solves

    (K + a0 M + a1 C) u_{n+1} = F + M (a0 u + a2 v + a3 a) + C (a1 u + a4 v + a5 a)

at t_{n+1}, then a_{n+1} = a0 (u_{n+1} - u) - a2 v - a3 a and
v_{n+1} = v + dt ((1 - gamma) a + gamma a_{n+1}). Average acceleration (beta = 1/4,
gamma = 1/2) is second order and unconditionally stable for a time-invariant linear system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Newmark:
    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    @property
    def order(self) -> int:
        """Global order of accuracy in dt: 2 for gamma = 1/2, otherwise 1."""
        return 2 if abs(self.gamma - 0.5) < 1e-12 else 1

    @property
    def coefficients(self) -> tuple[float, float, float, float, float, float]:
        b, g, dt = self.beta, self.gamma, self.dt
        return 1 / (b * dt**2), g / (b * dt), 1 / (b * dt), 1 / (2 * b) - 1, g / b - 1, dt * (g / (2 * b) - 1)

    def predictors(self, u: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The vectors that multiply M and C on the right-hand side: (a0 u + a2 v + a3 a, a1 u + a4 v + a5 a)."""
        a0, a1, a2, a3, a4, a5 = self.coefficients
        return a0 * u + a2 * v + a3 * a, a1 * u + a4 * v + a5 * a

    def update(self, u: np.ndarray, v: np.ndarray, a: np.ndarray, u_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration at t_{n+1} from the new displacement."""
        a0, _, a2, a3, _, _ = self.coefficients
        a_new = a0 * (u_new - u) - a2 * v - a3 * a
        return v + self.dt * ((1 - self.gamma) * a + self.gamma * a_new), a_new

    def step(self, u, v, a, M, C, K, F):
        """One dense step; returns (u, v, a) at t_{n+1}. M, C, K, F are those at t_{n+1}."""
        a0, a1 = self.coefficients[:2]
        mu, cu = self.predictors(u, v, a)
        u_new = np.linalg.solve(K + a0 * M + a1 * C, F + M @ mu + C @ cu)
        return (u_new, *self.update(u, v, a, u_new))
