"""The ballasted track (runtime/tracks/ballasted.py, the paper's Fig. 2): statics against an independent solve of
the same discrete model (the exact Green's function of the pinned rail, not its elements), the uniform limit of
the Winkler beam, the receptance against an independent frequency-domain solve (the exact dynamic stiffness of
each rail span, no modes, the dampers as they are) and the pinned-pinned frequency, the sleeper-passing
frequency of a moving wheel, zones, the following track, bad input."""

import numpy as np
import pytest

import runtime
from modelgen.errors import InputError
from runtime import scenario
from runtime.tracks import ballasted
from runtime.tracks.fe.mesh import rail_rows

A = 0.6
ZHAI = {  # Zhai, Wang & Lin 2004 (docs/validation.md sec. 7), per rail doubled: both rails together
    "model": "ballasted", "length": 30.0, "modes": 200,
    "rail": {"bending_stiffness": 2 * 2.059e11 * 3.217e-5, "mass_per_length": 2 * 60.64},
    "pads": {"stiffness": 2 * 6.5e7, "damping": 2 * 7.5e4, "spacing": A}, "sleepers": {"mass": 2 * 125.5},
    "ballast": {"mass": 2 * 531.4, "stiffness": 2 * 137.75e6, "damping": 2 * 5.88e4, "shear_stiffness": 2 * 7.84e7,
                "shear_damping": 2 * 8.0e4},
    "subgrade": {"stiffness": 2 * 77.5e6, "damping": 2 * 3.115e4}}


def track_of(table, tmp_path=None):
    from modelgen.errors import Collector

    c = Collector("test")
    track = ballasted.from_table(table, c)
    assert not c.problems, c.problems
    return track


def pinned_green(x, xi, L, EI):
    """Static deflection of a pinned-pinned beam at x under a unit load at xi (exact, piecewise cubic)."""
    x, xi = np.broadcast_arrays(np.asarray(x, dtype=float)[:, None], np.asarray(xi, dtype=float)[None, :])
    a, b = np.minimum(x, xi), np.maximum(x, xi)
    return a * (L - b) * (L**2 - a**2 - (L - b) ** 2) / (6 * EI * L)


def independent_static(table, x_load, loads, x):
    """The rail deflection at x under the loads, the same discrete model solved by flexibility: the rail by its
    exact Green's function, each sleeper's pad, sleeper, ballast and subgrade, the shear springs between ballast
    masses; unknowns the pad forces F_s, the sleepers' y_s and the ballast masses' y_b."""
    L, EI = table["length"], table["rail"]["bending_stiffness"]
    count = int(np.floor(L / A + 1e-9))
    xs = 0.5 * (L - (count - 1) * A) + A * np.arange(count)
    kp, kb, kf = table["pads"]["stiffness"], table["ballast"]["stiffness"], table["subgrade"]["stiffness"]
    kw = table["ballast"]["shear_stiffness"]
    S = len(xs)
    G_ss, G_sl = pinned_green(xs, xs, L, EI), pinned_green(xs, x_load, L, EI)
    # rows: pads F = kp (w(x_s) - y_s), w = G_sl P - G_ss F; sleepers F = kb (y_s - y_b); ballast kb (y_s - y_b) =
    # kf y_b + kw (2 y_b - neighbours)
    I = np.eye(S)
    shear = 2 * I - np.eye(S, k=1) - np.eye(S, k=-1)
    shear[0, 0] = shear[-1, -1] = 1.0
    system = np.block([[I / kp + G_ss, I, np.zeros((S, S))],
                       [I, -kb * I, kb * I],
                       [np.zeros((S, S)), kb * I, -(kb + kf) * I - kw * shear]])
    rhs = np.concatenate([G_sl @ loads, np.zeros(2 * S)])
    F = np.linalg.solve(system, rhs)[:S]
    return pinned_green(x, x_load, L, EI) @ loads - pinned_green(x, xs, L, EI) @ F


@pytest.mark.parametrize("modes", [50, 500])
@pytest.mark.parametrize("offset", [0.0, A / 2, A / 4])
def test_a_standing_car_against_an_independent_static_solve(modes, offset, tmp_path, monkeypatch):
    """A wagon standing on the track (the static start at 1 km/h): the rail deflection under its wheels, over a
    sleeper, half-way between two (a rail node) and a quarter of the way (inside a rail element), within 1 % of the
    independent static solve, with 50 modes and with 500 (the static correction makes the statics exact at any
    mode count; found: 1.5e-6 at the nodes, 0.18 % inside an element, where the Hermite cubic leaves out the
    element's own bending under the load)."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    table = {**ZHAI, "length": 120.0, "modes": modes}
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 1.0, "start": 0.0},
            "track": table, "solver": {"dt": 1e-4, "duration": 1e-4}}
    front = scenario.load(data).train.x0[0]  # the front wheel with the train's front end at 0
    target = 0.3 + 100 * A + offset  # the 101st of the 200 sleepers (the rear wheel, 9 m behind, over the 86th), or between
    data["train"]["start"] = target - front
    sc = scenario.load(data)
    x = sc.train.x0
    sc = scenario.load({**data, "output": {"probes": list(map(float, x))}})
    ds = runtime.simulate(sc)
    expected = independent_static(table, x, sc.train.static_load, x)
    assert np.allclose(ds.rail_deflection.values[0], expected, rtol=0.01, atol=0)


def winkler_static(P, k, EI):
    beta = (k / (4 * EI)) ** 0.25
    return P * beta / (2 * k)


def test_the_uniform_limit_is_the_winkler_beam_of_the_springs_in_series():
    """No shear springs, the spacing shrinking with every per-sleeper value scaled by it (the foundation modulus
    k = k_s / a fixed, k_s the pad, ballast and subgrade in series): the static deflection under a load at the
    middle of a 60 m section tends to the Winkler beam's P beta / 2k; the error falls at second order in a."""
    k_s = 1 / (1 / ZHAI["pads"]["stiffness"] + 1 / ZHAI["ballast"]["stiffness"] + 1 / ZHAI["subgrade"]["stiffness"])
    k = k_s / A
    EI = ZHAI["rail"]["bending_stiffness"]
    errors = []
    spacings = [0.6, 0.3, 0.15]
    for a in spacings:
        f = a / A
        table = {**ZHAI, "length": 60.0,
                 "pads": {**ZHAI["pads"], "stiffness": ZHAI["pads"]["stiffness"] * f, "spacing": a},
                 "ballast": {**ZHAI["ballast"], "stiffness": ZHAI["ballast"]["stiffness"] * f, "shear_stiffness": 0.0},
                 "subgrade": {**ZHAI["subgrade"], "stiffness": ZHAI["subgrade"]["stiffness"] * f}}
        track = track_of(table)
        x = np.array([track.sleepers[len(track.sleepers) // 2] + a / 2])  # half-way between two sleepers
        flex = track.flexibility[:2 * len(track.rail_x)]
        H = rail_rows(track.rail_x, 0, 2 * len(track.rail_x), x).toarray()
        deflection = (H @ flex @ H.T)[0, 0]
        errors.append(abs(deflection / winkler_static(1.0, k, EI) - 1))
    slope = np.polyfit(np.log(spacings), np.log(errors), 1)[0]
    assert errors[-1] < 1e-3 and errors[0] < 0.01 and slope > 1.8, (errors, slope)


def dynamic_stiffness(l, EI, m, omega):
    """The exact 4 x 4 dynamic stiffness of an Euler-Bernoulli span of length l at omega, DOFs (w_1, theta_1,
    w_2, theta_2) (e.g. Przemieniecki, the exact element), from the span's solution cos/cosh, sin/sinh."""
    b = (m * omega**2 / EI) ** 0.25
    bl = b * l
    c, s, ch, sh = np.cos(bl), np.sin(bl), np.cosh(bl), np.sinh(bl)
    d = 1 - c * ch
    k11 = EI * b**3 * (c * sh + s * ch) / d
    k12 = EI * b**2 * s * sh / d
    k13 = -EI * b**3 * (s + sh) / d
    k14 = EI * b**2 * (ch - c) / d
    k22 = EI * b * (ch * s - c * sh) / d
    k24 = EI * b * (sh - s) / d
    return np.array([[k11, k12, k13, k14], [k12, k22, -k14, k24], [k13, -k14, k11, -k12], [k14, k24, -k12, k22]])


def independent_receptance(table, x_force, omega):
    """Rail receptance at x_force (m/N) at the angular frequencies omega, directly: the rail of exact spans
    between the sleepers (and the force point), each sleeper's pad, mass, ballast and subgrade with their
    dampers, the shear coupling; no modes."""
    L, EI, m = table["length"], table["rail"]["bending_stiffness"], table["rail"]["mass_per_length"]
    count = int(np.floor(L / A + 1e-9))
    xs = 0.5 * (L - (count - 1) * A) + A * np.arange(count)
    nodes = np.unique(np.concatenate([[0.0, L], xs, [x_force]]))
    n, S = len(nodes), len(xs)
    at = {float(x): i for i, x in enumerate(nodes)}
    p, b, s = table["pads"], table["ballast"], table["subgrade"]
    out = []
    for w in omega:
        size = 2 * n + 2 * S
        Z = np.zeros((size, size), dtype=complex)
        for e in range(n - 1):
            dofs = np.arange(2 * e, 2 * e + 4)
            Z[np.ix_(dofs, dofs)] += dynamic_stiffness(nodes[e + 1] - nodes[e], EI, m, w)
        kp, kb, kf = p["stiffness"] + 1j * w * p["damping"], b["stiffness"] + 1j * w * b["damping"], \
            s["stiffness"] + 1j * w * s["damping"]
        kw = b["shear_stiffness"] + 1j * w * b["shear_damping"]
        for j, x in enumerate(xs):
            r, ys, yb = 2 * at[float(x)], 2 * n + j, 2 * n + S + j
            Z[r, r] += kp
            Z[r, ys] -= kp
            Z[ys, r] -= kp
            Z[ys, ys] += kp + kb - w**2 * table["sleepers"]["mass"]
            Z[ys, yb] -= kb
            Z[yb, ys] -= kb
            Z[yb, yb] += kb + kf - w**2 * b["mass"]
            if j + 1 < S:
                Z[yb, yb] += kw
                Z[yb + 1, yb + 1] += kw
                Z[yb, yb + 1] -= kw
                Z[yb + 1, yb] -= kw
        keep = np.setdiff1d(np.arange(size), [0, 2 * n - 2])  # the rail pinned at its ends
        f = np.zeros(size, dtype=complex)
        f[2 * at[float(x_force)]] = 1.0
        u = np.zeros(size, dtype=complex)
        u[keep] = np.linalg.solve(Z[np.ix_(keep, keep)], f[keep])
        out.append(u[2 * at[float(x_force)]])
    return np.array(out)


def modal_receptance(track, x, omega):
    """The receptance the reduced model holds: sum_n Phi_n(x)^2 / (omega_n^2 - omega^2 + 2 i xi_n omega_n omega),
    plus the static residual R(x, x) the modes leave out."""
    phi = track.shapes(np.array([x]))[0][:, 0]
    w, xi = track.omega, track.damping_ratio
    modal = (phi**2 / (w**2 - omega[:, None] ** 2 + 2j * xi * w * omega[:, None])).sum(axis=1)
    return modal + track.residual(np.array([x]), np.array([x]))[0, 0]


def full_receptance(track, x, omega):
    """The receptance of the discrete model itself, its K, M and C solved at each frequency (no modes)."""
    import scipy.sparse.linalg as sla

    K, M, C = track.matrices
    H = rail_rows(track.rail_x, 0, track.ndof, np.array([x])).toarray()[0][track.free]
    return np.array([H @ sla.spsolve((K + 1j * w * C - w**2 * M)[track.free][:, track.free].tocsc(), H.astype(complex))
                     for w in omega])


def test_the_receptance_against_an_independent_frequency_domain_solve():
    """Under a rail seat and at mid-span, 50-1200 Hz. The discrete model (its matrices solved at each frequency)
    against the independent exact dynamic-stiffness solve: within 1 % (found: 0.4 %, the Hermite rail elements);
    the exact solve's mid-span receptance peaks at the pinned-pinned frequency f_pp = (pi / a)^2 sqrt(EI / m) / 2 pi
    (Grassie et al. 1982; 1442 Hz here) to 2 % (found: 1445 Hz). The reduced model (the
    modes below 3 kHz with their classical damping, the dampers' diagonal share) within 16 % (found: 14 %, near
    the track's resonance at about 200 Hz; docs/validation.md sec. 12 shows the curves)."""
    table = {k: v for k, v in ZHAI.items() if k != "modes"} | {"max_frequency": 3000.0}
    track = track_of(table)
    omega = 2 * np.pi * np.linspace(50.0, 1200.0, 47)
    seat = track.sleepers[len(track.sleepers) // 2]
    for x in (seat, seat + A / 2):
        exact = independent_receptance(table, x, omega)
        assert np.max(np.abs(full_receptance(track, x, omega) / exact - 1)) < 0.01, x
        assert np.max(np.abs(np.abs(modal_receptance(track, x, omega)) / np.abs(exact) - 1)) < 0.16, x
    EI, m = table["rail"]["bending_stiffness"], table["rail"]["mass_per_length"]
    f_pp = (np.pi / A) ** 2 * np.sqrt(EI / m) / (2 * np.pi)
    fine = np.linspace(1200.0, 1700.0, 251)
    mid = np.abs(independent_receptance(table, seat + A / 2, 2 * np.pi * fine))
    assert fine[np.argmax(mid)] == pytest.approx(f_pp, rel=0.02)


def test_a_wheel_feels_the_sleepers_pass():
    """A wagon on smooth rail at 300 km/h on the following ballasted track, once its start-up has passed: above
    20 Hz its wheel load's largest spectral peak is the sleeper-passing frequency V / a (138.9 Hz) to 5 %."""
    track = {k: v for k, v in ZHAI.items() if k not in ("modes", "length")} | {"extent": "following",
                                                                               "max_frequency": 600.0}
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 300.0}, "track": track,
            "solver": {"dt": 1e-4, "duration": 2.5}}
    ds = runtime.simulate(data)
    inside = ds.in_window_wheel.values[:, 0] == 1
    P = ds.wheel_load.values[inside, 0]
    t = np.arange(P.size)
    spectrum = np.abs(np.fft.rfft(P - np.polyval(np.polyfit(t, P, 1), t)))
    frequency = np.fft.rfftfreq(P.size, 1e-4)
    above = frequency > 20.0
    peak = frequency[above][np.argmax(spectrum[above])]
    assert peak == pytest.approx(300.0 / 3.6 / A, rel=0.05)


def test_zones_and_the_following_track(tmp_path, monkeypatch):
    """A hanging sleeper (no ballast stiffness under one sleeper) deflects the rail over it more; a following
    ballasted track carries its state across the crossings (the energy kept to 1e-3)."""
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    plain = track_of(ZHAI)
    s = len(plain.sleepers) // 2
    hanging = track_of({**ZHAI, "zones": [{"start": plain.sleepers[s] - 0.1, "end": plain.sleepers[s] + 0.1,
                                           "ballast.stiffness": 0.0}]})
    assert hanging.values["ballast.stiffness"][s] == 0.0 and np.count_nonzero(hanging.values["ballast.stiffness"] == 0) == 1
    x = np.array([plain.sleepers[s]])
    assert hanging.residual(x, x)[0, 0] + hanging.shapes(x)[0][:, 0] @ (hanging.shapes(x)[0][:, 0] / hanging.omega**2) > \
        1.2 * (plain.residual(x, x)[0, 0] + plain.shapes(x)[0][:, 0] @ (plain.shapes(x)[0][:, 0] / plain.omega**2))
    line = {k: v for k, v in ZHAI.items() if k != "length"} | {"extent": "following", "margin": 20.0, "modes": 150}
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 200.0}, "track": line,
            "solver": {"dt": 1e-4, "duration": 0.8}, "output": {"sleeper_probes": [30.0]}}
    ds = runtime.simulate(data)
    ratio = ds.shift_energy_after.values / ds.shift_energy_before.values
    assert ds.sizes["shift"] >= 3 and np.all(np.abs(ratio - 1) < 1e-3)
    assert abs(ds.sleeper_position.values[-1, 0] - 30.0) <= A / 2 + 1e-9  # the sleeper nearest the probe
    assert ds.subgrade_force.max() > 0


@pytest.mark.parametrize("change, words", [
    ({"pads": {**ZHAI["pads"], "stiffness": 0.0}}, "track.pads.stiffness"),
    ({"ballast": {**ZHAI["ballast"], "stiffness": -1.0}}, "track.ballast.stiffness"),
    ({"pads": {**ZHAI["pads"], "spacing": 40.0}}, "track.pads.spacing: is longer than the section"),
    ({"zones": [{"start": 20.0, "end": 40.0, "subgrade.stiffness": 1e7}]}, "track.zones[0]: spans 20.0 m to 40.0 m"),
    ({"zones": [{"start": 2.0, "end": 4.0, "subgrade.stifness": 1e7}]}, "track.zones[0].subgrade.stifness"),
    ({"subgrade": {"stiffness": 1e8}}, "track.subgrade.damping: is missing"),
])
def test_bad_input(change, words):
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 100.0, "start": 15.0}, "track": {**ZHAI, **change},
            "solver": {"dt": 1e-4, "duration": 0.01}}
    with pytest.raises(InputError, match=words.replace("[", r"\[")):
        scenario.load(data)


def test_sensitivities_to_every_numeric_key(tmp_path, monkeypatch):
    """The added modal damping ratio and a vehicle parameter exactly, against central differences; a subgrade's
    stiffness by the code's central differences (said so) against the test's Richardson-extrapolated ones."""
    import warnings

    from test_sensitivity import OUTPUTS, central_difference, check_against_differences, flat

    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    track = {k: v for k, v in ZHAI.items()} | {"length": 24.0, "modes": 60, "damping_ratio": 0.1}
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 100.0, "start": 17.0}, "track": track,
            "irregularity": {"kind": "harmonic", "amplitude": 0.0005, "wavelength": 4.0},
            "solver": {"dt": 1e-4, "duration": 0.05}, "output": {"probes": [12.0], "window": [0.0, 24.0]}}
    sc = scenario.load(data)
    exact = ["track.damping_ratio", "two_axle_wagon.carbody.mass"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = runtime.sensitivity(sc, wrt=[*exact, "track.subgrade.stiffness"], of=OUTPUTS)
    assert [str(w.message).split(":")[0] for w in caught] == ["track.subgrade.stiffness"]
    check_against_differences(sc, result, exact, matters=3e-3)  # 0.05 s: the added damping matters little yet
    k = ZHAI["subgrade"]["stiffness"]
    fd = central_difference(sc, "track.subgrade.stiffness", k, 1e-3 * k)
    given = flat(result, "gradient", "track.subgrade.stiffness")
    significant = np.abs(flat(result, "elasticity", "track.subgrade.stiffness")) > 0.01
    assert significant.any() and np.max(np.abs(given - fd)[significant] / np.abs(fd)[significant]) < 1e-4
    with pytest.raises(InputError, match="not a parameter of the ballasted track.*track.ballast.mass"):
        runtime.sensitivity(sc, wrt=["track.ballast.colour"], of=OUTPUTS)


def test_a_zone_without_a_sleeper_is_refused():
    with pytest.raises(InputError, match=r"track.zones\[0\]: spans 14.9-15.1 m, where no sleeper stands"):
        scenario.load({"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 100.0, "start": 15.0},
                       "track": {**ZHAI, "zones": [{"start": 14.9, "end": 15.1, "ballast.stiffness": 0.0}]},
                       "solver": {"dt": 1e-4, "duration": 0.01}})


def test_a_moving_force_against_the_full_model_integrated_directly():
    """100 kN moving at 200 km/h over a 30 m track, from rest: the reduced model (the modes below 1 kHz with their
    classical damping and the static correction, through the product's coupled step) against the discrete model
    itself, its K, M and C integrated by average-acceleration Newmark with the force on the rail's Hermite DOFs
    (no modes, the dampers as they are). The rail deflection at mid-span agrees to 2 % of its peak (found: 0.6 %)."""
    from beams import moving_force

    table = {k: v for k, v in ZHAI.items() if k != "modes"} | {"max_frequency": 1000.0}
    track = track_of(table)
    speed, dt, force, x0 = 200 / 3.6, 5e-5, 1e5, 5.0
    steps = int(20.0 / speed / dt)
    probe = track.sleepers[len(track.sleepers) // 2] + A / 2
    _, reduced = moving_force(track, force, speed, x0, dt, steps, [probe])
    K, M, C = (m[track.free][:, track.free].tocsc() for m in track.matrices)
    a0, a1 = 4 / dt**2, 2 / dt
    from scipy.sparse.linalg import splu

    effective = splu((K + a0 * M + a1 * C).tocsc())
    n = len(track.free)
    u, v, a = np.zeros(n), np.zeros(n), np.zeros(n)

    def load(t):
        return (rail_rows(track.rail_x, 0, track.ndof, [x0 + speed * t]).toarray()[0] * force)[track.free]

    H = rail_rows(track.rail_x, 0, track.ndof, [probe]).toarray()[0][track.free]
    a = splu(M).solve(load(0.0))  # from rest: the force applied as a step, as the reduced run does
    direct = [H @ u]
    for i in range(1, steps + 1):
        u_new = effective.solve(load(i * dt) + M @ (a0 * u + 4 / dt * v + a) + C @ (a1 * u + v))
        a_new = a0 * (u_new - u) - 4 / dt * v - a
        v = v + dt / 2 * (a + a_new)
        u, a = u_new, a_new
        direct.append(H @ u)
    direct = np.array(direct)
    assert np.abs(reduced[:, 0] - direct).max() < 0.02 * np.abs(direct).max()


@pytest.mark.parametrize("contact, formulation", [("compatibility", "paper"), ("compatibility", "full"), ("hertz", "full")])
def test_the_compiled_step_equals_the_dense_baseline(contact, formulation, tmp_path, monkeypatch):
    """Both formulations and Hertz contact on the ballasted track: the compiled step against the naive dense one."""
    from runtime.step.coupling import DenseStepper

    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path))
    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 150.0, "start": 20.0},
            "track": {**ZHAI, "modes": 40}, "irregularity": {"kind": "harmonic", "amplitude": 0.0005, "wavelength": 3.0},
            "contact": {"model": contact}, "solver": {"dt": 5e-5, "duration": 0.01} | (
                {"formulation": formulation} if contact == "compatibility" else {}),
            "output": {"probes": [15.0], "sleeper_probes": [15.0]}}
    compiled, dense = runtime.simulate(data), runtime.simulate(data, stepper=DenseStepper)
    for name in ("displacement", "modal_coordinate", "wheel_load", "rail_deflection", "subgrade_force"):
        scale = np.abs(dense[name].values).max()
        assert scale > 0 and np.abs(compiled[name].values - dense[name].values).max() < 1e-9 * scale, name
