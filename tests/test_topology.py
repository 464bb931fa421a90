"""Topology files: every bad field reported at once with its path and fix; exit code 2 on the command line."""


import pytest

from modelgen import topology
from modelgen.errors import InputError
from scenarios import cli

GOOD = """
[vehicle]
name = "test_car"
length = 20.0

[carbody]
mass = 30000.0
pitch_inertia = 1.5e6

[[bogies]]
offset = 7.0
mass = 2000.0
pitch_inertia = 1500.0
secondary = { stiffness = 8e5, damping = 4e4 }
primary = { stiffness = 2e6, damping = 2e4 }
wheelsets = [ { offset = 1.25, mass = 1500.0 }, { offset = -1.25, mass = 1500.0 } ]

[[bogies]]
offset = -7.0
mass = 2000.0
pitch_inertia = 1500.0
secondary = { stiffness = 8e5, damping = 4e4 }
primary = { stiffness = 2e6, damping = 2e4 }
wheelsets = [ { offset = 1.25, mass = 1500.0 }, { offset = -1.25, mass = 1500.0 } ]
"""


def problems(text):
    with pytest.raises(InputError) as info:
        topology.parse(text, "bad.toml")
    return info.value.problems


def test_good_file_parses():
    topo = topology.parse(GOOD)
    assert topo.name == "test_car" and len(topo.bogies) == 2 and topo.front == 10.0


@pytest.mark.parametrize("old, new, path, words", [
    ('name = "test_car"\n', "", "vehicle.name", "missing"),
    ("stiffness = 8e5, damping = 4e4 }\nprimary", "stifness = 8e5, damping = 4e4 }\nprimary", "bogies[0].secondary.stifness", "did you mean 'stiffness'"),
    ("mass = 30000.0", 'mass = "heavy"', "carbody.mass", "finite number"),
    ("mass = 30000.0", "mass = -1.0", "carbody.mass", "positive"),
    ("pitch_inertia = 1.5e6", "pitch_inertia = 0.0", "carbody.pitch_inertia", "positive"),
    ("length = 20.0", "length = 0", "vehicle.length", "positive"),
    ("damping = 2e4 }\nwheelsets = [ { offset = 1.25, mass = 1500.0 }, { offset = -1.25, mass = 1500.0 } ]\n\n[[bogies]]",
     "damping = -2e4 }\nwheelsets = [ { offset = 1.25, mass = 1500.0 }, { offset = -1.25, mass = 1500.0 } ]\n\n[[bogies]]",
     "bogies[0].primary.damping", "negative"),
    ("{ offset = -1.25, mass = 1500.0 } ]\n\n[[bogies]]", "{ offset = 1.25, mass = 1500.0 } ]\n\n[[bogies]]",
     "bogies[0].wheelsets", "two wheelsets at one offset"),
    ('name = "test_car"', 'name = "Test-Car"', "vehicle.name", "module name"),
])
def test_each_bad_field_is_named(old, new, path, words):
    assert old in GOOD
    found = problems(GOOD.replace(old, new, 1))
    assert any(p.path == path and words in p.message + p.fix for p in found), found


def test_carbody_on_a_single_bogie_is_rejected():
    one_bogie = GOOD[: GOOD.rindex("[[bogies]]")]
    found = problems(one_bogie)
    assert [p.path for p in found] == ["carbody"] and "pitch has no support" in found[0].message


def test_all_problems_of_a_file_come_at_once():
    text = GOOD.replace("mass = 30000.0", "mass = -1.0").replace("length = 20.0", "lenght = 20.0")
    paths = {p.path for p in problems(text)}
    assert {"carbody.mass", "vehicle.lenght", "vehicle.length"} <= paths


def test_command_line_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("stiffness = 2e6", "stifness = 2e6"))
    run = cli("derive", str(bad))
    assert run.returncode == 2
    assert "Traceback" not in run.stderr
    assert f"{bad}: bogies[0].primary.stifness: is not a known key" in run.stderr
    assert "bogies[1].primary.stifness" in run.stderr  # both bogies, in one message


def test_every_bundled_vehicle_says_where_its_values_come_from():
    for name, path in topology.bundled().items():
        topo = topology.load(path)
        assert topo.name == name == path.stem
        assert len(topo.description) > 20
