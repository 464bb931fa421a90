"""Before and after: the set-up artefacts that the defaults remove (docs/artefacts.md).

Top: examples/reference_train.toml, the train standing on the section at t = 0. Started at rest with the loads
applied as a step (initial = "rest", the old behaviour), the wheels and car bodies swing for a tenth of a
second; from the static start (the default) they do not. Bottom: the leading wheel of
examples/harmonic_beam.toml along the whole run; the peaks at the ends of the section are the set-up, the
default window leaves them out. Writes artefacts.png into ./example_output (--out DIR), or into docs/ with
--docs, and prints the peaks the summary reports each way. Usage: python examples/artefacts.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from figures import target  # noqa: E402
from runtime import scenario  # noqa: E402
from runtime.outputs import results  # noqa: E402
from runtime.simulation import simulate  # noqa: E402

HERE = Path(__file__).parent


def peaks(ds):
    s = results.summary(ds)
    return (max(v for v in s["peak_wheel_unloading_rate"].values() if v is not None),
            max(v for v in s["peak_carbody_acceleration"].values() if v is not None))


def main():
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), layout="constrained")
    train = scenario.load(HERE / "reference_train.toml")
    whole = [0.0, train.track.length]
    print("reference train: peak unloading rate, peak car-body acceleration (m/s^2) the summary reports")
    for initial, style in (("rest", "-"), ("static", "-")):
        ds = simulate(train.replaced({"solver.initial": initial, "output.window": whole}))
        u, a = peaks(ds)
        print(f"  initial = {initial!r:9s}, over the whole section: {u:.3f}, {a:.3f}")
        axes[0].plot(ds.time, ds.wheel_load[:, 8] / 1e3, style, lw=0.8, label=f'initial = "{initial}"')
        axes[1].plot(ds.time, ds.carbody_acceleration[:, 1], style, lw=0.8, label=f'initial = "{initial}"')
    axes[0].set(ylabel="wheel load (kN)", title="reference train, leading wheel of vehicle 1 (a coach)")
    axes[1].set(xlabel="time (s)", ylabel="car-body acceleration (m/s$^2$)", title="reference train, vehicle 1")
    for ax in axes[:2]:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    example = scenario.load(HERE / "harmonic_beam.toml")
    ds = simulate(example)
    print("harmonic example: peak unloading rate, peak car-body acceleration (m/s^2)")
    print(f"  over the whole section 0-{example.track.length:g} m: "
          + ", ".join(f"{v:.3f}" for v in peaks(simulate(example.replaced({"output.window": [0.0, 200.0]})))))
    print(f"  over the default window {example.window.label}: " + ", ".join(f"{v:.3f}" for v in peaks(ds)))
    x = ds.wheel_start_position[0].item() + example.speed * ds.time
    axes[2].plot(x, ds.wheel_unloading_rate[:, 0], lw=0.8, color="tab:blue", label="leading wheel")
    axes[2].axvspan(example.window.start, example.window.end, color="0.9", zorder=0, label="default window")
    axes[2].set(xlabel="position of the wheel (m); the section spans 0-200 m", ylabel="unloading rate (P_s - P)/P_s",
                title="harmonic example at 300 km/h: the end spikes lie outside the window", ylim=(-0.5, 1.0))
    axes[2].legend(fontsize=8)
    axes[2].grid(alpha=0.3)
    out = target("artefacts.png", __doc__)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
