"""The FE section's statics against an independent FE code, OpenSees (docs/validation.md sec. 11).

One section (18 m long, the four layers of examples/embankment_soft_zone.toml, 10.05 m deep, a
soft spot in the subgrade bed from 9 to 12 m, ends = "rollers") is built twice: by vtsgen from its
``[track]`` table (runtime.tracks.fe.from_table), and in OpenSees (openseespy) from the same
definition, on the same node coordinates (vtsgen's grid: geometry only, no matrix of vtsgen's):

- continuum: "quad" elements (bilinear, 2 x 2 Gauss points), "PlaneStrain", thickness = width, an
  ElasticIsotropic nDMaterial per element from the layer the element's row lies in, replaced by the
  zone's values where the element's centre lies inside the zone; bottom nodes fixed, u_x held at
  both ends (rollers; u_d too with --ends fixed). vtsgen integrates its quads with 3 x 3 Gauss
  points (scikit-fem's default order for ElementQuad1); on rectangles both rules are exact, so the
  two element stiffnesses are the same;
- rail: elasticBeamColumn elements (EI of both rails, linear transformation) on vtsgen's rail node
  positions, u_x held at every rail node (vtsgen's rail has no axial DOF), w held at both ends;
- pads and sleepers: vtsgen's sleeper is rigid in the vertical, its displacement the mean of the
  continuum's top displacement over its footprint, s = sum_i g_i u_i with
  g_i = (1/b) int_footprint N_i dx (N_i the top nodes' hat functions, b the bearing width), and
  its pad force P reaches the continuum as the uniform pressure P / (b W), the nodal forces g_i P.
  The pad with this sleeper stores k_p (w - sum_i g_i u_i)^2 / 2; as sum_i g_i = 1 that quadratic
  form is exactly a network of two-node springs (its matrix has zero row sums): k_p g_i between
  the rail node at the sleeper and top node i, and -k_p g_i g_j between top nodes i < j. Each is
  an OpenSees zeroLength spring in the vertical (an Elastic uniaxialMaterial, negative for the
  pairs), its far end an auxiliary node tied by equalDOF. The weights g_i are integrated here by
  the midpoint rule on each element edge (exact for linear hats), not read from vtsgen.

Static 100 kN loads on the rail beam (both rails together), one case each: at a sleeper, at
mid-span between two sleepers, and inside the soft spot between two rail nodes (an eleLoad
-beamPoint in OpenSees, vtsgen's Hermite load vector). Solved by OpenSees (Transformation
constraints, UmfPack, one linear static step) and by vtsgen (FETrack.static_rail_deflection,
the stress from FETrack.continuum_residual plus the modal part, i.e. what a simulation uses).

Compared: the rail deflection at every rail node (OpenSees' nodal displacements) and at the load
(Hermite interpolation of the nodal w, theta, as vtsgen interpolates); the vertical stress
sigma_v = -sigma_yy (compression positive) at points (x, depth), the point in the element below
and ahead of it, as vtsgen's continuum_rows takes it, (a) recomputed from OpenSees' nodal
displacements of that element with the bilinear shape functions' derivatives (same evaluation,
isolates the solver), and (b) OpenSees' own Gauss-point stresses (eleResponse "stresses")
extrapolated bilinearly to the point (exact: sigma_yy of a bilinear rectangle is linear in x and y).

Nothing is written into the repository (the mode cache goes to a temporary folder, removed at the
end, unless VTSGEN_CACHE is set). Needs the optional dependency openseespy. Usage:

    python benchmarks/fe_against_opensees.py [--element-size H] [--ends rollers|fixed]
"""

from __future__ import annotations

import sys

sys.dont_write_bytecode = True  # no __pycache__ next to the script either

import argparse  # noqa: E402
import importlib.metadata  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

LAYERS = [  # examples/embankment_soft_zone.toml
    {"name": "ballast", "thickness": 0.35, "youngs_modulus": 1.5e8, "poisson_ratio": 0.27, "density": 1800.0},
    {"name": "subgrade_bed", "thickness": 0.7, "youngs_modulus": 1.2e8, "poisson_ratio": 0.28, "density": 1950.0},
    {"name": "embankment", "thickness": 3.0, "youngs_modulus": 6.0e7, "poisson_ratio": 0.3, "density": 1900.0},
    {"name": "foundation", "thickness": 6.0, "youngs_modulus": 3.0e7, "poisson_ratio": 0.33, "density": 1800.0},
]
ZONE = {"layer": "subgrade_bed", "start": 9.0, "end": 12.0, "youngs_modulus": 3.0e7, "poisson_ratio": 0.35}
FORCE = 1.0e5  # N, downward, on the rail beam (both rails)
LOADS = [(4.5, "at a sleeper"), (4.8, "mid-span"), (10.62, "in the zone, between rail nodes")]  # x (m)
POINTS = [  # (x, depth) m: where the vertical stress is compared
    (4.5, 0.0, "top of ballast, under a sleeper"),
    (4.5, 0.35, "top of subgrade bed"),
    (4.6, 0.5, "in the subgrade bed"),
    (10.5, 0.35, "top of subgrade bed, zone"),
    (10.5, 1.05, "top of embankment, below zone"),
    (4.5, 4.05, "top of foundation"),
]
MODES = 20


def track_table(element_size: float, ends: str = "rollers") -> dict:
    return {"model": "fe", "length": 18.0, "element_size": element_size, "width": 3.0, "modes": MODES,
            "damping_ratio": 0.05, "ends": ends,
            "rail": {"bending_stiffness": 1.3248e7, "mass_per_length": 121.28},
            "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6},
            "sleepers": {"mass": 251.0, "bearing_width": 0.3},
            "layers": LAYERS, "zones": [ZONE]}


def import_opensees():
    try:
        import openseespy.opensees as ops
    except (ImportError, OSError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"fe_against_opensees: openseespy cannot be imported ({reason}); install it with "
              f"pip install -e \".[validation]\" (on Debian/Ubuntu also apt-get install libblas3 liblapack3)",
              file=sys.stderr)
        sys.exit(2)
    return ops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--element-size", type=float, default=0.175, help="m (default 0.175)")
    parser.add_argument("--ends", choices=("rollers", "fixed"), default="rollers", help="(default rollers)")
    args = parser.parse_args()
    ops = import_opensees()
    if os.environ.get("VTSGEN_CACHE"):
        run(ops, args)
        return
    with tempfile.TemporaryDirectory(prefix="vtsgen-opensees-") as cache:
        os.environ["VTSGEN_CACHE"] = cache
        run(ops, args)


# --- vtsgen ----------------------------------------------------------------------------------------

def vtsgen_solution(track, x_load: float) -> dict:
    """Rail deflection at the rail nodes and at the load, and sigma_v at POINTS, by vtsgen's API."""
    from runtime.tracks.fe import reduction

    rail_x = track.grid.rail_x
    px, pd = (np.array([p[k] for p in POINTS]) for k in (0, 1))
    w_nodes = track.static_rail_deflection([x_load], [FORCE], rail_x)
    w_load = track.static_rail_deflection([x_load], [FORCE], [x_load])[0]
    # the stress as a simulation sees it: residual (static correction) plus the modal part
    _, s_res = track.continuum_residual(px, pd, [x_load])
    _, s_modal = track.continuum_shapes(px, pd)
    phi = track.shapes([x_load])[0]  # (N, 1)
    sigma = FORCE * (s_res + (s_modal.T / track.omega**2) @ phi)[:, 0]
    # and from the direct static solve K u = H^T P (as static_rail_deflection does)
    mesh = track.mesh
    f = mesh.rail_interpolation([x_load]).T @ np.array([FORCE])
    u = np.zeros(mesh.ndof)
    u[mesh.free] = track.factor.solve(f[mesh.free])
    sigma_direct = reduction.continuum_rows(track, px, pd)[1] @ u
    return {"w_nodes": w_nodes, "w_load": w_load, "sigma": sigma, "sigma_direct": sigma_direct}


# --- OpenSees --------------------------------------------------------------------------------------

def footprint_weights(x, a, b) -> dict[int, float]:
    """g_i = (1/(b - a)) int_a^b N_i dx over the hat functions on the nodes x, by the midpoint rule on
    each element edge's overlap with [a, b] (exact: N_i is linear there)."""
    g: dict[int, float] = {}
    for i in range(len(x) - 1):
        lo, hi = max(a, x[i]), min(b, x[i + 1])
        if hi <= lo:
            continue
        m, le = 0.5 * (lo + hi), x[i + 1] - x[i]
        g[i] = g.get(i, 0.0) + (hi - lo) * (x[i + 1] - m) / le / (b - a)
        g[i + 1] = g.get(i + 1, 0.0) + (hi - lo) * (m - x[i]) / le / (b - a)
    return g


class OpenSeesSection:
    """The section in OpenSees from the track table, on the node coordinates x, depth, rail_x,
    sleeper_x; y = -depth (upward), so u_y = -u_d and the rail's w = -u_y, theta = -r_z."""

    RAIL, AUX = 1_000_000, 2_000_000  # node tag offsets

    def __init__(self, ops, table: dict, x, depth, rail_x, sleeper_x):
        self.ops = ops
        self.x, self.depth, self.rail_x, self.sleeper_x = (np.asarray(a, dtype=float)
                                                            for a in (x, depth, rail_x, sleeper_x))
        nx, nd = len(self.x), len(self.depth)
        self.nd = nd
        ops.wipe()
        ops.model("basic", "-ndm", 2, "-ndf", 2)
        for i in range(nx):
            for j in range(nd):
                ops.node(self.cnode(i, j), float(self.x[i]), -float(self.depth[j]))
                bottom, end = j == nd - 1, i in (0, nx - 1)
                if bottom or end:
                    held_d = bottom or table["ends"] == "fixed"
                    ops.fix(self.cnode(i, j), 1, 1 if held_d else 0)
        # materials: layer of each element row from the table's thicknesses, zones by element centre
        tops = np.concatenate([[0.0], np.cumsum([la["thickness"] for la in table["layers"]])])
        self.props = {}  # (i, j) -> (E, nu)
        materials = {}
        for j in range(nd - 1):
            mid = 0.5 * (self.depth[j] + self.depth[j + 1])
            k = int(np.searchsorted(tops, mid)) - 1
            layer = table["layers"][k]
            for i in range(nx - 1):
                e, nu = layer["youngs_modulus"], layer["poisson_ratio"]
                centre = 0.5 * (self.x[i] + self.x[i + 1])
                for z in table.get("zones", []):
                    if z["layer"] == layer["name"] and z["start"] < centre < z["end"]:
                        e, nu = z.get("youngs_modulus", e), z.get("poisson_ratio", nu)
                if (e, nu) not in materials:
                    materials[(e, nu)] = len(materials) + 1
                    ops.nDMaterial("ElasticIsotropic", materials[(e, nu)], e, nu)
                self.props[(i, j)] = (e, nu)
                # counter-clockwise in (x, y): bottom-left, bottom-right, top-right, top-left
                ops.element("quad", self.element(i, j), self.cnode(i, j + 1), self.cnode(i + 1, j + 1),
                            self.cnode(i + 1, j), self.cnode(i, j), float(table["width"]), "PlaneStrain",
                            materials[(e, nu)])
        # rail
        ops.model("basic", "-ndm", 2, "-ndf", 3)
        nr = len(self.rail_x)
        for k, xr in enumerate(self.rail_x):
            ops.node(self.RAIL + k, float(xr), 1.0)  # above the continuum; only x matters
            ops.fix(self.RAIL + k, 1, 1 if k in (0, nr - 1) else 0, 0)  # no axial DOF; pinned ends
        ops.geomTransf("Linear", 1)
        for k in range(nr - 1):
            ops.element("elasticBeamColumn", self.RAIL + k, self.RAIL + k, self.RAIL + k + 1, 1.0,
                        float(table["rail"]["bending_stiffness"]), 1.0, 1)
        # pads and sleepers: the spring network of k_p (w - sum g_i u_i)^2 / 2
        ops.model("basic", "-ndm", 2, "-ndf", 2)
        kp, half = float(table["pads"]["stiffness"]), 0.5 * float(table["sleepers"]["bearing_width"])
        self.weights = []
        aux = self.AUX
        mat = 1000
        springs = []  # (retained node, top node i, stiffness)
        for xs in self.sleeper_x:
            (seat,) = np.flatnonzero(np.abs(self.rail_x - xs) < 1e-9)
            g = footprint_weights(self.x, xs - half, xs + half)
            self.weights.append(g)
            nodes = sorted(g)
            springs += [(self.RAIL + int(seat), i, kp * g[i]) for i in nodes]
            springs += [(self.cnode(i, 0), j, -kp * g[i] * g[j]) for a, i in enumerate(nodes) for j in nodes[a + 1:]]
        for retained, i, k in springs:
            aux += 1
            mat += 1
            ops.node(aux, float(self.x[i]), 0.0)  # at top node i, so that the spring has zero length
            ops.fix(aux, 1, 0)
            ops.equalDOF(retained, aux, 2)
            ops.uniaxialMaterial("Elastic", mat, k)
            ops.element("zeroLength", aux, aux, self.cnode(i, 0), "-mat", mat, "-dir", 2)
        self.springs = len(springs)
        self.elements = (nx - 1) * (nd - 1)

    def cnode(self, i, j) -> int:
        return int(1 + i * self.nd + j)

    def element(self, i, j) -> int:
        return int(1 + i * (self.nd - 1) + j)

    def solve(self, case: int, x_load: float, force: float) -> float:
        """One linear static step under the rail load; returns the sum of the vertical reactions at
        the held DOFs (the bottom, the rail's ends), NaN when a sleeper's footprint reaches a held node."""
        ops = self.ops
        ops.timeSeries("Linear", case)
        ops.pattern("Plain", case, case)
        on = np.flatnonzero(np.abs(self.rail_x - x_load) < 1e-9)
        if len(on):
            ops.load(self.RAIL + int(on[0]), 0.0, -force, 0.0)
        else:
            k = int(np.searchsorted(self.rail_x, x_load)) - 1
            ops.eleLoad("-ele", self.RAIL + k, "-type", "-beamPoint", -force,
                        (x_load - self.rail_x[k]) / (self.rail_x[k + 1] - self.rail_x[k]))
        ops.constraints("Transformation")
        ops.numberer("RCM")
        ops.system("UmfPack")
        ops.algorithm("Linear")
        ops.integrator("LoadControl", 1.0)
        ops.analysis("Static")
        if ops.analyze(1) != 0 or abs(ops.getLoadFactor(case) - 1.0) > 1e-12:
            raise RuntimeError("OpenSees: the static analysis failed")
        ops.reactions()
        held = [n for n in ops.getFixedNodes() if 2 in ops.getFixedDOFs(n)]
        if set(held) & set(ops.getRetainedNodes()):
            return math.nan  # a held node carries an equalDOF too: its reaction includes the spring's force
        return sum(ops.nodeReaction(n, 2) for n in held)

    def clear(self, case: int) -> None:
        """Back to the unloaded state for the next case."""
        ops = self.ops
        ops.remove("loadPattern", case)
        ops.wipeAnalysis()
        ops.reset()
        ops.setTime(0.0)

    def rail(self, x) -> np.ndarray:
        """Rail deflection (downward) at x by the Hermite cubics of the nodal w and theta."""
        k = np.clip(np.searchsorted(self.rail_x, x, side="right") - 1, 0, len(self.rail_x) - 2)
        out = []
        for xi, ki in zip(np.atleast_1d(x), np.atleast_1d(k).tolist()):
            le = self.rail_x[ki + 1] - self.rail_x[ki]
            s = (xi - self.rail_x[ki]) / le
            w0, w1 = (-self.ops.nodeDisp(self.RAIL + ki + a, 2) for a in (0, 1))
            t0, t1 = (-self.ops.nodeDisp(self.RAIL + ki + a, 3) for a in (0, 1))
            out.append((1 - 3 * s**2 + 2 * s**3) * w0 + le * (s - 2 * s**2 + s**3) * t0
                       + (3 * s**2 - 2 * s**3) * w1 + le * (s**3 - s**2) * t1)
        return np.array(out)

    def cell(self, x, d):
        """The element (i, j) a point belongs to: below and ahead of it on a boundary."""
        i = min(max(int(np.searchsorted(self.x, x, side="right")) - 1, 0), len(self.x) - 2)
        j = min(max(int(np.searchsorted(self.depth, d, side="right")) - 1, 0), len(self.depth) - 2)
        return i, j

    def sigma_from_displacements(self, x, d) -> float:
        """sigma_v = -sigma_yy at (x, -d) from the element's nodal displacements (bilinear shape functions)."""
        i, j = self.cell(x, d)
        x0, x1, y0, y1 = self.x[i], self.x[i + 1], -self.depth[j + 1], -self.depth[j]
        y = -d
        corners = [(i, j + 1, x0, y0), (i + 1, j + 1, x1, y0), (i + 1, j, x1, y1), (i, j, x0, y1)]
        hx, hy = x1 - x0, y1 - y0
        exx = eyy = 0.0
        for ci, cj, xc, yc in corners:
            ux, uy = self.ops.nodeDisp(self.cnode(ci, cj))
            sx, sy = (1.0 if xc == x1 else -1.0), (1.0 if yc == y1 else -1.0)
            fx = (x - x0) / hx if xc == x1 else (x1 - x) / hx  # the 1-D linear factors
            fy = (y - y0) / hy if yc == y1 else (y1 - y) / hy
            exx += ux * sx / hx * fy
            eyy += uy * sy / hy * fx
        e, nu = self.props[(i, j)]
        lam, mu = e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))
        return -(lam * (exx + eyy) + 2 * mu * eyy)

    def sigma_from_gauss_points(self, x, d) -> float:
        """-sigma_yy of OpenSees' 2 x 2 Gauss points (order (-,-), (+,-), (+,+), (-,+) in the element's
        natural coordinates) extrapolated bilinearly to the point."""
        i, j = self.cell(x, d)
        s = np.asarray(self.ops.eleResponse(self.element(i, j), "stresses")).reshape(4, 3)[:, 1]
        xi = 2 * (x - self.x[i]) / (self.x[i + 1] - self.x[i]) - 1
        eta = 2 * (-d + self.depth[j + 1]) / (self.depth[j + 1] - self.depth[j]) - 1
        r, q = math.sqrt(3) * xi, math.sqrt(3) * eta  # in units of the Gauss points' coordinates
        n = [(1 - r) * (1 - q), (1 + r) * (1 - q), (1 + r) * (1 + q), (1 - r) * (1 + q)]
        return -0.25 * float(np.dot(n, s))


# --- the comparison --------------------------------------------------------------------------------

def rel(a, b) -> float:
    a, b = np.atleast_1d(a), np.atleast_1d(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def versions(ops) -> str:
    def v(name):
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return "?"
    return (f"vtsgen {v('vtsgen')}, openseespy {v('openseespy')} (OpenSees {ops.version()}), "
            f"scikit-fem {v('scikit-fem')}, numpy {v('numpy')}, scipy {v('scipy')}, Python {platform.python_version()}")


def run(ops, args) -> None:
    from modelgen.errors import Collector
    from runtime.tracks import fe

    t0 = time.perf_counter()
    table = track_table(args.element_size, args.ends)
    c = Collector("fe_against_opensees")
    track = fe.from_table(table, c)
    c.raise_if_any()
    g = track.grid
    track.omega  # the modes, for the stress by the public route
    t1 = time.perf_counter()
    section = OpenSeesSection(ops, table, g.x, g.depth, g.rail_x, g.sleeper_x)
    t2 = time.perf_counter()
    vt_time, os_time = t1 - t0, t2 - t1
    rows, worst = [], {"rail": 0.0, "sigma": 0.0, "gauss": 0.0, "direct": 0.0, "equilibrium": 0.0}
    for case, (x_load, what) in enumerate(LOADS, start=1):
        a = time.perf_counter()
        ref = vtsgen_solution(track, x_load)
        b = time.perf_counter()
        reaction = section.solve(case, x_load, FORCE)
        w_nodes = section.rail(g.rail_x)
        w_load = section.rail([x_load])[0]
        sig = [section.sigma_from_displacements(px, pd) for px, pd, _ in POINTS]
        gauss = [section.sigma_from_gauss_points(px, pd) for px, pd, _ in POINTS]
        section.clear(case)
        worst["equilibrium"] = float(np.max([worst["equilibrium"], abs(reaction - FORCE) / FORCE]))  # NaN stays
        e = time.perf_counter()
        vt_time, os_time = vt_time + (b - a), os_time + (e - b)
        head = f"load {FORCE / 1e3:g} kN at x = {x_load:g} m ({what})"
        rows.append((head,))
        r_nodes, r_load = rel(w_nodes, ref["w_nodes"]), rel(w_load, ref["w_load"])
        rows.append(("  rail w at the load (mm)", 1e3 * ref["w_load"], 1e3 * w_load, r_load))
        rows.append((f"  rail w, {len(g.rail_x)} rail nodes (max |d| / max |w|)", 1e3 * ref["w_nodes"].max(),
                     1e3 * w_nodes.max(), r_nodes))
        worst["rail"] = max(worst["rail"], r_nodes, r_load)
        for (px, pd, name), s_vt, s_os, s_gp, s_dir in zip(POINTS, ref["sigma"], sig, gauss, ref["sigma_direct"]):
            rows.append((f"  sigma_v (kPa) at ({px:g}, {pd:g}) {name}", s_vt / 1e3, s_os / 1e3, rel(s_os, s_vt),
                         s_gp / 1e3, rel(s_gp, s_vt)))
            worst["sigma"] = max(worst["sigma"], rel(s_os, s_vt))
            worst["gauss"] = max(worst["gauss"], rel(s_gp, s_vt))
            worst["direct"] = max(worst["direct"], rel(s_dir, s_vt))

    nx, nd = len(g.x) - 1, len(g.depth) - 1
    print(f"FE section {table['length']:g} m x {g.depth[-1]:g} m, {nx} x {nd} quads, {len(g.rail_x)} rail nodes, "
          f"{len(g.sleeper_x)} sleepers, {g.free_dofs} free DOFs in vtsgen; zone {ZONE['layer']} "
          f"{ZONE['start']:g}-{ZONE['end']:g} m (E = {ZONE['youngs_modulus']:g} Pa, nu = {ZONE['poisson_ratio']:g}); "
          f"ends = {table['ends']!r}")
    print(f"OpenSees: {section.elements} quad (PlaneStrain, thickness {table['width']:g} m), {len(g.rail_x) - 1} "
          f"elasticBeamColumn, {section.springs} zeroLength pad/sleeper springs")
    print()
    print(f"{'quantity':<62} {'vtsgen':>12} {'OpenSees':>12} {'rel. diff':>9}   {'OpenSees GP':>12} {'rel. diff':>9}")
    for row in rows:
        if len(row) == 1:
            print(row[0])
        elif len(row) == 4:
            print(f"{row[0]:<62} {row[1]:12.6f} {row[2]:12.6f} {row[3]:9.1e}")
        else:
            print(f"{row[0]:<62} {row[1]:12.4f} {row[2]:12.4f} {row[3]:9.1e}   {row[4]:12.4f} {row[5]:9.1e}")
    print()
    print("OpenSees: sigma_v recomputed from OpenSees' nodal displacements by the bilinear shape functions;")
    print("OpenSees GP: OpenSees' own Gauss-point stresses (eleResponse 'stresses') extrapolated bilinearly to it.")
    print("vtsgen sigma_v: continuum_residual + modal part (what a simulation uses); against vtsgen's direct solve")
    print(f"  K u = H^T P with reduction.continuum_rows: max rel. diff {worst['direct']:.1e}")
    if math.isnan(worst["equilibrium"]):
        print("OpenSees equilibrium: not checked (a sleeper's footprint reaches a held end node)")
    else:
        print(f"OpenSees equilibrium: the vertical reactions sum to the load within {worst['equilibrium']:.1e}")
    print(f"worst rel. diff: rail {worst['rail']:.1e}, sigma_v (nodal) {worst['sigma']:.1e}, sigma_v (Gauss points) "
          f"{worst['gauss']:.1e}")
    print(f"time: vtsgen {vt_time:.2f} s (mesh, assembly, LU, {MODES} modes, 3 cases), OpenSees {os_time:.2f} s "
          f"(model, 3 cases), total {time.perf_counter() - t0:.2f} s")
    print(f"versions: {versions(ops)}", flush=True)


if __name__ == "__main__":
    main()
