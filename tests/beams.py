"""Beams for the tests: closed forms of docs/validation.md, and a constant moving force through the product code.

:func:`moving_force` is a degenerate train: one wheel with no mass and no suspension, carrying its
static load, on a dummy vehicle DOF that nothing couples to. The product code path (Coupling,
StructuredStepper, Newmark, the track with its static correction) then solves the track under a
moving load, starting at rest (the load applied as a step, as in the closed forms)."""

import numpy as np

from runtime.step.coupling import Coupling, StructuredStepper
from runtime.step.newmark import Newmark
from runtime.train import Train


class Smooth:
    def profile(self, x):
        zero = np.zeros_like(np.asarray(x, dtype=float))
        return zero, zero, zero


def moving_force(track, force, speed, x0, dt, steps, probes):
    one, none = np.eye(1), np.zeros((1, 1))
    train = Train(names=("force",), modules=(), parameters=(), speed=speed, dofs=("0:dummy",), wheels=("0:load",),
                  carbodies=("0:dummy",), carbody_dof=np.array([0]), carbody_pitch_dof=np.array([0]),
                  carbody_vehicle=np.array([0]), carbody_offset=np.array([0.0]), M=one, C=none, K=one, Kc=none, Cc=none,
                  x0=np.array([x0]), wheel_mass=np.zeros(1), wheel_stiffness=np.zeros(1), wheel_damping=np.zeros(1),
                  static_load=np.array([force]))
    coupling = Coupling(train, track, Smooth())
    stepper = StructuredStepper(coupling, Newmark(dt))
    probes = np.asarray(probes, dtype=float)
    shapes = track.shapes(probes)[0]

    def rail(t, u):  # the modes and the static correction R(x_p, x_w) P at the probes
        return shapes.T @ u[1:1 + coupling.N] + track.residual(probes, train.positions(t))[:, 0] * force

    u, v, a = coupling.initial_state("rest")
    history = [rail(0.0, u)]
    for i in range(1, steps + 1):
        u, v, a, _ = stepper.step(i * dt, u, v, a)
        history.append(rail(i * dt, u))
    return np.arange(steps + 1) * dt, np.array(history)


def winkler_green(s, k, EI):
    """Static deflection of an infinite beam on a Winkler foundation at distance s from a unit load
    (Hetenyi 1946; docs/validation.md sec. 3): (beta / 2k) e^(-beta|s|) (cos beta s + sin beta|s|)."""
    beta = (k / (4 * EI)) ** 0.25
    s = np.asarray(s, dtype=float)
    return beta / (2 * k) * np.exp(-beta * np.abs(s)) * (np.cos(beta * s) + np.sin(beta * np.abs(s)))


def pinned_flexibility(x, xi, L, k, EI):
    """(len(x), len(xi)) static flexibility of a simply supported beam on a Winkler foundation, by images
    of the infinite beam: G(x, xi) = sum_j g(x - xi - 2jL) - g(x + xi - 2jL) (odd and 2L-periodic, so
    w = w'' = 0 at both ends); terms with |j| > 1 are below e^(-2 beta L)."""
    x, xi = np.asarray(x, dtype=float)[:, None], np.asarray(xi, dtype=float)[None, :]
    return sum(winkler_green(x - xi - 2 * j * L, k, EI) - winkler_green(x + xi - 2 * j * L, k, EI) for j in (-1, 0, 1))


def winkler_peak(P, k, EI, m, speed):
    """docs/validation.md sec. 3: load-point deflection of an infinite beam, steady state, undamped."""
    beta = (k / (4 * EI)) ** 0.25
    alpha = speed / (4 * k * EI / m**2) ** 0.25
    return P * beta / (2 * k * np.sqrt(1 - alpha**2))
