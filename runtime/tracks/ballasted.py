"""The paper's Fig. 2 track, Zhai's model: the rail on discrete pads, sleepers, ballast and subgrade
(``[track] model = "ballasted"``), reduced to its lowest modes.

Every value is for the whole track (both rails together), per sleeper::

     x = 0                                                                         x = length
     o================ rail: EI, m (both rails), Euler-Bernoulli, pinned ends ==========o
            |k_p c_p            |k_p c_p            |k_p c_p        pads, at the spacing a
         [m_s]               [m_s]               [m_s]              sleepers, y_s
            |k_b c_b            |k_b c_b            |k_b c_b        ballast
         [m_b]~~~k_w c_w~~~~[m_b]~~~k_w c_w~~~~[m_b]                ballast masses, y_b, shear-coupled
            |k_f c_f            |k_f c_f            |k_f c_f        subgrade
        /////////////////////////////////////////////////////

Sleepers sit as the FE track places them (runtime/tracks/fe/mesh.py): centred on the section, a apart; the
rail's nodes are the sleepers, the points half-way between them and the ends. The DOFs are the rail's (w,
theta) per node, then y_s, then y_b, all downward; the potential energy is

    V = rail bending + sum_s [k_p (w(x_s) - y_s)^2 + k_b (y_s - y_b)^2 + k_f y_b^2] / 2
        + sum_(s, s+1) k_w (y_b,s - y_b,s+1)^2 / 2

and the dissipation likewise with the dampers; the rail has its consistent mass, the sleepers and ballast
masses their lumped ones. ``[[track.zones]]`` give the sleepers with start <= x_s <= end their own pad,
ballast and subgrade values (a shear spring joining two sleepers takes the mean of theirs).

Reduction as the FE track's (runtime/tracks/fe/reduction.py): the lowest modes by shift-invert Lanczos,
mass-normalised; modal damping the dampers' diagonal share phi_n^T C phi_n / (2 omega_n) plus the optional
``damping_ratio`` (the classical-damping approximation, its off-diagonal terms dropped); the static flexibility
the modes leave out on the rail DOFs, so that modes plus correction give this discrete model's statics
exactly (runtime/tracks/rail.py). The modes and the flexibility are cached on disk by the definition's hash.

At the sleepers nearest ``[output] sleeper_probes``: the sleeper displacement y_s, the ballast acceleration
y_b'' and the force on the subgrade k_f y_b + c_f y_b' (N, downward on the ground), the displacements with the
static correction (modes plus the static response to the wheel loads they leave out), the rates from the modes.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from runtime.tracks.fe import cache
from runtime.tracks.fe.assembly import beam
from runtime.tracks.fe.mesh import rail_rows, subdivide
from runtime.tracks.rail import HermiteRail, hermite

FORMAT = "vtsgen-ballasted-2"  # part of the hash: change it when the model or the stored arrays change
ZONE_KEYS = {"pads.stiffness": "N/m", "pads.damping": "N s/m", "ballast.mass": "kg", "ballast.stiffness": "N/m",
             "ballast.damping": "N s/m", "ballast.shear_stiffness": "N/m", "ballast.shear_damping": "N s/m",
             "subgrade.stiffness": "N/m", "subgrade.damping": "N s/m"}
SUPPORT = ("pads.stiffness", "pads.damping", "ballast.mass", "ballast.stiffness", "ballast.damping",
           "ballast.shear_stiffness", "ballast.shear_damping", "subgrade.stiffness", "subgrade.damping")


@dataclass(frozen=True)
class Zone:
    """Sleepers with start <= x_s <= end take these values (a key of ZONE_KEYS to a number)."""

    start: float  # m
    end: float  # m
    values: tuple[tuple[str, float], ...]


@dataclass(frozen=True, eq=False)
class BallastedTrack(HermiteRail):
    length: float  # m
    rail_bending_stiffness: float  # N m^2, both rails
    rail_mass_per_length: float  # kg/m, both rails
    sleeper_spacing: float  # m
    sleeper_mass: float  # kg
    support: tuple[float, ...]  # the values of SUPPORT, in that order: pads, ballast, subgrade
    modes: int | None
    max_frequency: float | None  # Hz
    damping: float  # modal damping ratio added to the dampers' share
    zones: tuple[Zone, ...] = ()
    source: str = field(default="track", compare=False)

    # --- identity and layout -------------------------------------------------------------------------

    @cached_property
    def definition(self) -> str:
        """The whole track definition as canonical JSON, kept in its cache files (runtime/tracks/fe/cache.py)."""
        data = asdict(self)
        del data["source"]
        return json.dumps({"format": FORMAT, "track": data}, sort_keys=True, separators=(",", ":"))

    @cached_property
    def sha256(self) -> str:
        return hashlib.sha256(self.definition.encode()).hexdigest()

    @cached_property
    def sleepers(self) -> np.ndarray:
        """Sleeper positions (m), centred on the section."""
        a = self.sleeper_spacing
        count = int(math.floor(self.length / a + 1e-9))
        return 0.5 * (self.length - (count - 1) * a) + a * np.arange(count)

    @cached_property
    def rail_x(self) -> np.ndarray:
        s = self.sleepers
        return subdivide([0.0, *np.sort(np.concatenate([s, 0.5 * (s[:-1] + s[1:])])), self.length],
                         0.5 * self.sleeper_spacing)

    @property
    def ndof(self) -> int:
        return 2 * len(self.rail_x) + 2 * len(self.sleepers)

    def sleeper_dof(self, s) -> np.ndarray:
        return 2 * len(self.rail_x) + np.asarray(s)

    def ballast_dof(self, s) -> np.ndarray:
        return 2 * len(self.rail_x) + len(self.sleepers) + np.asarray(s)

    @cached_property
    def values(self) -> dict[str, np.ndarray]:
        """Each SUPPORT key's value at every sleeper, the zones applied."""
        out = {k: np.full(len(self.sleepers), v) for k, v in zip(SUPPORT, self.support)}
        for z in self.zones:
            inside = (self.sleepers >= z.start - 1e-9) & (self.sleepers <= z.end + 1e-9)
            for key, v in z.values:
                out[key][inside] = v
        return out

    # --- the matrices ---------------------------------------------------------------------------------

    @cached_property
    def matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """(K, M, C) over all DOFs (module docstring)."""
        n, S = self.ndof, len(self.sleepers)
        v = self.values
        k_rail, m_rail = beam(self.rail_x, self.rail_bending_stiffness, self.rail_mass_per_length)
        pad = (rail_rows(self.rail_x, 0, n, self.sleepers)
               - sp.csr_matrix((np.ones(S), (np.arange(S), self.sleeper_dof(np.arange(S)))), shape=(S, n)))
        sleeper = sp.csr_matrix((np.ones(S), (np.arange(S), self.sleeper_dof(np.arange(S)))), shape=(S, n))
        ballast = sp.csr_matrix((np.ones(S), (np.arange(S), self.ballast_dof(np.arange(S)))), shape=(S, n))
        compress = sleeper - ballast
        shear = ballast[:-1] - ballast[1:]
        mean = lambda key: 0.5 * (v[key][:-1] + v[key][1:])  # noqa: E731
        rail = sp.block_diag([k_rail, sp.csr_matrix((2 * S, 2 * S))])

        def springs(kp, kb, kf, kw):
            return (pad.T @ sp.diags(kp) @ pad + compress.T @ sp.diags(kb) @ compress
                    + ballast.T @ sp.diags(kf) @ ballast + shear.T @ sp.diags(kw) @ shear)

        K = rail + springs(v["pads.stiffness"], v["ballast.stiffness"], v["subgrade.stiffness"],
                           mean("ballast.shear_stiffness"))
        C = springs(v["pads.damping"], v["ballast.damping"], v["subgrade.damping"], mean("ballast.shear_damping"))
        masses = np.concatenate([np.full(S, self.sleeper_mass), v["ballast.mass"]])
        M = sp.block_diag([m_rail, sp.diags(masses)])
        return K.tocsr(), M.tocsr(), C.tocsr()

    @cached_property
    def free(self) -> np.ndarray:
        """The DOFs but the rail's w at both ends (pinned)."""
        return np.setdiff1d(np.arange(self.ndof), [0, 2 * len(self.rail_x) - 2])

    @cached_property
    def factor(self):
        from scipy.sparse.linalg import splu

        K = self.matrices[0][self.free][:, self.free].tocsc()
        return splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    # --- the reduction --------------------------------------------------------------------------------

    @cached_property
    def eigen(self) -> tuple[np.ndarray, np.ndarray]:
        """(omega (N,), mass-normalised mode vectors over all DOFs (N, ndof)), from the cache or solved."""
        data = cache.cached(self, "ballasted-modes", self._solve_modes, {"omega": (self.modes,),
                                                                         "vectors": (self.modes, self.ndof)})
        return data["omega"], data["vectors"]

    def _solve_modes(self) -> dict:
        from runtime.tracks.fe.reduction import lowest_modes

        K, M, _ = self.matrices
        k, m = (a[self.free][:, self.free].tocsc() for a in (K, M))
        lam, vec = lowest_modes(k, m, self.factor.solve, self.modes, self.max_frequency, self.source, "ballasted track")
        full = np.zeros((len(lam), self.ndof))
        full[:, self.free] = vec.T
        rail_w = full[:, 0:2 * len(self.rail_x):2]
        sign = np.sign(rail_w[np.arange(len(lam)), np.argmax(np.abs(rail_w), axis=1)])
        return {"omega": np.sqrt(np.maximum(lam, 0.0)), "vectors": full * sign[:, None]}

    @property
    def omega(self) -> np.ndarray:
        return self.eigen[0]

    @cached_property
    def damping_ratio(self) -> np.ndarray:
        """(N,) the dampers' diagonal share phi_n^T C phi_n / (2 omega_n) plus ``damping``."""
        vec = self.eigen[1]
        C = self.matrices[2]
        return self.damping + np.einsum("nd,nd->n", vec, (C @ vec.T).T) / (2 * self.omega)

    @cached_property
    def rail_modes(self) -> tuple[np.ndarray, np.ndarray]:
        rail = self.eigen[1][:, :2 * len(self.rail_x)]
        return rail[:, 0::2], rail[:, 1::2]

    @cached_property
    def flexibility(self) -> np.ndarray:
        """(ndof, 2 n_rail): K^-1 for loads on the rail DOFs, zero at the held ones; from the cache or solved."""
        def solve():
            rail = np.flatnonzero(self.free < 2 * len(self.rail_x))
            rhs = np.zeros((len(self.free), len(rail)))
            rhs[rail, np.arange(len(rail))] = 1.0
            out = np.zeros((self.ndof, 2 * len(self.rail_x)))
            out[np.ix_(self.free, self.free[rail])] = self.factor.solve(rhs)
            return {"flexibility": out}

        return cache.cached(self, "ballasted-flexibility", solve,
                            {"flexibility": (self.ndof, 2 * len(self.rail_x))})["flexibility"]

    @cached_property
    def rail_residual(self) -> np.ndarray:
        """(2 n_rail, 2 n_rail): the static flexibility of the rail DOFs less that of the modes."""
        n = 2 * len(self.rail_x)
        rail = self.eigen[1][:, :n]
        return self.flexibility[:n] - (rail.T / self.omega**2) @ rail

    # --- the sleepers' outputs --------------------------------------------------------------------------

    def nearest_sleepers(self, x) -> np.ndarray:
        """The index of the sleeper nearest each position x (m); -1 outside the section."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        index = np.clip(np.rint((x - self.sleepers[0]) / self.sleeper_spacing).astype(np.int64), 0,
                        len(self.sleepers) - 1)
        return np.where((x >= 0) & (x <= self.length), index, -1)

    def support_shapes(self, s) -> tuple[np.ndarray, np.ndarray]:
        """(N, P) modal displacements of the sleepers s and of their ballast masses (zero for s = -1)."""
        vec = self.eigen[1]
        s = np.asarray(s)
        on = s >= 0
        shapes = [np.where(on, vec[:, dof(np.maximum(s, 0))], 0.0) for dof in (self.sleeper_dof, self.ballast_dof)]
        return shapes[0], shapes[1]

    def support_residual(self, s, xi) -> tuple[np.ndarray, np.ndarray]:
        """(P, len(xi)) m/N each: the static displacement of the sleepers s and of their ballast masses per unit rail
        load at xi that the modes leave out, G - sum_n phi_n(s) Phi_n(xi) / omega_n^2."""
        idx, n, _, _ = hermite(self.rail_x, xi)
        dofs = 2 * idx[:, None] + np.arange(4)
        s = np.asarray(s)
        on = s >= 0
        out = []
        for dof in (self.sleeper_dof, self.ballast_dof):
            rows = self.flexibility[dof(np.maximum(s, 0))] - (self.eigen[1][:, dof(np.maximum(s, 0))].T
                                                               / self.omega**2) @ self.eigen[1][:, :2 * len(self.rail_x)]
            out.append(np.where(on[:, None], np.einsum("pqb,bq->pq", rows[:, dofs], n), 0.0))
        return out[0], out[1]

    # --- a field carried to another segment (runtime/tracks/following.py) ---------------------------------

    def transfer_from(self, old, offset: float) -> np.ndarray:
        """(N, N_old): the modal coordinates here of a field of ``old`` starting ``offset`` m (a whole number of
        sleeper spacings) before this one: the rail read by the old rail's Hermite cubic and its slope at the
        new nodes, each sleeper and ballast mass by the old one at the same line position (zero ahead of the old
        segment), then projected with this track's mass matrix, the held DOFs left out."""
        nr, S, So = len(self.rail_x), len(self.sleepers), len(old.sleepers)
        rows, cols, vals = [], [], []
        idx, n, dn, _ = hermite(old.rail_x, self.rail_x + offset)
        rail = 2 * idx[:, None] + np.arange(4)
        for k, basis in enumerate((n, dn)):
            rows.append(np.repeat(2 * np.arange(nr) + k, 4))
            cols.append(rail.ravel())
            vals.append(basis.T.ravel())
        first = (old.sleepers[0] - self.sleepers[0] - offset) / self.sleeper_spacing  # old index 0 in new indices
        source = np.arange(S) - int(round(first))
        keep = (source >= 0) & (source < So)
        for dof_new, dof_old in ((self.sleeper_dof, old.sleeper_dof), (self.ballast_dof, old.ballast_dof)):
            rows.append(dof_new(np.arange(S)[keep]))
            cols.append(dof_old(source[keep]))
            vals.append(np.ones(keep.sum()))
        P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.ndof, old.ndof))
        carried = np.zeros((self.ndof, len(old.omega)))
        carried[self.free] = (P @ old.eigen[1].T)[self.free]
        return (self.matrices[1] @ self.eigen[1].T).T @ carried


# --- the scenario's [track] table ---------------------------------------------------------------------------

KEYS = {"model": "", "length": "m", "modes": "1", "max_frequency": "Hz", "damping_ratio": "1", "rail": "", "pads": "",
        "sleepers": "", "ballast": "", "subgrade": "", "zones": ""}
TABLES = {"rail": {"bending_stiffness": "N m^2", "mass_per_length": "kg/m"},
          "pads": {"stiffness": "N/m", "damping": "N s/m", "spacing": "m"}, "sleepers": {"mass": "kg"},
          "ballast": {"mass": "kg", "stiffness": "N/m", "damping": "N s/m", "shear_stiffness": "N/m",
                      "shear_damping": "N s/m"},
          "subgrade": {"stiffness": "N/m", "damping": "N s/m"}}
ZERO_ALLOWED = {"pads.damping", "ballast.damping", "ballast.shear_stiffness", "ballast.shear_damping",
                "subgrade.damping"}  # a damper, or the shear coupling, may be left out
MAX_SLEEPERS = 200_000


def from_table(table: dict, c, path: str = "track", following: bool = False) -> BallastedTrack | None:
    """Check a ``[track] model = "ballasted"`` table; problems go to the collector ``c`` (all of them). On a
    following track ``length`` is the segment's and optional (None), the zones in line coordinates."""
    from modelgen.checks import join, known_keys, number, plausible, whole

    before = len(c.problems)
    required = set(TABLES) | (set() if following else {"length"})
    known_keys(c, table, path, KEYS, required=required)
    length = number(c, table, path, "length", "m", positive=True)
    if (("modes" in table) == ("max_frequency" in table)):
        c.add(join(path, "modes"), "give exactly one of 'modes' and 'max_frequency'", "write modes = 200 or max_frequency = 500.0")
    modes = whole(c, table, path, "modes", minimum=1, maximum=10**6, fix="give the number of modes to keep, e.g. modes = 200")
    frequency = number(c, table, path, "max_frequency", "Hz", positive=True)
    damping = number(c, table, path, "damping_ratio", "1", positive=True, allow_zero=True, default=0.0)
    if damping is not None and damping >= 1:
        c.add(join(path, "damping_ratio"), f"must be below 1 (critical damping), got {damping}",
              "give a ratio of critical damping added to the dampers', e.g. 0.02, or leave it out")
    values = {}
    for name, units in TABLES.items():
        sub = table.get(name)
        if sub is None:
            continue
        where = join(path, name)
        if not known_keys(c, sub, where, units, required=set(units)):
            continue
        for key, unit in units.items():
            if key in sub:
                values[f"{name}.{key}"] = plausible(c, f"{where}.{key}", number(
                    c, sub, where, key, unit, positive=True, allow_zero=f"{name}.{key}" in ZERO_ALLOWED), unit)
    spacing = values.get("pads.spacing")
    if spacing is not None and length is not None and spacing > length:
        c.add(join(path, "pads.spacing"), f"is longer than the section ({spacing} m > {length} m)",
              "give a spacing shorter than the section, e.g. 0.6")
    if spacing is not None and length is not None and length / spacing > MAX_SLEEPERS:
        c.add(join(path, "length"), f"holds {length / spacing:.3g} sleepers, more than {MAX_SLEEPERS}",
              "give a shorter section, or a following track (extent = \"following\")")
    zones = _zones(c, table.get("zones", []), join(path, "zones"), None if following else length)
    if len(c.problems) > before or None in values.values() or None in zones or \
            any(f"{n}.{k}" not in values for n, u in TABLES.items() for k in u) or (modes is None and frequency is None):
        return None
    track = BallastedTrack(length, values["rail.bending_stiffness"], values["rail.mass_per_length"], spacing,
                           values["sleepers.mass"], tuple(values[k] for k in SUPPORT), modes, frequency, damping,
                           tuple(zones), source=c.source)
    return track if following else sized(c, track, path)


def sized(c, track: BallastedTrack, path: str = "track") -> BallastedTrack | None:
    """The track, or None with a problem when it has no more free DOFs than the modes asked for, or a zone that
    holds no sleeper."""
    for i, z in enumerate(track.zones):
        if not np.any((track.sleepers >= z.start - 1e-9) & (track.sleepers <= z.end + 1e-9)):
            near = track.sleepers[np.argmin(np.abs(track.sleepers - 0.5 * (z.start + z.end)))]
            c.add(f"{path}.zones[{i}]", f"spans {z.start:g}-{z.end:g} m, where no sleeper stands (the nearest is at "
                  f"{near:g} m; they are {track.sleeper_spacing:g} m apart, centred on the section)",
                  "widen the zone or move it onto a sleeper")
            return None
    free = track.ndof - 2
    if track.modes is not None and track.modes >= free:
        c.add(f"{path}.modes", f"asks for {track.modes} modes but the track has {free} free degrees of freedom",
              f"ask for at most {free - 1} modes, or a longer section")
        return None
    return track


def _zones(c, raw, where, length) -> list:
    from modelgen.checks import known_keys, number, zone_span, zone_tables

    tables = zone_tables(c, raw, where)
    if tables is None:
        return [None]
    zones = []
    for p, t in tables:
        known_keys(c, t, p, {"start": "m", "end": "m", **ZONE_KEYS}, required={"start", "end"})
        start, end = zone_span(c, t, p, length)
        changes = tuple((k, number(c, t, p, k, unit, positive=True, allow_zero=k in ZERO_ALLOWED or k == "ballast.stiffness"))
                        for k, unit in ZONE_KEYS.items() if k in t)
        if not changes:
            c.add(p, "changes nothing", f"give one or more of {', '.join(ZONE_KEYS)}")
        zones.append(None if start is None or end is None or any(v is None for _, v in changes)
                     else Zone(start, end, changes))
    return zones


def segment(template: BallastedTrack, length: float) -> BallastedTrack:
    """A following track's segment without zones: the template at ``length`` (a multiple of the spacing), with
    ``max_frequency``, the number of modes below it in this segment kept for every segment."""
    import dataclasses

    plain = dataclasses.replace(template, length=length, zones=())
    if template.max_frequency is not None:
        plain = dataclasses.replace(plain, modes=len(plain.omega), max_frequency=None)
    return plain


# --- what ``vtsgen modes`` prints and draws ------------------------------------------------------------------

TEST_LOAD = 1.0e5  # N on the track model (both rails)


def describe(track: BallastedTrack) -> str:
    """The track, each mode's frequency and damping, and the static rail deflection under TEST_LOAD at the quarter
    points and at each zone's centre: the direct solve, the share the modes carry, the modes with the correction."""
    omega, xi = track.omega, track.damping_ratio
    lines = [f"ballasted track {track.length:g} m, {len(track.sleepers)} sleepers {track.sleeper_spacing:g} m apart, "
             f"{track.ndof - 2} free DOFs, {len(omega)} modes up to {omega.max() / (2 * np.pi):.1f} Hz",
             "   mode   f (Hz)   damping ratio"]
    lines += [f"  {n:5d} {w / (2 * np.pi):8.2f}   {z:.4f}" for n, (w, z) in enumerate(zip(omega, xi), start=1)]
    kn = TEST_LOAD / 1e3
    lines.append(f"static rail deflection under {kn:g} kN on the track model (both rails: {kn / 2:g} kN per rail):")
    lines.append("      x (m)   direct (mm)   modes alone (mm, share)   modes + static correction (mm)")
    points = [*(np.array([0.25, 0.5, 0.75]) * track.length), *(0.5 * (z.start + z.end) for z in track.zones)]
    n = 2 * len(track.rail_x)
    for x in points:
        H = rail_rows(track.rail_x, 0, n, [x]).toarray()
        direct = TEST_LOAD * float((H @ track.flexibility[:n] @ H.T)[0, 0])
        modal = TEST_LOAD * float(np.sum((track.shapes([x])[0][:, 0] / omega) ** 2))
        corrected = modal + TEST_LOAD * float(track.residual([x], [x])[0, 0])
        where = "" if x in points[:3] else "  (a zone's centre)"
        lines.append(f"  {x:9.2f}   {direct * 1e3:11.4f}   {modal * 1e3:10.4f} ({100 * modal / direct:5.1f} %)"
                     f"        {corrected * 1e3:12.4f}{where}")
    lines.append("The simulation uses the modes with the static correction ([track] static_correction, default true).")
    return "\n".join(lines)


def plot_modes(track: BallastedTrack, path, count: int = 6) -> None:
    """PNG of the first ``count`` modes: the rail deflection, and the sleepers' and the ballast masses'
    displacements at their positions (mass-normalised, 1/sqrt(kg)), the zones shaded. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from modelgen.atomic import atomic_path

    count = min(count, len(track.omega))
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True, layout="constrained")
    xs = np.linspace(0, track.length, 20 * len(track.rail_x))
    phi = track.shapes(xs)[0]
    s = np.arange(len(track.sleepers))
    sleeper, ballast = track.support_shapes(s)
    for n in range(count):
        label = f"mode {n + 1}: {track.omega[n] / (2 * np.pi):.2f} Hz"
        axes[0].plot(xs, phi[n], lw=0.9, label=label)
        axes[1].plot(track.sleepers, sleeper[n], ".-", lw=0.6, ms=2)
        axes[2].plot(track.sleepers, ballast[n], ".-", lw=0.6, ms=2)
    for ax, what in zip(axes, ("rail", "sleepers", "ballast masses")):
        ax.set_ylabel(f"{what} (1/sqrt(kg))", fontsize=8)
        ax.grid(alpha=0.3)
        for z in track.zones:
            ax.axvspan(z.start, z.end, color="0.9", zorder=0)
    axes[0].set_title("mode shapes of the ballasted track (downward +), zones shaded", fontsize=9)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("x (m)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
