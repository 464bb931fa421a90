"""The FE section reduced to its lowest modes (paper Eqs. 5-7), and the static flexibility they leave out.

Modes: K phi_n = omega_n^2 M phi_n over the free DOFs, phi_n^T M phi_n = 1, by shift-invert Lanczos
about 0 (scipy eigsh with the sparse LU of K), each signed so that its largest rail deflection is
positive. They give Eq. 7, A_n'' + 2 xi_n omega_n A_n' + omega_n^2 A_n = sum_w Phi_n(x_w) P_w, with
Phi_n(x) the rail deflection of mode n from the beam's Hermite functions. Modal damping is diagonal:

    xi_n = damping_ratio  or  alpha / (2 omega_n) + beta omega_n / 2   (rayleigh = [alpha, beta])
           + c_p |R phi_n|^2 / (2 omega_n)                             (pad dampers)

The pad term is the diagonal of phi^T C_pad phi; its off-diagonal terms are dropped (the
classical-damping approximation, fair while the pad coupling between two modes is small against
the gap of their squared frequencies).

Static correction. The lowest modes of a soil section are soil modes (tens of Hz); the rail on
its pads and the sleepers on the ballast move in modes of hundreds of Hz, so a few hundred modes
carry only part of the static rail deflection (and none of it over a stiff structure). The rest is

    R(x, xi) = G(x, xi) - sum_n Phi_n(x) Phi_n(xi) / omega_n^2,    G = H(x) K^-1 H(xi)^T,

G the static flexibility of the discrete model and H the rail's Hermite interpolation. It is held
on the rail DOFs (w, theta per node), K^-1 restricted to them less the modal part, and read by the
same Hermite functions as the modes, so modes plus correction give the discrete model's static
deflection exactly. The continuum's deflection and stress get the same correction.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, eigsh, splu

from modelgen import progress
from runtime.tracks.fe import cache
from runtime.tracks.rail import hermite


def free_matrices(track) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """K and M over the free DOFs."""
    free = track.mesh.free
    return tuple(a[free][:, free].tocsc() for a in track.matrices)


def factor(track):
    """Sparse LU of K over the free DOFs. K is symmetric positive definite (fixed bottom, pinned rail
    ends), so SuperLU's symmetric mode (diagonal pivots, minimum degree on K + K^T) is stable and
    halves the fill of the default ordering."""
    k = track.free_matrices[0]  # assembled first (its own message), then factored
    progress.stage(f"FE section: factoring K ({track.grid.free_dofs} free DOFs)")
    return splu(k, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True})


def eigen(track) -> tuple[np.ndarray, np.ndarray]:
    """(omega (N,), mass-normalised mode vectors over all DOFs (N, ndof)), from the cache or solved."""
    ndof = track.mesh.ndof
    data = cache.cached(track, "modes", lambda: _solve_modes(track), {"omega": (track.modes,),
                                                                      "vectors": (track.modes, ndof)})
    return data["omega"], data["vectors"]


def _solve_modes(track) -> dict:
    k, m = track.free_matrices
    lam, vec = lowest_modes(k, m, track.factor.solve, track.modes, track.max_frequency, track.source, "FE section")
    mesh = track.mesh
    full = np.zeros((len(lam), mesh.ndof))
    full[:, mesh.free] = vec.T
    rail_w = full[:, mesh.nc::2]
    sign = np.sign(rail_w[np.arange(len(lam)), np.argmax(np.abs(rail_w), axis=1)])
    return {"omega": np.sqrt(np.maximum(lam, 0.0)), "vectors": full * sign[:, None]}  # largest rail w positive


def lowest_modes(k, m, solve, modes: int | None, max_frequency: float | None, source: str, what: str):
    """(omega^2 (N,), mass-normalised vectors (DOFs, N)) of K phi = omega^2 M phi: the lowest ``modes``, or all
    below ``max_frequency`` (Hz), by shift-invert Lanczos about 0 (``solve`` applies K^-1), from a fixed start
    vector (same input, same modes)."""
    progress.stage(f"{what}: the lowest {modes or 'modes below ' + format(max_frequency, 'g') + ' Hz'}"
                   f" modes by shift-invert Lanczos ({k.shape[0]} DOFs; cached afterwards)")
    n = k.shape[0]
    op = LinearOperator(k.shape, matvec=solve, dtype=float)
    v0 = np.random.default_rng(0).standard_normal(n)
    target = None if max_frequency is None else (2 * np.pi * max_frequency) ** 2
    count = modes or min(n - 1, 40)
    while True:
        lam, vec = eigsh(k, k=count, M=m, sigma=0.0, which="LM", OPinv=op, v0=v0)
        if target is None or lam.max() > target or count == n - 1:
            break
        count = min(2 * count, n - 1)
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    if target is not None:
        from modelgen.errors import InputError, Problem

        keep = lam <= target
        if not keep.any() or keep.all():
            what = "no mode lies" if not keep.any() else f"all {n - 1} modes the mesh can give lie"
            raise InputError(source, [Problem(
                "track.max_frequency", f"{what} below {max_frequency} Hz "
                f"(lowest {np.sqrt(lam[0]) / (2 * np.pi):.3g} Hz)",
                "raise max_frequency above the lowest frequency" if not keep.any()
                else "lower max_frequency, give a smaller element_size, or give modes = N")])
        lam, vec = lam[keep], vec[:, keep]
    return lam, vec / np.sqrt(np.einsum("in,in->n", vec, m @ vec))


def rail_modes(track) -> tuple[np.ndarray, np.ndarray]:
    """Rail deflections w and slopes theta of the modes at the beam nodes, each (N, n_rail)."""
    rail = track.eigen[1][:, track.mesh.nc:]
    return rail[:, 0::2], rail[:, 1::2]


def pad_damping_ratio(track) -> np.ndarray:
    """(N,) c_p |R phi_n|^2 / (2 omega_n), the pads' share of the modal damping."""
    stretch = track.mesh.R @ track.eigen[1].T  # (sleepers, N)
    return track.pad_damping * (stretch**2).sum(axis=0) / (2 * track.omega)


def damping_ratio(track) -> np.ndarray:
    """(N,) material damping plus the pads' share (module docstring)."""
    w = track.omega
    if track.damping is not None:
        return track.damping + track.pad_damping_ratio
    alpha, beta = track.rayleigh
    return alpha / (2 * w) + beta * w / 2 + track.pad_damping_ratio


# --- the static flexibility and the correction ------------------------------------------------------

def rail_flexibility(track) -> np.ndarray:
    """K^-1 restricted to the rail DOFs, (2 n_rail, 2 n_rail), zero where held; from the cache or solved."""
    rail = track.mesh.ndof - track.mesh.nc
    return cache.cached(track, "flexibility", lambda: _solve_rail_flexibility(track),
                        {"flexibility": (rail, rail)})["flexibility"]


def _solve_rail_flexibility(track) -> dict:
    mesh = track.mesh
    pos = np.flatnonzero(mesh.free >= mesh.nc)  # the rail DOFs are the last ones
    progress.stage(f"FE section: the static flexibility of the rail ({len(pos)} solves; cached afterwards)")
    rail = mesh.free[pos] - mesh.nc
    out = np.zeros((mesh.ndof - mesh.nc,) * 2)
    for chunk in np.array_split(np.arange(len(pos)), max(1, len(pos) // 64)):
        rhs = np.zeros((len(mesh.free), len(chunk)))
        rhs[pos[chunk], np.arange(len(chunk))] = 1.0
        out[np.ix_(rail, rail[chunk])] = track.factor.solve(rhs)[pos]
    return {"flexibility": out}


def rail_residual(track) -> np.ndarray:
    """(2 n_rail, 2 n_rail): the static flexibility of the rail DOFs less that of the N modes."""
    rail = track.eigen[1][:, track.mesh.nc:]
    return track.rail_flexibility - (rail.T / track.omega**2) @ rail


def static_rail_deflection(track, x_load, force, x) -> np.ndarray:
    """Rail deflection (m) at x under downward forces (N) at x_load: K u = sum H(x_w)^T P_w, directly."""
    mesh = track.mesh
    f = mesh.rail_interpolation(x_load).T @ np.atleast_1d(np.asarray(force, dtype=float))
    u = np.zeros(mesh.ndof)
    u[mesh.free] = track.factor.solve(f[mesh.free])
    idx, n, _, _ = hermite(track.grid.rail_x, x)
    b = mesh.nc + 2 * idx
    return u[b] * n[0] + u[b + 1] * n[1] + u[b + 2] * n[2] + u[b + 3] * n[3]


# --- the continuum ----------------------------------------------------------------------------------

def continuum_rows(track, x, depth) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Sparse (P, ndof) rows giving u_d and sigma_v at the points from the DOFs (bilinear element)."""
    g, mesh = track.grid, track.mesh
    x = np.atleast_1d(np.asarray(x, dtype=float))
    d = np.atleast_1d(np.asarray(depth, dtype=float))
    if x.shape != d.shape or x.ndim != 1:
        raise ValueError("x and depth must be 1-D and of the same length")
    if np.any((x < 0) | (x > track.length) | (d < 0) | (d > g.depth[-1])):
        raise ValueError(f"points must lie in the section, 0 <= x <= {track.length} m, 0 <= depth <= {g.depth[-1]} m")
    i = np.clip(np.searchsorted(g.x, x, side="right") - 1, 0, len(g.x) - 2)
    j = np.clip(np.searchsorted(g.depth, d, side="right") - 1, 0, len(g.depth) - 2)
    hx, hd = g.x[i + 1] - g.x[i], g.depth[j + 1] - g.depth[j]
    s, t = (x - g.x[i]) / hx, (d - g.depth[j]) / hd
    lam, mu = (a[mesh.element[i, j]] for a in track.lame)
    corners = [(i, j, (1 - s) * (1 - t), -(1 - t) / hx, -(1 - s) / hd),
               (i + 1, j, s * (1 - t), (1 - t) / hx, -s / hd),
               (i, j + 1, (1 - s) * t, -t / hx, (1 - s) / hd),
               (i + 1, j + 1, s * t, t / hx, s / hd)]
    point = np.arange(len(x))
    u_rows, s_rows = [], []
    for ci, cj, n, dndx, dndd in corners:
        ux, ud = mesh.ux[ci, cj], mesh.ud[ci, cj]
        u_rows.append((n, point, ud))
        s_rows += [(-lam * dndx, point, ux), (-(lam + 2 * mu) * dndd, point, ud)]

    def matrix(parts):
        values, rows, cols = (np.concatenate(a) for a in zip(*parts))
        return sp.csr_matrix((values, (rows, cols)), shape=(len(x), mesh.ndof))

    return matrix(u_rows), matrix(s_rows)


def continuum_residual(track, x, depth, xi) -> tuple[np.ndarray, np.ndarray]:
    """Deflection (m/N) and vertical stress (Pa/N) at the points (x, depth) per unit rail load at xi not
    carried by the modes, each (P, len(xi)); the static part E K^-1 H(xi)^T by reciprocity (K is
    symmetric): one solve per point."""
    free = track.mesh.free
    load = track.mesh.rail_interpolation(xi)[:, free]  # (len(xi), free)
    out = []
    for rows, modal in zip(continuum_rows(track, x, depth), track.continuum_shapes(x, depth)):
        adjoint = track.factor.solve(np.ascontiguousarray(rows[:, free].T.toarray()))  # (free, P)
        static = (load @ adjoint).T
        out.append(static - (modal.T / track.omega**2) @ track.shapes(xi)[0])
    return tuple(out)
