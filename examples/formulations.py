"""How much the convective terms matter: the paper's formulation (Eqs. 11-14) against the full one,
on examples/harmonic_beam.toml at 200, 300 and 400 km/h, with the defaults otherwise (static start,
static correction). Writes formulations.png into ./example_output (--out DIR), or into docs/ with --docs, and prints the leading wheel's load while it is in
the default window, and the peak rail deflection at the probe. Usage: python examples/formulations.py



"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from figures import target  # noqa: E402
from runtime import scenario  # noqa: E402
from runtime.simulation import simulate  # noqa: E402

HERE = Path(__file__).parent


def main():
    base = scenario.load(HERE / "harmonic_beam.toml")
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True, layout="constrained")
    print("leading wheel while it is inside the default window; P_s = static load\n"
          "| speed | mean P - P_s, paper | mean P - P_s, full | rms of P about its mean, paper / full "
          "| peak rail deflection at the probe, paper / full |\n|---|---|---|---|---|")
    for ax, speed in zip(axes, (200.0, 300.0, 400.0)):
        runs = {f: simulate(base.replaced({"train.speed_kmh": speed, "solver.formulation": f})) for f in ("paper", "full")}
        row = []
        for f, r in runs.items():
            x = r.wheel_start_position[0].item() + r.attrs["speed"] * r.time.values
            inside = r.in_window_wheel[:, 0].values == 1
            dP = (r.wheel_load[:, 0] - r.static_wheel_load[0]).values[inside]
            peak = float(r.rail_deflection.where(r.in_window_probe == 1).max())
            row.append((dP.mean() / 1e3, dP.std() / 1e3, peak * 1e3))
            ax.plot(x, r.wheel_load[:, 0] / 1e3, lw=0.8, label=f"{f} formulation")
        (m0, s0, d0), (m1, s1, d1) = row
        print(f"| {speed:.0f} km/h | {m0:+.1f} kN | {m1:+.1f} kN | {s0:.2f} / {s1:.2f} kN | {d0:.3f} / {d1:.3f} mm |")
        window = runs["full"].attrs
        ax.axvspan(window["window_start"], window["window_end"], color="0.9", zorder=0, label="default window")
        ax.set_title(f"{speed:.0f} km/h: leading wheel of the power car", fontsize=10)
        ax.set_ylabel("wheel load (kN)")
        ax.set_ylim(100, 300)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("position of the wheel on the track (m); the section spans 0-200 m")
    out = target("formulations.png", __doc__)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
