"""The definition of an FE section and its modal-track interface (runtime/tracks/__init__.py).

:class:`FETrack` holds a scenario's ``[track] model = "fe"`` table, checked (runtime/tracks/fe/input.py),
and computes each stage on first use, once: the grid and mesh (runtime/tracks/fe/mesh.py), the
matrices (runtime/tracks/fe/assembly.py), the modes and the static correction
(runtime/tracks/fe/reduction.py, cached on disk by runtime/tracks/fe/cache.py).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from runtime.tracks.fe import assembly, cache, mesh, reduction
from runtime.tracks.rail import HermiteRail


@dataclass(frozen=True)
class Layer:
    name: str
    thickness: float  # m
    youngs_modulus: float  # Pa
    poisson_ratio: float
    density: float  # kg/m^3


@dataclass(frozen=True)
class Zone:
    """A change of one layer's properties for start <= x <= end; None keeps the layer's value."""

    layer: str
    start: float  # m
    end: float  # m
    youngs_modulus: float | None
    poisson_ratio: float | None
    density: float | None


@dataclass(frozen=True)
class FETrack(HermiteRail):
    """An FE track-subgrade section (runtime/tracks/fe/__init__.py for the model)."""

    length: float  # m
    element_size: float  # m, target size of the continuum elements
    width: float  # m, out-of-plane width of the plane-strain continuum
    ends: str  # "fixed" | "rollers"
    modes: int | None  # the lowest `modes` modes, or
    max_frequency: float | None  # Hz, all modes below it
    damping: float | None  # modal damping ratio of every mode, or
    rayleigh: tuple[float, float] | None  # (alpha 1/s, beta s)
    rail_bending_stiffness: float  # N m^2, both rails
    rail_mass_per_length: float  # kg/m, both rails
    pad_stiffness: float  # N/m per rail seat, both rails
    pad_damping: float  # N s/m per rail seat, both rails
    sleeper_spacing: float  # m
    sleeper_mass: float  # kg
    sleeper_bearing_width: float  # m, footprint of a sleeper along the track
    layers: tuple[Layer, ...]  # top to bottom
    zones: tuple[Zone, ...] = ()
    source: str = field(default="track", compare=False)  # file name, for messages

    # --- identity ---------------------------------------------------------------------------------

    @cached_property
    def definition(self) -> str:
        """The whole track definition (every key) as canonical JSON, kept in its cache files."""
        data = asdict(self)
        del data["source"]
        return json.dumps({"format": cache.FORMAT, "track": data}, sort_keys=True, separators=(",", ":"))

    @cached_property
    def sha256(self) -> str:
        """Hash of the definition, the name of its cache files."""
        return hashlib.sha256(self.definition.encode()).hexdigest()

    @property
    def cache_file(self) -> Path:
        """Where the modes of this definition are stored."""
        return cache.path(self.sha256, "modes")

    # --- the stages, each computed once -------------------------------------------------------------

    @cached_property
    def grid(self) -> mesh.Grid:
        return mesh.grid(self)

    @cached_property
    def mesh(self) -> mesh.Mesh:
        return mesh.build(self)

    @cached_property
    def materials(self) -> np.ndarray:
        return assembly.materials(self)

    @cached_property
    def lame(self) -> tuple[np.ndarray, np.ndarray]:
        return assembly.lame(self)

    @cached_property
    def matrices(self):
        """(K, M) over all DOFs."""
        return assembly.matrices(self)

    @cached_property
    def free_matrices(self):
        """(K, M) over the free DOFs."""
        return reduction.free_matrices(self)

    @cached_property
    def factor(self):
        return reduction.factor(self)

    @cached_property
    def eigen(self) -> tuple[np.ndarray, np.ndarray]:
        """(omega, mode vectors over all DOFs)."""
        return reduction.eigen(self)

    @cached_property
    def rail_modes(self) -> tuple[np.ndarray, np.ndarray]:
        return reduction.rail_modes(self)

    @cached_property
    def rail_flexibility(self) -> np.ndarray:
        return reduction.rail_flexibility(self)

    # --- the ModalTrack interface --------------------------------------------------------------------

    @property
    def omega(self) -> np.ndarray:
        """(N,) rad/s, ascending."""
        return self.eigen[0]

    @cached_property
    def damping_ratio(self) -> np.ndarray:
        return reduction.damping_ratio(self)

    @cached_property
    def pad_damping_ratio(self) -> np.ndarray:
        return reduction.pad_damping_ratio(self)

    @cached_property
    def rail_residual(self) -> np.ndarray:
        """(2 n_rail, 2 n_rail): the static flexibility of the rail DOFs less that of the modes."""
        return reduction.rail_residual(self)

    @property
    def rail_x(self) -> np.ndarray:
        return self.grid.rail_x

    def transfer_from(self, old, offset: float) -> np.ndarray:
        """(N, N_old) modal coordinates here of a field of ``old`` (an FE section starting ``offset`` m before this
        one on the line): runtime/tracks/fe/transfer.py."""
        from runtime.tracks.fe.transfer import transfer

        return transfer(old, self, offset)

    # --- the continuum and the static solution ----------------------------------------------------------

    def continuum_shapes(self, x, depth) -> tuple[np.ndarray, np.ndarray]:
        """Modal deflection and vertical stress of the continuum at points (x, depth), each (N, P).

        ``depth`` is measured downward from the top of the continuum (the sleeper bed), so the top
        of layer k is at the sum of the thicknesses above it. A point on an element boundary
        belongs to the element below it and ahead of it: the top of a layer gives that layer's
        stress. The deflection u_d is downward positive; the vertical stress is compression
        positive, sigma_v = -(lambda (e_xx + e_dd) + 2 mu e_dd), plane strain. The response is
        sum_n A_n(t) * shape_n(point), as for the rail.
        """
        vec = self.eigen[1]
        return tuple((rows @ vec.T).T for rows in reduction.continuum_rows(self, x, depth))

    def continuum_residual(self, x, depth, xi) -> tuple[np.ndarray, np.ndarray]:
        """Deflection (m/N) and vertical stress (Pa/N) at the points (x, depth) per unit rail load at xi
        not carried by the modes, each (P, len(xi)): u(p, t) = sum_n A_n u_n(p) + sum_w R_u(p, x_w) P_w."""
        return reduction.continuum_residual(self, x, depth, xi)

    def static_rail_deflection(self, x_load, force, x) -> np.ndarray:
        """Rail deflection (m) at x under downward forces (N) at x_load, by a direct static solve."""
        return reduction.static_rail_deflection(self, x_load, force, x)
