"""The modal-track interface (runtime/tracks/__init__.py) of a track whose rail is a row of Euler-Bernoulli
beam elements: the FE section (runtime/tracks/fe) and the ballasted track (runtime/tracks/ballasted.py).

A mode at the rail is the cubic Hermite interpolation of its nodal deflections w and slopes theta, so its
x-derivatives are those of the cubics, and the static flexibility the modes leave out (the residual of the
mode-acceleration correction) is R = G - sum_n Phi_n Phi_n / omega_n^2 on the rail DOFs, read at two points
by their Hermite functions. A class using this provides ``rail_x`` (the nodes, m), ``rail_modes`` ((N, nodes)
w and theta), ``rail_residual`` ((2 nodes, 2 nodes)), ``omega`` and ``length``; the compiled step evaluates
the same interpolation (runtime/step/compiled.py, ``HERMITE``).
"""

from __future__ import annotations

import numpy as np


def hermite(nodes, x):
    """Element index and Hermite cubics N (4, P) with d/dx and d2/dx2 at x; zero outside the nodes.

    On an element of length l, s = (x - x_i) / l, DOFs (w_i, theta_i, w_j, theta_j):
    N = (1 - 3s^2 + 2s^3, l (s - 2s^2 + s^3), 3s^2 - 2s^3, l (s^3 - s^2)).
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    idx = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, len(nodes) - 2)
    le = nodes[idx + 1] - nodes[idx]
    s = (x - nodes[idx]) / le
    inside = (x >= nodes[0]) & (x <= nodes[-1])
    n = np.array([1 - 3 * s**2 + 2 * s**3, le * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3, le * (s**3 - s**2)])
    dn = np.array([(6 * s**2 - 6 * s) / le, 1 - 4 * s + 3 * s**2, (6 * s - 6 * s**2) / le, 3 * s**2 - 2 * s])
    d2n = np.array([(12 * s - 6) / le**2, (6 * s - 4) / le, (6 - 12 * s) / le**2, (6 * s - 2) / le])
    return idx, n * inside, dn * inside, d2n * inside


class HermiteRail:
    def shapes(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phi, dPhi/dx, d2Phi/dx2 of the rail at x (m), each (N, len(x)), zero outside the section."""
        idx, n, dn, d2n = hermite(self.rail_x, x)
        w, t = self.rail_modes

        def at(b):  # b: (4, P) shape-function values
            return w[:, idx] * b[0] + t[:, idx] * b[1] + w[:, idx + 1] * b[2] + t[:, idx + 1] * b[3]
        return at(n), at(dn), at(d2n)

    def residual(self, x, xi) -> np.ndarray:
        """(len(x), len(xi)) m/N: rail deflection at x per unit load at xi not carried by the modes, both sides by
        the rail's Hermite functions (zero off the section): each point touches the four rail DOFs of its element."""
        (ix, nx, _, _), (iq, nq, _, _) = (hermite(self.rail_x, p) for p in (x, xi))
        dofs = lambda idx: 2 * idx[:, None] + np.arange(4)  # noqa: E731
        rows = np.einsum("ap,pac->pc", nx, self.rail_residual[dofs(ix)])  # (len(x), 2 nodes)
        return np.einsum("pqb,bq->pq", rows[:, dofs(iq)], nq)

    @property
    def shortest_wavelength(self) -> float:
        """m: two rail elements, the shortest wavelength the rail's mesh carries."""
        return 2 * float(np.diff(self.rail_x).min())

    @property
    def rail_nodes(self) -> np.ndarray:
        """Beam nodes of the rail (m); the shapes are cubic Hermite between them (for compiled stepping)."""
        return self.rail_x

    @property
    def rail_values(self) -> np.ndarray:
        """(nodes, N) rail deflection of each mode at the nodes."""
        return self.rail_modes[0].T

    @property
    def rail_slopes(self) -> np.ndarray:
        """(nodes, N) rail slope of each mode at the nodes."""
        return self.rail_modes[1].T
