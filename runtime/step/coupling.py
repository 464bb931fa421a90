"""The coupled vehicle-track equations (paper Eqs. 11-14) and their Newmark solution.

Unknowns u = [q; A; d]: every vehicle DOF of the train, the N modal coordinates of the track,
and per wheel the residual deflection d_w of the rail under it that the N modes leave out (the
static correction; zero without it). Wheel w at x_w = x_w0 + V t follows the rail by
displacement compatibility (Eq. 12, with the residual):

    z_w   = Phi_w^T A + d_w + r
    z_w'  = Phi_w^T A' + e V Phi_w'^T A + V r'
    z_w'' = Phi_w^T A'' + e (2 V Phi_w'^T A' + V^2 Phi_w''^T A) + V^2 r''

with Phi_w = Phi(x_w), primes on Phi and r for d/dx, and e = 1 for the full formulation (the
default; docs/validation.md sec. 4) or e = 0 for the paper's (Eqs. 13-14 keep only Phi^T A' and
Phi^T A''). The residual is the mode-acceleration (static) correction, d = R P, R_wv = R(x_w, x_v)
the static flexibility of the track less that of its modes (runtime/tracks): quasi-static, so it
carries neither inertia nor damping, and d is not a Newmark state (its rates are kept at zero).
What that neglects is the inertia and damping of the left-out modes, the wheel's included
(docs/static_correction.md). Substituted into the vehicle rows M q'' + C q' + K q = Kc z + Cc z'
and the modal rows A'' + 2 xi omega A' + omega^2 A = Phi P with the wheel force (Eq. 8)

    P = P_s + Kc^T q + Cc^T q' - k1 z - c1 z' - m_w z''

this gives, with Phi the (N, W) matrix of the Phi_w and k1, c1, m_w diagonal,

    M_AA = I + Phi m_w Phi^T
    C_AA = 2 xi omega + Phi c1 Phi^T + e 2V Phi m_w Phi'^T
    K_AA = omega^2 + Phi k1 Phi^T + e (V Phi c1 Phi'^T + V^2 Phi m_w Phi''^T),   K_Ad = Phi k1
    C_qA = -Cc Phi^T,  C_Aq = -Phi Cc^T
    K_qA = -Kc Phi^T - e V Cc Phi'^T,  K_Aq = -Phi Kc^T,  K_qd = -Kc
    F_q  = Kc r + V Cc r',   F_A = Phi P_0,   P_0 = P_s - k1 r - V c1 r' - V^2 m_w r''

and the residual rows d - R P = 0. The paper's formulation without the residual is symmetric.

With Hertz contact (runtime/step/contact.py) the wheels are degrees of freedom of their own and the unknowns
are u = [q; A; z; delta], delta the wheelsets' contact compressions (algebraic, like d). The vehicle
with its wheels, the track and the contact:

    M q'' + C q' + K q - Kc z - Cc z' = 0
    m_w z'' + c1 z' + k1 z - Kc^T q - Cc^T q' = P_s - P
    A'' + 2 xi omega A' + omega^2 A = Phi P
    delta = delta_s + z - Phi^T A - R P - r,   P = P(delta)

that is M u'' + C u' + K u = F - E P(delta) over [q; A; z], E = [0; -Phi; I], with
delta = delta_s + E^T u - R P - r. No derivative of Phi enters: the contact is a spring between the
wheel and the rail point under it, so both formulations are the same equations here.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from modelgen.errors import SimulationError
from runtime.step.contact import MAX_ITERATIONS, TOLERANCE
from runtime.step.newmark import Newmark
from runtime.train import Train


@dataclass(frozen=True)
class Kinematics:
    """Everything at the wheels at one time: positions, the mode shapes, the irregularity and the residual flexibility."""

    x: np.ndarray
    Phi: np.ndarray  # (N, W)
    dPhi: np.ndarray
    ddPhi: np.ndarray
    r: np.ndarray  # (W,)
    dr: np.ndarray
    ddr: np.ndarray
    R: np.ndarray  # (W, W) m/N


class Coupling:
    """The coupled system of one train on one modal track with one irregularity."""

    def __init__(self, train: Train, track, irregularity, formulation: str = "full", correction: bool = True,
                 contact=None, origin: float = 0.0):
        self.train, self.track, self.irregularity = train, track, irregularity
        self.origin = float(origin)  # m: the line position of the track's x = 0 (runtime/tracks/following.py)
        self.convective = {"paper": 0.0, "full": 1.0}[formulation]
        self.correction = bool(correction)
        self.contact = contact  # None: displacement compatibility; else a runtime.step.contact.Hertz
        self.nq, self.N, self.W = len(train.dofs), len(track.omega), len(train.wheels)
        if contact is not None:
            self.static_compression = contact.compression(train.static_load)

    @property
    def size(self) -> int:
        return self.nq + self.N + self.W * (1 if self.contact is None else 2)

    @property
    def dynamic(self) -> int:
        """The unknowns that are Newmark states; the rest (d, or delta with Hertz) are algebraic."""
        return self.nq + self.N + (0 if self.contact is None else self.W)

    def split(self, u):
        """(q, A, d) of a state vector; with Hertz (q, A, [z; delta])."""
        return u[: self.nq], u[self.nq:self.nq + self.N], u[self.nq + self.N:]

    def at(self, origin: float) -> "Coupling":
        """The same system with the track's x = 0 at line position ``origin`` (a following track's segment)."""
        moved = copy.copy(self)
        moved.origin = float(origin)
        return moved

    def kinematics(self, t: float) -> Kinematics:
        """At the wheels at time t; ``x`` the track coordinates (line position less the origin), the
        irregularity at the line positions."""
        line = self.train.positions(t)
        x = line - self.origin
        R = self.track.residual(x, x) if self.correction else np.zeros((self.W, self.W))
        return Kinematics(x, *self.track.shapes(x), *self.irregularity.profile(line), R)

    def wheels(self, k: Kinematics, u, v, a):
        """Wheel displacement, velocity, acceleration and force P (compression positive) from the state."""
        tr, V, e = self.train, self.train.speed, self.convective
        if self.contact is not None:
            z, delta = slice(self.nq + self.N, self.dynamic), slice(self.dynamic, self.size)
            return u[z], v[z], a[z], self.contact.force(u[delta])
        (q, A, d), (qd, Ad, _), (_, Add, _) = self.split(u), self.split(v), self.split(a)
        z = k.Phi.T @ A + d + k.r
        zd = k.Phi.T @ Ad + e * V * (k.dPhi.T @ A) + V * k.dr
        zdd = k.Phi.T @ Add + e * (2 * V * (k.dPhi.T @ Ad) + V**2 * (k.ddPhi.T @ A)) + V**2 * k.ddr
        P = (tr.static_load + tr.Kc.T @ q + tr.Cc.T @ qd - tr.wheel_stiffness * z - tr.wheel_damping * zd
             - tr.wheel_mass * zdd)
        return z, zd, zdd, P

    def dense(self, k: Kinematics):
        """The full matrices M, C, K and load F at one time (the naive baseline, and the reference).

        The wheel force is linear in the state, P = P_0 + (Pu) u + (Pv) v + (Pa) a; every row that
        P enters is built from those three (W, size) blocks. The columns of d hold stiffness only."""
        tr, V, e = self.train, self.train.speed, self.convective
        nq, N, W = self.nq, self.N, self.W
        Phi, dPhi, ddPhi = k.Phi, k.dPhi, k.ddPhi
        m, c1, k1 = tr.wheel_mass, tr.wheel_damping, tr.wheel_stiffness
        A, d = slice(nq, nq + N), slice(nq + N, nq + N + W)
        Pu, Pv, Pa = (np.zeros((W, self.size)) for _ in range(3))
        Pu[:, :nq], Pv[:, :nq] = tr.Kc.T, tr.Cc.T
        Pu[:, A] = -(k1[:, None] * Phi.T) - e * (V * c1[:, None] * dPhi.T + V**2 * m[:, None] * ddPhi.T)
        Pv[:, A] = -(c1[:, None] * Phi.T) - e * 2 * V * m[:, None] * dPhi.T
        Pa[:, A] = -(m[:, None] * Phi.T)
        Pu[:, d] = -np.diag(k1)
        P0 = tr.static_load - k1 * k.r - V * c1 * k.dr - V**2 * m * k.ddr
        M, C, K = (np.zeros((self.size, self.size)) for _ in range(3))
        M[:nq, :nq], C[:nq, :nq], K[:nq, :nq] = tr.M, tr.C, tr.K
        C[:nq, A] = -tr.Cc @ Phi.T
        K[:nq, A], K[:nq, d] = -tr.Kc @ Phi.T - e * V * tr.Cc @ dPhi.T, -tr.Kc
        M[A, A], C[A, A], K[A, A] = np.eye(N), np.diag(2 * self.track.damping_ratio * self.track.omega), \
            np.diag(self.track.omega**2)
        K[d, d] = np.eye(W)  # d - R P = 0
        for rows, B in ((A, Phi), (d, k.R)):
            M[rows] -= B @ Pa
            C[rows] -= B @ Pv
            K[rows] -= B @ Pu
        F = np.concatenate([tr.Kc @ k.r + V * tr.Cc @ k.dr, Phi @ P0, k.R @ P0])
        return M, C, K, F

    def hertz_dense(self, k: Kinematics):
        """Hertz contact: M, C, K, F over [q; A; z] without the contact force, and E (see the module
        docstring): M u'' + C u' + K u = F - E P, delta = delta_s + E^T u - R P - r."""
        tr, nq, N, W = self.train, self.nq, self.N, self.W
        n = nq + N + W
        A, z = slice(nq, nq + N), slice(nq + N, n)
        M, C, K = (np.zeros((n, n)) for _ in range(3))
        M[:nq, :nq], C[:nq, :nq], K[:nq, :nq] = tr.M, tr.C, tr.K
        C[:nq, z], C[z, :nq], K[:nq, z], K[z, :nq] = -tr.Cc, -tr.Cc.T, -tr.Kc, -tr.Kc.T
        M[z, z], C[z, z], K[z, z] = np.diag(tr.wheel_mass), np.diag(tr.wheel_damping), np.diag(tr.wheel_stiffness)
        M[A, A], C[A, A], K[A, A] = np.eye(N), np.diag(2 * self.track.damping_ratio * self.track.omega), \
            np.diag(self.track.omega**2)
        F = np.zeros(n)
        F[z] = tr.static_load
        E = np.zeros((n, W))
        E[A], E[z] = -k.Phi, np.eye(W)
        return M, C, K, F, E

    def hertz_solve(self, S, rhs, k: Kinematics, u, delta, step: int | None = None):
        """The nonlinear system S u + E P(delta) = rhs, delta = delta_s + E^T u - R P(delta) - r, by Newton's
        method on [u; delta] from the guess (u, delta), all of it assembled (the reference the structured
        steps are checked against). A step that would more than halve a compression is shortened, so
        that a contact opens only once its compression has fallen below 1e-6 delta_s: for the static
        start (``step`` None), where a vehicle whose wheels all opened would have no support. Returns
        (u, delta)."""
        E, W, n = self.hertz_dense(k)[4], self.W, S.shape[0]
        h = self.contact
        tolerance = contact_tolerance(self)
        for _ in range(4 * MAX_ITERATIONS):
            P, D = h.force(delta), h.stiffness(delta)
            residual = np.concatenate([S @ u + E @ P - rhs, delta - self.static_compression - E.T @ u + k.R @ P + k.r])
            J = np.block([[S, E * D], [-E.T, np.eye(W) + k.R * D]])
            try:
                change = np.linalg.solve(J, -residual)
            except np.linalg.LinAlgError:  # a singular or non-finite Jacobian: Newton's method has failed
                break
            closing = (delta > 1e-6 * self.static_compression) & (change[n:] < -0.5 * delta)
            alpha = min(1.0, *(0.5 * delta[closing] / -change[n:][closing])) if closing.any() else 1.0
            u, delta = u + alpha * change[:n], delta + alpha * change[n:]
            if alpha == 1.0 and np.max(np.abs(change[n:])) <= tolerance:
                return u, delta
        where = "at the start (initial = \"static\"); try initial = \"rest\"" if step is None else \
            f"at step {step}; reduce dt"
        raise SimulationError(f"the Hertz contact did not converge {where}")

    def initial_state(self, kind: str = "static"):
        """(u, v, a) at t = 0.

        ``"static"``: at rest in the static equilibrium of the coupled system, K(0) u = F(0), so the
        wheels stand on the deflected track and the irregularity, and a = 0. ``"rest"``: the vehicles in
        static equilibrium on rigid smooth rail and the track undeformed (q = A = 0), the loads applied as
        a step; the accelerations (and the massless residual deflection d, with d'' = 0) from the equations
        at t = 0."""
        if self.contact is not None:
            return self.hertz_start(kind)[:3]
        M, _, K, F = self.dense(self.kinematics(0.0))
        zero = np.zeros(self.size)
        if not np.all(np.isfinite(F)):
            return zero, zero.copy(), np.full_like(F, np.nan)
        if kind == "static":
            return np.linalg.solve(K, F), zero.copy(), zero.copy()
        qA, d = slice(0, self.nq + self.N), slice(self.nq + self.N, self.size)
        x = np.linalg.solve(np.hstack([M[:, qA], K[:, d]]), F)
        u, a = zero.copy(), zero.copy()
        a[qA], u[d] = x[qA], x[d]
        return u, zero.copy(), a


    def hertz_start(self, kind: str):
        """Hertz contact, as initial_state, and which start it is: (u, v, a, "kinematic" | "static" | "rest").
        ``"static"`` is the equilibrium at rest of the vehicles and the track
        with the wheels moving with the rail point under them, z' = V (Phi'^T A + r'), z'' = V^2 (Phi''^T A + r'')
        (as compatibility makes them): K u + C_z z' + M_z z'' + E P = F, so that the start matches the
        compatibility model's as the contact stiffens. Where that would hold a wheel to the rail in tension
        (rough track at speed), the plain static equilibrium K u + E P = F instead, the wheels moving with
        the rail point and their accelerations from the equations of motion. ``"rest"``
        keeps q = A = z = 0 (the vehicles on rigid smooth rail, the track undeformed) and applies the contact
        forces P(delta), delta = delta_s - R P - r, as a step."""
        k = self.kinematics(0.0)
        M, C, K, F, E = self.hertz_dense(k)
        n = self.dynamic
        zero = np.zeros(self.size)
        if not np.all(np.isfinite(k.r)):
            return zero, zero.copy(), np.full(self.size, np.nan), kind
        if kind == "static":
            nq, N, V = self.nq, self.N, self.train.speed
            A, z = slice(nq, nq + N), slice(nq + N, n)
            B_v, B_a = np.zeros((self.W, n)), np.zeros((self.W, n))  # z' = B_v u + V r', z'' = B_a u + V^2 r''
            B_v[:, A], B_a[:, A] = V * k.dPhi.T, V**2 * k.ddPhi.T
            v, a = zero.copy(), zero.copy()
            try:
                x, delta = self.hertz_solve(K + C[:, z] @ B_v + M[:, z] @ B_a,
                                            F - C[:, z] @ (V * k.dr) - M[:, z] @ (V**2 * k.ddr), k, np.zeros(n),
                                            self.static_compression.copy())
                moving = bool(np.all(delta > 0))
            except SimulationError:
                moving = False
            if moving:
                v[z], a[z] = B_v @ x + V * k.dr, B_a @ x + V**2 * k.ddr
                return np.concatenate([x, delta]), v, a, "kinematic"
            # a wheel would need a pull from the rail to follow it: the plain static equilibrium
            x, delta = self.hertz_solve(K, F, k, np.zeros(n), self.static_compression.copy())
            v[z] = B_v @ x + V * k.dr
            a[:n] = np.linalg.solve(M, F - K @ x - C @ v[:n] - E @ self.contact.force(delta))
            return np.concatenate([x, delta]), v, a, "static"
        h, delta = self.contact, self.static_compression.copy()
        for _ in range(MAX_ITERATIONS):  # delta + R P(delta) = delta_s - r
            change = np.linalg.solve(np.eye(self.W) + k.R * h.stiffness(delta),
                                     self.static_compression - k.r - delta - k.R @ h.force(delta))
            delta += change
            if np.max(np.abs(change)) <= contact_tolerance(self):
                break
        else:
            raise SimulationError("the Hertz contact did not converge at the start (initial = \"rest\"); check the "
                                  "irregularity and the hertz_constant")
        a = zero.copy()
        a[:n] = np.linalg.solve(M, F - E @ self.contact.force(delta))
        return np.concatenate([np.zeros(n), delta]), zero.copy(), a, "rest"


def contact_tolerance(coupling) -> float:
    """m: the Newton iterations of the contact stop when delta changes by less than this."""
    return TOLERANCE * float(np.max(coupling.static_compression))


class Stepper:
    """Steps one at a time through ``step``; ``advance`` runs a chunk of steps and keeps every N-th."""

    def at(self, origin: float) -> "Stepper":
        """The same stepper, its track's x = 0 at line position ``origin`` (the factors are shared)."""
        moved = copy.copy(self)
        moved.coupling = self.coupling.at(origin)
        return moved

    def advance(self, i0: int, steps: int, u, v, a, every: int, rates: bool = False):
        """Steps i0+1 .. i0+steps. Returns (u, v, a, records, failed): the rows of u, the vehicle
        accelerations (with ``rates`` the modal accelerations after them, and the modal velocities as "vel"),
        the wheel loads and wheel displacements at the steps i % every == 0, and the index in the chunk of the
        first step whose state is not finite (-1: none)."""
        c = self.coupling
        width = c.nq + c.N * rates
        rows = {"u": [], "acc": [], "vel": [], "P": [], "z": []}
        if c.contact is not None:
            rows["delta"] = []
        failed = -1
        for j, i in enumerate(range(i0 + 1, i0 + steps + 1)):
            u, v, a, k = self.step(i * self.newmark.dt, u, v, a)
            if not np.all(np.isfinite(u)):
                failed = j
                break
            if i % every == 0:
                z, _, _, P = c.wheels(k, u, v, a)
                rows["u"].append(u)
                rows["acc"].append(a[:width])
                rows["vel"].append(v[c.nq:c.nq + c.N * rates])
                rows["P"].append(P)
                rows["z"].append(z)
                if c.contact is not None:
                    rows["delta"].append(u[c.dynamic:])
        sizes = {"u": c.size, "acc": width, "vel": c.N * rates, "P": c.W, "z": c.W, "delta": c.W}
        count = len(rows["u"])
        return u, v, a, {key: np.array(r, dtype=float).reshape(count, sizes[key]) for key, r in rows.items()}, failed


class DenseStepper(Stepper):
    """The naive scheme: assemble and solve the whole system every step."""

    def __init__(self, coupling: Coupling, newmark: Newmark):
        self.coupling, self.newmark = coupling, newmark

    def step(self, t_new: float, u, v, a):
        c = self.coupling
        k = c.kinematics(t_new)
        if c.contact is not None:
            M, C, K, F, _ = c.hertz_dense(k)
            n, (a0, a1) = c.dynamic, self.newmark.coefficients[:2]
            mu, cu = self.newmark.predictors(u[:n], v[:n], a[:n])
            x, delta = c.hertz_solve(K + a0 * M + a1 * C, F + M @ mu + C @ cu, k, u[:n], u[n:],
                                     step=int(round(t_new / self.newmark.dt)))
            u_new = np.concatenate([x, delta])
            v_new, a_new = self.newmark.update(u, v, a, u_new)
        else:
            u_new, v_new, a_new = self.newmark.step(u, v, a, *c.dense(k))
        v_new[c.dynamic:], a_new[c.dynamic:] = 0.0, 0.0  # d and delta are algebraic
        return u_new, v_new, a_new, k


class StructuredStepper(Stepper):
    """The same step, using the structure of Eq. (14).

    The effective matrix S = K + a0 M + a1 C has a constant vehicle block S_qq (factored once),
    a diagonal modal part Lambda = omega^2 + a0 + a1 2 xi omega, and wheel terms of rank <= W.
    With the Newmark predictors (mu, cu) of each part, q = y + Z Phi^T A + e V Zc Phi'^T A + Zk d,
    y = S_qq^-1 f_q, Z = S_qq^-1 Gq, Zc = S_qq^-1 Cc, Zk = S_qq^-1 Kc, Gq = Kc + a1 Cc, and the
    wheel force is

        P = P_k - Y A - Xd d,   X = s - H,  s = k1 + a0 m_w + a1 c1,  H = Gq^T Z,  H2 = Gq^T Zc
        Y = X Phi^T + e [(V c1 + 2 V a1 m_w - V H2) Phi'^T + V^2 m_w Phi''^T],   Xd = k1 - Gq^T Zk

    (P_k holds the loads and the predictors; d, quasi-static, enters through the springs only). With
    Lambda A = b = mu_A + D cu_A + Phi P and d = R P, the unknown z = P_k - P solves the W x W system

        (I + Y Lambda^-1 Phi + Xd R) z = Y Lambda^-1 b_k + Xd R P_k,   b_k = mu_A + D cu_A + Phi P_k

    (Woodbury), and A = Lambda^-1 (b_k - Phi z). In the paper's formulation without the correction,
    Y = X Phi^T and it is X (X^-1 + Phi^T Lambda^-1 Phi) z = X Phi^T Lambda^-1 b_k, symmetric positive definite.
    """

    def __init__(self, coupling: Coupling, newmark: Newmark):
        self.coupling, self.newmark = coupling, newmark
        tr, track = coupling.train, coupling.track
        a0, a1 = newmark.coefficients[:2]
        self.factor = scipy.linalg.cho_factor(tr.K + a0 * tr.M + a1 * tr.C)
        self.Gq = tr.Kc + a1 * tr.Cc
        self.Z, self.Zc, self.Zk = (scipy.linalg.cho_solve(self.factor, B) for B in (self.Gq, tr.Cc, tr.Kc))
        self.H = self.Gq.T @ self.Z
        self.H2 = self.Gq.T @ self.Zc
        self.s = tr.wheel_stiffness + a0 * tr.wheel_mass + a1 * tr.wheel_damping
        self.X = np.diag(self.s) - self.H
        self.Xd = np.diag(tr.wheel_stiffness) - self.Gq.T @ self.Zk
        self.D = 2 * track.damping_ratio * track.omega
        self.Lam = track.omega**2 + a0 + a1 * self.D
        if coupling.contact is not None:  # the wheels' flexibility in the step (X of massless wheels is singular)
            self.Xinv = np.linalg.inv(self.X)

    def step(self, t_new: float, u, v, a):
        if self.coupling.contact is not None:
            return self._hertz_step(t_new, u, v, a)
        c, tr, nm = self.coupling, self.coupling.train, self.newmark
        V, e = tr.speed, c.convective
        a1 = nm.coefficients[1]
        m, c1, k1 = tr.wheel_mass, tr.wheel_damping, tr.wheel_stiffness
        k = c.kinematics(t_new)
        Phi, dPhi = k.Phi, k.dPhi
        mu, cu = nm.predictors(u, v, a)
        (mu_q, mu_A, _), (cu_q, cu_A, _) = c.split(mu), c.split(cu)
        Phi_cu = Phi.T @ cu_A
        f_q = tr.Kc @ k.r + V * tr.Cc @ k.dr + tr.M @ mu_q + tr.C @ cu_q - tr.Cc @ Phi_cu
        y = scipy.linalg.cho_solve(self.factor, f_q, check_finite=False)
        P_k = (tr.static_load - k1 * k.r - V * c1 * k.dr - V**2 * m * k.ddr + m * (Phi.T @ mu_A) + c1 * Phi_cu
               + e * 2 * V * m * (dPhi.T @ cu_A) - tr.Cc.T @ cu_q + self.Gq.T @ y)
        b = mu_A + self.D * cu_A + Phi @ P_k
        Y = self.X @ Phi.T
        if e:
            Y += (np.diag(V * c1 + 2 * V * a1 * m) - V * self.H2) @ dPhi.T + (V**2 * m)[:, None] * k.ddPhi.T
        L_b, L_Phi = b / self.Lam, Phi / self.Lam[:, None]
        XR = self.Xd @ k.R
        z = np.linalg.solve(np.eye(c.W) + Y @ L_Phi + XR, Y @ L_b + XR @ P_k)
        A = L_b - L_Phi @ z
        d = k.R @ (P_k - z)
        q = y + self.Z @ (Phi.T @ A) + (e * V) * (self.Zc @ (dPhi.T @ A)) + self.Zk @ d
        u_new = np.concatenate([q, A, d])
        v_new, a_new = nm.update(u, v, a, u_new)
        v_new[c.nq + c.N:], a_new[c.nq + c.N:] = 0.0, 0.0  # d is algebraic
        return u_new, v_new, a_new, k

    def _hertz_step(self, t_new: float, u, v, a):
        """The step with Hertz contact. The vehicle rows give q = y + Z z and, by the Schur complement X on
        the wheels, z = z_k - X^-1 P; the modes A = Lambda^-1 (b + Phi P). So the compressions solve the W x W
        nonlinear system (runtime.step.contact.solve_compression)

            delta + T P(delta) = c,   T = X^-1 + Phi^T Lambda^-1 Phi + R,   c = delta_s + z_k - Phi^T Lambda^-1 b - r

        with y = S_qq^-1 (M mu_q + C cu_q - Cc cu_z), z_k = X^-1 (m mu_z + c1 cu_z - Cc^T cu_q + P_s + Gq^T y)
        and b = mu_A + D cu_A."""
        from runtime.step.contact import solve_compression

        c, tr, nm = self.coupling, self.coupling.train, self.newmark
        nq, N, n = c.nq, c.N, c.dynamic
        k = c.kinematics(t_new)
        mu, cu = nm.predictors(u[:n], v[:n], a[:n])
        (mu_q, mu_A, mu_z), (cu_q, cu_A, cu_z) = (np.split(x, [nq, nq + N]) for x in (mu, cu))
        y = scipy.linalg.cho_solve(self.factor, tr.M @ mu_q + tr.C @ cu_q - tr.Cc @ cu_z, check_finite=False)
        z_k = self.Xinv @ (tr.wheel_mass * mu_z + tr.wheel_damping * cu_z - tr.Cc.T @ cu_q + tr.static_load
                           + self.Gq.T @ y)
        L_b, L_Phi = (mu_A + self.D * cu_A) / self.Lam, k.Phi / self.Lam[:, None]
        delta = u[n:].copy()
        if solve_compression(self.Xinv + k.Phi.T @ L_Phi + k.R, c.static_compression + z_k - k.Phi.T @ L_b - k.r,
                             c.contact.constant, delta, contact_tolerance(c), MAX_ITERATIONS) < 0:
            raise SimulationError(f"the Hertz contact did not converge at step {round(t_new / nm.dt)} "
                                  f"(t = {t_new:.6g} s); reduce dt")
        P = c.contact.force(delta)
        z = z_k - self.Xinv @ P
        u_new = np.concatenate([y + self.Z @ z, L_b + L_Phi @ P, z, delta])
        v_new, a_new = nm.update(u, v, a, u_new)
        v_new[n:], a_new[n:] = 0.0, 0.0  # delta is algebraic
        return u_new, v_new, a_new, k
