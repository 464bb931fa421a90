"""The FE track-subgrade section (runtime/tracks/fe.py) against references nobody here wrote:
Q1 eigenvalue convergence, the spectral identity K^-1 = sum phi phi^T / omega^2, Hooke's law,
vertical equilibrium and the closed-form beam on a Winkler foundation (docs/validation.md sec. 3)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from modelgen.errors import Collector, InputError
from runtime.cli import main
from runtime.tracks import beam, fe
from runtime.tracks.fe import reduction

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def layer(name, thickness, e, nu, rho):
    return {"name": name, "thickness": thickness, "youngs_modulus": e, "poisson_ratio": nu, "density": rho}


def table(**changes):
    """A small embankment section with the issue's track values; ``changes`` replace top-level keys."""
    t = {"model": "fe", "length": 12.0, "element_size": 0.3, "width": 3.0, "modes": 6, "damping_ratio": 0.05,
         "ends": "rollers", "rail": {"bending_stiffness": 1.33e7, "mass_per_length": 121.3},
         "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6}, "sleepers": {"mass": 251.0},
         "layers": [layer("ballast", 0.3, 1.5e8, 0.27, 1800.0), layer("subgrade_bed", 0.6, 1.2e8, 0.28, 1950.0),
                    layer("embankment", 1.2, 6.0e7, 0.3, 1900.0)],
         "zones": [{"layer": "subgrade_bed", "start": 4.0, "end": 6.0, "youngs_modulus": 3.0e7}]}
    t.update(changes)
    return t


def table_without(key, **changes):
    t = table(**changes)
    del t[key]
    return t


def build(t) -> fe.FETrack:
    c = Collector("test.toml")
    track = fe.from_table(t, c)
    c.raise_if_any()
    return track


def fitted_order(values, ratio=2.0):
    """Richardson: p = log(|f1 - f2| / |f2 - f3|) / log(ratio) for three meshes refined by ``ratio``."""
    f = np.asarray(values)
    return np.log(np.abs(f[0] - f[1]) / np.abs(f[1] - f[2])) / np.log(ratio)


# --- invariants of the assembled model --------------------------------------------------------------

def test_mass_and_rigid_translation():
    """1^T M 1 over the vertical DOFs is the whole mass; a rigid vertical shift strains nothing."""
    track = build(table())
    k, m = track.matrices
    mesh, g = track.mesh, track.grid
    down = np.zeros(mesh.ndof)
    down[mesh.ud.ravel()] = 1.0
    down[mesh.nc::2] = 1.0  # rail deflections (not slopes)
    soil = track.width * track.length * sum(la["density"] * la["thickness"] for la in table()["layers"])
    total = soil + 121.3 * track.length + 251.0 * len(g.sleeper_x)
    assert down @ m @ down == pytest.approx(total, rel=1e-12)
    assert np.abs(k @ down).max() < 1e-12 * np.abs(k).max()
    assert abs(k - k.T).max() < 1e-12 * abs(k).max() and abs(m - m.T).max() == 0


def test_modes_are_mass_normalised_and_shapes_consistent():
    track = build(table())
    k, m = track.free_matrices
    phi = track.eigen[1][:, track.mesh.free]
    assert np.allclose(phi @ m @ phi.T, np.eye(len(track.omega)), atol=1e-10)
    assert np.allclose(phi @ k @ phi.T, np.diag(track.omega**2), rtol=1e-8, atol=1e-8 * track.omega.max() ** 2)
    assert np.all(np.diff(track.omega) > 0)
    # Phi' and Phi'' are the derivatives of Phi (central differences inside a beam element)
    x = np.array([1.23, 5.55, 9.07])
    h = 1e-4
    p, dp, d2p = track.shapes(x)
    pm, pp = track.shapes(x - h)[0], track.shapes(x + h)[0]
    assert np.allclose((pp - pm) / (2 * h), dp, rtol=1e-6, atol=1e-9 * np.abs(dp).max())
    assert np.allclose((pp - 2 * p + pm) / h**2, d2p, rtol=1e-4, atol=1e-5 * np.abs(d2p).max())
    assert np.all(np.stack(track.shapes(np.array([-0.5, 12.5]))) == 0)
    assert np.allclose(track.shapes(np.array([0.0, 12.0]))[0], 0)  # pinned rail ends


def test_damping_ratio_adds_the_pads_share():
    rayleigh = build(table_without("damping_ratio", rayleigh=[0.5, 2e-4],
                                   pads={"stiffness": 1.3e8, "damping": 0.0, "spacing": 0.6}))
    w = rayleigh.omega
    assert np.allclose(rayleigh.damping_ratio, 0.5 / (2 * w) + 2e-4 * w / 2)
    track = build(table())
    assert np.all(track.pad_damping_ratio > 0)
    assert np.allclose(track.damping_ratio, 0.05 + track.pad_damping_ratio)


# --- mesh convergence --------------------------------------------------------------------------------

def test_mesh_convergence_of_the_first_frequencies():
    """Bilinear elements: frequency errors O(h^2). A uniform section whose layer interfaces and
    sleeper footprints (0.2 m wide, centred 0.3 + 0.6 k) lie on the mesh lines of every mesh."""
    t = table(modes=3, zones=[], layers=[layer("ballast", 0.4, 1.5e8, 0.27, 1800.0),
                                         layer("subgrade_bed", 0.6, 1.2e8, 0.28, 1950.0),
                                         layer("embankment", 1.0, 6.0e7, 0.3, 1900.0)])
    t["sleepers"] = {"mass": 251.0, "bearing_width": 0.2}
    freqs = [build(t | {"element_size": h}).omega for h in (0.2, 0.1, 0.05)]
    order = fitted_order(freqs)
    print(f"\nfirst frequencies (Hz) at h = 0.2, 0.1, 0.05 m: {np.array(freqs) / (2 * np.pi)}; fitted orders {order}")
    assert np.all((1.7 < order) & (order < 2.3))
    assert np.all(np.diff(freqs, axis=0) < 0)  # a conforming mesh refined converges from above


# --- modal truncation against the direct static solve -----------------------------------------------

def test_modal_truncation_converges_to_the_static_solve():
    """sum_{n<=N} Phi_n(x)^2 / omega_n^2 rises monotonically to the direct solve G(x, x) (the
    spectral identity K^-1 = sum phi phi^T / omega^2 with every mode); the residual flexibility
    (mode-acceleration correction) closes the gap at any N."""
    short = {"length": 7.2}
    every = build(table(**short, modes=build(table(**short)).grid.free_dofs - 1))
    x = np.array([3.6])  # mid-section, half-way between two sleepers
    direct = every.static_rail_deflection(x, [1.0], x)[0]
    partial = np.cumsum(every.shapes(x)[0][:, 0] ** 2 / every.omega**2)
    assert np.all(np.diff(partial) >= 0) and partial[-1] <= direct * (1 + 1e-9)
    assert partial[-1] == pytest.approx(direct, rel=1e-6)  # all but the mesh's highest mode
    error = 1 - partial / direct
    needed = {tol: int(np.argmax(error <= tol)) + 1 for tol in (0.02, 0.005)}
    print(f"\nstatic rail deflection {direct * 1e5 * 1e3:.3f} mm per 100 kN; of {len(partial)} modes, "
          + ", ".join(f"{n} (up to {every.omega[n - 1] / (2 * np.pi):.0f} Hz) for {100 * tol:g} %"
                      for tol, n in needed.items()))
    ten = build(table(**short, modes=10))
    for truncated in (ten, every):
        z = np.sum(truncated.shapes(x)[0][:, 0] ** 2 / truncated.omega**2) + truncated.residual(x, x)[0, 0]
        assert z == pytest.approx(direct, rel=1e-9)
    points = np.array([1.0, 3.6, 5.9])
    r = ten.residual(points, points)
    assert np.allclose(r, r.T, rtol=1e-9) and np.linalg.eigvalsh(r).min() > 0


# --- thin stiff layer = beam on a Winkler foundation -------------------------------------------------

def winkler_section(spacing):
    """Rail on pads k_p = k s on one thin layer 10^5 times stiffer than the pads, fixed below."""
    k_winkler = 1.3e8 / 0.6
    return {"length": 24.0, "element_size": 0.05, "width": 3.0, "modes": 6, "damping_ratio": 0.0, "ends": "fixed",
            "rail": {"bending_stiffness": 1.33e7, "mass_per_length": 121.3},
            "pads": {"stiffness": k_winkler * spacing, "damping": 0.0, "spacing": spacing},
            "sleepers": {"mass": 251.0 * spacing / 0.6, "bearing_width": spacing / 2},
            "layers": [layer("stiff", 0.1, 2e12, 0.2, 2500.0)]}


def test_thin_stiff_layer_is_a_beam_on_a_winkler_foundation():
    """Static deflection (docs/validation.md sec. 3, infinite beam) and frequencies (beam.py, simply
    supported) of the rail on the equivalent Winkler foundation k = k_series / s, k_series the pad in
    series with the layer column under a footprint (E_oed b W / t, a 1e-5 correction).

    Tolerance: the supports are discrete. Replacing sum_s k_p w(x_s)^2 by int k w^2 dx (Euler-Maclaurin,
    sleepers centred) leaves no s^2 term (it is a boundary term, zero here), so the difference is
    O((beta s)^4): under 2 % (static) and 0.5 % (frequencies) at the usual s = 0.6 m (beta s = 0.85),
    and falling with a fitted order near 4 (3.5 to 5: the next term is O(s^6)) as the sleepers are made denser at constant k_p / s.
    A wrong factor in the pads, the layer or the beam leaves a difference that does not fall."""
    static, freq = [], []
    for s in (0.6, 0.3, 0.15):
        t = winkler_section(s)
        track = build(t)
        lay = t["layers"][0]
        nu = lay["poisson_ratio"]
        e_oed = lay["youngs_modulus"] * (1 - nu) / ((1 + nu) * (1 - 2 * nu))
        k_layer = e_oed * (s / 2) * t["width"] / lay["thickness"]
        k = 1 / (1 / t["pads"]["stiffness"] + 1 / k_layer) / s
        ei, p = 1.33e7, 1e5
        b = (k / (4 * ei)) ** 0.25
        x = 12.0 + np.array([0.0, 1 / b, 2 / b])  # load at mid-section, half-way between two sleepers
        d = x - 12.0
        closed = p * b / (2 * k) * np.exp(-b * d) * (np.cos(b * d) + np.sin(b * d))
        static.append(np.abs(track.static_rail_deflection([12.0], [p], x) / closed - 1).max())
        analytic = beam.BeamTrack(t["length"], ei, 121.3, k, 0.0, t["modes"])
        freq.append(np.abs(track.omega / analytic.omega - 1).max())
        print(f"\ns = {s} m (beta s = {b * s:.2f}): static {static[-1]:.2e}, frequencies {freq[-1]:.2e}")
    assert static[0] < 0.02 and freq[0] < 0.005
    for errors in (static, freq):
        order = np.log2(errors[0] / errors[1]), np.log2(errors[1] / errors[2])
        assert all(3.5 < o < 5.0 for o in order), order


# --- the continuum output ----------------------------------------------------------------------------

def test_continuum_shapes_follow_hookes_law():
    """A linear field u_x = a x, u_d = b d put in as a 'mode': deflection b d and, in plane strain,
    sigma_v = -(lambda (a + b) + 2 mu b) with the element's layer (or zone) values; a point on a
    layer interface takes the layer below."""
    track = build(table(modes=1))
    mesh, g = track.mesh, track.grid
    a, b = 2e-4, -3e-4
    vec = np.zeros((1, mesh.ndof))
    xx, dd = np.meshgrid(g.x, g.depth, indexing="ij")
    vec[0, mesh.ux], vec[0, mesh.ud] = a * xx, b * dd
    track.__dict__["eigen"] = (np.ones(1), vec)
    x, d = np.array([1.0, 3.3, 5.0, 7.7, 11.9]), np.array([0.1, 0.3, 0.6, 0.9, 2.05])
    u, sigma = track.continuum_shapes(x, d)
    assert np.allclose(u[0], b * d)
    ballast, bed, zone, embankment = (1.5e8, 0.27), (1.2e8, 0.28), (3.0e7, 0.28), (6.0e7, 0.3)
    e, nu = np.array([ballast, bed, zone, embankment, embankment]).T
    lam, mu = e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))
    assert np.allclose(sigma[0], -(lam * (a + b) + 2 * mu * b), rtol=1e-12)
    with pytest.raises(ValueError, match="must lie in the section"):
        track.continuum_shapes([1.0], [3.0])


def test_static_stress_balances_the_load():
    """Vertical equilibrium of the part above a horizontal cut (rollers: the walls carry no vertical
    force): sum over the cut's elements of sigma_v (at the centre, the element mean for bilinear
    fields) * dx * width = P + the rail end reactions. The static field is sum_n of 10 modes plus the
    continuum's residual flexibility, checked against the direct solve."""
    track = build(table(modes=10))
    g, mesh = track.grid, track.mesh
    x_load, p = 5.0, 1e5
    k, _ = track.matrices
    f = mesh.rail_interpolation([x_load]).T @ np.array([p])
    u = np.zeros(mesh.ndof)
    u[mesh.free] = track.factor.solve(f[mesh.free])
    reaction = (k @ u - f)[[mesh.nc, mesh.ndof - 2]].sum()  # downward force of the pinned rail ends
    for row in (1, 2, 5):  # in the ballast, the bed and the embankment
        xc = 0.5 * (g.x[:-1] + g.x[1:])
        dc = np.full_like(xc, 0.5 * (g.depth[row] + g.depth[row + 1]))
        modal = track.continuum_shapes(xc, dc)
        residual = track.continuum_residual(xc, dc, [x_load])
        phi = track.shapes([x_load])[0][:, 0] / track.omega**2
        deflection, stress = ((m.T @ phi + r[:, 0]) * p for m, r in zip(modal, residual))
        u_rows, s_rows = reduction.continuum_rows(track, xc, dc)
        assert np.allclose(deflection, u_rows @ u, rtol=1e-9, atol=1e-15)
        assert np.allclose(stress, s_rows @ u, rtol=1e-9, atol=1e-6)
        assert np.sum(stress * np.diff(g.x)) * track.width == pytest.approx(p + reaction, rel=1e-9)
    assert abs(reaction) < 0.01 * p  # the soil carries (nearly) all of it


# --- the cache ---------------------------------------------------------------------------------------

def test_second_construction_reads_the_cache(cache, monkeypatch):
    calls = []
    real = reduction.eigsh
    monkeypatch.setattr(reduction, "eigsh", lambda *a, **k: calls.append(1) or real(*a, **k))
    first = build(table())
    omega, shapes = first.omega, first.shapes(np.array([2.0, 7.1]))
    assert len(calls) == 1 and first.cache_file.parent == cache / "fe"
    assert [p.name for p in first.cache_file.parent.iterdir()] == [first.cache_file.name]  # no temporary left
    second = build(table())
    assert np.array_equal(second.omega, omega) and np.array_equal(second.shapes(np.array([2.0, 7.1]))[0], shapes[0])
    assert len(calls) == 1  # no eigen-solve
    assert np.array_equal(second.static_rail_deflection([6.0], [1.0], [6.0]),
                          first.static_rail_deflection([6.0], [1.0], [6.0]))
    flexibility = first.residual([6.0], [6.0])
    monkeypatch.setattr(reduction, "_solve_rail_flexibility", lambda track: pytest.fail("solved again"))
    assert np.array_equal(build(table()).residual([6.0], [6.0]), flexibility)


def test_same_input_same_modes_and_a_bad_cache_file_is_solved_again():
    first = build(table())
    omega, vectors = first.omega, first.eigen[1]
    first.cache_file.write_bytes(b"not an npz file")
    again = build(table())
    assert np.array_equal(again.omega, omega) and np.array_equal(again.eigen[1], vectors)
    with np.load(again.cache_file) as data:  # rewritten
        assert np.array_equal(data["omega"], omega)


def test_max_frequency_keeps_every_mode_below_it():
    lowest = build(table(modes=12)).omega
    limit = 0.5 * (lowest[8] + lowest[9]) / (2 * np.pi)
    below = build(table_without("modes", max_frequency=limit)).omega
    assert np.allclose(below, lowest[:9], rtol=1e-10)
    too_low = build(table_without("modes", max_frequency=0.5 * lowest[0] / (2 * np.pi)))
    with pytest.raises(InputError, match="track.max_frequency: no mode lies below"):
        too_low.omega


def test_one_key_changes_the_hash():
    base = table()
    variants = [table(length=12.5), table(element_size=0.25), table(width=2.9), table(modes=7),
                table_without("modes", max_frequency=30.0), table(damping_ratio=0.04), table(ends="fixed"),
                table(rail={"bending_stiffness": 1.3e7, "mass_per_length": 121.3}),
                table(pads={"stiffness": 1.3e8, "damping": 1.4e5, "spacing": 0.6}),
                table(sleepers={"mass": 251.0, "bearing_width": 0.25}), table(zones=[])]
    changed_layer = table()
    changed_layer["layers"][2]["density"] = 1901.0
    changed_zone = table(zones=[{"layer": "subgrade_bed", "start": 4.0, "end": 6.5, "youngs_modulus": 3.0e7}])
    hashes = [build(t).sha256 for t in [base, *variants, changed_layer, changed_zone]]
    assert len(set(hashes)) == len(hashes)
    assert build(table()).sha256 == hashes[0]


# --- bad input ---------------------------------------------------------------------------------------

def test_every_problem_reported_at_once():
    t = table(lenght=3.0, element_size=0.5, max_frequency=100.0, rayleigh=[1.0], ends="free")
    t["pads"] = {"stiffness": -1.0, "damping": 1.5e5, "spacing": 0.6}
    t["rail"] = {"bending_stiffness": 1.33e7}
    t["layers"][1]["poisson_ratio"] = 0.5
    t["layers"][2]["thickness"] = -1.2
    t["zones"] = [{"layer": "subgrade", "start": 10.0, "end": 14.0, "youngs_modulus": 3.0e7},
                  {"layer": "ballast", "start": 2.0, "end": 3.0}]
    c = Collector("bad.toml")
    assert fe.from_table(t, c) is None
    with pytest.raises(InputError) as info:
        c.raise_if_any()
    text = str(info.value)
    for path in ("track.lenght", "did you mean 'length'", "track.element_size: is larger than layer 'ballast'",
                 "track.modes: give exactly one", "track.damping_ratio: give exactly one", "track.ends",
                 "track.pads.stiffness: must be positive", "track.rail.mass_per_length: is missing",
                 "track.layers[1].poisson_ratio: must lie strictly between 0 and 0.5",
                 "track.layers[2].thickness: must be positive", "track.zones[0].layer: names no layer",
                 "did you mean 'subgrade_bed'", "track.zones[0]: spans 10.0 m to 14.0 m, not inside",
                 "track.zones[1]: changes nothing"):
        assert path in text, path
    assert all(line.startswith("bad.toml: ") and "Fix: " in line for line in text.splitlines())


def test_more_modes_than_the_mesh_has():
    c = Collector("bad.toml")
    n = build(table()).grid.free_dofs
    assert fe.from_table(table(modes=n), c) is None
    with pytest.raises(InputError, match=rf"track.modes: asks for {n} modes but the mesh has {n} free"):
        c.raise_if_any()


def test_a_mesh_too_fine_is_refused_before_it_is_made():
    c = Collector("bad.toml")
    assert fe.from_table(table(element_size=1e-4), c) is None
    with pytest.raises(InputError, match="track.element_size: gives a mesh of about .* degrees of freedom"):
        c.raise_if_any()


def test_cli_modes(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text("""[track]
model = "fe"
length = 6.0
element_size = 0.3
width = 3.0
modes = 4
damping_ratio = 0.05
ends = "fixed"
rail = { bending_stiffness = 1.33e7, mass_per_length = 121.3 }
pads = { stiffness = 1.3e8, damping = 1.5e5, spacing = 0.6 }
sleepers = { mass = 251.0 }
[[track.layers]]
name = "ballast"
thickness = 0.3
youngs_modulus = 1.5e8
poisson_ratio = 0.27
density = 1800.0
""")
    png = tmp_path / "modes.png"
    assert main(["modes", str(scenario), "--plot", str(png), "--count", "2"]) == 0
    out = capsys.readouterr().out
    assert "f (Hz)" in out and "solved and cached" in out and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "100 kN on the track model (both rails: 50 kN per rail)" in out
    rows = [line.split() for line in out.splitlines() if line.strip().split(" ")[0] in ("1.50", "3.00", "4.50")]
    full, corrected = (np.array([float(r[i]) for r in rows]) for i in (1, -1))  # mm
    assert len(rows) == 3 and np.allclose(corrected, full, rtol=1e-3)  # four digits printed
    assert main(["modes", str(scenario)]) == 0 and "read from the cache" in capsys.readouterr().out
    assert main(["modes", str(scenario), "--plot", str(scenario / "x.png")]) == 2  # a file as the folder
    err = capsys.readouterr().err
    assert "--plot" in err and "is a file" in err and "Traceback" not in err
    scenario.write_text(scenario.read_text().replace("poisson_ratio = 0.27", "poisson_ratio = 0.7"))
    assert main(["modes", str(scenario), "--plot", str(tmp_path / "new" / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "track.layers[0].poisson_ratio" in err and "Traceback" not in err and not (tmp_path / "new").exists()


@pytest.mark.parametrize("name", ["embankment_soft_zone.toml", "embankment_transition.toml"])
def test_examples_check(name):
    """The bundled FE examples pass the track check (their eigen-solve is left to `vtsgen modes`)."""
    data = tomllib.loads((EXAMPLES / name).read_text())
    track = build(data["track"])
    assert track.zones and all(0 <= p <= track.length for p in data["output"]["probes"])


SMALL_FE = {
    "model": "fe", "length": 30.0, "element_size": 0.5, "width": 3.0, "modes": 40, "damping_ratio": 0.05,
    "ends": "rollers",
    "rail": {"bending_stiffness": 1.3248e7, "mass_per_length": 121.28},
    "pads": {"stiffness": 1.3e8, "damping": 1.5e5, "spacing": 0.6},
    "sleepers": {"mass": 251.0},
    "layers": [{"name": "ballast", "thickness": 0.5, "youngs_modulus": 1.5e8, "poisson_ratio": 0.27, "density": 1800.0},
               {"name": "subgrade", "thickness": 2.0, "youngs_modulus": 6.0e7, "poisson_ratio": 0.3, "density": 1900.0}],
}


@pytest.mark.parametrize("formulation", ["paper", "full"])
def test_fe_track_runs_through_the_simulation(tmp_path, monkeypatch, formulation):
    """The whole simulation path on an FE track: the compiled step equals the dense baseline, and
    the subgrade outputs are the modal sums at their points."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    from runtime.simulation import simulate
    from runtime.step.coupling import DenseStepper

    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 200.0, "start": 3.0},
            "track": SMALL_FE, "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 10.0},
            "solver": {"dt": 5e-4, "duration": 0.15, "formulation": formulation},
            "output": {"probes": [10.0], "subgrade_points": [[10.0, 0.5]]}}
    compiled, dense = simulate(data), simulate(data, stepper=DenseStepper)
    for name in ("displacement", "modal_coordinate", "wheel_load", "rail_deflection"):
        scale = np.abs(dense[name].values).max()
        assert scale > 0 and np.abs(compiled[name].values - dense[name].values).max() < 1e-9 * scale
    # the subgrade deflection at a mesh node is the modal sum of the mode vectors' values there plus the
    # static response to the wheel loads that the modes leave out: here from a direct sparse solve of
    # K u = H(x_w)^T per wheel position (not the code's solve by reciprocity), less its modal part
    import scipy.sparse.linalg as sla

    from runtime import scenario

    track = scenario.load(data).track
    node = (int(np.flatnonzero(np.isclose(track.grid.x, 10.0))[0]), int(np.flatnonzero(np.isclose(track.grid.depth, 0.5))[0]))
    omega, vectors = track.eigen
    ud = track.mesh.ud[node]
    modal = compiled.modal_coordinate.values @ vectors[:, ud]
    free = track.mesh.free
    x = compiled.wheel_start_position.values[None, :] + compiled.attrs["speed"] * compiled.time.values[:, None]
    samples = np.arange(0, compiled.sizes["time"], 25)
    K = track.free_matrices[0]
    expected = modal[samples].copy()
    position = np.flatnonzero(free == ud)[0]
    for row, t in enumerate(samples):
        H = track.mesh.rail_interpolation(x[t])[:, free].toarray().T  # (free, W)
        static = sla.spsolve(K, H)[position]
        rail_modes = track.shapes(x[t])[0]  # (N, W)
        residual = static - (vectors[:, ud] / omega**2) @ rail_modes
        expected[row] += residual @ compiled.wheel_load.values[t]
    got = compiled.subgrade_deflection.values[samples, 0]
    assert np.abs(got - expected).max() < 1e-9 * np.abs(expected).max()



def test_subgrade_stress_carries_the_wheel_loads(tmp_path, monkeypatch):
    """A train creeping at 1 km/h: the vertical stress integrated over a horizontal cut through the
    subgrade, times the width, carries the wheel loads (vertical equilibrium; the rollers take no
    vertical load). The retained modes alone carry only part of it: the mode-acceleration
    correction supplies the rest."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    from runtime.simulation import simulate

    cut = np.linspace(0.0, 30.0, 241)
    data = {"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 1.0, "start": 27.75},
            "track": {**SMALL_FE, "damping_ratio": 0.3}, "solver": {"dt": 5e-4, "duration": 1.0},
            "output": {"every": 200, "subgrade_points": [[x, 1.0] for x in cut]}}
    ds = simulate(data)
    stress = ds.subgrade_stress[-1].values
    carried = np.sum((stress[1:] + stress[:-1]) / 2 * np.diff(cut)) * SMALL_FE["width"]
    load = float(ds.wheel_load[-1].sum())
    assert carried == pytest.approx(load, rel=0.02)
    from runtime import scenario

    track = scenario.from_dict(data, "fe", tmp_path).track
    modal_only = ds.modal_coordinate[-1].values @ track.continuum_shapes(cut, np.full_like(cut, 1.0))[1]
    modal_carried = np.sum((modal_only[1:] + modal_only[:-1]) / 2 * np.diff(cut)) * SMALL_FE["width"]
    assert abs(modal_carried - load) > 3 * abs(carried - load)  # here the 40 modes carry about 91 %


def test_the_mode_cache_serves_only_the_track_it_was_solved_for(cache):
    """Another track's file copied under this track's name, or a 6-mode file relabelled as this 12-mode track's,
    is not used: a warning names the file, the modes are solved again and are this track's."""
    import shutil

    few, many = build(table(modes=6)), build(table(modes=12))
    omega_few = few.omega.copy()
    truth = build(table(modes=12)).omega.copy()  # solved and cached
    many.cache_file.unlink()
    shutil.copy(few.cache_file, many.cache_file)  # another track's file under this name
    with pytest.warns(UserWarning, match="holds another track definition: solved again"):
        assert np.array_equal(build(table(modes=12)).omega, truth)
    with np.load(few.cache_file) as data:  # the 6 modes, with this track's key and definition
        arrays = {k: data[k] for k in data.files}
    arrays.update(_key=np.array(many.sha256), _definition=np.array(many.definition))
    with open(many.cache_file, "wb") as f:
        np.savez(f, **arrays)
    with pytest.warns(UserWarning, match=r"holds omega of shape \(6,\), not \(12,\)"):
        assert np.array_equal(build(table(modes=12)).omega, truth)
    assert np.array_equal(build(table(modes=6)).omega, omega_few)  # its own file still serves it


def test_gram_matrices_from_the_rail_flexibility_equal_the_modal_sums(tmp_path, monkeypatch):
    """On a Hermite track the compiled step reads G_k = (d^k Phi/dx^k)^T Lambda^-1 Phi at the wheels as
    h_i^(k)T F h_j from the rail DOFs' flexibility F (O(W^2) a step): equal to the sums over the modes to
    1e-12 of their largest entries, wheels off the section (zero), at its ends and on a node included."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    from runtime import scenario
    from runtime.simulation import build
    from runtime.step import compiled

    sc = scenario.load({"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 200.0, "start": 3.0},
                        "track": SMALL_FE, "solver": {"dt": 5e-4, "duration": 0.15}})
    coupling, newmark = build(sc)
    stepper = compiled.CompiledStepper(coupling, newmark)
    x = np.concatenate([[-1.0, 0.0, 1e-3, 10.0, 29.999, 30.0, 31.0], np.random.default_rng(0).uniform(0.0, 30.0, 9)])
    wk = compiled.work(stepper.track, x)
    compiled._at_positions(0.0, stepper.track, stepper.step_constants, wk, True, False,
                            *compiled.shapes_only(*wk.Phi.T.shape))
    for k, shapes in enumerate((wk.Phi, wk.dPhi, wk.ddPhi)):
        exact = shapes @ (wk.Phi * stepper.track.inv_lam).T
        assert np.abs(wk.gram[k] - exact).max() < 1e-12 * np.abs(exact).max(), k


def test_the_held_blocks_follow_the_wheels_into_new_elements(tmp_path, monkeypatch):
    """The Work holds the blocks of the rail's flexibility and residual flexibility between the wheels' elements
    (compiled._hold) and renews a wheel's when it enters another element: the Gram matrices and R of a Work carried
    along as the wheels move across elements, onto the section and off it, equal those of a fresh Work there."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    from runtime import scenario
    from runtime.simulation import build
    from runtime.step import compiled

    sc = scenario.load({"train": {"vehicles": ["double_deck_coach"], "speed_kmh": 200.0, "start": 3.0},
                        "track": SMALL_FE, "solver": {"dt": 5e-4, "duration": 0.15}})
    coupling, newmark = build(sc)
    stepper = compiled.CompiledStepper(coupling, newmark)
    trk, s, x0 = stepper.track, stepper.step_constants, stepper.vehicle.x0
    carried = compiled.work(trk, x0)
    changed = 0
    for shift in np.linspace(-x0.max() - 1.0, 31.0 - x0.min(), 40):
        before = carried.element.copy()
        compiled._at_positions(shift, trk, s, carried, True, False,
                                *compiled.shapes_only(*carried.Phi.T.shape))
        changed += np.count_nonzero(carried.element != before)
        fresh = compiled.work(trk, x0)
        compiled._at_positions(shift, trk, s, fresh, True, False,
                                *compiled.shapes_only(*fresh.Phi.T.shape))
        assert np.array_equal(carried.gram, fresh.gram) and np.array_equal(carried.R, fresh.R), shift
    assert changed > 3 * x0.size  # the wheels did change elements, entering and leaving the section
