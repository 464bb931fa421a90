"""Progress shows on a terminal and nowhere else: bars with steps and rate, stages of long work, and a
notice before the one-time compilation of the stepper; nothing through a pipe or with --quiet."""

import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen import progress

ROOT = Path(__file__).parent.parent
SCENARIO = (ROOT / "examples" / "harmonic_beam.toml").read_text().replace("dt = 2e-4", "dt = 2e-4\nduration = 0.2")


@pytest.fixture
def scenario(tmp_path, monkeypatch):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    return path


def on_a_terminal(*args) -> str:
    """Everything the command writes, run on a fresh pseudo-terminal (which reports a size of 0 x 0)."""
    master, slave = pty.openpty()
    run = subprocess.Popen([sys.executable, "-m", "runtime.cli", *map(str, args)], stdout=slave, stderr=slave,
                           close_fds=True)
    os.close(slave)
    out = b""
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        out += data
    assert run.wait() == 0, out.decode(errors="replace")
    return out.decode(errors="replace").replace("\r", "\n")


def through_a_pipe(*args) -> str:
    run = subprocess.run([sys.executable, "-m", "runtime.cli", *map(str, args)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return run.stderr


def test_simulate_shows_a_bar_on_a_terminal_and_nothing_otherwise(scenario, tmp_path):
    shown = on_a_terminal("simulate", scenario, "--out", tmp_path / "r.nc")
    assert "simulate:" in shown and "1.00k/1.00k" in shown and "step/s" in shown
    assert through_a_pipe("simulate", scenario, "--out", tmp_path / "r.nc") == ""
    assert "step/s" not in on_a_terminal("simulate", scenario, "--out", tmp_path / "r.nc", "--quiet")


def test_a_stage_said_while_a_bar_is_drawn_has_a_line_of_its_own(monkeypatch, capsys):
    """A notice said during a bar (the stepper compiling ahead, as the run's bar stands at 0 %) does not run on
    from the bar's line: the bar is cleared, the notice written, and the bar drawn again below it."""
    monkeypatch.setattr(progress, "shown", lambda: True)
    with progress.bar(100, "step", "run") as bar:
        bar.update(1)
        progress.stage("compiled the stepper in 13 s")
    lines = capsys.readouterr().err.replace("\r", "\n").split("\n")
    assert "vtsgen: compiled the stepper in 13 s" in lines


def test_verify_and_derive_show_their_stages(scenario):
    shown = on_a_terminal("verify", "two_axle_wagon")
    assert "vtsgen: derive two_axle_wagon" in shown and "vtsgen: verify two_axle_wagon: Eq. 14c" in shown
    assert "vtsgen:" not in through_a_pipe("verify", "two_axle_wagon")


def test_modes_shows_the_fe_stages(scenario, tmp_path):
    path = tmp_path / "fe.toml"
    path.write_text("""[track]
model = "fe"
length = 6.0
element_size = 0.3
width = 3.0
modes = 4
damping_ratio = 0.05
ends = "rollers"
rail = { bending_stiffness = 1.33e7, mass_per_length = 121.3 }
pads = { stiffness = 1.3e8, damping = 1.5e5, spacing = 0.6 }
sleepers = { mass = 251.0 }
[[track.layers]]
name = "ballast"
thickness = 0.6
youngs_modulus = 1.5e8
poisson_ratio = 0.27
density = 1800.0
""")
    shown = on_a_terminal("modes", path)
    for stage in ("assembling K and M", "factoring K", "the lowest 4 modes by shift-invert Lanczos",
                  "the static flexibility of the rail"):
        assert f"vtsgen: FE section: {stage}" in shown, stage
    again = on_a_terminal("modes", path)  # from the cache: no eigen-solve
    assert "read from the cache" in again and "shift-invert Lanczos" not in again
    for text in (shown, again):  # each matrix assembled before it is factored, cached or not
        assert "factoring K" not in text or text.index("assembling K and M") < text.index("factoring K")
