"""vtsgen verify: the paper's equations (modelgen.paper) against the Lagrange derivation (modelgen.verify).

The references here are the derivation (itself checked by hand in test_derivation.py), hand counts
of the springs, and the convective derivatives of docs/validation.md sec. 4; the checker is shown
able to fail by planting changes in the transcription.
"""

import dataclasses
import functools
import json

import pytest
import sympy as sp

from modelgen import derivation, paper, topology, verify
from modelgen.dimensions import Checker, describe
from modelgen.paper import (C_2, K_1, K_cphi, K_cz, Phi, eta_b, eta_w, i, j, l, l_p, m_w, n, p_sl, t, x_p, x_w,
                            z_s, z_t, z_w)
from runtime import cli
from scenarios import cli as run_cli


@functools.cache
def vehicle(name: str) -> verify.Vehicle:
    return verify.Vehicle(derivation.derive(topology.resolve(name)))


@functools.cache
def results(name: str) -> dict[str, verify.Result]:
    v = vehicle(name)
    return {eq.number: v.result(eq) for eq in paper.EQUATIONS}


def statuses(name):
    return {k: (r.as_printed, r.intended) for k, r in results(name).items()}


def status(name, eq, reading):
    return vehicle(name).compare(eq, reading)[0]


def notes(name, number):
    return "\n".join(results(name)[number].notes)


# --- the two vehicle types of the paper -----------------------------------------------------------

FOUR_AXLE = {
    # (as printed, as intended); the reason of each "differs" beside it
    "1": ("differs",  # stiffness sum from j = 2; zdot_tij in the pitch stiffness term
          "differs"),  # no bounce-pitch coupling eta_j l_c (K_2ij phi_c, K_2ij z_c): exact only for equal K_2, C_2
    "2": ("differs", "match"),  # z_t2 printed for z_ti2
    "3": ("differs", "match"),  # factor 2 in the pitch right-hand side (2 eta_l l_w)
    "8": ("differs", "match"),  # C_1i zddot_tij, zdot_wigl, m_ijl in P_sl
    "10": ("differs", "match"),  # P_jlw in front of its own expansion; C_1i zddot_tij; m_ijl
    "13": ("differs",  # z_wij in Eq. 11; sum over j adds the other bogie's wheels
           "differs"),  # the wheel velocity lacks the convective term V Phi_n'(x) A_n
    "14a": ("differs", "match"),  # as Eq. 2 (printed again)
    "14b": ("differs", "differs"),  # no misprint, but the convective term V Phi_n'(x) A_n is dropped
    "14c": ("differs",  # P_jlw twice; C_1i zddot_tij; m_ijl
            "differs"),  # the wheel inertia lacks 2 V Phi' Adot + V^2 Phi'' A
    "19": ("differs", "match"),  # (l_p/l_u) phiddot: not an acceleration
    "20": ("differs", "match"),  # (p - p_sl)/p_sl is the load increase, not the reduction; p_jw
    "21": ("match", "match"),
    "count": ("match", "match"),
}
SIX_AXLE = FOUR_AXLE | {
    "3": ("differs",  # factor 2 in the pitch right-hand side
          "differs"),  # K_tphi = N_k K_1 l_w^2 = 3 K_1 l_w^2; three-axle bogie: sum eta_l^2 = 2
}


def test_four_axle_coach_statuses():
    assert statuses("china_star_power_car") == FOUR_AXLE


def test_six_axle_vehicle_statuses():
    assert statuses("six_axle_locomotive") == SIX_AXLE


def test_the_derivation_confirms_which_alternative_explains_each_intended_difference():
    four, six = "china_star_power_car", "six_axle_locomotive"
    assert "modelling simplification (confirmed" in notes(four, "1")
    assert "error of substance" not in notes(four, "14b")  # K_tphi = N_k K_1 l_w^2 is right for N_k = 2
    assert "error of substance (confirmed" in notes(six, "3")
    assert "error of substance (confirmed" in notes(six, "14b") and "modelling simplification (confirmed" in notes(six, "14b")
    for number in ("13", "14c"):
        assert "modelling simplification (confirmed" in notes(six, number)
        assert "not explained" not in notes(six, number)


# --- the differences against independent references ------------------------------------------------

def difference(name, eq, row, place=""):
    (d,) = [d for d in vehicle(name).differences(eq, eq.intended) if d.row == row and d.place.startswith(place)
            and d.side in ("", "right side")]
    return d.expr


def params(name):
    return {p.name: p.symbol for p in vehicle(name).model.parameters}


def fn(name):
    return sp.Function(name, real=True)(t)


def test_eq1_lacks_exactly_the_bounce_pitch_coupling():
    s = params("china_star_power_car")
    lc = s["bogies[0].offset"]
    dk = s["bogies[0].secondary.stiffness"] - s["bogies[1].secondary.stiffness"]
    dc = s["bogies[0].secondary.damping"] - s["bogies[1].secondary.damping"]
    # by hand: the car body's springs at +-l_c add l_c (K_21 - K_22) phi_c to the bounce line
    expected = -lc * (dk * fn("phi_c") + dc * sp.Derivative(fn("phi_c"), t))
    assert sp.expand(difference("china_star_power_car", paper.EQ1, "bounce line") - expected) == 0


def test_three_axle_bogie_pitch_stiffness_is_two_not_three_k1_lw2():
    s = params("six_axle_locomotive")
    k1, c1, lw = s["bogies[0].primary.stiffness"], s["bogies[0].primary.damping"], s["bogies[0].wheelsets[0].offset"]
    # wheelsets at +l_w, 0, -l_w: sum of squared arms 2 l_w^2, the paper's N_k l_w^2 = 3 l_w^2
    expected = (3 - 2) * lw**2 * (k1 * fn("phi_t1") + c1 * sp.Derivative(fn("phi_t1"), t))
    assert sp.expand(difference("six_axle_locomotive", paper.EQ3, "pitch row", "bogie j = 1") - expected) == 0


def concrete(e):
    """Give the mode shapes a concrete form so that derivatives of them compare as numbers do."""
    return sp.expand(e.replace(Phi, lambda m, x: sp.sin((m + 1) * x) + m * x**2).doit())


def wheel_positions(name, bogie):
    v = vehicle(name)
    eq = paper.EQ13
    equal = v.equalities(eq)
    return [(w, (verify.x_0 + paper.V * t + v.model.wheel_offsets[w]).xreplace(equal))
            for (jj, _), w in sorted(v.wheel_index.items()) if jj == bogie]


def test_modal_primary_force_lacks_the_convective_term_of_validation_md():
    """docs/validation.md sec. 4: dz_w/dt = Phi^T A' + V Phi'^T A + V r'; the paper keeps Phi^T A' + V r'."""
    name = "china_star_power_car"
    c1, V, y = params(name)["bogies[0].primary.damping"], paper.V, sp.Symbol("y")
    expected = -c1 * V * sum(paper.A(m, t) * sp.diff(Phi(m, y), y).subs(y, x)
                             for _, x in wheel_positions(name, 1) for m in (1, 2))
    got = difference(name, paper.EQ13, "(13) upper entry", "bogie j = 1")
    assert concrete(got - expected) == 0


def test_modal_wheel_inertia_lacks_the_convective_terms_of_validation_md():
    """docs/validation.md sec. 4: d2z_w/dt2 adds 2 V Phi'^T A' + V^2 Phi''^T A to Phi^T A'' + V^2 r''."""
    name = "china_star_power_car"
    v, V, y = vehicle(name), paper.V, sp.Symbol("y")
    A = paper.A
    expected = 0
    for bogie in (1, 2):
        for w, x in wheel_positions(name, bogie):
            dphi = [sp.diff(Phi(m, y), y).subs(y, x) for m in (1, 2)]
            ddphi = [sp.diff(Phi(m, y), y, 2).subs(y, x) for m in (1, 2)]
            convective = sum(2 * V * dphi[m - 1] * sp.Derivative(A(m, t), t) + V**2 * ddphi[m - 1] * A(m, t) for m in (1, 2))
            # a balance row: (lhs - F_n) paper minus (lhs - F_n) derived = F_n derived - F_n paper, and the
            # derived F_n has -m_w times the full acceleration: the difference is -m_w Phi_n times the convective part
            expected -= Phi(n, x) * v.model.wheel_masses[w].xreplace(v.equalities(paper.EQ14C)) * convective
    got = difference(name, paper.EQ14C, "mode n")
    assert concrete(got - expected) == 0


# --- the checker can fail: a planted change flips a matching reading --------------------------------

def planted(reading, old, new):
    rows = tuple(dataclasses.replace(r, eq=r.eq.xreplace({old: new})) for r in reading.rows)
    return paper.Reading(rows, tuple(sp.Eq(e.lhs, e.rhs.xreplace({old: new})) for e in reading.totals))


def scaled_total(reading, lhs, factor):
    return paper.Reading(reading.rows, tuple(sp.Eq(e.lhs, factor * e.rhs) if e.lhs == lhs else e for e in reading.totals))


def full(eq):
    return paper.with_alternatives(eq.intended, eq.alternatives)


_x = x_w(i, j, l, t)
PLANTS = {  # equation: (matching reading, planted change)
    "1": (full(paper.EQ1), lambda r: planted(r, eta_b(i, j), -eta_b(i, j))),  # sign
    "2": (paper.EQ2.intended, lambda r: scaled_total(r, K_cphi(i), sp.Rational(1, 2))),  # factor in K_cphi
    "3": (paper.EQ3.intended, lambda r: planted(r, z_w(i, j, l, t), z_w(i, j, 1, t))),  # index
    "8": (paper.EQ8.intended, lambda r: planted(r, K_1(i), -K_1(i))),  # sign
    "10": (paper.EQ10.intended, lambda r: planted(r, Phi(n, _x), Phi(1, _x))),  # index
    "13": (full(paper.EQ13), lambda r: planted(r, z_s(_x), 2 * z_s(_x))),  # factor
    "14a": (paper.EQ14A.intended, lambda r: planted(r, C_2(i), -C_2(i))),  # sign
    "14b": (full(paper.EQ14B), lambda r: planted(r, eta_b(j), -eta_b(j))),  # sign
    "14c": (full(paper.EQ14C), lambda r: planted(r, m_w(i, j, l), 2 * m_w(i, j, l))),  # factor
    "19": (paper.EQ19.intended, lambda r: planted(r, l_p, -l_p)),  # sign
    "20": (paper.EQ20.intended, lambda r: planted(r, p_sl, 2 * p_sl)),  # factor
    "21": (paper.EQ21.intended, lambda r: planted(r, Phi(n, x_p), Phi(n + 1, x_p))),  # index
    "count": (paper.EQ_COUNT.intended, lambda r: planted(r, paper.N_v, 2 * paper.N_v)),  # factor
}


def test_every_equation_has_a_planted_change():
    assert set(PLANTS) == {eq.number for eq in paper.EQUATIONS}


@pytest.mark.parametrize("number", sorted(PLANTS))
def test_a_planted_change_flips_the_status(number):
    eq = next(e for e in paper.EQUATIONS if e.number == number)
    base, plant = PLANTS[number]
    assert status("china_star_power_car", eq, base) == "match"
    assert status("china_star_power_car", eq, plant(base)) == "differs"


def test_a_planted_middle_axle_lever_is_seen_on_three_axle_bogies():
    base = full(paper.EQ3)
    assert status("six_axle_locomotive", paper.EQ3, base) == "match"
    moved = planted(base, eta_w(l), eta_w(l) ** 3 + (1 - eta_w(l) ** 2) / 2)  # 1, 0, -1 -> 1, 1/2, -1
    assert status("six_axle_locomotive", paper.EQ3, moved) == "differs"


# --- dimensions ------------------------------------------------------------------------------------

CHECK = Checker(paper.dimension_of, paper.text)


def problems(reading):
    return [p for r in reading.rows for p in CHECK.problems(r.eq)] + [p for e in reading.totals for p in CHECK.problems(e)]


def test_printed_dimension_errors_are_found_term_by_term():
    found = {eq.number: problems(eq.printed) for eq in paper.EQUATIONS}
    assert {k for k, v in found.items() if v} == {"1", "8", "10", "14c", "19"}
    zdot_t, zddot_t = paper.text(paper.dot(z_t(i, j, t))), paper.text(paper.ddot(z_t(i, j, t)))
    assert found["1"] == [f"the term -η_ij*l_ci*{zdot_t} has dimension L^2 T^-1 where the others have L^2"]
    assert found["8"] == [f"the term {zddot_t} has dimension L T^-2 where the others have L T^-1"]  # C_1i zddot_tij
    assert any("P_jlw" in p and "M^2 L^2 T^-4" in p for p in found["10"])  # the force squared
    assert found["19"] == [f"the term {paper.text(l_p * paper.ddot(paper.phi_c(i, t)) / paper.l_u)} has dimension T^-2 "
                           "where the others have L T^-2"]


def test_intended_readings_and_alternatives_are_dimensionally_consistent():
    for eq in paper.EQUATIONS:
        assert problems(eq.intended) == [], eq.number
        for alt in eq.alternatives:
            assert problems(paper.with_alternatives(eq.intended, [alt])) == [], eq.number


def test_a_planted_dimension_error_is_reported():
    wrong = paper.Reading(paper.EQ2.intended.rows, (sp.Eq(K_cz(i), 2 * paper.K_2(i) * paper.l_c(i)),))
    (message,) = problems(wrong)
    assert "M L T^-2 where the others have M T^-2" in message
    assert describe(paper.FORCE) == "M L T^-2"


# --- scope ----------------------------------------------------------------------------------------

BOGIE_FORMS = ("1", "2", "3", "8", "10", "13", "14a", "14b", "14c")


@pytest.mark.parametrize("name, reason", [
    ("three_bogie_car", "3 bogies"),
    ("two_axle_wagon", "wheelsets without bogies"),
    ("articulated_pair", "shared bogies"),
])
def test_out_of_scope_vehicles_give_n_a_with_the_reason(name, reason):
    got = statuses(name)
    for number in BOGIE_FORMS:
        assert got[number] == ("n/a", "n/a")
        assert reason in results(name)[number].notes[0]
    assert got["19"] == ("differs", "match") and got["21"] == ("match", "match")


def test_count_holds_for_any_vehicle_with_own_bogies():
    assert statuses("three_bogie_car")["count"] == ("match", "match")  # 2 (1 + 3) = 8 DOFs
    assert statuses("two_axle_wagon")["count"] == ("match", "match")  # no bogies: 2 DOFs
    assert statuses("articulated_pair")["count"] == ("n/a", "n/a")
    assert "carries several car bodies" in results("articulated_pair")["count"].notes[0]


SYMMETRIC = """
[vehicle]
name = "symmetric"
length = 24.0
[carbody]
mass = 40000.0
pitch_inertia = 2.0e6
[[bogies]]
offset = 8.0
mass = 3000.0
pitch_inertia = 2000.0
secondary = { stiffness = 1.0e6, damping = 5e4 }
primary = { stiffness = 2.0e6, damping = 2e4 }
wheelsets = [ { offset = 1.2, mass = 1800.0 }, { offset = -1.2, mass = 1800.0 } ]
[[bogies]]
offset = -8.0
mass = 3000.0
pitch_inertia = 2000.0
secondary = { stiffness = 1.0e6, damping = 5e4 }
primary = { stiffness = 2.0e6, damping = 2e4 }
wheelsets = [ { offset = 1.2, mass = 1800.0 }, { offset = -1.2, mass = 1800.0 } ]
"""


def parsed(text):
    return verify.Vehicle(derivation.derive(topology.parse(text)))


def test_unequal_secondary_suspensions_leave_eq2_out_and_show_eq1_s_missing_coupling():
    v = parsed(SYMMETRIC.replace("stiffness = 1.0e6, damping = 5e4 }", "stiffness = 6.0e5, damping = 5e4 }", 1))
    r1, r2 = v.result(paper.EQ1), v.result(paper.EQ2)
    assert (r2.as_printed, r2.intended) == ("n/a", "n/a") and "secondary.stiffness (600000 and 1e+06)" in r2.notes[0]
    assert r1.intended == "differs" and any("modelling simplification (confirmed" in x for x in r1.notes)
    assert v.result(paper.EQ3).intended == "n/a"  # its K_2i is per car body too
    assert v.result(paper.EQ8).intended == "match"  # the wheel force has no secondary suspension in it


def test_single_wheelset_bogies_leave_the_bogie_forms_out_and_break_the_count():
    text = SYMMETRIC.replace("wheelsets = [ { offset = 1.2, mass = 1800.0 }, { offset = -1.2, mass = 1800.0 } ]",
                             "wheelsets = [ { offset = 0.0, mass = 1800.0 } ]")
    v = parsed(text)
    assert v.result(paper.EQ3).as_printed == "n/a" and "no pitch DOF" in v.result(paper.EQ3).notes[0]
    assert v.result(paper.EQ2).intended == "match"
    count = v.result(paper.EQ_COUNT)
    assert count.intended == "differs"  # 2 (1 + 2) = 6, the derivation has 4: no bogie pitch
    assert count.notes[0].endswith("paper - derivation = 2")


def test_asymmetric_bogies_are_out_of_scope():
    v = parsed(SYMMETRIC.replace("offset = -8.0", "offset = -6.0"))
    assert v.result(paper.EQ1).as_printed == "n/a" and "not at +-l_c" in v.result(paper.EQ1).notes[0]


# --- the command ----------------------------------------------------------------------------------

def test_json_and_report(tmp_path, capsys, verify_once):
    report = tmp_path / "verify.md"
    assert cli.main(["verify", "china_star_power_car", "--json", "--report", str(report)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["equation"] for r in out] == ["1", "2", "3", "8", "10", "13", "14a", "14b", "14c", "19", "20", "21", "count"]
    for r in out:
        assert set(r) <= {"equation", "as_printed", "intended", "notes", "printed", "derived"}
        assert {"equation", "as_printed", "intended", "notes"} <= set(r)
        assert (r["as_printed"], r["intended"]) == FOUR_AXLE[r["equation"]]
        assert all(isinstance(x, str) for x in r["notes"])
    text = report.read_text(encoding="utf-8")
    assert "## Eq. (14c): mode n" in text and "| printed | intended | derived |" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["verify.md"]  # nothing half-written left


def test_table_names_equations_and_statuses():
    table = verify.table(list(results("six_axle_locomotive").values()))
    assert table.splitlines()[0].split() == ["equation", "as", "printed", "as", "intended", "notes"]
    assert any(line.startswith("3        differs     differs") for line in table.splitlines())


def test_bad_input_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SYMMETRIC.replace("pitch_inertia = 2.0e6", "pitch_inertia = -1.0"))
    run = run_cli("verify", str(bad))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert f"{bad}: carbody.pitch_inertia: must be positive" in run.stderr


def test_report_under_a_file_exits_2_and_a_missing_folder_is_made(tmp_path, capsys, verify_once):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["verify", "china_star_power_car", "--report", str(blocker / "r.md")]) == 2
    assert "--report" in capsys.readouterr().err and sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    target = tmp_path / "missing" / "r.md"
    assert cli.main(["verify", "china_star_power_car", "--report", str(target)]) == 0 and target.exists()
