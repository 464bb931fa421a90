"""Every test runs with its caches in a temporary folder, never the user's ~/.cache/vtsgen: the FE modes,
the rail flexibility and the generated vehicle modules go to a session folder (a test may set its own)."""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def temporary_cache(tmp_path_factory):
    before = os.environ.get("VTSGEN_CACHE")
    os.environ["VTSGEN_CACHE"] = str(tmp_path_factory.mktemp("vtsgen-cache"))
    yield os.environ["VTSGEN_CACHE"]
    if before is None:
        del os.environ["VTSGEN_CACHE"]
    else:
        os.environ["VTSGEN_CACHE"] = before


_VERIFIED = {}


@pytest.fixture
def verify_once(monkeypatch):
    """modelgen.verify.verify of a vehicle, computed once a session per topology: the tests of what the command
    and the README print from a verification share one (each verification of a four-axle car takes seconds)."""
    from modelgen import verify

    original = verify.verify

    def cached(model, *equations):
        if equations:
            return original(model, *equations)
        key = model.topology.sha256
        if key not in _VERIFIED:
            _VERIFIED[key] = original(model)
        return _VERIFIED[key]

    monkeypatch.setattr(verify, "verify", cached)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """On two xdist workers, each compiles one half of the Numba kernels first (the steps and the Hertz contact's
    tangent and adjoint on gw0, the compatibility tangent and adjoint on gw1), so that no kernel is compiled twice at once:
    compiling them all takes about five minutes on one core of this machine, and the kernels are cached on
    disk for every later use. Serial runs compile each kernel where it is first needed."""
    import warnings

    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker not in ("gw0", "gw1"):
        return
    import runtime

    data = {"train": {"vehicles": ["two_axle_wagon"], "speed_kmh": 100.0, "start": 10.0},
            "track": {"model": "beam", "length": 20.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
                      "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 4},
            "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 10.0},
            "solver": {"dt": 5e-4, "duration": 0.01}, "output": {"probes": [10.0]}}
    hertz = {**data, "contact": {"model": "hertz"}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if worker == "gw0":
            runtime.simulate(data)
            runtime.simulate(hertz)
        for mode in ("forward", "reverse"):
            runtime.sensitivity(hertz if worker == "gw0" else data, wrt=["train.speed_kmh"],
                                of=["wheel_unloading_rate_rms"], mode=mode)
