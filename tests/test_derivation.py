"""The Lagrange derivation: invariants of every bundled vehicle and matrices derived by hand."""

import numpy as np
import pytest
import sympy as sp

from modelgen import derivation, topology

BUNDLED = sorted(topology.bundled())


def model_of(name):
    return derivation.derive(topology.load(topology.bundled()[name]))


def is_spd(a):
    return np.allclose(a, a.T) and np.linalg.eigvalsh(a).min() > 0


def is_spsd(a):
    return np.allclose(a, a.T) and np.linalg.eigvalsh(a).min() > -1e-9 * np.abs(a).max()


@pytest.mark.parametrize("name", BUNDLED)
def test_invariants(name):
    v = model_of(name).numeric()
    assert is_spd(v["M"])
    assert is_spd(v["K"])  # wheels held fixed
    assert is_spsd(v["C"])
    # the whole system (DOFs and free wheels) is positive semidefinite: springs only connect bodies
    full = np.block([[v["K"], -v["Kc"]], [-v["Kc"].T, np.diag(v["wheel_primary_stiffness"])]])
    assert is_spsd(full) and np.linalg.matrix_rank(full) < full.shape[0]
    total_mass = v["M"].diagonal()[[i for i, d in enumerate(model_of(name).dofs) if d.endswith("bounce")]].sum()
    total_mass += v["wheel_masses"].sum()
    assert v["static_wheel_loads"].sum() == pytest.approx(total_mass * derivation.GRAVITY, rel=1e-12)
    assert np.all(np.diff(v["wheel_offsets"]) < 0)  # front to back


@pytest.mark.parametrize("name", BUNDLED)
def test_rigid_vehicle_translation_costs_no_spring_energy(name):
    """Moving every body and wheel down by one metre stretches no spring."""
    model = model_of(name)
    v = model.numeric()
    q = np.array([1.0 if d.endswith("bounce") else 0.0 for d in model.dofs])
    ones = np.ones(len(model.wheels))
    assert np.allclose(v["K"] @ q, v["Kc"] @ ones)
    assert np.allclose(v["Kc"].T @ q, v["wheel_primary_stiffness"] * ones)


def symbols(model):
    return {p.name: p.symbol for p in model.parameters}


def assert_equal(derived, expected):
    assert derived.shape == expected.shape
    for i in range(derived.rows):
        for j in range(derived.cols):
            assert sp.simplify(derived[i, j] - expected[i, j]) == 0, (i, j, derived[i, j], expected[i, j])


def test_four_axle_vehicle_by_hand():
    """Written out by hand from the springs: secondary between bogie centre and car body at l_t,
    primary between bogie point a and wheel; nothing here comes from the code."""
    model = model_of("china_star_power_car")
    s = symbols(model)
    Mc, Jc = s["carbody.mass"], s["carbody.pitch_inertia"]
    l1, l2 = s["bogies[0].offset"], s["bogies[1].offset"]
    M1, J1, M2, J2 = s["bogies[0].mass"], s["bogies[0].pitch_inertia"], s["bogies[1].mass"], s["bogies[1].pitch_inertia"]
    k21, c21, k22, c22 = (s[f"bogies[{j}].secondary.{x}"] for j in (0, 1) for x in ("stiffness", "damping"))
    k11, c11, k12, c12 = (s[f"bogies[{j}].primary.{x}"] for j in (0, 1) for x in ("stiffness", "damping"))
    a = [[s[f"bogies[{j}].wheelsets[{w}].offset"] for w in (0, 1)] for j in (0, 1)]

    def stiffness(k2a, k2b, k1a, k1b):
        return sp.Matrix([
            [k2a + k2b, k2a * l1 + k2b * l2, -k2a, 0, -k2b, 0],
            [k2a * l1 + k2b * l2, k2a * l1**2 + k2b * l2**2, -k2a * l1, 0, -k2b * l2, 0],
            [-k2a, -k2a * l1, k2a + 2 * k1a, k1a * (a[0][0] + a[0][1]), 0, 0],
            [0, 0, k1a * (a[0][0] + a[0][1]), k1a * (a[0][0] ** 2 + a[0][1] ** 2), 0, 0],
            [-k2b, -k2b * l2, 0, 0, k2b + 2 * k1b, k1b * (a[1][0] + a[1][1])],
            [0, 0, 0, 0, k1b * (a[1][0] + a[1][1]), k1b * (a[1][0] ** 2 + a[1][1] ** 2)],
        ])

    def coupling(k1a, k1b):
        return sp.Matrix([
            [0, 0, 0, 0], [0, 0, 0, 0],
            [k1a, k1a, 0, 0], [k1a * a[0][0], k1a * a[0][1], 0, 0],
            [0, 0, k1b, k1b], [0, 0, k1b * a[1][0], k1b * a[1][1]],
        ])

    assert model.dofs == ("carbody.bounce", "carbody.pitch", "bogies[0].bounce", "bogies[0].pitch",
                          "bogies[1].bounce", "bogies[1].pitch")
    assert_equal(model.M, sp.diag(Mc, Jc, M1, J1, M2, J2))
    assert_equal(model.K, stiffness(k21, k22, k11, k12))
    assert_equal(model.C, stiffness(c21, c22, c11, c12))
    assert_equal(model.Kc, coupling(k11, k12))
    assert_equal(model.Cc, coupling(c11, c12))


def test_three_axle_bogies_by_hand():
    model = model_of("six_axle_locomotive")
    s = symbols(model)
    k1 = s["bogies[0].primary.stiffness"]
    a = [s[f"bogies[0].wheelsets[{w}].offset"] for w in range(3)]
    k2 = s["bogies[0].secondary.stiffness"]
    rows = slice(2, 4)  # the front bogie's bounce and pitch
    expected = sp.Matrix([[k2 + 3 * k1, k1 * sum(a)], [k1 * sum(a), k1 * sum(x**2 for x in a)]])
    assert_equal(model.K[rows, rows], expected)
    assert_equal(model.Kc[rows, 0:3], sp.Matrix([[k1, k1, k1], [k1 * a[0], k1 * a[1], k1 * a[2]]]))
    # at the file's values (axles at +2, 0, -2 m) the pitch stiffness is 2 k1 l_w^2, not 3 k1 l_w^2
    v = model.numeric()
    assert v["K"][3, 3] == pytest.approx(2 * 2.08e6 * 2.0**2)


UNEQUAL = """
[vehicle]
name = "unequal"
length = 22.0
[carbody]
mass = 40000.0
pitch_inertia = 2.0e6
[[bogies]]
offset = 8.0
mass = 3000.0
pitch_inertia = 2000.0
secondary = { stiffness = 1.0e6, damping = 5e4 }
primary = { stiffness = 2.0e6, damping = 2e4 }
wheelsets = [ { offset = 1.4, mass = 1800.0 }, { offset = -1.4, mass = 1800.0 } ]
[[bogies]]
offset = -6.0
mass = 2000.0
pitch_inertia = 1200.0
secondary = { stiffness = 6.0e5, damping = 3e4 }
primary = { stiffness = 1.5e6, damping = 1e4 }
wheelsets = [ { offset = 1.0, mass = 1500.0 }, { offset = -1.0, mass = 1500.0 } ]
"""


def test_unequal_bogies():
    model = derivation.derive(topology.parse(UNEQUAL))
    v = model.numeric()
    # bounce-pitch coupling k21 l1 + k22 l2 no longer cancels
    assert v["K"][0, 1] == pytest.approx(1.0e6 * 8.0 + 6.0e5 * -6.0)
    # static loads by the lever rule (a statically determinate vehicle): independent of the code
    g = derivation.GRAVITY
    front = 40000.0 * g * 6.0 / 14.0
    rear = 40000.0 * g * 8.0 / 14.0
    expected = [(front + 3000.0 * g) / 2 + 1800.0 * g] * 2 + [(rear + 2000.0 * g) / 2 + 1500.0 * g] * 2
    assert np.allclose(v["static_wheel_loads"], expected, rtol=1e-12)
    # the symbolic static loads agree with the numeric ones
    sym = model.static_wheel_loads.subs(model.defaults | {derivation.g: g})
    assert np.allclose(np.array(sym, dtype=float).ravel(), expected, rtol=1e-12)


def test_single_wheelset_bogie_has_no_pitch_dof():
    text = UNEQUAL.replace("wheelsets = [ { offset = 1.0, mass = 1500.0 }, { offset = -1.0, mass = 1500.0 } ]",
                           "wheelsets = [ { offset = 0.0, mass = 1500.0 } ]")
    model = derivation.derive(topology.parse(text))
    assert "bogies[1].pitch" not in model.dofs and "bogies[0].pitch" in model.dofs
    assert any("bogies[1] has a single wheelset" in n for n in model.notes)
    assert is_spd(model.numeric()["K"])


def test_articulated_unit_shares_the_jacobs_bogie():
    model = model_of("articulated_pair")
    v = model.numeric()
    jacobs_bounce = model.dofs.index("bogies[1].bounce")
    # the Jacobs bogie's secondary stiffness (1.4e6) is split between the two car bodies
    assert v["K"][0, jacobs_bounce] == pytest.approx(-0.7e6)
    assert v["K"][2, jacobs_bounce] == pytest.approx(-0.7e6)
    # statically determinate: each 30 000 kg body rests half on each of its two bogies, so an outer bogie's
    # wheel carries (15 000 + 3 500) / 2 + 1 800 = 11 050 kg and a Jacobs-bogie wheel (30 000 + 3 500) / 2 + 1 800
    # = 18 550 kg, times g (the lever rule, independent of the code)
    g = derivation.GRAVITY
    expected = np.array([11050.0, 11050.0, 18550.0, 18550.0, 11050.0, 11050.0]) * g
    assert np.allclose(v["static_wheel_loads"], expected, rtol=1e-12, atol=0)


def test_derive_prints_the_equations_as_text_latex_and_json(capsys):
    """``vtsgen derive``: the wagon's equations by hand (a body on two wheelsets at +-4.5 m), read back from
    each output form: the text's bounce row, the LaTeX equations, and the JSON matrices as SymPy strings."""
    import json

    from runtime.cli import main

    assert main(["derive", "two_axle_wagon"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("two_axle_wagon: 2 DOFs, 2 wheels")
    assert "[carbody.bounce]" in text and "[carbody.pitch]" in text and "z_c = carbody.bounce (m)" in text
    assert main(["derive", "two_axle_wagon", "--latex"]) == 0
    latex = capsys.readouterr().out
    assert latex.count("\\begin{equation}") == 4 and "\\ddot{z}_{c}" in latex and "\\ddot{\\varphi}_{c}" in latex
    assert main(["derive", "two_axle_wagon", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["dofs"] == ["carbody.bounce", "carbody.pitch"] and data["wheels"] == ["wheelsets[0]", "wheelsets[1]"]
    K1a, K1b, la, lb = sp.symbols("K_1w1 K_1w2 l_w1 l_w2")
    by_hand = sp.Matrix([[K1a + K1b, K1a * la + K1b * lb], [K1a * la + K1b * lb, K1a * la**2 + K1b * lb**2]])
    assert sp.simplify(sp.Matrix(sp.sympify(data["K"])) - by_hand) == sp.zeros(2, 2)
    assert sp.Matrix(sp.sympify(data["Kc"])) == sp.Matrix([[K1a, K1b], [K1a * la, K1b * lb]])
    g = derivation.GRAVITY  # 20 000 kg body on two wheelsets of 2 400 kg, symmetric: 10 000 + 2 400 kg per wheel
    assert np.allclose(data["static_wheel_loads_at_defaults"], [12400.0 * g] * 2, rtol=1e-12)
