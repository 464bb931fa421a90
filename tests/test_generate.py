"""Generated vehicle modules (modelgen.emit, ``vtsgen generate``, runtime.vehicles).

The references are the SymPy matrices of the derivation (``VehicleModel.numeric``, evaluated by
SymPy itself) and finite differences; the two backends are also compared with each other.
"""

import ast
import dataclasses
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import generated
from modelgen import derivation, emit, topology
from modelgen.errors import InputError
from runtime import cli, vehicles

BUNDLED = sorted(topology.bundled())
GENERATED = Path(generated.__file__).parent
FUNCTIONS = {  # generated function -> key of VehicleModel.numeric
    "mass_matrix": "M", "damping_matrix": "C", "stiffness_matrix": "K", "wheel_stiffness_coupling": "Kc",
    "wheel_damping_coupling": "Cc", "wheel_offsets": "wheel_offsets", "wheel_masses": "wheel_masses",
    "wheel_primary_stiffness": "wheel_primary_stiffness", "wheel_primary_damping": "wheel_primary_damping",
    "gravity_load": "gravity_load", "static_wheel_loads": "static_wheel_loads",
}
# A car on a two-wheelset bogie and a single-wheelset one (no bogie pitch: a note in the docstring).
TEST_CAR = """
[vehicle]
name = "test_car"
description = {description}
length = 16.0
front = 7.0

[carbody]
mass = 30000.0
pitch_inertia = 1.2e6

[[bogies]]
offset = 5.0
mass = 2500.0
pitch_inertia = 2000.0
secondary = {{ stiffness = 9.0e5, damping = 5.0e4 }}
primary = {{ stiffness = 2.0e6, damping = 3.0e4 }}
wheelsets = [ {{ offset = 1.2, mass = 1500.0 }}, {{ offset = -1.2, mass = 1500.0 }} ]

[[bogies]]
offset = -5.5
mass = 1800.0
pitch_inertia = 900.0
secondary = {{ stiffness = 7.0e5, damping = 4.0e4 }}
primary = {{ stiffness = 2.5e6, damping = 3.5e4 }}
wheelsets = [ {{ offset = 0.0, mass = 1600.0 }} ]
"""
# Blocks imports of the named top-level packages in a subprocess.
BLOCKER = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {blocked!r}:
            raise ImportError("blocked by the test: " + name)
sys.meta_path.insert(0, Block())
"""


def import_file(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def car_text(description="A test car"):
    return TEST_CAR.format(description=json.dumps(description))  # a JSON string is a TOML basic string


def model_of(name):
    return derivation.derive(topology.load(topology.bundled()[name]))


_LOADS = {}


def loads_of(name):
    """The static wheel loads of a bundled vehicle from its derivation (numeric), computed once."""
    if name not in _LOADS:
        _LOADS[name] = model_of(name).numeric()["static_wheel_loads"]
    return _LOADS[name]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """name -> (model, {backend: module}, {file name: text}): freshly generated, imported from a temporary folder."""
    folder = tmp_path_factory.mktemp("fresh")
    (folder / "test_car.toml").write_text(car_text())
    out = {}
    for name in BUNDLED + ["test_car"]:
        model = derivation.derive(topology.load(folder / "test_car.toml" if name == "test_car" else topology.bundled()[name]))
        files = emit.generate(model)
        emit.write(folder, files)
        modules = {b: import_file(folder / f"{name}_{b}.py", f"fresh_{name}_{b}") for b in emit.BACKENDS}
        out[name] = (model, modules, files)
    return out


def parameter_vectors(model, count=2, seed=0):
    """The defaults, then random vectors: every value scaled by U(0.5, 1.5), offsets also shifted by U(-1, 1) m."""
    rng = np.random.default_rng(seed)
    defaults = np.array([p.default for p in model.parameters])
    is_offset = np.array([p.unit == "m" for p in model.parameters])
    vectors = [defaults]
    for _ in range(count):
        vectors.append(defaults * rng.uniform(0.5, 1.5, defaults.size) + is_offset * rng.uniform(-1, 1, defaults.size))
    return vectors


def numpy_values(module, p):
    return {f: np.asarray(getattr(module, f)(p)) for f in FUNCTIONS}


def casadi_values(module, p, shapes):
    return {f: getattr(module, f)(p).full().reshape(shapes[f]) for f in FUNCTIONS}


def assert_close(actual, expected, rtol=1e-12):
    """Relative ``rtol`` per entry; an entry below the roundoff of the largest one counts as zero
    (SymPy's evalf leaves ~1e-120 where exact cancellation gives 0)."""
    assert actual.shape == expected.shape
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=1e-15 * np.abs(expected).max())


@pytest.mark.parametrize("name", BUNDLED + ["test_car"])
def test_both_backends_match_the_sympy_matrices(fresh, name):
    model, modules, _ = fresh[name]
    for p in parameter_vectors(model):
        reference = model.numeric(p)
        got = numpy_values(modules["numpy"], p)
        for f, key in FUNCTIONS.items():
            assert_close(got[f], reference[key])
        got = casadi_values(modules["casadi"], p, {f: reference[k].shape for f, k in FUNCTIONS.items()})
        for f, key in FUNCTIONS.items():
            assert_close(got[f], reference[key])


@pytest.mark.parametrize("name", BUNDLED + ["test_car"])
def test_the_two_backends_agree(fresh, name):
    """At random vectors, static loads included; the CasADi functions also take MX, and their
    derivatives match central finite differences of the NumPy module."""
    model, modules, _ = fresh[name]
    np_mod, ca_mod = modules["numpy"], modules["casadi"]
    for p in parameter_vectors(model, count=3, seed=1)[1:]:
        a = numpy_values(np_mod, p)
        b = casadi_values(ca_mod, p, {f: v.shape for f, v in a.items()})
        for f in FUNCTIONS:
            assert_close(b[f], a[f])
    x = ca.MX.sym("x", len(np_mod.PARAMETERS))
    loads = ca.Function("loads", [x], [ca_mod.static_wheel_loads(x)])
    assert_close(loads(p).full().ravel(), a["static_wheel_loads"])
    jacobian = ca.Function("d", [x], [ca.jacobian(ca_mod.static_wheel_loads(x), x)])(p).full()
    h = 1e-6 * np.maximum(np.abs(p), 1.0)
    for j in range(p.size):
        step = np.zeros_like(p)
        step[j] = h[j]
        fd = (np_mod.static_wheel_loads(p + step) - np_mod.static_wheel_loads(p - step)) / (2 * h[j])
        scale = np.abs(a["static_wheel_loads"]).max() / max(abs(p[j]), 1.0)  # of a derivative
        np.testing.assert_allclose(jacobian[:, j], fd, rtol=1e-6, atol=1e-7 * scale)


@pytest.mark.parametrize("name", BUNDLED + ["test_car"])
def test_modules_describe_themselves(fresh, name):
    model, modules, _ = fresh[name]
    topo = model.topology
    for module in modules.values():
        assert module.NAME == name and module.DESCRIPTION == topo.description
        assert module.DOFS == model.dofs and module.WHEELS == model.wheels
        assert module.PARAMETERS == tuple(p.name for p in model.parameters)
        assert isinstance(module.DEFAULTS, np.ndarray) and module.DEFAULTS.shape == (len(model.parameters),)
        assert module.DEFAULTS.tolist() == [p.default for p in model.parameters]
        assert module.UNITS == {p.name: p.unit for p in model.parameters}
        assert (module.LENGTH, module.FRONT, module.GRAVITY) == (topo.length, topo.front, derivation.GRAVITY)
        assert module.TOPOLOGY_SHA256 == topo.sha256
        doc = module.__doc__
        assert all(f"  {d}  [{'rad' if d.endswith('pitch') else 'm'}]" in doc for d in model.dofs)
        assert all(f"  {w}\n" in doc for w in model.wheels)
        assert all(f"  {p.name}  ({p.symbol}, {p.unit})" in doc for p in model.parameters)
        assert all(note in doc for note in model.notes)
    assert name != "test_car" or model.notes  # the single-wheelset bogie is noted


def test_output_is_deterministic(fresh, tmp_path):
    """Generating twice, and in fresh interpreters with other hash seeds, gives byte-identical files."""
    digest = {n: hashlib.sha256(t.encode()).hexdigest() for name in BUNDLED for n, t in fresh[name][2].items()}
    assert {n: hashlib.sha256(t.encode()).hexdigest() for name in BUNDLED for n, t in emit.generate(model_of(name)).items()} == digest
    script = textwrap.dedent("""
        import hashlib, json
        from modelgen import derivation, emit, topology
        out = {}
        for path in topology.bundled().values():
            for n, t in emit.generate(derivation.derive(topology.load(path))).items():
                out[n] = hashlib.sha256(t.encode()).hexdigest()
        print(json.dumps(out))
    """)
    runs = [subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, stdout=subprocess.PIPE, text=True,
                             env=os.environ | {"PYTHONHASHSEED": seed}) for seed in ("0", "4242")]
    for run in runs:
        stdout, _ = run.communicate(timeout=120)
        assert run.returncode == 0 and json.loads(stdout) == digest


def test_committed_modules_are_fresh(capsys):
    assert cli.main(["generate", "--check"]) == 0
    assert f"0 of {2 * len(BUNDLED)} generated files stale or missing" in capsys.readouterr().out


def test_check_names_stale_and_missing_files_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "test_car.toml").write_text(car_text())
    out = tmp_path / "out"
    assert cli.main(["generate", "two_axle_wagon", str(tmp_path / "test_car.toml"), "--out", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == ["test_car_casadi.py", "test_car_numpy.py", "two_axle_wagon_casadi.py", "two_axle_wagon_numpy.py"]
    args = ["generate", "two_axle_wagon", str(tmp_path / "test_car.toml"), "--out", str(out), "--check"]
    assert cli.main(args) == 0
    stale = out / "two_axle_wagon_numpy.py"
    stale.write_text(stale.read_text().replace("out[0, 0] = M_c", "out[0, 0] = 2*M_c"))
    (out / "test_car_casadi.py").unlink()
    capsys.readouterr()
    assert cli.main(args) == 1
    printed = capsys.readouterr().out
    assert f"stale: {stale}" in printed and f"missing: {out / 'test_car_casadi.py'}" in printed
    assert "test_car_numpy.py" not in printed and "two_axle_wagon_casadi.py" not in printed
    assert "2*M_c" in stale.read_text() and not (out / "test_car_casadi.py").exists()  # --check wrote nothing
    assert cli.main(["generate", "two_axle_wagon", str(tmp_path / "test_car.toml"), "--out", str(out)]) == 0
    assert cli.main(args) == 0


def test_generate_one_backend(tmp_path):
    assert cli.main(["generate", "two_axle_wagon", "--backend", "casadi", "--out", str(tmp_path)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["two_axle_wagon_casadi.py"]


def test_bad_files_are_all_reported_and_nothing_is_written(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text(car_text().replace("mass = 30000.0", "mass = -1.0"))
    (tmp_path / "twin.toml").write_text(car_text())
    (tmp_path / "twin2.toml").write_text(car_text())
    out = tmp_path / "out"
    assert cli.main(["generate", "two_axle_wagon", str(tmp_path / "bad.toml"), str(tmp_path / "missing.toml"),
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: carbody.mass: must be positive" in err and "missing.toml: cannot read the topology" in err
    assert cli.main(["generate", str(tmp_path / "twin.toml"), str(tmp_path / "twin2.toml"), "--out", str(out)]) == 2
    assert "two files define the vehicle 'test_car'" in capsys.readouterr().err
    assert not out.exists()


def test_free_text_is_an_inert_literal(tmp_path):
    sentinel = tmp_path / "ran"
    description = (
        "quotes \" and ' ; triple \"\"\" and ''' ; backslash \\ and \\n and \\\"\"\" ; {{ 7 * 7 }} {% if true %}x{% endif %}"
        " {# c #} {{ description }}\nnew line\r\ttab \u2028 é\n"
        f"\"\"\"\nimport pathlib; pathlib.Path({str(sentinel)!r}).write_text('1')\n\"\"\"\n"
        f"'''\nimport pathlib; pathlib.Path({str(sentinel)!r}).write_text('1')\n'''\n"
        f"# \nimport pathlib; pathlib.Path({str(sentinel)!r}).write_text('1')"
    )
    (tmp_path / "car.toml").write_text(car_text(description))
    model = derivation.derive(topology.load(tmp_path / "car.toml"))
    assert model.topology.description == description
    emit.write(tmp_path, emit.generate(model))
    for backend in emit.BACKENDS:
        module = import_file(tmp_path / f"test_car_{backend}.py", f"inert_{backend}")
        assert module.DESCRIPTION == description
        for f, key in FUNCTIONS.items():  # the description changes nothing else
            expected = model.numeric()[key]
            assert_close(np.asarray(getattr(module, f)(module.DEFAULTS), dtype=float).reshape(expected.shape), expected)
    assert not sentinel.exists()


def test_check_rejects_what_the_code_could_not_hold():
    model = model_of("two_axle_wagon")
    x = sp.Symbol("x_stray", real=True)
    bad = dataclasses.replace(model, M=model.M + sp.diag(sp.sin(model.parameters[0].symbol), 0), K=model.K * x)
    with pytest.raises(ValueError, match=r"(?s)M holds sin.*K uses x_stray, which are not parameters"):
        emit.check(bad)
    renamed = dataclasses.replace(model.parameters[0], symbol=sp.Symbol("x0", real=True))
    with pytest.raises(ValueError, match="parameter symbol 'x0' cannot be a local name"):
        emit.check(dataclasses.replace(model, parameters=(renamed,) + model.parameters[1:]))


def test_generated_modules_need_neither_sympy_nor_each_other(tmp_path):
    """Each committed NumPy module imports numpy only, each CasADi module casadi only; both work
    with SymPy, Jinja2 and vtsgen blocked, the NumPy ones with CasADi blocked too."""
    for path in sorted([*GENERATED.glob("*_numpy.py"), *GENERATED.glob("*_casadi.py")]):
        backend = path.stem.rsplit("_", 1)[1]
        imports = {alias.name for node in ast.walk(ast.parse(path.read_text()))
                   if isinstance(node, (ast.Import, ast.ImportFrom)) for alias in node.names}
        assert imports == {backend}, path
    for backend, blocked in (("numpy", ["sympy", "casadi", "jinja2", "modelgen", "runtime"]),
                             ("casadi", ["sympy", "jinja2", "modelgen", "runtime"])):
        script = BLOCKER.format(blocked=blocked) + textwrap.dedent(f"""
            import importlib.util, pathlib
            for path in sorted(pathlib.Path({str(GENERATED)!r}).glob("*_{backend}.py")):
                spec = importlib.util.spec_from_file_location(path.stem, path)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                print(path.stem, repr(float(module.static_wheel_loads(module.DEFAULTS)[0])))
        """)
        run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        printed = dict(line.split() for line in run.stdout.splitlines())
        assert sorted(printed) == [f"{name}_{backend}" for name in BUNDLED]
        for name in BUNDLED:  # the blocked process computes what the derivation does
            expected = loads_of(name)[0]
            assert float(printed[f"{name}_{backend}"]) == pytest.approx(expected, rel=1e-12), name


def test_load_by_name():
    for backend in emit.BACKENDS:
        module = vehicles.load("six_axle_locomotive", backend=backend)
        assert module.__name__ == f"generated.six_axle_locomotive_{backend}"
    with pytest.raises(InputError, match="no_such_car: is not a bundled or generated vehicle") as info:
        vehicles.load("no_such_car")
    assert all(name in str(info.value) for name in BUNDLED)
    with pytest.raises(InputError, match="is not a backend"):
        vehicles.load("six_axle_locomotive", backend="jax")
    with pytest.raises(InputError, match="missing.toml: cannot read the topology"):
        vehicles.load("missing.toml", base_dir=Path("/nonexistent"))


def test_topology_file_is_generated_once_into_the_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("VTSGEN_CACHE", str(cache))
    (tmp_path / "cars").mkdir()
    (tmp_path / "cars" / "car.toml").write_text(car_text())
    module = vehicles.load("cars/car.toml", base_dir=tmp_path)
    model = derivation.derive(topology.load(tmp_path / "cars" / "car.toml"))
    reference = model.numeric()
    for f, key in FUNCTIONS.items():
        assert_close(np.asarray(getattr(module, f)(module.DEFAULTS)), reference[key])
    folder = cache / vehicles.generator_fingerprint() / model.topology.sha256
    assert sorted(p.name for p in folder.glob("*.py")) == ["test_car_casadi.py", "test_car_numpy.py"]

    # a second use in this process, module forgotten: read from the cache, no derivation
    del sys.modules[module.__name__]
    monkeypatch.setattr(derivation, "derive", lambda *a: pytest.fail("derived again"))
    monkeypatch.setattr(emit, "generate", lambda *a: pytest.fail("generated again"))
    again = vehicles.load(str(tmp_path / "cars" / "car.toml"), backend="casadi")
    assert again.NAME == "test_car" and again.__file__ == str(folder / "test_car_casadi.py")

    # a second use in another process, SymPy and the emitter blocked: no symbolic work at all
    script = BLOCKER.format(blocked=["sympy", "jinja2"]) + textwrap.dedent(f"""
        from runtime import vehicles
        m = vehicles.load("cars/car.toml", base_dir={str(tmp_path)!r})
        print(m.NAME, repr(float(m.static_wheel_loads(m.DEFAULTS).sum())))
    """)
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                         env=os.environ | {"VTSGEN_CACHE": str(cache)})
    assert run.returncode == 0, run.stderr
    name, total = run.stdout.split()
    assert name == "test_car" and float(total) == pytest.approx(reference["static_wheel_loads"].sum(), rel=1e-12)


def test_two_processes_filling_the_cache_at_once(tmp_path):
    (tmp_path / "car.toml").write_text(car_text())
    script = "from runtime import vehicles; m = vehicles.load('car.toml'); print(repr(m.static_wheel_loads(m.DEFAULTS).tolist()))"
    env = os.environ | {"VTSGEN_CACHE": str(tmp_path / "cache")}
    runs = [subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outputs = [run.communicate(timeout=120) for run in runs]
    assert [run.returncode for run in runs] == [0, 0], outputs
    expected = derivation.derive(topology.load(tmp_path / "car.toml")).numeric()["static_wheel_loads"]
    for out, _ in outputs:
        assert np.allclose(eval(out), expected, rtol=1e-12, atol=0)  # a list literal printed by the script
    left = sorted(p.name for p in (tmp_path / "cache").rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    assert left == ["test_car_casadi.py", "test_car_numpy.py"]  # no temporary file left behind
