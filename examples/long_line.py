"""Several km of FE line with zones (examples/long_line.toml, docs/following.md): runs it on the following
track and draws, against the line coordinate, the car-body acceleration of each vehicle and the load of each
vehicle's leading wheel, the soft spot and the culvert shaded, and the rail deflection at a probe in each
zone; prints the indices over the window. Every segment that holds part of a zone is reduced once and cached
(the first run takes minutes for those reductions). Writes long_line.png into --out (default: ./example_output),
or into docs/ with --docs. Usage: python examples/long_line.py [--out DIR | --docs]
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from figures import target  # noqa: E402
from runtime import results, scenario  # noqa: E402
from runtime.simulation import segments, simulate  # noqa: E402

HERE = Path(__file__).parent


def main():
    out = target("long_line.png", __doc__)
    sc = scenario.load(HERE / "long_line.toml")
    plan = segments(sc)
    print(f"{sc.following.length:g} m segments, {len(plan)} of them, {len({id(s.track) for s in plan})} track models "
          f"(one without a zone, the others each holding part of one)")
    ds = simulate(sc, progress=True)
    summary = results.summary(ds)
    print(results.format_summary(summary))
    zones = sc.following.zones
    fig, axes = plt.subplots(3, 1, figsize=(10, 8.5), layout="constrained", sharex=True)
    x = ds.wheel_position.values
    owner = [int(str(w).split(":")[0]) for w in ds.wheel.values]
    for k, vehicle in enumerate(ds.vehicle.values):
        lead = owner.index(k)
        axes[0].plot(x[:, lead], ds.carbody_acceleration.values[:, k], lw=0.5, label=str(vehicle))
        axes[1].plot(x[:, lead], ds.wheel_load.values[:, lead] / 1e3, lw=0.5, label=f"{ds.wheel.values[lead]}")
    for j, probe in enumerate(ds.probe.values):
        axes[2].plot(x[:, 0], ds.rail_deflection.values[:, j] * 1e3, lw=0.7, label=f"probe at {probe:g} m")
    for ax in axes:
        for z in zones:
            label = f"{z.layer}: E = {z.youngs_modulus:.3g} Pa, {z.start:g}-{z.end:g} m"
            ax.axvspan(z.start, z.end, color="C3" if z.youngs_modulus < 1e9 else "C2", alpha=0.25, lw=0, label=label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    after = sc.window.after
    axes[0].set_title(f"{', '.join(str(v) for v in ds.vehicle.values)} at {sc.speed * 3.6:.0f} km/h on the following FE "
                      f"line, {sc.irregularity.label}; the indices count from t = {after:.3g} s", fontsize=9)
    axes[0].set_ylabel("car-body acceleration (m/s$^2$)")
    axes[1].set_ylabel("leading wheel's load (kN)")
    axes[2].set_ylabel("rail deflection (mm)")
    axes[2].set_xlabel("line coordinate of the leading wheel (m)")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
