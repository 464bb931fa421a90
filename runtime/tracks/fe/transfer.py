"""A field of one FE section carried onto another that starts ``offset`` metres further along the line: the
crossing of a following track (runtime/tracks/following.py).

The old field u = Phi_old^T A (every DOF) is read at the new section's DOFs: a continuum node at x (of the new
section) by linear interpolation along the old grid row at x + offset (the two sections have the same depth
nodes), a rail node's w and theta by the old rail's Hermite cubic and its slope there; a node beyond the old
section reads zero. With P that (sparse) reading and M the new section's mass matrix, the new modal
coordinates are the mass-orthogonal projection A_new = Phi_new M P Phi_old^T A (Phi mass-normalised, so this
is exact for a field the new modes hold), the field at the new section's supports left out. Where the sections' nodes coincide (no zone end between them), P
only renumbers.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from runtime.tracks.rail import hermite


def reading(old, new, offset: float) -> sp.csr_matrix:
    """(ndof_new, ndof_old): the old section's field read at the new section's DOFs."""
    go, gn = old.grid, new.grid
    if go.depth.shape != gn.depth.shape or not np.allclose(go.depth, gn.depth):
        raise ValueError("the two sections must have the same layers and depth nodes")
    mo, mn = old.mesh, new.mesh
    rows, cols, values = [], [], []
    x = gn.x + offset  # the new continuum columns in the old section's coordinates
    inside = (x >= go.x[0] - 1e-9) & (x <= go.x[-1] + 1e-9)
    i = np.clip(np.searchsorted(go.x, x, side="right") - 1, 0, len(go.x) - 2)
    s = np.clip((x - go.x[i]) / (go.x[i + 1] - go.x[i]), 0.0, 1.0)
    for column in np.flatnonzero(inside):
        for dofs_new, dofs_old in ((mn.ux, mo.ux), (mn.ud, mo.ud)):
            for weight, source in ((1.0 - s[column], i[column]), (s[column], i[column] + 1)):
                if weight:
                    rows.append(dofs_new[column])
                    cols.append(dofs_old[source])
                    values.append(np.full(len(gn.depth), weight))
    xr = gn.rail_x + offset
    idx, n, dn, _ = hermite(go.rail_x, xr)  # zero off the old rail
    rail = mo.nc + 2 * idx[:, None] + np.arange(4)  # (nodes, 4) old rail DOFs of each element
    for k, basis in enumerate((n, dn)):  # w, then theta = dw/dx
        rows.append(np.repeat(mn.nc + 2 * np.arange(len(xr)) + k, 4))
        cols.append(rail.ravel())
        values.append(basis.T.ravel())
    matrix = sp.coo_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(mn.ndof, mo.ndof)).tocsr()
    matrix.eliminate_zeros()
    return matrix


def transfer(old, new, offset: float) -> np.ndarray:
    """(N_new, N_old): A_new = Phi_new M_new P Phi_old^T A_old (module docstring)."""
    phi_old, phi_new = old.eigen[1], new.eigen[1]  # (N, ndof), mass-normalised
    M = new.matrices[1]
    carried = np.zeros((new.mesh.ndof, phi_old.shape[0]))
    free = new.mesh.free  # the new section's supports hold their DOFs: the field there is not carried
    carried[free] = (reading(old, new, offset) @ phi_old.T)[free]
    return (M @ phi_new.T).T @ carried
