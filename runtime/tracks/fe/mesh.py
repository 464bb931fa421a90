"""Nodes, degrees of freedom and boundary conditions of an FE section, and the interpolations
that tie the rail, the sleepers and the continuum together.

Continuum: bilinear quadrilaterals on a tensor grid (scikit-fem), node breaks at 0, the length,
the zone ends and the layer interfaces. Rail: Euler-Bernoulli beam, Hermite cubic elements, DOFs
(w, theta = dw/dx) per node, nodes at the sleepers, half-way between them and at the ends; its
DOFs follow the continuum's. A sleeper is rigid in the vertical: its displacement is the mean of
the continuum's top displacement over its footprint, g_s u, and its pad force P reaches the
continuum as the uniform pressure P / (bearing_width * width) over that footprint (the transpose;
a point load would give a logarithmically infinite deflection in plane strain). The pad stretch
at sleeper s is r_s u = w_rail(x_s) - g_s u.

Held: the bottom (u_x = u_d = 0), u_x at both ends, the rail's w at both ends (pinned), and u_d
at the ends when ``ends = "fixed"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from runtime.tracks.rail import hermite


@dataclass(frozen=True, eq=False)
class Grid:
    """Node coordinates; element (i, j) spans x[i]..x[i+1], depth[j]..depth[j+1]."""

    x: np.ndarray  # continuum node abscissae, breaks at 0, length and the zone ends
    depth: np.ndarray  # node depths, breaks at the layer interfaces
    row_layer: np.ndarray  # layer index of each element row
    rail_x: np.ndarray  # beam nodes
    sleeper_x: np.ndarray  # sleeper centres, centred on the section
    free_dofs: int  # degrees of freedom left after the boundary conditions


def grid(track) -> Grid:
    """The node coordinates of a track (cheap: no arrays of the size of the mesh)."""
    h = track.element_size
    breaks = sorted({0.0, track.length, *(z.start for z in track.zones), *(z.end for z in track.zones)})
    x = subdivide(breaks, h)
    tops = np.concatenate([[0.0], np.cumsum([layer.thickness for layer in track.layers])])
    depth = subdivide(tops, h)
    row_layer = np.searchsorted(tops, 0.5 * (depth[:-1] + depth[1:])) - 1
    count = int(math.floor(track.length / track.sleeper_spacing + 1e-9))
    sleepers = 0.5 * (track.length - (count - 1) * track.sleeper_spacing) + track.sleeper_spacing * np.arange(count)
    rail_x = subdivide([0.0, *np.sort(np.concatenate([sleepers, 0.5 * (sleepers[:-1] + sleepers[1:])])),
                        track.length], 0.5 * track.sleeper_spacing)
    nx, nd = len(x), len(depth)
    fixed_per_end = 2 * (nd - 1) if track.ends == "fixed" else nd - 1
    free = 2 * nx * nd - 2 * nx - 2 * fixed_per_end + 2 * len(rail_x) - 2
    return Grid(x, depth, row_layer, rail_x, sleepers, free)


@dataclass(frozen=True, eq=False)
class Mesh:
    """The continuum mesh and basis (scikit-fem), the DOF numbering and the coupling rows."""

    grid: Grid
    mesh: object  # skfem MeshQuad
    basis: object  # skfem Basis of the vector bilinear element
    ux: np.ndarray  # (columns, rows) DOF of u_x at each continuum node
    ud: np.ndarray  # ... of u_d (downward)
    element: np.ndarray  # (columns, rows) scikit-fem element of each grid cell
    nc: int  # continuum DOFs; the rail's follow, (w, theta) per rail node
    ndof: int
    free: np.ndarray  # DOFs left by the boundary conditions
    G: sp.csr_matrix  # (sleepers, ndof): sleeper displacement g_s u
    R: sp.csr_matrix  # (sleepers, ndof): pad stretch r_s u

    def rail_interpolation(self, x) -> sp.csr_matrix:
        """Sparse (len(x), ndof) rows mapping the DOFs to the rail deflection at x (Hermite)."""
        return rail_rows(self.grid.rail_x, self.nc, self.ndof, x)


def rail_rows(rail_x, nc: int, ndof: int, x) -> sp.csr_matrix:
    """Sparse (len(x), ndof) rows giving the rail deflection at x from the rail DOFs (from nc on)."""
    idx, n, _, _ = hermite(rail_x, x)
    rows = np.repeat(np.arange(len(idx)), 4)
    cols = (nc + 2 * idx[:, None] + np.arange(4)).ravel()
    return sp.csr_matrix((n.T.ravel(), (rows, cols)), shape=(len(idx), ndof))


def build(track) -> Mesh:
    """The mesh of a track: nodes, DOF numbering, boundary conditions, sleeper and pad rows."""
    from skfem import Basis, ElementQuad1, ElementVector, MeshQuad

    g = track.grid
    mesh = MeshQuad.init_tensor(g.x, g.depth)
    basis = Basis(mesh, ElementVector(ElementQuad1()))
    col = np.searchsorted(g.x, mesh.p[0])  # node (column, row) from its coordinates
    row = np.searchsorted(g.depth, mesh.p[1])
    ux, ud = (np.empty((len(g.x), len(g.depth)), dtype=np.int64) for _ in range(2))
    ux[col, row], ud[col, row] = basis.nodal_dofs
    centre = mesh.p[:, mesh.t].mean(axis=1)
    element = np.empty((len(g.x) - 1, len(g.depth) - 1), dtype=np.int64)
    element[np.searchsorted(g.x, centre[0]) - 1, np.searchsorted(g.depth, centre[1]) - 1] = np.arange(mesh.t.shape[1])
    nc = basis.N
    ndof = nc + 2 * len(g.rail_x)
    fixed = [ux[:, -1], ud[:, -1], ux[0], ux[-1], [nc, ndof - 2]]
    if track.ends == "fixed":
        fixed += [ud[0], ud[-1]]
    free = np.setdiff1d(np.arange(ndof), np.concatenate(fixed))
    assert len(free) == g.free_dofs
    half = 0.5 * track.sleeper_bearing_width
    weights = np.array([footprint(g.x, xs - half, xs + half) for xs in g.sleeper_x])
    s, i = np.nonzero(weights)
    gmat = sp.csr_matrix((weights[s, i], (s, ud[i, 0])), shape=(len(g.sleeper_x), ndof))
    pads = (rail_rows(g.rail_x, nc, ndof, g.sleeper_x) - gmat).tocsr()
    return Mesh(g, mesh, basis, ux, ud, element, nc, ndof, free, gmat, pads)


def subdivide(breaks, h) -> np.ndarray:
    """Nodes with every break kept and each interval cut into equal parts no longer than h."""
    breaks = np.asarray(breaks, dtype=float)
    parts = [np.linspace(a, b, int(math.ceil((b - a) / h - 1e-9)) + 1)[:-1] for a, b in zip(breaks[:-1], breaks[1:])]
    return np.concatenate([*parts, breaks[-1:]])


def footprint(x, a, b) -> np.ndarray:
    """(1/(b - a)) int_a^b N_i dx for the hat functions N_i on the nodes x (exact)."""
    lo, hi, le = np.clip(a, x[:-1], x[1:]), np.clip(b, x[:-1], x[1:]), np.diff(x)
    w = np.zeros(len(x))
    w[:-1] += ((x[1:] - lo) ** 2 - (x[1:] - hi) ** 2) / (2 * le)
    w[1:] += ((hi - x[:-1]) ** 2 - (lo - x[:-1]) ** 2) / (2 * le)
    return w / (b - a)
