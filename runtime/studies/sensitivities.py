"""Sensitivities of a scenario's outputs to its parameters: the derivative of the discrete Newmark
solution, exact to rounding, by the tangent or the adjoint of the compiled step (runtime/step/tangent.py).

Outputs. Each is a norm over the recorded steps inside the window (runtime/outputs/window.py), i.e. over
the time samples t_r = r * every * dt of the Dataset of :func:`runtime.simulate` that count for that
entry (R_y of them, the mask held at its nominal value): the rms (p = 2) or, as a smooth stand-in for
the peak that a limit is written on, the p-norm of the positive part (p = P_NORM = 8):

    J = ((1/R_y) sum_r phi(y(t_r)))^(1/p),   phi(y) = y^2 (rms) or max(y, 0)^p (p-norm),
    dJ/dp = J^(1-p) (1/R_y) sum_r (phi'(y)/p) dy(t_r)/dp,   elasticity = (p/J) dJ/dp

    carbody_acceleration_rms     y = the bounce acceleration of a car body (m/s^2), one J per car body
    wheel_unloading_rate_rms     y = (P_static - P) / P_static (1), one per wheel
    rail_deflection_rms          y = the rail deflection at a probe (m), one per [output] probe
    wheel_unloading_rate_pnorm   the p-norm of the unloading rate, one per wheel
    rail_deflection_pnorm        the p-norm of the rail deflection, one per probe

The p-norm lies below the peak of the positive part and tends to it as p grows (a signal at its peak for
R_peak of the R_y samples and below it elsewhere gives at least (R_peak/R_y)^(1/p) of the peak); it follows
the few largest samples, as the peak does, while staying differentiable. J is smooth wherever it is not zero
(where it is, y <= 0 at every sample and dJ is undefined: reported as None).

Parameters p. ``"<vehicle name>.<PARAMETER>"`` (every car of that type), ``"train.speed_kmh"``,
and ``"track.<key>"``: for the beam every numeric key (length, bending_stiffness,
mass_per_length, foundation_stiffness, damping_ratio; ``modes`` is a whole number, not
differentiable); for the FE track the modal damping (``damping_ratio``, or ``rayleigh[0]`` and
``rayleigh[1]``) exactly, and the material keys in :data:`FE_FINITE_DIFFERENCE` by central finite
differences of runtime.simulate (a warning says so); for the ballasted track its added ``damping_ratio``
exactly and every other number (rail, pads, sleepers, ballast, subgrade, zones; the spacing places the
sleepers and is not varied) by central finite differences likewise. With Hertz contact, ``contact.hertz_constant``
(or ``contact.wheel_radius`` when G comes from it). The number of steps is held at the nominal
scenario's (it matters for speed when [solver] duration is not given), and so are the window and the
grid of the beam's residual table.

The derivative data (:func:`directions`): the vehicle matrices' derivatives from the generated CasADi
modules (evaluated once per run), the track's by a complex step of its own formulas (the beam's
frequencies and residual table), the shapes' by their analytic dependence on x, the length and the
mass (runtime/step/tangent.py). The start is differentiated as it is solved: the static start by the
same pseudo-loads and the coupled static matrix, the start at rest likewise. ``forward`` carries one
tangent per parameter along the primal run; ``reverse`` stores a checkpoint every CHUNK steps, and
runs the adjoint of each output entry back through each segment recomputed from its checkpoint (memory
of a segment, not of the run). ``mode="auto"`` takes the one with fewer directions.
"""

from __future__ import annotations

import copy
import functools
import math
import re
import warnings
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from modelgen import progress
from modelgen.errors import Collector, InputError, Problem, SimulationError
from runtime import scenario as scenario_module
from runtime.step import tangent
from runtime.step.compiling import first_call
from runtime.step.tangent import P_NORM  # the p-norms' exponent, where the sweeps take their sums
from runtime.tracks.following import carry

OUTPUTS = {  # output: the entries it has one J for
    "carbody_acceleration_rms": "carbody",
    "wheel_unloading_rate_rms": "wheel",
    "rail_deflection_rms": "probe",
    "wheel_unloading_rate_pnorm": "wheel",
    "rail_deflection_pnorm": "probe",
}
UNITS = {"carbody_acceleration_rms": "m/s^2", "wheel_unloading_rate_rms": "1", "rail_deflection_rms": "m",
         "wheel_unloading_rate_pnorm": "1", "rail_deflection_pnorm": "m"}
SIGNALS = {name: name.rsplit("_", 1)[0] for name in OUTPUTS}  # the Dataset variable of each output
BEAM_KEYS = ("length", "bending_stiffness", "mass_per_length", "foundation_stiffness", "damping_ratio")
FE_FINITE_DIFFERENCE = {"": ("width",), "rail": ("bending_stiffness", "mass_per_length"),
                        "pads": ("stiffness", "damping"), "sleepers": ("mass",),
                        "layers[i]": ("youngs_modulus", "poisson_ratio", "density"),
                        "zones[i]": ("youngs_modulus", "poisson_ratio", "density")}  # FE keys by finite differences
FD_STEP = 1e-4  # relative step of the central finite differences
CHUNK = 2000  # steps per call of a sweep kernel, and between the checkpoints of the reverse sweep
KEPT_BYTES = 256 * 2**20  # the solved unknowns the reverse sweep keeps from its primal pass (not recomputed)
STEP = 1e-30  # relative complex step (exact to rounding for analytic functions)
EXTRA_PRIMAL = 2  # the reverse sweep's extra work (its primal pass, the operator formed again going back), in
# directions: reverse when it has fewer directions


@dataclass(frozen=True)
class Parameter:
    name: str
    value: float  # nominal
    kind: str  # "vehicle" | "speed" | "track" | "contact" (exact) | "fd" (central finite differences)


def sensitivity(scenario, wrt, of, *, mode: str = "auto", progress: bool = False) -> dict:
    """``{"value": {OUTPUT: [...]}, "gradient": {OUTPUT: {NAME: [...]}}, "elasticity": {...}}``.

    ``scenario`` is a path, TOML text, a dict or a Scenario; ``wrt`` parameter names, ``of`` output
    names (module docstring); ``mode`` "auto", "forward" or "reverse". Raises InputError for bad names.
    """
    sc = scenario_module.load(scenario)
    params, outputs = resolve(sc, list(wrt), list(of), mode)
    exact = [p for p in params if p.kind != "fd"]
    sweeps = Sweeps(sc, exact, outputs, progress)
    if mode == "auto":
        mode = "forward" if len(exact) <= len(sweeps.entries) + EXTRA_PRIMAL else "reverse"
    mode = "forward" if mode == "forward" or not exact else "reverse"
    kernels = {"forward": ("at_time", "forward"), "reverse": ("at_time", "primal", "adjoint")}[mode]
    with first_call(tuple(getattr(tangent, k + ("_hertz" if sweeps.hertz else "")) for k in kernels),
                    f"the {mode} sensitivity sweep" + (" with Hertz contact" if sweeps.hertz else "")):
        value, grad = sweeps.forward() if mode == "forward" else sweeps.reverse()
    gradient = dict(zip([p.name for p in exact], grad.T))
    for p in params:
        if p.kind == "fd":
            gradient[p.name] = _finite_difference(sc, p, outputs)
    sizes = entry_counts(sc)
    result = {"value": {}, "gradient": {}, "elasticity": {}}
    empty = _empty(sc, outputs, sweeps.window)
    if empty:  # never a bare null: which entry, which window, the fix
        result["notes"] = empty
        for output, entries in empty.items():
            for entry, reason in entries.items():
                warnings.warn(f"{sc.source}: {output} of {entry}: {reason}", stacklevel=2)
    start = 0
    for name in outputs:
        rows = slice(start, start + sizes[OUTPUTS[name]])
        start = rows.stop
        J = value[rows]
        result["value"][name] = _listed(J)
        result["gradient"][name] = {p.name: _listed(gradient[p.name][rows]) for p in params}
        with np.errstate(divide="ignore", invalid="ignore"):  # undefined where J = 0
            result["elasticity"][name] = {p.name: _listed(gradient[p.name][rows] * p.value / J) for p in params}
    return result


def entry_counts(sc) -> dict:
    """The entries of each kind of output (OUTPUTS' values): car bodies, wheels, probes."""
    return {"carbody": len(sc.train.carbodies), "wheel": len(sc.train.wheels), "probe": len(sc.probes)}


def _empty(sc, outputs: list[str], window: np.ndarray) -> dict:
    """{output: {entry: why it has no value, and the fix}} for the entries with no sample inside the window."""
    names = {"carbody": list(sc.train.carbodies), "wheel": list(sc.train.wheels),
             "probe": [f"probe {x:g} m" for x in sc.probes]}
    counted = window.sum(axis=0)
    nb = len(sc.train.carbodies)
    first = {"carbody": 0, "wheel": nb, "probe": nb + len(sc.train.wheels)}
    out = {}
    for output in outputs:
        kind = OUTPUTS[output]
        what = {"carbody": "has never all the wheels of its vehicle", "wheel": "is never", "probe": "has no wheel"}[kind]
        for i, entry in enumerate(names[kind]):
            if counted[first[kind] + i] == 0:
                out.setdefault(output, {})[entry] = (
                    f"{entry} {what} inside the window {sc.window.label}: no sample counts, so it has no value and no "
                    "gradient; give [output] window, a longer [solver] duration or (on a section) a longer section")
    return out


def _listed(values) -> list:
    """Floats, None where undefined (an output that is zero throughout)."""
    return [float(v) if math.isfinite(v) else None for v in values]


def _value(sums, R, p):
    """J = (sums / R)^(1/p) per entry (module docstring); NaN where nothing counts (R = 0)."""
    return np.divide(sums, R, out=np.full_like(sums, np.nan), where=R > 0) ** (1.0 / p)


def _norm(sums, slopes, R, p):
    """J and dJ/dp = J^(1-p) slopes / R, per entry; dJ/dp NaN where J = 0 or nothing counts. ``slopes`` (entries, P)."""
    J = _value(sums, R, p)
    return J, slopes * _scale(J, R, p, np.nan)[:, None]


def _scale(J, R, p, otherwise):
    """dJ/d(sums) = J^(1-p) / R where J > 0, else ``otherwise``."""
    positive = J > 0
    out = np.full_like(J, otherwise)
    out[positive] = J[positive] ** (1.0 - np.broadcast_to(p, J.shape)[positive]) / R[positive]
    return out


def _phi(y, p):
    """The summand of each output over y (records, entries): y^2 for an rms (p = 2), max(y, 0)^p for a p-norm;
    and its y-derivative over p: y, max(y, 0)^(p-1)."""
    positive = np.where(p > 2.0, np.maximum(y, 0.0), y)
    return np.abs(positive) ** p, np.sign(positive) * np.abs(positive) ** (p - 1.0)


class Sweeps:
    """The primal, tangent and adjoint runs of one scenario for the exact parameters ``params``."""

    def __init__(self, sc, params: list[Parameter], outputs: list[str], show: bool = False):
        from runtime.simulation import segments

        self.sc, self.params, self.show = sc, params, show
        self.segments, self._made = segments(sc), {}
        self._use(self.segments[0])
        _refuse_undifferentiated(sc, self.directions)
        c = self.coupling
        self.carbody = np.asarray(c.train.carbody_dof, dtype=np.int64)
        self.entries = _entries(sc, outputs)
        self.power = _powers(sc, outputs)
        self.norm = (self.power != 2.0).astype(np.int64)  # each entry's sums: 0 the rms's, 1 the p-norm's
        self.window = _window(sc, sc.steps // sc.every + 1)
        self.hertz = c.contact is not None
        if self.hertz:  # the compression at the static loads, and G, the tolerance and the iterations of the solve
            from runtime.step.contact import MAX_ITERATIONS
            from runtime.step.coupling import contact_tolerance

            self.contact = (np.ascontiguousarray(c.static_compression, dtype=float),
                            np.array([c.contact.constant, contact_tolerance(c), MAX_ITERATIONS]))
        self.opened = 0  # wheel-steps with an open contact (Hertz)

    # -- the pieces ---------------------------------------------------------------------------------

    def _use(self, segment):
        """Make ``segment`` (runtime/tracks/following.py; the section is one) the current one: the run constants
        of its track model (made once a model), its vehicle constants, probes and the kernel's per-step arrays
        (``work``: the wheels' positions are the Work's) at its origin."""
        from runtime.simulation import build
        from runtime.step import compiled
        from runtime.step.coupling import StructuredStepper

        key = id(segment.track)
        if key not in self._made:
            coupling, newmark = build(self.sc, segment.track)
            stepper = StructuredStepper(coupling, newmark)
            self._made[key] = (coupling, newmark, *compiled.run_constants(coupling, newmark, stepper),
                               directions(self.sc, coupling, self.params))
        coupling, self.newmark, vehicle, self.track, self.step, self.directions = self._made[key]
        self.coupling = coupling.at(segment.origin)
        self.vehicle = compiled.Vehicle(**{**vehicle._values, "x0": coupling.train.x0 - segment.origin})
        self.probes = _probes(self.sc, self.coupling, self.directions, self.track)
        self.work = compiled.work(self.track, self.vehicle.x0)
        self.segment = segment

    def _crossing(self, old, new) -> np.ndarray:
        """T of the crossing from segment ``old`` to ``new`` (a following track's)."""
        return self.sc.following.crossing(old, new)

    def _inputs(self, steps: np.ndarray, third: bool = True):
        """The irregularity at the wheels (r, r', r'', r''': zero unless ``third`` and a direction moves the wheels)
        and the state-free loads of the steps ``steps``."""
        c, sc = self.coupling, self.sc
        tr, V = c.train, c.train.speed
        x = tr.x0[None, :] + V * (steps * sc.dt)[:, None]
        r, dr, ddr = (np.ascontiguousarray(p.reshape(x.shape)) for p in sc.irregularity.profile(x.ravel()))
        moving = third and self.directions.moving
        r3 = np.ascontiguousarray(_third_derivative(sc.irregularity, x)) if moving else np.zeros_like(x)
        load_q = np.ascontiguousarray(r @ tr.Kc.T + V * (dr @ tr.Cc.T))
        load_w = np.ascontiguousarray(tr.static_load - tr.wheel_stiffness * r - V * tr.wheel_damping * dr
                                      - V**2 * tr.wheel_mass * ddr)
        return r, dr, ddr, r3, load_q, load_w

    def _at_start(self, u, v, a, du, dv, da):
        """(pseudo-loads (P, .), signals y, their derivatives dY (P, ny)) at t = 0; with Hertz contact also
        the contact stiffness D there."""

        r, dr, ddr, r3, _, _ = self._inputs(np.zeros(1))
        c = self.coupling
        P, ny = len(self.params), len(self.window[0])
        y, dY = np.zeros(ny), np.zeros((P, ny))
        if self.hertz:
            loads, D = np.zeros((P, c.nq + c.N + 3 * c.W)), np.zeros(c.W)
            tangent.at_time_hertz(0.0, dr[0], u, v, a, du, dv, da, c.nq, self.vehicle, self.track, self.step,
                                  self.work, self.directions, self.probes, self.carbody, *self.contact, loads, D, y, dY)
            return loads, y, dY, D
        loads = np.zeros((P, c.nq + 2 * c.W + c.N))
        tangent.at_time(0.0, r[0], dr[0], ddr[0], r3[0], u, v, a, du, dv, da, c.nq, self.vehicle, self.track, self.step,
                        self.work, self.directions, self.probes, self.carbody, loads, y, dY)
        return loads, y, dY, None

    def initial(self):
        """The start and its tangents: (u, v, a), (du, dv, da) (P, size) each, y and dY at t = 0.

        Static start: K(0) u = F(0), so K(0) du = -dR/dp (u, 0, 0), the pseudo-load at the start as a dense
        vector [L_q; L_A + Phi L_w; L_d + R L_w]. At rest: [M_qA, K_d] [a_qA; d] = F(0), likewise. With Hertz
        contact, :meth:`_hertz_initial`."""
        self._use(self.segments[0])
        c, sc = self.coupling, self.sc
        P = len(self.params)
        zero = np.zeros((P, c.size))
        if self.hertz:
            (u, v, a), (du, dv, da) = self._hertz_initial()
        else:
            u, v, a = c.initial_state(sc.initial)
            loads = self._at_start(u, v, a, zero, zero, zero)[0]
            nq, N, W = c.nq, c.N, c.W
            k = c.kinematics(0.0)
            L_q, L_w, L_A, L_d = np.split(loads, [nq, nq + W, nq + W + N], axis=1)
            dense = np.concatenate([L_q, L_A + L_w @ k.Phi.T, L_d + L_w @ k.R.T], axis=1)
            M, _, K, _ = c.dense(k)
            du, dv, da = zero.copy(), zero.copy(), zero.copy()
            if P and sc.initial == "static":
                du = np.linalg.solve(K, dense.T).T
            elif P:
                qA, d = slice(0, nq + N), slice(nq + N, c.size)
                x = np.linalg.solve(np.hstack([M[:, qA], K[:, d]]), dense.T).T
                da[:, qA], du[:, d] = x[:, qA], x[:, d]
        du, dv, da = (np.ascontiguousarray(x) for x in (du, dv, da))
        _, y, dY, _ = self._at_start(u, v, a, du, dv, da)
        return (u, v, a), (du, dv, da), y, dY

    def _hertz_initial(self):
        """The Hertz start (runtime.step.coupling.Coupling.hertz_start) and its tangents. Its equations, over
        [q; A; z] = x and delta, with M u'' + C u' + K u = F - E P the Hertz system and J its Newton matrix:

            kinematic static start (v, a = 0 but z' = B_v x + V r', z'' = B_a x + V^2 r''):
                J [dx; ddelta] = [L - E p_G - C_z dz' - M_z dz''; L_delta - R p_G],
                dz', dz'' the derivatives of the wheels' kinematics at x held (the e-terms of runtime.step.tangent)
            at rest (x = 0, v = 0): (I + R D) ddelta = L_delta - R p_G,  M da = L - E (D ddelta + p_G)

        L, L_delta and p_G the pseudo-loads at the start (runtime.step.tangent._pseudo_hertz). The plain static
        start, taken where the kinematic one would hold a wheel to the rail in tension, is not differentiated."""
        from runtime.step import compiled

        c, sc = self.coupling, self.sc
        u, v, a, kind = c.hertz_start(sc.initial)
        if kind == "static":
            raise InputError(sc.source, [Problem(
                "solver.initial", "the static start with Hertz contact fell back to the plain static equilibrium here (a "
                "wheel would be pulled to the rail to follow it), and that start is not differentiated",
                'write initial = "rest" in [solver] for a gradient, or reduce the speed or the irregularity')])
        P, nq, N, W = len(self.params), c.nq, c.N, c.W
        n = nq + N + W
        du, dv, da = (np.zeros((P, c.size)) for _ in range(3))
        if not P:
            return (u, v, a), (du, dv, da)
        zero = np.zeros((P, c.size))
        loads, _, _, D = self._at_start(u, v, a, zero, zero, zero)
        L = np.concatenate([loads[:, :nq], loads[:, nq + W:n], loads[:, nq:nq + W]], axis=1)  # over [q; A; z]
        L_delta, p_G = loads[:, n:n + W], loads[:, n + W:]
        k = c.kinematics(0.0)
        M, C, K, _, E = c.hertz_dense(k)
        zs = slice(nq + N, n)
        if kind == "rest":
            dd = np.linalg.solve(np.eye(W) + k.R * D, (L_delta - p_G @ k.R.T).T).T
            da[:, :n] = np.linalg.solve(M, (L - (dd * D + p_G) @ E.T).T).T
            du[:, n:] = dd
            return (u, v, a), (du, dv, da)
        V, dV = c.train.speed, self.directions.dV
        x = c.train.x0 - c.origin
        wk = self.work
        # at the start: the wheels at their reference positions
        compiled._shapes(0.0, self.track, True, compiled.KEPT_THIRD, wk, *compiled.shapes_only(*wk.Phi.T.shape))
        A = u[nq:nq + N]
        d1, d2, d3 = wk.dPhi @ A, wk.ddPhi @ A, wk.d3Phi @ A
        r, r1, r2, r3, _, _ = self._inputs(np.zeros(1))
        alpha, beta, gamma = self.directions.shape.T
        dx = self.directions.dx0
        sc_ = dx + gamma[:, None] * x
        dzd = dV[:, None] * (d1 + r1[0]) + V * ((alpha + beta)[:, None] * d1 + sc_ * d2 + r2[0] * dx)
        dzdd = 2 * V * dV[:, None] * (d2 + r2[0]) + V**2 * ((alpha + 2 * beta)[:, None] * d2 + sc_ * d3 + r3[0] * dx)
        B_v, B_a = np.zeros((W, n)), np.zeros((W, n))
        B_v[:, nq:nq + N], B_a[:, nq:nq + N] = V * k.dPhi.T, V**2 * k.ddPhi.T
        S = K + C[:, zs] @ B_v + M[:, zs] @ B_a
        J = np.block([[S, E * D], [-E.T, np.eye(W) + k.R * D]])
        rhs = np.concatenate([L - p_G @ E.T - dzd @ C[:, zs].T - dzdd @ M[:, zs].T, L_delta - p_G @ k.R.T], axis=1)
        du[:] = np.linalg.solve(J, rhs.T).T
        dv[:, zs] = du[:, :n] @ B_v.T + dzd
        da[:, zs] = du[:, :n] @ B_a.T + dzdd
        return (u, v, a), (du, dv, da)

    def _chunks(self, what: str, reverse: bool = False):
        """(crossing, i0, n): steps i0+1 .. i0+n, at most CHUNK at a time within a segment, the segment made the
        current one, with a progress bar. ``crossing`` is the T of the crossing into the segment before step
        i0 + 1 when the chunk is a following track's segment's first, else None."""
        bounds = [(previous, segment, i0, min(CHUNK, segment.last - i0))
                  for previous, segment in zip([None, *self.segments[:-1]], self.segments)
                  for i0 in range(segment.first, segment.last, CHUNK)]
        with progress.enabled(self.show), progress.bar(self.sc.steps, "step", what) as bar:
            for previous, segment, i0, n in bounds[::-1] if reverse else bounds:
                self._use(segment)
                first = previous is not None and i0 == segment.first
                yield (self._crossing(previous, segment) if first else None), i0, n
                bar.update(n)

    def _primal(self, steps, state, rows, signals, solved):
        """The primal steps ``steps`` on state (3, size) in place (runtime.step.tangent.primal; their solved unknowns
        into ``solved`` when it has a row per step): (failed, status)."""

        c, sc, wk = self.coupling, self.sc, self.work
        if self.hertz:
            status = np.zeros(2, dtype=np.int64)
            r = self._inputs(steps, third=False)[0]
            failed = tangent.primal_hertz(steps * sc.dt, r, state, c.nq, self.vehicle, self.track, self.step, wk,
                                          self.probes, self.carbody, *self.contact, rows, signals, solved, status)
            return failed, status
        load_q, load_w = self._inputs(steps, third=False)[4:]
        failed = tangent.primal(steps * sc.dt, load_q, load_w, state, c.nq, self.vehicle, self.track, self.step, wk,
                                self.probes, self.carbody, rows, signals, solved)
        return failed, None

    def _check(self, failed: int, i0: int, status=None):
        """A failed step as the simulation reports it; counts the wheel-steps with an open contact (Hertz)."""
        if status is not None:
            self.opened += int(status[1])
        if failed >= 0:
            i = i0 + failed + 1
            what = "the Hertz contact did not converge" if status is not None and status[0] == 2 else \
                "the state became non-finite"
            raise SimulationError(f"{self.sc.source}: {what} at step {i} (t = {i * self.sc.dt:.6g} s); check the "
                                  "parameters, or reduce dt")

    def _warn_opened(self):
        if self.opened:
            warnings.warn(f"{self.sc.source}: a wheel left the rail during the run ({self.opened * self.sc.dt:.4g} "
                          "wheel-seconds of open contact): the outputs are nonsmooth functions of the parameters where "
                          "a contact opens or closes, and the gradient is that of the discrete solution with the run's "
                          "contact history held", stacklevel=3)

    # -- the sweeps ---------------------------------------------------------------------------------

    def forward(self):
        """(J, dJ/dp (entries, P)) by the tangent sweep: every direction carried along the primal run."""

        sc, c = self.sc, self.coupling
        (u, v, a), (du, dv, da), y0, dY0 = self.initial()
        square, cross = np.zeros((2, y0.size)), np.zeros((2, y0.size, dY0.shape[0]))  # [rms, p-norm] sums per signal
        for norm, p in enumerate((2.0, P_NORM)):
            phi, slope = _phi(y0[None, :], p)
            square[norm], cross[norm] = self.window[0] * phi[0], (self.window[0] * slope[0])[:, None] * dY0.T
        with threadpool_limits(limits=1):
            for crossing, i0, n in self._chunks("tangent"):
                if crossing is not None:  # into the next segment of a following track: the state and its tangents
                    u, v, a, du, dv, da = (np.ascontiguousarray(x) for x in carry(crossing, c.nq, u, v, a, du, dv, da))
                steps = i0 + 1 + np.arange(n)
                rows = np.nonzero(steps % sc.every == 0)[0]
                window = np.ascontiguousarray(self.window[steps[rows] // sc.every])
                if self.hertz:
                    r, dr, *_ = self._inputs(steps, third=False)
                    status = np.zeros(2, dtype=np.int64)
                    failed = tangent.forward_hertz(steps * sc.dt, r, dr, u, v, a, du, dv, da, c.nq, self.vehicle,
                                                   self.track, self.step, self.work, self.directions, self.probes,
                                                   self.carbody, *self.contact, rows, window, square, cross, status)
                    self._check(failed, i0, status)
                else:
                    failed = tangent.forward(steps * sc.dt, *self._inputs(steps), u, v, a, du, dv, da, c.nq,
                                             self.vehicle, self.track, self.step, self.work, self.directions,
                                             self.probes, self.carbody, rows, window, square, cross)
                    self._check(failed, i0)
        self._warn_opened()
        R = self.window.sum(axis=0)[self.entries]
        return _norm(square[self.norm, self.entries], cross[self.norm, self.entries], R, self.power)

    def reverse(self):
        """(J, dJ/dp (entries, P)) by the adjoint sweep: a primal pass keeps a checkpoint every CHUNK steps,
        the signals and, up to KEPT_BYTES, the chunks' solved unknowns; then backward, each chunk's states are
        replayed from its checkpoint and solved unknowns (tangent.replay; those not kept recomputed first) and
        the adjoint of every output entry runs back through them."""

        sc, c = self.sc, self.coupling
        (u, v, a), tangents, y0, dY0 = self.initial()
        records = sc.steps // sc.every + 1
        ys = np.zeros((records, len(y0)))
        ys[0] = y0
        checkpoints, kept, room = {0: np.stack([u, v, a])}, {}, KEPT_BYTES
        with threadpool_limits(limits=1):
            state = checkpoints[0].copy()
            for crossing, i0, n in self._chunks("primal"):
                if crossing is not None:  # the checkpoint of a segment's first chunk holds the state carried into it
                    state = np.ascontiguousarray(carry(crossing, c.nq, state)[0])
                    checkpoints[i0] = state.copy()
                steps = i0 + 1 + np.arange(n)
                rows = np.nonzero(steps % sc.every == 0)[0]
                signals = np.zeros((rows.size, len(y0)))
                solved = np.empty((n if n * c.size * 8 <= room else 0, c.size))
                room -= solved.nbytes
                failed, status = self._primal(steps, state, rows, signals, solved)
                self._check(failed, i0, status)
                if solved.size:
                    kept[i0] = solved
                ys[steps[rows] // sc.every] = signals
                checkpoints[i0 + n] = state.copy()
            w, R = self.window[:, self.entries], self.window.sum(axis=0)[self.entries]
            phi, slope = _phi(ys[:, self.entries], self.power)
            J = _value((w * phi).sum(axis=0), R, self.power)
            seeds = np.ascontiguousarray(w * slope * _scale(J, R, self.power, 0.0))  # (records, K): dJ_k/dy_k(t_r)
            K = len(self.entries)
            lam, grad = np.zeros((K, 3, c.size)), np.zeros((K, len(self.params)))
            for crossing, i0, n in self._chunks("adjoint", reverse=True):
                steps = i0 + np.arange(n + 1)  # states i0 .. i0 + n
                solved = kept.pop(i0, None)
                if solved is None:
                    solved = np.empty((n, c.size))
                    self._primal(steps[1:], checkpoints[i0].copy(), np.zeros(0, dtype=np.int64),
                                 np.zeros((0, len(y0))), solved)
                states = np.empty((n + 1, 3, c.size))
                states[0] = checkpoints[i0]
                tangent.replay(solved, c.nq + c.N + (c.W if self.hertz else 0), self.step, states)
                recorded = np.where(steps % sc.every == 0, steps // sc.every, -1).astype(np.int64)
                r, dr, ddr, r3, _, _ = self._inputs(steps, third=not self.hertz)
                if self.hertz:
                    tangent.adjoint_hertz(steps * sc.dt, dr, states, c.nq, self.vehicle, self.track, self.step,
                                          self.work, self.directions, self.probes, self.carbody, *self.contact,
                                          recorded, self.entries, seeds, lam, grad)
                else:
                    tangent.adjoint(steps * sc.dt, r, dr, ddr, r3, states, c.nq, self.vehicle, self.track, self.step,
                                    self.work, self.directions, self.probes, self.carbody, recorded, self.entries,
                                    seeds, lam, grad)
                if crossing is not None:  # back across the crossing: the adjoint of A_new = T A_old is T^T
                    lam = np.ascontiguousarray(carry(crossing.T, c.nq, lam)[0])
        self._warn_opened()
        grad += seeds[0][:, None] * dY0[:, self.entries].T
        grad += np.einsum("kis,jis->kj", lam, np.stack(tangents, axis=1))
        return J, grad


def _refuse_undifferentiated(sc, dirs) -> None:
    """What the sweeps do not differentiate, refused with the key and the fix."""
    from runtime.tracks.beam import BeamTrack

    c = Collector(sc.source)
    if dirs.moving and sc.formulation == "full" and not isinstance(sc.track, BeamTrack):
        c.add("--wrt", "a parameter that moves the wheels (the speed, an offset) on the FE track with the full "
              "formulation: the rail's curvature Phi'' is discontinuous at the FE nodes, so the results jump where a "
              "wheel's passage over a node moves across a time step, and have no derivative there",
              'use formulation = "paper" for these parameters, or leave out the speed and the offsets')
    c.raise_if_any()


def _entries(sc, outputs: list[str]) -> np.ndarray:
    """The signal entries of the outputs, in the order [car bodies | wheels | probes] of the sweeps."""
    nb, W = len(sc.train.carbodies), len(sc.train.wheels)
    first = {"carbody": 0, "wheel": nb, "probe": nb + W}
    size = {"carbody": nb, "wheel": W, "probe": len(sc.probes)}
    return np.concatenate([first[OUTPUTS[o]] + np.arange(size[OUTPUTS[o]]) for o in outputs]).astype(np.int64)


def _powers(sc, outputs: list[str]) -> np.ndarray:
    """The exponent p of each entry's norm, in the order of :func:`_entries`: 2 for an rms, P_NORM for a p-norm."""
    return np.concatenate([np.full(len(_entries(sc, [o])), P_NORM if o.endswith("_pnorm") else 2.0) for o in outputs])


def _window(sc, records: int) -> np.ndarray:
    """(records, entries) of 0 and 1: which recorded samples count for each signal entry, in the order
    [car bodies | wheels | probes] (runtime/outputs/window.py): a car body's while all wheels of its vehicle are
    inside."""
    from runtime.outputs.window import masks

    train = sc.train
    time = np.arange(records) * sc.every * sc.dt
    owner = np.array([int(w.split(":", 1)[0]) for w in train.wheels])
    m = masks(sc.window, train.x0, train.speed, time, owner, len(sc.modules))
    probes = np.repeat(m.probe[:, None], len(sc.probes), axis=1)
    return np.concatenate([m.vehicle[:, train.carbody_vehicle], m.wheel, probes], axis=1).astype(float)


# --- the derivative data -----------------------------------------------------------------------------

def directions(sc, coupling, params: list[Parameter]):
    """runtime.step.tangent.Directions of the parameters (see there): the vehicle matrices' derivatives from the
    generated CasADi modules, the track's by a complex step of its formulas, the shapes' analytically."""
    from runtime.step.compiled import _offsets
    from runtime.step.tangent import Directions
    from runtime.tracks.beam import BeamTrack

    tr, track = coupling.train, sc.track
    nq, W, N, P = coupling.nq, coupling.W, coupling.N, len(params)
    beam = isinstance(track, BeamTrack)
    table = track.residual_table[1].size if beam and sc.correction else 2
    z = lambda *shape: np.zeros((P, *shape))  # noqa: E731
    d = dict(dM=z(nq, nq), dC=z(nq, nq), dK=z(nq, nq), dKc=z(nq, W), dCc=z(nq, W), dm=z(W), dk1=z(W), dc1=z(W),
             dPs=z(W), dx0=z(W), dV=np.zeros(P), shape=z(3), dw2=z(N), dD=z(N), dT=z(2, table), rho=np.zeros(P),
             dG=np.zeros(P), vehicle=np.zeros(P, dtype=np.bool_), table=np.zeros(P, dtype=np.bool_))
    dofs, wheels = _offsets(tr.dofs), _offsets(tr.wheels)
    jacobians = {}
    for j, p in enumerate(params):
        head, _, rest = p.name.partition(".")
        if p.kind == "speed":
            d["dV"][j] = 1 / 3.6
        elif p.kind == "vehicle":
            d["vehicle"][j] = True
            for k, name in enumerate(tr.names):
                if name != head:
                    continue
                if name not in jacobians:
                    jacobians[name] = _vehicle_jacobians(sc, k)
                J = {key: value[..., sc.modules[k].PARAMETERS.index(rest)] for key, value in jacobians[name].items()}
                q, w = slice(dofs[k], dofs[k + 1]), slice(wheels[k], wheels[k + 1])
                for key in ("dM", "dC", "dK"):
                    d[key][j, q, q] = J[key]
                for key in ("dKc", "dCc"):
                    d[key][j, q, w] = J[key]
                for key in ("dm", "dk1", "dc1", "dPs", "dx0"):
                    d[key][j, w] = J[key]
        elif p.kind == "track":
            _track_direction(sc, coupling, rest, p.value, d, j)
        elif p.kind == "contact":  # G itself, or G = 4.57e-8 R^-0.149 (runtime.step.contact.zhai_constant)
            d["dG"][j] = 1.0 if rest == "hertz_constant" else -0.149 * sc.contact.constant / p.value
    moving = bool(np.any(d["dx0"]) or np.any(d["dV"]))
    d["minus_slopes"], d["dT_minus"] = np.zeros((W, W)), np.zeros((P, W, W))
    if beam and sc.correction:  # the residual at the wheels' distances s = x_i - x_j: constant as they move together
        from runtime.tracks.beam import periodic_hermite

        (h, values, slopes), period = track.residual_table, 2 * track.length
        s = tr.x0[:, None] - tr.x0[None, :]
        d["minus_slopes"] = np.sign(s) * periodic_hermite(s, h, values, slopes, period, derivative=True)
        for k in np.nonzero(d["table"])[0]:
            d["dT_minus"][k] = periodic_hermite(s, h, d["dT"][k, 0], d["dT"][k, 1], period)
    d["modal"] = np.any(d["dw2"] != 0, axis=1) | np.any(d["dD"] != 0, axis=1)
    d["offset"] = np.any(d["dx0"] != 0, axis=1)
    d["nonzero"] = np.stack([np.any(d[key] != 0, axis=(1, 2)) for key in ("dM", "dC", "dK", "dKc", "dCc")], axis=1)
    return Directions(**d, moving=moving, shapes=moving or bool(np.any(d["shape"])),
                      slopes=moving or bool(np.any(d["rho"])))


def _vehicle_jacobians(sc, k: int) -> dict[str, np.ndarray]:
    """The derivatives of car k's matrices and wheel vectors in its parameters, (rows, cols, parameters)
    or (W, parameters), from its generated CasADi module at its parameter values."""
    from runtime.vehicles import load

    jacobians, shapes = _jacobian_function(load(sc.vehicles[k], sc.base_dir, backend="casadi"))
    values = jacobians(sc.parameters[k])
    out = {}
    for (key, (rows, cols)), J in zip(shapes.items(), values if isinstance(values, (list, tuple)) else [values]):
        J = np.asarray(J.full())
        out[key] = J.reshape(cols, rows, -1).transpose(1, 0, 2) if cols > 1 else J  # vec is column-major
    return out


@functools.lru_cache(maxsize=None)
def _jacobian_function(mod):
    """A generated CasADi vehicle module's Jacobians of its matrices and wheel vectors in its parameters, as one
    CasADi function of the parameters, and each one's (rows, cols): built once a module and process (a
    gradient's set-up, several milliseconds a vehicle)."""
    import casadi as ca

    p = ca.SX.sym("p", len(mod.PARAMETERS))
    names = {"dM": mod.mass_matrix, "dC": mod.damping_matrix, "dK": mod.stiffness_matrix,
             "dKc": mod.wheel_stiffness_coupling, "dCc": mod.wheel_damping_coupling, "dx0": mod.wheel_offsets,
             "dm": mod.wheel_masses, "dk1": mod.wheel_primary_stiffness, "dc1": mod.wheel_primary_damping,
             "dPs": mod.static_wheel_loads}
    exprs = {key: fn(p) for key, fn in names.items()}
    jacobians = ca.Function("jacobians", [p], [ca.jacobian(ca.vec(e), p) for e in exprs.values()])
    return jacobians, {key: e.shape for key, e in exprs.items()}


def _track_direction(sc, coupling, key: str, value: float, d: dict, j: int) -> None:
    """A track key's derivatives: d(omega^2), dD (D = 2 xi omega), the shape coefficients and the residual
    table's tangent. Beam by a complex step of BeamTrack's own formulas; FE: the modal damping only."""
    import dataclasses

    from runtime.tracks.beam import BeamTrack, residual_table

    track = sc.track
    if not isinstance(track, BeamTrack):  # D = 2 (xi + xi_pads) omega, xi = damping_ratio or alpha/(2 omega) + beta omega/2
        omega = track.omega
        d["dD"][j] = {"damping_ratio": 2 * omega, "rayleigh[0]": np.ones_like(omega), "rayleigh[1]": omega**2}[key]
        return
    field = {"damping_ratio": "damping_ratio_all"}.get(key, key)
    h = STEP * abs(value)
    moved = dataclasses.replace(track, **{field: value + 1j * h})
    d["dw2"][j] = (moved.omega**2).imag / h
    d["dD"][j] = (2 * moved.damping_ratio * moved.omega).imag / h
    L, m = track.length, track.mass_per_length
    d["shape"][j] = {"length": (-0.5 / L, -1 / L, -1 / L), "mass_per_length": (-0.5 / m, 0.0, 0.0)}.get(key, (0.0, 0.0, 0.0))
    if sc.correction and key in ("length", "bending_stiffness", "foundation_stiffness"):
        args = {"L": L, "EI": track.bending_stiffness, "k": track.foundation_stiffness}
        name = {"length": "L", "bending_stiffness": "EI", "foundation_stiffness": "k"}[key]
        args[name] = args[name] + 1j * h
        _, values, slopes = residual_table(args["L"], args["EI"], args["k"], track.modes)
        d["dT"][j, 0] = values.imag / h
        d["dT"][j, 1] = slopes.imag / h
        d["table"][j] = True
        if key == "length":  # the nodes scale with L: the tangent along them, and -(s/L) T'(s) in the kernel
            d["dT"][j, 1] += track.residual_table[2] / L
            d["rho"][j] = -1 / L


def _probes(sc, coupling, dirs, track):
    """runtime.step.tangent.Probes: the probe positions, Phi there and its derivatives, their Hermite elements
    (``track`` the kernel's runtime.step.compiled.Track)."""
    from runtime.step import compiled
    from runtime.step.tangent import Probes

    x = np.asarray(sc.probes, dtype=float) - coupling.origin  # track coordinates
    n = x.size
    wk = compiled.work(track, x if n else np.zeros(1))
    if n:
        compiled._shapes(0.0, track, True, compiled.KEPT_DERIVATIVES, wk, *compiled.shapes_only(*wk.Phi.T.shape))
    Phi, dPhi = wk.Phi[:n].T.copy(), wk.dPhi[:n].T.copy()  # (N, n) each
    alpha, gamma = dirs.shape[:, 0], dirs.shape[:, 2]
    derivative = alpha[:, None, None] * Phi[None] + gamma[:, None, None] * (x[None, None, :] * dPhi[None])
    return Probes(x=x, Phi=Phi, dPhi=derivative, element=wk.element[:n], basis=wk.basis[:n])


def _finite_difference(sc, p: Parameter, outputs: list[str]) -> np.ndarray:
    """dJ/dp = (J(p + h) - J(p - h)) / 2h, h = FD_STEP |p|, each J from runtime.simulate (a FE material key)."""
    from runtime.simulation import simulate

    warnings.warn(f"{p.name}: gradient by central finite differences of runtime.simulate (relative step "
                  f"{FD_STEP:g}), not by automatic differentiation", stacklevel=3)
    h = FD_STEP * (abs(p.value) or 1.0)
    J = []
    for x in (p.value + h, p.value - h):
        data = copy.deepcopy(sc.data)
        parts = p.name.split(".")[1:]
        if parts[0].startswith("zones[") and data["track"]["model"] == "ballasted":  # a zone's key "subgrade.stiffness"
            parts = [parts[0], ".".join(parts[1:])]
        *path, last = parts
        node = data["track"]
        for part in path:
            key, _, index = part.partition("[")
            node = node[key] if not index else node[key][int(index[:-1])]
        node[last] = x
        ds = simulate(scenario_module.from_dict(data, sc.source, sc.base_dir))
        y = np.concatenate([ds[SIGNALS[name]].values for name in outputs], axis=1)
        w = _window(sc, len(y))[:, _entries(sc, outputs)]
        power = _powers(sc, outputs)
        J.append(_value((w * _phi(y, power)[0]).sum(axis=0), w.sum(axis=0), power))
    return (J[0] - J[1]) / (2 * h)


def resolve(sc, wrt: list[str], of: list[str], mode: str = "auto") -> tuple[list[Parameter], list[str]]:
    """Check the names (all problems at once) and give the parameters and outputs."""
    c = Collector("vtsgen sensitivity")
    if mode not in ("auto", "forward", "reverse"):
        c.add("mode", f"must be auto, forward or reverse, got {mode!r}", "use mode='auto'")
    if not of:
        c.add("--of", "no output given", f"give one or more of {', '.join(OUTPUTS)}")
    for name in of:
        if name not in OUTPUTS:
            c.add("--of", f"'{name}' is not an output", f"use one of {', '.join(OUTPUTS)}")
        elif OUTPUTS[name] == "probe" and not sc.probes:
            c.add("--of", f"'{name}' needs rail probes, and the scenario has none",
                  "add [output] probes = [x, ...] to the scenario")
    if not wrt:
        c.add("--wrt", "no parameter given", "give one or more parameter names (see the list with a wrong name)")
    params = []
    for name in wrt:
        p = _parameter(c, sc, name)
        if p is not None and any(q.name == name for q in params):
            c.add("--wrt", f"'{name}' is given twice", "give each parameter once")
        elif p is not None:
            params.append(p)
    if len(set(of)) != len(of):
        c.add("--of", "an output is given twice", "give each output once")
    c.raise_if_any()
    return params, list(of)


def _parameter(c: Collector, sc, name: str) -> Parameter | None:
    head, _, rest = name.partition(".")
    names = [m.NAME for m in sc.modules]
    track = sc.data["track"]
    if head == "train":
        if rest != "speed_kmh":
            c.add("--wrt", f"'{name}' is not a parameter here", "use train.speed_kmh (the only train parameter)")
            return None
        return Parameter(name, float(sc.data["train"]["speed_kmh"]), "speed")
    if head == "contact":
        given = "hertz_constant" in sc.data.get("contact", {})
        valid = "contact.hertz_constant" if given else "contact.wheel_radius"
        if sc.contact is None:
            c.add("--wrt", f"'{name}' is a parameter of the Hertz contact, and this scenario uses displacement "
                  "compatibility", 'write [contact] model = "hertz" in the scenario, or leave it out')
        elif rest != valid.split(".")[1]:
            why = "G is given, so the wheel radius does not enter" if given else "G comes from the wheel radius here"
            c.add("--wrt", f"'{name}' is not a parameter here ({why})", f"use {valid}")
        else:
            value = sc.contact.constant if given else sc.contact.wheel_radius
            return Parameter(name, float(value), "contact")
        return None
    if head == "track":
        keys = [k for k in BEAM_KEYS if not (sc.following is not None and k == "length")]
        ad, fd = ({k: float(track[k]) for k in keys}, {}) if track["model"] == "beam" else \
            _ballasted_parameters(track) if track["model"] == "ballasted" else _fe_parameters(track)
        if rest in ad or rest in fd:
            return Parameter(name, ad[rest], "track") if rest in ad else Parameter(name, fd[rest], "fd")
        valid = ", ".join("track." + k for k in [*ad, *fd])
        if rest == "modes":
            c.add("--wrt", "'track.modes' is a whole number of modes, not differentiable", f"use one of {valid}")
        elif rest == "length" and sc.following is not None:
            c.add("--wrt", "'track.length' of a following track is the length of the segment that moves with the train, "
                  "a numerical choice, not a property of the track", f"use one of {valid}")
        elif track["model"] == "beam":
            c.add("--wrt", f"'{name}' is not a numeric key of the beam [track] table", f"use one of {valid}")
        elif track["model"] == "ballasted":
            c.add("--wrt", f"'{name}' is not a parameter of the ballasted track", f"use one of {valid}")
        else:
            c.add("--wrt", f"'{name}' is not a parameter of the FE track", f"use one of {valid} (the modal damping "
                  "by AD, the others by finite differences; the mesh and geometry keys are not differentiable)")
        return None
    if head not in names:
        known = ", ".join(sorted(set(names)))
        c.add("--wrt", f"'{name}' names vehicle '{head}', which is not in the train ({known})",
              f"use '<vehicle name>.<PARAMETER>' with one of {known}, 'track.<key>' or 'train.speed_kmh'")
        return None
    k = names.index(head)
    module = sc.modules[k]
    if rest not in module.PARAMETERS:
        c.add("--wrt", f"'{rest}' is not a parameter of {head}", f"use one of: {', '.join(module.PARAMETERS)}")
        return None
    return Parameter(name, float(sc.parameters[k][module.PARAMETERS.index(rest)]), "vehicle")


def _ballasted_parameters(track: dict) -> tuple[dict[str, float], dict[str, float]]:
    """The ballasted [track] keys: the added modal damping ratio by AD, every other number (of the rail, the pads,
    the sleepers, the ballast, the subgrade and the zones) by finite differences, with their values."""
    from runtime.tracks.ballasted import TABLES, ZONE_KEYS

    ad = {"damping_ratio": float(track.get("damping_ratio", 0.0))}
    fd = {f"{name}.{key}": float(track[name][key]) for name, units in TABLES.items() for key in units
          if key != "spacing"}
    fd |= {f"zones[{i}].{key}": float(zone[key]) for i, zone in enumerate(track.get("zones", [])) for key in ZONE_KEYS
           if key in zone}
    return ad, fd


def _fe_parameters(track: dict) -> tuple[dict[str, float], dict[str, float]]:
    """The FE [track] keys differentiated by AD (modal damping) and by finite differences, with their values."""
    ad = {"damping_ratio": track["damping_ratio"]} if "damping_ratio" in track else \
        {"rayleigh[0]": track["rayleigh"][0], "rayleigh[1]": track["rayleigh"][1]}
    tables = {"": track, "rail": track["rail"], "pads": track["pads"], "sleepers": track["sleepers"]}
    tables |= {f"{name}[{i}]": t for name in ("layers", "zones") for i, t in enumerate(track.get(name, []))}
    fd = {}
    for prefix, t in tables.items():
        keys = FE_FINITE_DIFFERENCE[re.sub(r"\[\d+\]", "[i]", prefix)]
        fd |= {(f"{prefix}." if prefix else "") + k: t[k] for k in keys if k in t}
    return {k: float(v) for k, v in ad.items()}, {k: float(v) for k, v in fd.items()}




def _third_derivative(irregularity, x) -> np.ndarray:
    """d3z/dx3 of the irregularity at x (the jet of a moving wheel needs it for r'')."""
    from runtime import irregularity as irr

    if isinstance(irregularity, irr.NoIrregularity):
        return np.zeros(np.shape(x))
    if isinstance(irregularity, irr.HarmonicIrregularity):
        k = irr.TWO_PI / irregularity.wavelength
        return -irregularity.amplitude * k**3 * np.cos(k * np.asarray(x) + irregularity.phase)
    if isinstance(irregularity, irr.DipIrregularity):
        k = irr.TWO_PI / irregularity.length
        offset = np.asarray(x) - irregularity.position
        inside = np.abs(offset) <= irregularity.length / 2
        return 0.5 * irregularity.depth * inside * k**3 * np.sin(k * offset)
    if isinstance(irregularity, irr.MeasuredIrregularity):
        return irregularity.spline(np.asarray(x), 3)
    if isinstance(irregularity, irr.SpectralIrregularity):
        return irregularity.third_derivative(x)  # of the interpolant the wheels follow
    raise InputError("vtsgen sensitivity", [Problem(
        "--wrt", f"the {irregularity.kind!r} irregularity gives no third derivative, which a moving wheel needs",
        "leave out the speed and the offsets, or use another irregularity kind")])


