"""Three tracks under one train (README, "The ballasted track"): the China Star power car and a double-deck coach at
200 km/h over the same random profile on (1) the continuous beam whose foundation is Zhai's springs in series per
sleeper, spread over the spacing, (2) Zhai's ballasted track itself (examples/zhai_ballasted.toml) and (3) the FE
section of examples/embankment_soft_zone.toml. Prints the peak rail deflection at the middle of each section, the
rms of the leading wheel's load about its mean inside the window and its spectral amplitude at the sleeper-passing
frequency V / a, and draws the wheel loads and their spectra.
Writes ballasted.png into ./example_output (--out DIR), or into docs/ with --docs. Usage: python
examples/ballasted.py [--out DIR | --docs]
"""

import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from figures import target  # noqa: E402
from runtime.simulation import simulate  # noqa: E402

HERE = Path(__file__).parent
SPEED = 200.0  # km/h: below the FE embankment's shear-wave speed (about 79 m/s in its foundation)


def tracks() -> dict[str, dict]:
    zhai = tomllib.loads((HERE / "zhai_ballasted.toml").read_text())["track"]
    series = 1 / sum(1 / zhai[k]["stiffness"] for k in ("pads", "ballast", "subgrade"))  # N/m per sleeper
    a = zhai["pads"]["spacing"]
    beam = {"model": "beam", "length": zhai["length"], "bending_stiffness": zhai["rail"]["bending_stiffness"],
            "mass_per_length": zhai["rail"]["mass_per_length"] + zhai["sleepers"]["mass"] / a,
            "foundation_stiffness": series / a, "damping_ratio": 0.05, "modes": 300}
    fe = tomllib.loads((HERE / "embankment_soft_zone.toml").read_text())["track"]
    return {"continuous beam (springs in series / a)": beam, "ballasted (Zhai)": zhai, "FE section (soft zone)": fe}


def main():
    out = target("ballasted.png", __doc__)
    fig, (trace, spectra) = plt.subplots(2, 1, figsize=(10, 8), layout="constrained")
    a = 0.6
    passing = SPEED / 3.6 / a
    for name, track in tracks().items():
        middle = track["length"] / 2
        data = {"train": {"vehicles": ["china_star_power_car", "double_deck_coach"], "speed_kmh": SPEED,
                          "start": 0.0},
                "track": track, "irregularity": {"kind": "psd", "spectrum": "german_low", "seed": 1},
                "solver": {"dt": 1e-4}, "output": {"probes": [middle]}}
        ds = simulate(data)
        inside = ds.in_window_wheel.values[:, 0] == 1
        P = ds.wheel_load.values[inside, 0]
        fluctuation = P - P.mean()
        f = np.fft.rfftfreq(P.size, 1e-4)
        amplitude = 2 * np.abs(np.fft.rfft(fluctuation * np.hanning(P.size))) / np.hanning(P.size).sum()
        near = np.abs(f - passing) < 3.0
        print(f"{name}: peak rail deflection at {middle:g} m {ds.rail_deflection.max().item() * 1e3:.3f} mm, leading "
              f"wheel's load rms about its mean {fluctuation.std() / 1e3:.2f} kN, its amplitude at the sleeper-passing "
              f"frequency {passing:.1f} Hz {amplitude[near].max() / 1e3:.3f} kN (largest within 3 Hz)")
        trace.plot(ds.wheel_position.values[inside, 0], P / 1e3, lw=0.6, label=name)
        spectra.semilogy(f[f < 400], amplitude[f < 400] / 1e3, lw=0.8, label=name)
    spectra.axvline(passing, color="k", lw=0.6, ls="--", label=f"sleeper passing V / a = {passing:.1f} Hz")
    trace.set(xlabel="position of the leading wheel (m)", ylabel="leading wheel's load (kN)",
              title=f"power car and coach at {SPEED:g} km/h over German low-interference profile, inside each "
                    "section's window")
    spectra.set(xlabel="frequency (Hz)", ylabel="amplitude of the wheel load (kN, Hann window)",
                title="its spectrum (resolution 1 / the record's length)")
    for ax in (trace, spectra):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
