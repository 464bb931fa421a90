"""The tangent and the adjoint of the compiled step (runtime/step/compiled.py), for the sensitivities.

A Newmark step solves the equations of motion at t_{n+1},

    R(p; u', v', a') = M a' + C v' + K u' - F = 0,   v', a' the Newmark updates of u' from (u, v, a)

(runtime/step/coupling.py). Differentiating it in a parameter p, the tangent (du, dv, da) of the discrete
solution obeys the same step with the same operator S = K + a0 M + a1 C and a pseudo-load:

    S du' = M dmu + C dcu - dR/dp (u', v', a'),   dmu, dcu the Newmark predictors of (du, dv, da)

so the tangent directions are extra right-hand sides of the primal step: they reuse everything it has
factored at that time (_operator), and all of them together cost one batched _rhs and _solve (O(N W)
products a direction, as matrix products) and their pseudo-loads. The adjoint runs the transposed
steps backward (_solve_T, _rhs_T), the pseudo-loads contracted with it.

The pseudo-load is the parameter derivative of R at the primal state, the state held, in the
structured slots of runtime.step.compiled (f_q, w, b_A, b_d): with z, z', z'' and P the wheels' kinematics
and force at the state (compiled._wheels),

    dz   = dPhi^T A + dr
    dz'  = dPhi^T A' + e (dV Phi'^T A + V dPhi'^T A) + dV r' + V dr'
    dz'' = dPhi^T A'' + e (2 dV Phi'^T A' + 2 V dPhi'^T A' + 2 V dV Phi''^T A + V^2 dPhi''^T A)
           + 2 V dV r'' + V^2 dr''
    dP   = dP_s + dKc^T q + dCc^T q' - dk1 z - dc1 z' - dm z'' - k1 dz - c1 dz' - m dz''
    L_q = -(dM q'' + dC q' + dK q - dKc z - dCc z') + Kc dz + Cc dz',    L_w = dP
    L_A = -(dD A' + d(omega^2) A) + dPhi P,    L_d = dR P

(Hertz contact: the rows of runtime.step.coupling's Hertz system likewise, _pseudo_hertz, and the contact
linearised in the step, dP = P'(delta) ddelta + dP/dp at delta held.) A parameter moves the shapes
at the wheels by dPhi^(i) = (alpha + i beta) Phi^(i) + (dx + gamma x) Phi^(i+1), i the order of the
x-derivative: dx = dx0 + t dV for a parameter that moves the wheels (the speed, an offset), and
alpha, beta, gamma for the beam's length (-1/2L, -1/L, -1/L) and mass (-1/2m, 0, 0); likewise
dr^(i) = r^(i+1) dx for the irregularity, and the residual R by its tangent tables (beam) or the
x-derivative of its Hermite basis (FE). runtime/studies/sensitivities.py builds these derivative data.
"""

from __future__ import annotations

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

from runtime.step.compiled import (_FAST, AS_IS, B1, B2, F1, F2, F3, I1, KEPT_DERIVATIVES, KEPT_PHI, KEPT_THIRD, SINE,
                                   TRANSPOSED, _at_wheels, _block_dot, _define_proxy, _eliminate_hertz, _Fields,
                                   _FieldsType, _finish_hertz, _lu_factor, _lu_solve, _lu_solve_transposed,
                                   _near_forms, _newmark_update, _nodes, _operator, _operator_hertz, _predict,
                                   _products, _rhs, _rhs_T, _rhs_hertz, _rows_dot, _solve, _solve_T, _step,
                                   _step_hertz, _times, _times_T, _wheels, hermite_table, hermite_weights, shapes_only)

@structref.register
class _DirectionsType(_FieldsType):
    pass


@structref.register
class _ProbesType(_FieldsType):
    pass


class Directions(_Fields):
    """The derivative data of P parameters (runtime.studies.sensitivities.directions): vehicle matrices (P, nq, nq) and
    (P, nq, W), wheel vectors (P, W), the speed dV (P,), the shape coefficients (P, 3) alpha, beta, gamma, the
    modal d(omega^2) and dD (P, N), the beam residual's tangent tables (P, 2, nodes) with their node-scaling
    coefficient rho (P,), the Hertz constant dG (P,); for the beam's residual the constants of the wheels'
    distances s = x_i - x_j (the wheels move together), sign(s) T'(|s|) (W, W) and dT(|s|) (P, W, W); ``vehicle``,
    ``modal`` and ``table`` flag the parameters whose vehicle matrices, modal frequencies or damping, or residual
    table move, ``offset`` which move the wheels' reference positions (dx0), ``nonzero`` (P, 5) which of dM, dC,
    dK, dKc, dCc do; ``moving`` whether any moves the wheels, ``shapes`` whether any changes the shapes at the
    wheels (then the products with the shapes' x-derivatives up to the third are needed), ``slopes`` whether the
    residual's x-derivatives are (a moving wheel, the length).
    A Numba structure reference (runtime.step.compiled._Fields): read its fields into locals before a loop."""

    fields = {**dict.fromkeys(("dM", "dC", "dK", "dKc", "dCc"), F3),
              **dict.fromkeys(("dm", "dk1", "dc1", "dPs", "dx0"), F2), "dV": F1, "shape": F2, "dw2": F2, "dD": F2,
              "dT": F3, "rho": F1, "dG": F1, "minus_slopes": F2, "dT_minus": F3, "vehicle": B1, "nonzero": B2,
              "modal": B1, "table": B1, "offset": B1, **dict.fromkeys(("moving", "shapes", "slopes"), types.boolean)}


class Probes(_Fields):
    """The rail probes: positions, Phi(x_p) (N, np), its parameter derivatives (P, N, np), and their Hermite
    elements and bases for the FE track's residual."""

    fields = {"x": F1, "Phi": F2, "dPhi": F3, "element": I1, "basis": F2}


for _proxy, _type in ((Directions, _DirectionsType), (Probes, _ProbesType)):
    _define_proxy(_proxy, _type)


@numba.njit(cache=True)
def _new_directions(*values):
    return Directions(*values)


@numba.njit(cache=True)
def _new_probes(*values):
    return Probes(*values)


@numba.njit(cache=True, inline="always")
def _kept(dirs):
    """The shapes' rows that the tangents read (runtime.step.compiled.KEPT_PHI, ...): up to Phi''' when a direction
    changes the shapes, else Phi' and Phi''."""
    return KEPT_THIRD if dirs.shapes else KEPT_DERIVATIVES


Directions.construct, Probes.construct = staticmethod(_new_directions), staticmethod(_new_probes)


# --- what every direction shares at one step --------------------------------------------------------

@numba.njit(cache=True, fastmath=_FAST)
def _residual_slopes(x, shift, trk, wk, out_plus, sum_k, sum_w):
    """The x-derivatives of R at the wheels, shared by the directions. Beam: out_plus[i, j] = T'(x_i + x_j)
    (symmetric; what _residual_load reads of it where both wheels are on the section), and the node and Hermite
    weights of each distinct sum x_i + x_j = wk.sums + 2 shift (sum_k, sum_w; as compiled._residual) for the
    tables' tangents; Hermite track: out_plus[i, j] = h_i'^T G h_j (G's blocks held in wk.near by the operator)."""
    W = x.size
    if trk.kind == SINE:
        h, values, slopes = trk.params[2], trk.residual[0], trk.residual[1]
        nodes, offsets = _nodes(wk.sums, shift, h, values.size - 2)
        plus = np.empty(nodes.size)
        for p in range(nodes.size):
            k, w = nodes[p], sum_w[p]
            w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7] = hermite_weights(offsets[p], h)
            sum_k[p] = k
            plus[p] = w[4] * values[k] + w[5] * slopes[k] + w[6] * values[k + 1] + w[7] * slopes[k + 1]
        for i in range(W):  # a row at a time (pair_sum is symmetric)
            index, row_plus = wk.pair_sum[i], out_plus[i]
            for j in range(W):
                row_plus[j] = plus[index[j]]
        return
    forms = np.empty((2, W, W))  # h_i^T G h_j, h_i'^T G h_j (compiled._near_forms, the residual's blocks)
    _near_forms(wk.near[1], wk.basis, forms, 2)
    for i in range(W):
        for j in range(W):
            out_plus[i, j] = forms[1, i, j]


@numba.njit(cache=True, fastmath=_FAST)
def _residual_load(x, dx, trk, wk, dirs, j, slopes_plus, sum_k, sum_w, P, scale, out):
    """out += scale dR P of direction j, dR (symmetric) the change of R as the wheels move by dx and the beam's table
    by its tangent (read once for each distinct sum x_i + x_k, at the nodes and weights of _residual_slopes), by
    rows without forming dR. Beam, with a_i = dx_i + rho x_i and both wheels on the section,

        dR[i, k] = (a_i - a_k) T'_-[i, k] - (a_i + a_k) T'_+[i, k] + dT(x_i - x_k) - dT(x_i + x_k)

    (T'_- = sign(s) T'(|s|) at s = x_i - x_k, constant as the wheels move together, dirs.minus_slopes; T'_+ the
    shared slopes); Hermite track, dR[i, k] = dx_i S[i, k] + dx_k S[k, i], S the shared slopes."""
    W, length = x.size, trk.params[1]
    if trk.kind == SINE:
        rho, table, dT_minus = dirs.rho[j], dirs.table[j], dirs.dT_minus[j]
        values, slopes = dirs.dT[j, 0], dirs.dT[j, 1]
        tangent = np.zeros(sum_k.size)  # the table's tangent at the distinct sums
        if table:
            for p in range(sum_k.size):
                n, w = sum_k[p], sum_w[p]
                tangent[p] = w[0] * values[n] + w[1] * slopes[n] + w[2] * values[n + 1] + w[3] * slopes[n + 1]
        on_P, moved_P = np.empty(W), np.empty(W)  # P and a P of the wheels on the section, zero off it
        for k in range(W):
            on_P[k] = P[k] if 0.0 <= x[k] <= length else 0.0
            moved_P[k] = (dx[k] + rho * x[k]) * on_P[k]
        for i in range(W):
            if not 0.0 <= x[i] <= length:
                continue
            minus, plus = dirs.minus_slopes[i], slopes_plus[i]
            difference, total = 0.0, 0.0  # sum (T'_- - T'_+) P, sum (T'_- + T'_+) a P
            for k in range(W):
                difference += (minus[k] - plus[k]) * on_P[k]
                total += (minus[k] + plus[k]) * moved_P[k]
            value = (dx[i] + rho * x[i]) * difference - total
            if table:
                index, near = wk.pair_sum[i], dT_minus[i]
                for k in range(W):
                    value += (near[k] - tangent[index[k]]) * on_P[k]
            out[i] += scale * value
        return
    moved_P = np.empty(W)
    for k in range(W):
        moved_P[k] = dx[k] * P[k]
    for i in range(W):
        row, across = 0.0, 0.0
        for k in range(W):
            row += slopes_plus[i, k] * P[k]
            across += slopes_plus[k, i] * moved_P[k]
        out[i] += scale * (dx[i] * row + across)


@numba.njit(cache=True, fastmath=_FAST)
def _moves(dirs, j):
    """Whether direction j moves the wheels or scales the residual's nodes (then R's slopes enter dR)."""
    return dirs.dV[j] != 0.0 or dirs.rho[j] != 0.0 or dirs.offset[j]


@numba.njit(cache=True, fastmath=_FAST)
def _probe_residual(x, trk, wk, probes, R_p, S_p):
    """R_p[p, w] = R(x_p, x_w) at the rail probes and S_p[p, w] its slopes, shared by the directions: beam,
    R = T(x_p - x_w) - T(x_p + x_w), S_p = (sign(x_p - x_w) T'(|x_p - x_w|), T'(x_p + x_w)); Hermite track,
    S_p[p, w, 0] = dR/dx_w."""
    npr, W = R_p.shape
    length, residual, element, basis = trk.params[1], trk.residual, wk.element, wk.basis
    probe_x, probe_element, probe_basis = probes.x, probes.element, probes.basis
    for p in range(npr):
        xp = probe_x[p]
        for w in range(W):
            value, minus_slope, plus_slope = 0.0, 0.0, 0.0
            if trk.kind == SINE:
                if 0.0 <= x[w] <= length and 0.0 <= xp <= length:  # zero off the section (or segment)
                    h, values, slopes = trk.params[2], trk.residual[0], trk.residual[1]
                    minus, plus = xp - x[w], xp + x[w]
                    value = (hermite_table(abs(minus), h, values, slopes, False)
                             - hermite_table(plus, h, values, slopes, False))
                    minus_slope = np.sign(minus) * hermite_table(abs(minus), h, values, slopes, True)
                    plus_slope = hermite_table(plus, h, values, slopes, True)
            elif element[w] >= 0 and probe_element[p] >= 0:
                q, e = 2 * probe_element[p], 2 * element[w]
                for c in range(4):
                    t, dt = 0.0, 0.0
                    for b in range(4):
                        t += residual[q + c, e + b] * basis[w, b]
                        dt += residual[q + c, e + b] * basis[w, 4 + b]
                    value += probe_basis[p, c] * t
                    minus_slope += probe_basis[p, c] * dt
            R_p[p, w] = value
            S_p[p, w, 0], S_p[p, w, 1] = minus_slope, plus_slope


@numba.njit(cache=True, fastmath=_FAST)
def _probe_residual_derivative(x, dx, trk, probes, dirs, j, S_p, dR_p):
    """dR_p of direction j: the wheels moved by dx, the beam's nodes scaled by rho and its table by dT."""
    npr, W = dR_p.shape
    length, rho, probe_x, table, dT = trk.params[1], dirs.rho[j], probes.x, dirs.table[j], dirs.dT
    for p in range(npr):
        xp = probe_x[p]
        for w in range(W):
            if trk.kind == SINE:
                value = 0.0
                if 0.0 <= x[w] <= length and 0.0 <= xp <= length:
                    minus, plus = xp - x[w], xp + x[w]
                    value = (-dx[w] + rho * minus) * S_p[p, w, 0] - (dx[w] + rho * plus) * S_p[p, w, 1]
                    if table:
                        h = trk.params[2]
                        value += (hermite_table(abs(minus), h, dT[j, 0], dT[j, 1], False)
                                  - hermite_table(plus, h, dT[j, 0], dT[j, 1], False))
                dR_p[p, w] = value
            else:
                dR_p[p, w] = S_p[p, w, 0] * dx[w]


# --- the pseudo-loads ------------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=_FAST)
def _loaded_modes(x, wk, P, shapes, loaded):
    """What the directions' modal loads dPhi P share: loaded = (Phi P, Phi' P, Phi' (x P))."""
    np.dot(P, wk.Phi, loaded[0])
    if shapes:
        np.dot(P, wk.dPhi, loaded[1])
        np.dot(x * P, wk.dPhi, loaded[2])


@numba.njit(cache=True, fastmath=_FAST)
def _modal_load(dirs, j, t, u, v, nq, alpha, gamma, wk, P, loaded, L_A):
    """The modal slot of direction j's pseudo-load at the state (u, v): L_A = -(dD A' + d(omega^2) A) + dPhi P,
    dPhi P = alpha Phi P + Phi' ((dx0 + t dV + gamma x) P) from the shared ``loaded``."""
    if dirs.modal[j]:
        dD, dw2 = dirs.dD[j], dirs.dw2[j]
        for n in range(L_A.size):
            L_A[n] = -(dD[n] * v[nq + n] + dw2[n] * u[nq + n])
    else:
        L_A[:] = 0.0
    b = t * dirs.dV[j]
    if alpha != 0.0 or b != 0.0 or gamma != 0.0:
        for n in range(L_A.size):
            L_A[n] += alpha * loaded[0, n] + b * loaded[1, n] + gamma * loaded[2, n]
    if dirs.offset[j]:
        L_A += np.dot(dirs.dx0[j] * P, wk.dPhi)


@numba.njit(cache=True, fastmath=_FAST)
def _vehicle_load(veh, dirs, j, q, vq, aq, z, zd, zdd, L_q, L_w):
    """The vehicle matrices' part of direction j's pseudo-load, added to L_q and L_w (the matrices that do not
    move, dirs.nonzero[j], skipped):

        L_q += -(dM q'' + dC q' + dK q) + dKc z + dCc z',   L_w += dP_s - dk1 z - dc1 z' - dm z'' + dKc^T q + dCc^T q'"""
    nz, dofs, wheels = dirs.nonzero[j], veh.dofs, veh.wheels
    dPs, dk1, dc1, dm = dirs.dPs[j], dirs.dk1[j], dirs.dc1[j], dirs.dm[j]
    for w in range(z.size):
        L_w[w] += dPs[w] - dk1[w] * z[w] - dc1[w] * zd[w] - dm[w] * zdd[w]
    if nz[0]:
        _block_dot(dirs.dM[j], aq, L_q, dofs, dofs, AS_IS, -1.0, 1.0)
    if nz[1]:
        _block_dot(dirs.dC[j], vq, L_q, dofs, dofs, AS_IS, -1.0, 1.0)
    if nz[2]:
        _block_dot(dirs.dK[j], q, L_q, dofs, dofs, AS_IS, -1.0, 1.0)
    if nz[3]:
        _block_dot(dirs.dKc[j], q, L_w, dofs, wheels, TRANSPOSED, 1.0, 1.0)
        _block_dot(dirs.dKc[j], z, L_q, dofs, wheels, AS_IS, 1.0, 1.0)
    if nz[4]:
        _block_dot(dirs.dCc[j], vq, L_w, dofs, wheels, TRANSPOSED, 1.0, 1.0)
        _block_dot(dirs.dCc[j], zd, L_q, dofs, wheels, AS_IS, 1.0, 1.0)


@numba.njit(cache=True, fastmath=_FAST)
def _pseudo(veh, trk, s, wk, dirs, j, t, x, u, v, a, nq, z, zd, zdd, P, r1, r2, r3, prod, loaded, slopes_plus,
            sum_k, sum_w, L_q, L_w, L_A, L_d):
    """The pseudo-load -dR/dp of direction j at the primal state (u, v, a) of time t (module docstring),
    in the slots (L_q, L_w, L_A, L_d); L_w is the direct dP."""
    W = x.size
    V, e, dV = s.V, s.e, dirs.dV[j]
    alpha, beta, gamma = dirs.shape[j, 0], dirs.shape[j, 1], dirs.shape[j, 2]
    dx0 = dirs.dx0[j]
    L_q[:] = 0.0
    L_w[:] = 0.0
    if dV != 0.0 or dirs.offset[j] or alpha != 0.0 or beta != 0.0 or gamma != 0.0:  # the wheels' kinematics move
        c0, c1, c2 = alpha, alpha + beta, alpha + 2 * beta
        dz, dzd = np.empty(W), np.empty(W)
        k1, cw, m = veh.k1, veh.c1, veh.m
        for w in range(W):  # wheel by wheel: no temporaries
            dx = dx0[w] + t * dV
            sc = dx + gamma * x[w]
            dPA = c0 * prod[0, w] + sc * prod[1, w]
            dPV = c0 * prod[4, w] + sc * prod[5, w]
            dPAA = c0 * prod[7, w] + sc * prod[8, w]
            dz[w] = dPA + r1[w] * dx
            dzd[w] = dPV + dV * r1[w] + V * r2[w] * dx
            dzdd = dPAA + 2 * V * dV * r2[w] + V * V * r3[w] * dx
            if e != 0.0:
                ddPA = c1 * prod[1, w] + sc * prod[2, w]
                ddPV = c1 * prod[5, w] + sc * prod[6, w]
                dddPA = c2 * prod[2, w] + sc * prod[3, w]
                dzd[w] += e * (dV * prod[1, w] + V * ddPA)
                dzdd += e * (2 * dV * prod[5, w] + 2 * V * ddPV + 2 * V * dV * prod[2, w] + V * V * dddPA)
            L_w[w] = -(k1[w] * dz[w] + cw[w] * dzd[w] + m[w] * dzdd)
        _block_dot(veh.Kc, dz, L_q, veh.dofs, veh.wheels, AS_IS, 1.0, 0.0)
        _block_dot(veh.Cc, dzd, L_q, veh.dofs, veh.wheels, AS_IS, 1.0, 1.0)
    if dirs.vehicle[j]:
        _vehicle_load(veh, dirs, j, u[:nq], v[:nq], a[:nq], z, zd, zdd, L_q, L_w)
    _modal_load(dirs, j, t, u, v, nq, alpha, gamma, wk, P, loaded, L_A)
    L_d[:] = 0.0
    if s.correction and (_moves(dirs, j) or dirs.table[j]):
        _residual_load(x, dx0 + t * dV, trk, wk, dirs, j, slopes_plus, sum_k, sum_w, P, 1.0, L_d)


@numba.njit(cache=True, fastmath=_FAST)
def _signals(x, veh, trk, s, wk, probes, carbody, u, a, nq, P, R_p, S_p, y):
    """y = [car-body accelerations | unloading rates (P_s - P)/P_s | rail deflections Phi_p^T A + R_p P] at a
    state with the wheels at x; with the correction R_p and its slopes S_p first (_probe_residual)."""
    nv, W = carbody.size, P.size
    N = probes.Phi.shape[0]
    if s.correction:
        _probe_residual(x, trk, wk, probes, R_p, S_p)
    for k in range(nv):
        y[k] = a[carbody[k]]
    for w in range(W):
        y[nv + w] = (veh.Ps[w] - P[w]) / veh.Ps[w]
    if probes.x.size:
        rail, residual = np.dot(u[nq:nq + N], probes.Phi), np.dot(R_p, P)
        for k in range(rail.size):
            y[nv + W + k] = rail[k] + residual[k]


@numba.njit(cache=True, fastmath=_FAST)
def _wheels_T(veh, s, wk, nq, P_bar, lam):
    """The transpose of the state-linear part of compiled._wheels' P for K adjoints: adds the adjoint of each
    row of P_bar (K, W) to that of its state, lam[k] = (u_bar, v_bar, a_bar) (K, 3, size), with z_bar = -k1
    P_bar, z'_bar = -c1 P_bar, z''_bar = -m P_bar:

        q: u_bar += Kc P_bar, v_bar += Cc P_bar;   d: u_bar += z_bar
        A: u_bar += Phi z_bar (+ V Phi' z'_bar + V^2 Phi'' z''_bar),  v_bar += Phi z'_bar (+ 2 V Phi' z''_bar),
           a_bar += Phi z''_bar   (the terms in brackets in the full formulation)"""
    K, (W, N) = P_bar.shape[0], wk.Phi.shape
    full, V = s.e != 0.0, s.V
    t_q, t_v = np.empty((K, nq)), np.empty((K, nq))
    _rows_dot(veh.Kc, P_bar, veh.dofs, veh.wheels, AS_IS, t_q, 1.0, 0.0)
    _rows_dot(veh.Cc, P_bar, veh.dofs, veh.wheels, AS_IS, t_v, 1.0, 0.0)
    bars = np.empty((3, K, W))  # z_bar, z'_bar, z''_bar
    for k in range(K):
        for w in range(W):
            bars[0, k, w] = -veh.k1[w] * P_bar[k, w]
            bars[1, k, w] = -veh.c1[w] * P_bar[k, w]
            bars[2, k, w] = -veh.m[w] * P_bar[k, w]
    to_A = np.zeros((3, K, N))  # into u_bar, v_bar, a_bar of the modes
    _times(bars[0], wk.Phi, to_A[0], 1.0, 0.0)
    _times(bars[1], wk.Phi, to_A[1], 1.0, 0.0)
    _times(bars[2], wk.Phi, to_A[2], 1.0, 0.0)
    if full:
        _times(bars[1], wk.dPhi, to_A[0], V, 1.0)
        _times(bars[2], wk.ddPhi, to_A[0], V * V, 1.0)
        _times(bars[2], wk.dPhi, to_A[1], 2.0 * V, 1.0)
    for k in range(K):  # loops, not assignments of arrays to slices (compiled.py's note)
        for m in range(nq):
            lam[k, 0, m] += t_q[k, m]
            lam[k, 1, m] += t_v[k, m]
        for n in range(N):
            for r in range(3):
                lam[k, r, nq + n] += to_A[r, k, n]
        for w in range(W):
            lam[k, 0, nq + N + w] += bars[0, k, w]


# --- the sweeps ------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=_FAST)
def _shared_by_directions(x, shift, trk, s, wk, dirs, P, slopes_plus):
    """What the pseudo-loads of every direction share at a state, its wheels at x = x0 + shift: the residual's
    slopes at the wheels with the nodes and Hermite weights of the distinct sums x_i + x_j (sum_k, sum_w;
    _residual_slopes, when a direction needs them) and the loaded modes (_loaded_modes)."""
    N = trk.Lam.size
    sum_k, sum_w = np.zeros(wk.sums.size, dtype=np.int64), np.empty((wk.sums.size, 8))
    if s.correction and (dirs.slopes or np.any(dirs.table)):
        _residual_slopes(x, shift, trk, wk, slopes_plus, sum_k, sum_w)
    loaded = np.zeros((3, N))
    _loaded_modes(x, wk, P, dirs.shapes, loaded)
    return sum_k, sum_w, loaded


@numba.njit(cache=True, fastmath=_FAST)
def _at_state(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r, dr, ddr, r3, z, zd, zdd, P, prod,
              slopes_plus, loads, R_p, S_p, y):
    """At a primal state whose operator wk is formed: its wheels (z, z', z'', P), the products and slopes
    the pseudo-loads need, the pseudo-loads of every direction (loads: L_q | L_w | L_A | L_d per row) and
    the signals y."""
    N, W = trk.Lam.size, veh.x0.size
    x = veh.x0 + s.V * t
    _at_wheels(wk, u, v, a, nq, s.e != 0.0, dirs.shapes, prod)
    _wheels(veh, s, u, v, nq, prod, r, dr, ddr, veh.Ps, z, zd, zdd, P)
    sum_k, sum_w, loaded = _shared_by_directions(x, s.V * t, trk, s, wk, dirs, P, slopes_plus)
    for j in range(loads.shape[0]):
        L = loads[j]
        _pseudo(veh, trk, s, wk, dirs, j, t, x, u, v, a, nq, z, zd, zdd, P, dr, ddr, r3, prod, loaded, slopes_plus,
                sum_k, sum_w, L[:nq], L[nq:nq + W], L[nq + W:nq + W + N], L[nq + W + N:])
    _signals(x, veh, trk, s, wk, probes, carbody, u, a, nq, P, R_p, S_p, y)


@numba.njit(cache=True, fastmath=_FAST)
def _signal_tangents(veh, trk, s, wk, dirs, probes, carbody, t, u, du, da, nq, P, dP, R_p, S_p, dY):
    """dY (P, ny) of every direction at a state: from its tangent (du, da) and dP (P, W), the tangent of the
    wheel forces, and the direct terms (the static loads' and the probes' shapes and residual)."""
    nv, W, N, n_p = carbody.size, P.size, probes.Phi.shape[0], probes.x.size
    for j in range(du.shape[0]):  # loops, not assignments of arrays to slices (compiled.py's note)
        for k in range(nv):
            dY[j, k] = da[j, carbody[k]]
        for w in range(W):
            dY[j, nv + w] = -dP[j, w] / veh.Ps[w]
    rail, probe_Phi = np.empty((du.shape[0], n_p)), probes.Phi  # Phi_p^T dA + R_p dP (a few probes: loops)
    for j in range(du.shape[0]):
        for k in range(n_p):
            total = 0.0
            for n in range(N):
                total += probe_Phi[n, k] * du[j, nq + n]
            for w in range(W):
                total += R_p[k, w] * dP[j, w]
            rail[j, k] = total
    x, dR_p = veh.x0 + s.V * t, np.empty(R_p.shape)
    for j in range(du.shape[0]):
        if dirs.vehicle[j]:
            for w in range(W):
                dY[j, nv + w] += P[w] * dirs.dPs[j, w] / veh.Ps[w] ** 2
        if n_p and (dirs.shape[j, 0] != 0.0 or dirs.shape[j, 2] != 0.0):
            shape_term = np.dot(u[nq:nq + N], probes.dPhi[j])
            for k in range(n_p):
                rail[j, k] += shape_term[k]
        if n_p and s.correction and (_moves(dirs, j) or dirs.table[j]):
            _probe_residual_derivative(x, dirs.dx0[j] + t * dirs.dV[j], trk, probes, dirs, j, S_p, dR_p)
            residual_term = np.dot(dR_p, P)
            for k in range(n_p):
                rail[j, k] += residual_term[k]
        for k in range(n_p):
            dY[j, nv + W + k] = rail[j, k]


@numba.njit(cache=True)
def at_time(t, r, dr, ddr, r3, u, v, a, du, dv, da, nq, veh, trk, s, wk, dirs, probes, carbody, loads, y, dY):
    """At one state of time t (the start): the pseudo-loads of every direction (``loads``, rows L_q | L_w |
    L_A | L_d), the signals y and, for the tangents (du, dv, da) (P, size), their derivatives dY (P, ny)."""
    N, W = trk.Lam.size, veh.x0.size
    _operator(s.V * t, veh, trk, s, wk, _kept(dirs), *shapes_only(N, W))
    z, zd, zdd, P = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    _at_state(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r, dr, ddr, r3, z, zd, zdd, P, prod,
              slopes_plus, loads, R_p, S_p, y)
    zero, dP = np.zeros(W), np.empty((du.shape[0], W))
    for j in range(du.shape[0]):  # dP: the tangent's wheel forces (compiled._wheels, linear) and the direct dP
        _at_wheels(wk, du[j], dv[j], da[j], nq, s.e != 0.0, False, prod)
        _wheels(veh, s, du[j], dv[j], nq, prod, zero, zero, zero, zero, z, zd, zdd, dP[j])
        for w in range(W):
            dP[j, w] += loads[j, nq + w]
    _signal_tangents(veh, trk, s, wk, dirs, probes, carbody, t, u, du, da, nq, P, dP, R_p, S_p, dY)


@numba.njit(cache=True)
def primal(times, load_q, load_w, state, nq, veh, trk, s, wk, probes, carbody, rows, signals, solved):
    """The primal steps (compiled._advance) on state = (u, v, a) (3, size) in place: the signals at the
    recorded steps ``rows`` into ``signals`` (with the wheel forces of the step's solve) and, when solved has a
    row per step, each step's solved unknowns (before its Newmark update; :func:`replay` makes the states of
    them). Returns the index of the first step whose state is not finite, -1 for none."""
    N, W = trk.Lam.size, veh.x0.size
    u, v, a = state[0], state[1], state[2]
    new, P = np.empty(u.size), np.empty(W)
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    row = 0
    for i in range(times.size):
        if not _step(s.V * times[i], veh, trk, s, wk, u, v, a, nq, load_q[i], load_w[i], KEPT_PHI, new, P):
            return i
        if solved.shape[0] == times.size:
            for k in range(u.size):
                solved[i, k] = new[k]
        _newmark_update(u, v, a, new, nq + N, s)
        if row < rows.size and rows[row] == i:
            _signals(wk.x, veh, trk, s, wk, probes, carbody, u, a, nq, P, R_p, S_p, signals[row])
            row += 1
    return -1


@numba.njit(cache=True)
def replay(solved, dynamic, s, states):
    """The states of a run from its solved unknowns (primal's ``solved``): states[0] = (u, v, a) (3, size) in,
    states[i + 1] that after step i's Newmark update of solved[i] (compiled._newmark_update, the same arithmetic
    as the run's, so the same states)."""
    u, v, a = states[0, 0].copy(), states[0, 1].copy(), states[0, 2].copy()
    for i in range(solved.shape[0]):
        _newmark_update(u, v, a, solved[i], dynamic, s)
        for k in range(u.size):
            states[i + 1, 0, k], states[i + 1, 1, k], states[i + 1, 2, k] = u[k], v[k], a[k]


P_NORM = 8.0  # exponent of the p-norm outputs (runtime/studies/sensitivities.py): a smooth stand-in for a peak


@numba.njit(cache=True)
def _sums(w, y, square):
    """square[0] += w y^2 (the rms), square[1] += w max(y, 0)^P_NORM (the p-norm), per signal."""
    for k in range(y.size):
        square[0, k] += w[k] * y[k] * y[k]
        if y[k] > 0.0:
            square[1, k] += w[k] * y[k] ** P_NORM


@numba.njit(cache=True)
def _slopes(w, y, dY, cross):
    """cross[0, k] += w y dy/dp, cross[1, k] += w max(y, 0)^(P_NORM - 1) dy/dp: the sums' derivatives over p."""
    for k in range(y.size):
        g0, g1 = w[k] * y[k], w[k] * y[k] ** (P_NORM - 1.0) if y[k] > 0.0 else 0.0
        for j in range(dY.shape[0]):
            cross[0, k, j] += g0 * dY[j, k]
            cross[1, k, j] += g1 * dY[j, k]


@numba.njit(cache=True)
def forward(times, r, dr, ddr, r3, load_q, load_w, u, v, a, du, dv, da, nq, veh, trk, s, wk, dirs, probes, carbody,
            rows, window, square, cross):
    """Steps times (the primal in place on u, v, a; the P tangents on du, dv, da (P, size)) and, at the
    recorded steps ``rows`` (window weights window[row]), sums the outputs' norms (:func:`_sums`) into square
    and cross.
    Returns the index of the first step whose state is not finite, -1 for none."""
    N, W = trk.Lam.size, veh.x0.size
    Pn = du.shape[0]
    f_q, w, b_A, b_d = np.empty((Pn, nq)), np.empty((Pn, W)), np.empty((Pn, N)), np.empty((Pn, W))
    q, A, d, dP, new = np.empty((Pn, nq)), np.empty((Pn, N)), np.empty((Pn, W)), np.empty((Pn, W)), np.empty(u.size)
    modal, at = np.empty((3, Pn, N)), np.zeros((6, Pn, W))  # (at[2], at[4], at[5] only formed in the full formulation)
    z, zd, zdd, P = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    loads = np.empty((Pn, nq + 2 * W + N))
    y, dY = np.empty(square.shape[1]), np.empty((Pn, square.shape[1]))
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    row = 0
    for i in range(times.size):
        t = times[i]
        if not _step(s.V * t, veh, trk, s, wk, u, v, a, nq, load_q[i], load_w[i], _kept(dirs), new, P):
            return i
        _newmark_update(u, v, a, new, nq + N, s)
        _at_state(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r[i], dr[i], ddr[i], r3[i], z, zd, zdd, P,
                  prod, slopes_plus, loads, R_p, S_p, y)
        recorded = row < rows.size and rows[row] == i
        if recorded:
            _sums(window[row], y, square)
        if Pn:  # every direction's step at once, with the same operator
            _predict(s, trk, du, dv, da, nq, modal, b_A)
            for j in range(Pn):  # loops, not assignments of arrays to slices
                for k in range(N):
                    b_A[j, k] += loads[j, nq + W + k]
            _products(wk, trk, modal, b_A, s.e != 0.0, at)
            _rhs(veh, s, du, dv, da, nq, at, f_q, w)
            for j in range(Pn):
                for k in range(nq):
                    f_q[j, k] += loads[j, k]
                for k in range(W):
                    w[j, k] += loads[j, nq + k]
                    b_d[j, k] = loads[j, nq + W + N + k]
            _solve(veh, trk, s, wk, at, modal[2], f_q, w, b_d, q, A, d, dP)
        for j in range(Pn):
            for k in range(nq):
                new[k] = q[j, k]
            for k in range(N):
                new[nq + k] = A[j, k]
            for k in range(W):
                new[nq + N + k] = d[j, k]
            _newmark_update(du[j], dv[j], da[j], new, nq + N, s)
        if recorded:
            _signal_tangents(veh, trk, s, wk, dirs, probes, carbody, t, u, du, da, nq, P, dP, R_p, S_p, dY)
            _slopes(window[row], y, dY, cross)
            row += 1
    return -1


@numba.njit(cache=True, fastmath=_FAST)
def _signal_T(veh, trk, s, wk, dirs, probes, carbody, entry, g, t, u, nq, P, loads, direct, R_p, S_p, u_bar, a_bar,
              grad):
    """Seed g on the signal ``entry`` at a state: its adjoint goes to the state's A and car-body accelerations
    (u_bar, a_bar) and its direct terms to grad (P,), loads[:, direct:direct + W] being the direct dP.
    Returns P_bar, the adjoint of the wheel forces, for the caller to take back to the state."""
    nv, W, N = carbody.size, veh.x0.size, trk.Lam.size
    x = veh.x0 + s.V * t
    P_bar = np.zeros(W)
    if entry < nv:
        a_bar[carbody[entry]] += g
    elif entry < nv + W:
        w = entry - nv
        P_bar[w] = -g / veh.Ps[w]
        vehicle, dPs = dirs.vehicle, dirs.dPs
        for j in range(grad.size):
            grad[j] += P_bar[w] * loads[j, direct + w]
            if vehicle[j]:
                grad[j] += g * P[w] * dPs[j, w] / veh.Ps[w] ** 2
    else:
        p = entry - nv - W
        for n in range(N):  # loops, not assignments of arrays to slices (compiled.py's note)
            u_bar[nq + n] += g * probes.Phi[n, p]
        for w in range(W):
            P_bar[w] = g * R_p[p, w]
        dR_p = np.empty(R_p.shape)
        probe_dPhi, dx0, dV = probes.dPhi, dirs.dx0, dirs.dV
        for j in range(grad.size):
            grad[j] += (g * np.dot(u[nq:nq + N], np.ascontiguousarray(probe_dPhi[j, :, p]))
                        + np.dot(P_bar, loads[j, direct:direct + W]))
            if s.correction:
                _probe_residual_derivative(x, dx0[j] + t * dV[j], trk, probes, dirs, j, S_p, dR_p)
                grad[j] += g * np.dot(dR_p[p], P)
    return P_bar


@numba.njit(cache=True, fastmath=_FAST)
def _newmark_T(lam_u, lam_v, lam_a, dynamic, s, new_bar):
    """The transpose of compiled._newmark_update: the adjoint (lam_u, lam_v, lam_a) of the new state, in
    place, becomes that of the old one, and new_bar that of the solved unknowns."""
    for m in range(dynamic):
        acc = lam_a[m] + s.dt * s.gamma * lam_v[m]
        new_bar[m] = lam_u[m] + s.a0 * acc
        lam_u[m] = -s.a0 * acc
        lam_a[m] = s.dt * (1.0 - s.gamma) * lam_v[m] - s.a3 * acc
        lam_v[m] = lam_v[m] - s.a2 * acc
    for m in range(dynamic, lam_u.size):  # algebraic
        new_bar[m] = lam_u[m]
        lam_u[m], lam_v[m], lam_a[m] = 0.0, 0.0, 0.0


@numba.njit(cache=True)
def adjoint(times, r, dr, ddr, r3, states, nq, veh, trk, s, wk, dirs, probes, carbody, recorded, entries, seeds,
            lam, grad):
    """Backward over a segment: states[i] = (u, v, a) (3, size) of the primal at times[i], i = 0..n; lam (K, 3,
    size) the adjoint of state n in, of state 0 out, for the K signal entries ``entries``; recorded[i] >= 0
    the row of ``seeds`` (rows, K) that seeds state i. The contributions of steps 1..n and of the seeds of
    states 1..n go to grad (K, P)."""
    N, W = trk.Lam.size, veh.x0.size
    Pn, n_dyn = grad.shape[1], nq + N
    size = states.shape[2]
    z, zd, zdd, P = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    loads = np.empty((Pn, nq + 2 * W + N))
    y = np.empty(carbody.size + W + probes.x.size)
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    K = lam.shape[0]  # the entries' adjoints together: the transposed solve takes them as rows
    q_bar, A_bar, d_bar = np.empty((K, nq)), np.empty((K, N)), np.empty((K, W))
    f_bar, w_bar, bA_bar, bd_bar = np.empty((K, nq)), np.empty((K, W)), np.empty((K, N)), np.empty((K, W))
    slots, P_bar, new_bar = np.empty((K, loads.shape[1])), np.empty((K, W)), np.empty(size)
    for i in range(times.size - 1, 0, -1):
        t = times[i]
        u, v, a = states[i, 0], states[i, 1], states[i, 2]
        _operator(s.V * t, veh, trk, s, wk, _kept(dirs), *shapes_only(N, W))
        _at_state(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r[i], dr[i], ddr[i], r3[i], z, zd, zdd, P,
                  prod, slopes_plus, loads, R_p, S_p, y)
        if recorded[i] >= 0:  # the seeds of the state's signals, the wheel forces' back to the state at once
            forces = False  # whether a seeded signal reads the wheel forces (a car body's acceleration does not)
            for k in range(K):
                g = seeds[recorded[i], k]
                for w in range(W):
                    P_bar[k, w] = 0.0
                if g != 0.0:
                    seeded = _signal_T(veh, trk, s, wk, dirs, probes, carbody, entries[k], g, t, u, nq, P, loads,
                                       nq, R_p, S_p, lam[k, 0], lam[k, 2], grad[k])
                    for w in range(W):
                        P_bar[k, w] = seeded[w]
                        forces = forces or seeded[w] != 0.0
            if forces:
                _wheels_T(veh, s, wk, nq, P_bar, lam)
        for k in range(K):
            _newmark_T(lam[k, 0], lam[k, 1], lam[k, 2], n_dyn, s, new_bar)
            for m in range(nq):
                q_bar[k, m] = new_bar[m]
            for m in range(N):
                A_bar[k, m] = new_bar[nq + m]
            for m in range(W):
                d_bar[k, m] = new_bar[n_dyn + m]
        _solve_T(veh, trk, s, wk, q_bar, A_bar, d_bar, f_bar, w_bar, bA_bar, bd_bar)
        for k in range(K):  # the slots in the loads' order (L_q | L_w | L_A | L_d): grad += slots loads^T
            for m in range(nq):
                slots[k, m] = f_bar[k, m]
            for m in range(W):
                slots[k, nq + m] = w_bar[k, m]
                slots[k, nq + W + N + m] = bd_bar[k, m]
            for m in range(N):
                slots[k, nq + W + m] = bA_bar[k, m]
        _times_T(slots, loads, grad, 1.0, 1.0)
        _rhs_T(veh, trk, s, wk, f_bar, w_bar, bA_bar, nq, lam)


# --- Hertz contact ---------------------------------------------------------------------------------
# The state is [q; A; z; delta] (runtime.step.coupling); a row of ``loads`` is L_q | L_z | L_A | L_delta | p_G,
# p_G = dP/dp at fixed delta (the Hertz constant's); the tangent of the contact force is dP = D ddelta + p_G.

@numba.njit(cache=True, fastmath=_FAST)
def _pseudo_hertz(veh, trk, s, wk, dirs, j, t, x, u, v, a, nq, P, delta_s, G, r1, prod, loaded, slopes_plus,
                  sum_k, sum_w, L_q, L_z, L_A, L_d, p_G):
    """The pseudo-load -dR/dp of direction j with Hertz contact at the state (u, v, a) of time t, R the rows
    of runtime.step.coupling's Hertz system: with P = 2 (delta/G)^(3/2) and delta_s = G (P_s/2)^(2/3),

        L_q = -(dM q'' + dC q' + dK q - dKc z - dCc z'),   L_z = dP_s - dm z'' - dc1 z' - dk1 z + dKc^T q + dCc^T q'
        L_A = -(dD A' + d(omega^2) A) + dPhi P,   L_delta = ddelta_s - dPhi^T A - dr - dR P,   p_G = -3/2 P dG/G"""
    N, W = trk.Lam.size, x.size
    n = nq + N
    alpha, gamma = dirs.shape[j, 0], dirs.shape[j, 2]
    dx = dirs.dx0[j] + t * dirs.dV[j]
    sc = dx + gamma * x
    dG = dirs.dG[j]
    for w in range(W):  # loops, not assignments of arrays to slices (compiled.py's note)
        p_G[w] = -1.5 * (dG / G) * P[w]
        L_d[w] = delta_s[w] * (dG / G) - (alpha * prod[0, w] + sc[w] * prod[1, w] + r1[w] * dx[w])
        if dirs.vehicle[j]:
            L_d[w] += (2.0 / 3.0) * delta_s[w] * dirs.dPs[j, w] / veh.Ps[w]
    L_q[:] = 0.0
    L_z[:] = 0.0
    if dirs.vehicle[j]:
        _vehicle_load(veh, dirs, j, u[:nq], v[:nq], a[:nq], u[n:n + W], v[n:n + W], a[n:n + W], L_q, L_z)
    _modal_load(dirs, j, t, u, v, nq, alpha, gamma, wk, P, loaded, L_A)
    if s.correction and (_moves(dirs, j) or dirs.table[j]):
        _residual_load(x, dx, trk, wk, dirs, j, slopes_plus, sum_k, sum_w, P, -1.0, L_d)


@numba.njit(cache=True, fastmath=_FAST)
def _at_state_hertz(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r1, delta_s, G, P, D, prod,
                    slopes_plus, loads, R_p, S_p, y):
    """As _at_state, with Hertz contact (wk formed by compiled._operator_hertz): the contact forces P and
    their stiffness D = dP/d delta, the pseudo-loads of every direction and the signals y."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    x = veh.x0 + s.V * t
    k = 2.0 / G**1.5
    for w in range(W):
        d = u[n + w]
        P[w] = k * d**1.5 if d > 0.0 else 0.0
        D[w] = 1.5 * k * np.sqrt(d) if d > 0.0 else 0.0
    A = u[nq:nq + N]
    prod[0] = np.dot(wk.Phi, A)
    if dirs.shapes:
        prod[1] = np.dot(wk.dPhi, A)
    sum_k, sum_w, loaded = _shared_by_directions(x, s.V * t, trk, s, wk, dirs, P, slopes_plus)
    for j in range(loads.shape[0]):
        L = loads[j]
        _pseudo_hertz(veh, trk, s, wk, dirs, j, t, x, u, v, a, nq, P, delta_s, G, r1, prod, loaded, slopes_plus,
                      sum_k, sum_w, L[:nq], L[nq:nq + W], L[nq + W:n], L[n:n + W], L[n + W:])
    _signals(x, veh, trk, s, wk, probes, carbody, u, a, nq, P, R_p, S_p, y)


@numba.njit(cache=True, fastmath=_FAST)
def _contact_factor(wk, D, lu, pivots):
    """The LU factors of I + T D, the contact's part of the tangent step (T = wk.system, the step's flexibility)."""
    W, system = D.size, wk.system
    for i in range(W):
        for k in range(W):
            lu[i, k] = system[i, k] * D[k] + (1.0 if i == k else 0.0)
    _lu_factor(lu, pivots)


@numba.njit(cache=True, fastmath=_FAST)
def _tangent_hertz(veh, trk, s, wk, nq, du, dv, da, L, D, lu, pivots, new):
    """The tangent of compiled._step_hertz: the Hertz step's elimination with the loads L, and the contact
    linearised, (I + T D) ddelta = c - T p_G, dP = D ddelta + p_G; the new [dq; dA; dz; ddelta] into ``new``."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    f_q, f_z, b_A, y, z_k, L_b = np.empty(nq), np.empty(W), np.empty(N), np.empty(nq), np.empty(W), np.empty(N)
    _rhs_hertz(veh, trk, s, du, dv, da, nq, f_q, f_z, b_A)
    f_q += L[:nq]
    f_z += L[nq:nq + W]
    b_A += L[nq + W:n]
    p_G = L[n + W:]
    at_wheels = _eliminate_hertz(veh, trk, wk, f_q, f_z, b_A, y, z_k, L_b)
    c = L[n:n + W] + z_k - at_wheels - np.dot(wk.system, p_G)
    _lu_solve(lu, pivots, c)
    _finish_hertz(veh, trk, wk, y, z_k, L_b, D * c + p_G, new[:nq], new[nq:nq + N], new[nq + N:n])
    for w in range(W):
        new[n + w] = c[w]


@numba.njit(cache=True, fastmath=_FAST)
def _rhs_hertz_T(veh, trk, s, f_bar, fz_bar, bA_bar, nq, u_bar, v_bar, a_bar):
    """The transpose of compiled._rhs_hertz, added to (u_bar, v_bar, a_bar) (q, A and z entries)."""
    W = fz_bar.size
    mu_q, cu_q, t_q, t_w = np.empty(nq), np.empty(nq), np.empty(nq), np.empty(W)
    _block_dot(veh.M, f_bar, mu_q, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    _block_dot(veh.C, f_bar, cu_q, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)
    _block_dot(veh.Cc, fz_bar, t_q, veh.dofs, veh.wheels, AS_IS, 1.0, 0.0)
    cu_q -= t_q
    _block_dot(veh.Cc, f_bar, t_w, veh.dofs, veh.wheels, TRANSPOSED, 1.0, 0.0)
    mu = np.concatenate((mu_q, bA_bar, veh.m * fz_bar))
    cu = np.concatenate((cu_q, trk.D * bA_bar, veh.c1 * fz_bar - t_w))
    for k in range(mu.size):
        u_bar[k] += s.a0 * mu[k] + s.a1 * cu[k]
        v_bar[k] += s.a2 * mu[k] + s.a4 * cu[k]
        a_bar[k] += s.a3 * mu[k] + s.a5 * cu[k]


@numba.njit(cache=True, fastmath=_FAST)
def _step_T_hertz(veh, trk, s, wk, nq, new_bar, D, lu, pivots, loads, u_bar, v_bar, a_bar, grad):
    """The transpose of _tangent_hertz: the adjoint new_bar of [q; A; z; delta] back to the state's (added to
    u_bar, v_bar, a_bar), and the pseudo-loads' part of the gradient into grad (P,). _tangent_hertz's and
    compiled._finish_hertz's and _eliminate_hertz's lines in reverse order."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    q_bar, A_bar, z_bar = new_bar[:nq], new_bar[nq:nq + N], new_bar[nq + N:n].copy()
    t_w, t_q = np.empty(W), np.empty(nq)
    _block_dot(veh.Z, q_bar, t_w, veh.dofs, veh.wheels, TRANSPOSED, 1.0, 0.0)  # q = y + Z z
    z_bar += t_w
    y_bar = q_bar.copy()
    _block_dot(veh.Xinv, z_bar, t_w, veh.wheels, veh.wheels, TRANSPOSED, 1.0, 0.0)  # z = z_k - X^-1 P, A = L_b + Lambda^-1 Phi P
    P_bar = np.dot(wk.Phi, trk.inv_lam * A_bar) - t_w
    c_bar = new_bar[n:] + D * P_bar  # dP = D ddelta + p_G
    pG_bar = P_bar.copy()
    _lu_solve_transposed(lu, pivots, c_bar)  # ddelta = (I + T D)^-1 c
    zk_bar = z_bar + c_bar  # c = L_delta + z_k - Phi^T L_b - T p_G
    Lb_bar = A_bar - np.dot(c_bar, wk.Phi)
    pG_bar -= np.dot(c_bar, wk.system)
    fz_bar = np.empty(W)
    _block_dot(veh.Xinv, zk_bar, fz_bar, veh.wheels, veh.wheels, TRANSPOSED, 1.0, 0.0)  # z_k = X^-1 (f_z + Gq^T y)
    _block_dot(veh.Gq, fz_bar, t_q, veh.dofs, veh.wheels, AS_IS, 1.0, 0.0)
    y_bar += t_q
    fq_bar = np.empty(nq)
    _block_dot(veh.Sinv, y_bar, fq_bar, veh.dofs, veh.dofs, AS_IS, 1.0, 0.0)  # y = S_qq^-1 f_q (S_qq symmetric)
    bA_bar = Lb_bar * trk.inv_lam  # L_b = Lambda^-1 b_A
    for j in range(grad.size):
        L = loads[j]
        grad[j] += (np.dot(fq_bar, L[:nq]) + np.dot(fz_bar, L[nq:nq + W]) + np.dot(bA_bar, L[nq + W:n])
                    + np.dot(c_bar, L[n:n + W]) + np.dot(pG_bar, L[n + W:]))
    _rhs_hertz_T(veh, trk, s, fq_bar, fz_bar, bA_bar, nq, u_bar, v_bar, a_bar)


@numba.njit(cache=True)
def at_time_hertz(t, r1, u, v, a, du, dv, da, nq, veh, trk, s, wk, dirs, probes, carbody, delta_s, hertz, loads, D,
                  y, dY):
    """at_time with Hertz contact; also the contact stiffness D at the state."""
    W = veh.x0.size
    _operator_hertz(s.V * t, veh, trk, s, wk, dirs.shapes)
    P = np.empty(W)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    _at_state_hertz(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, r1, delta_s, hertz[0], P, D, prod,
                    slopes_plus, loads, R_p, S_p, y)
    n = nq + trk.Lam.size + W
    _signal_tangents(veh, trk, s, wk, dirs, probes, carbody, t, u, du, da, nq, P, D * du[:, n:] + loads[:, n + W:],
                     R_p, S_p, dY)


@numba.njit(cache=True)
def primal_hertz(times, r, state, nq, veh, trk, s, wk, probes, carbody, delta_s, hertz, rows, signals, solved, status):
    """primal with Hertz contact (compiled._step_hertz); status[0] as compiled._advance_hertz's, status[1] counts
    the wheel-steps with an open contact."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    u, v, a = state[0], state[1], state[2]
    P, new = np.empty(W), np.empty(u.size)
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    row = 0
    for i in range(times.size):
        failed = _step_hertz(s.V * times[i], r[i], u, v, a, nq, veh, trk, s, wk, delta_s, hertz, False, P, new)
        if failed:
            status[0] = failed
            return i
        if solved.shape[0] == times.size:
            for k in range(u.size):
                solved[i, k] = new[k]
        _newmark_update(u, v, a, new, n, s)
        for w in range(W):
            if u[n + w] <= 0.0:
                status[1] += 1
        if row < rows.size and rows[row] == i:
            _signals(wk.x, veh, trk, s, wk, probes, carbody, u, a, nq, P, R_p, S_p, signals[row])
            row += 1
    return -1


@numba.njit(cache=True)
def forward_hertz(times, r, dr, u, v, a, du, dv, da, nq, veh, trk, s, wk, dirs, probes, carbody, delta_s, hertz, rows,
                  window, square, cross, status):
    """forward with Hertz contact; status as primal_hertz's."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    Pn = du.shape[0]
    P, D, new = np.empty(W), np.empty(W), np.empty(u.size)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    loads = np.empty((Pn, n + 2 * W))
    y, dY = np.empty(square.shape[1]), np.empty((Pn, square.shape[1]))
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    lu, pivots = np.empty((W, W)), np.zeros(W, dtype=np.int64)
    row = 0
    for i in range(times.size):
        t = times[i]
        failed = _step_hertz(s.V * t, r[i], u, v, a, nq, veh, trk, s, wk, delta_s, hertz, dirs.shapes, P, new)
        if failed:
            status[0] = failed
            return i
        _newmark_update(u, v, a, new, n, s)
        _at_state_hertz(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, dr[i], delta_s, hertz[0], P, D, prod,
                        slopes_plus, loads, R_p, S_p, y)
        for w in range(W):
            if u[n + w] <= 0.0:
                status[1] += 1
        _contact_factor(wk, D, lu, pivots)
        recorded = row < rows.size and rows[row] == i
        if recorded:
            _sums(window[row], y, square)
        for j in range(Pn):
            _tangent_hertz(veh, trk, s, wk, nq, du[j], dv[j], da[j], loads[j], D, lu, pivots, new)
            _newmark_update(du[j], dv[j], da[j], new, n, s)
        if recorded:  # the wheel forces' tangent: dP = D ddelta + p_G
            _signal_tangents(veh, trk, s, wk, dirs, probes, carbody, t, u, du, da, nq, P,
                             D * du[:, n:] + loads[:, n + W:], R_p, S_p, dY)
            _slopes(window[row], y, dY, cross)
            row += 1
    return -1


@numba.njit(cache=True)
def adjoint_hertz(times, dr, states, nq, veh, trk, s, wk, dirs, probes, carbody, delta_s, hertz, recorded, entries,
                  seeds, lam, grad):
    """adjoint with Hertz contact."""
    N, W = trk.Lam.size, veh.x0.size
    n = nq + N + W
    Pn = grad.shape[1]
    P, D = np.empty(W), np.empty(W)
    prod, slopes_plus = np.zeros((9, W)), np.zeros((W, W))
    loads = np.empty((Pn, n + 2 * W))
    y = np.empty(carbody.size + W + probes.x.size)
    R_p, S_p = np.zeros((probes.x.size, W)), np.zeros((probes.x.size, W, 2))
    lu, pivots = np.empty((W, W)), np.zeros(W, dtype=np.int64)
    new_bar = np.empty(states.shape[2])
    for i in range(times.size - 1, 0, -1):
        t = times[i]
        u, v, a = states[i, 0], states[i, 1], states[i, 2]
        _operator_hertz(s.V * t, veh, trk, s, wk, dirs.shapes)
        _at_state_hertz(veh, trk, s, wk, dirs, probes, carbody, t, u, v, a, nq, dr[i], delta_s, hertz[0], P, D, prod,
                        slopes_plus, loads, R_p, S_p, y)
        _contact_factor(wk, D, lu, pivots)
        for k in range(lam.shape[0]):
            ub, vb, ab = lam[k, 0], lam[k, 1], lam[k, 2]
            if recorded[i] >= 0 and seeds[recorded[i], k] != 0.0:
                P_bar = _signal_T(veh, trk, s, wk, dirs, probes, carbody, entries[k], seeds[recorded[i], k], t, u, nq,
                                  P, loads, n + W, R_p, S_p, ub, ab, grad[k])
                for w in range(W):
                    ub[n + w] += D[w] * P_bar[w]
            _newmark_T(ub, vb, ab, n, s, new_bar)
            _step_T_hertz(veh, trk, s, wk, nq, new_bar, D, lu, pivots, loads, ub, vb, ab, grad[k])
