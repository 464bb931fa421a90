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
from runtime import scenario  # noqa: E402
from runtime.outputs import results  # noqa: E402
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
    x = ds.wheel_position.values
    owner = [int(str(w).split(":")[0]) for w in ds.wheel.values]
    leads = [owner.index(int(k)) for k in ds.carbody_vehicle.values]  # the leading wheel of each car body's vehicle
    fig = plt.figure(figsize=(11, 9), layout="constrained")
    grid = fig.add_gridspec(3, len(zones))
    line = fig.add_subplot(grid[0, :])
    for k, body in enumerate(ds.carbody.values):
        line.plot(x[:, leads[k]], ds.carbody_acceleration.values[:, k], lw=0.4, label=str(body))
    line.set(xlabel="line coordinate of the vehicle's leading wheel (m)", ylabel="car-body acceleration (m/s$^2$)")
    line.set_title(f"{sc.speed * 3.6:.0f} km/h on the following FE line over {sc.irregularity.label}; the indices "
                   f"count from t = {sc.window.after:.3g} s", fontsize=9)
    for j, z in enumerate(zones):
        colour = "C3" if z.youngs_modulus < 1e9 else "C2"
        what = f"{z.layer}, E = {z.youngs_modulus:.3g} Pa, {z.start:g}-{z.end:g} m"
        line.axvspan(z.start - 10, z.end + 10, color=colour, alpha=0.3, lw=0, label=f"{what} (band widened)")
        near = slice(z.start - 40, z.end + 40)
        load, rail = fig.add_subplot(grid[1, j]), fig.add_subplot(grid[2, j])
        for k, w in enumerate(leads):
            keep = (x[:, w] > near.start) & (x[:, w] < near.stop)
            load.plot(x[keep, w], ds.wheel_load.values[keep, w] / 1e3, lw=0.7, label=str(ds.wheel.values[w]))
        keep = (x[:, 0] > near.start) & (x[:, 0] < near.stop)
        rail.plot(x[keep, 0], ds.rail_deflection.values[keep, j] * 1e3, lw=0.8, color="k",
                  label=f"probe at {ds.probe.values[j]:g} m")
        for ax in (load, rail):
            ax.axvspan(z.start, z.end, color=colour, alpha=0.3, lw=0)
            ax.set_xlim(near.start, near.stop)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
        load.set_title(what, fontsize=9)
        load.set_ylabel("leading wheel's load (kN)")
        rail.set_ylabel("rail deflection (mm)")
        rail.set_xlabel("line coordinate of the wheel (m)")
    line.grid(alpha=0.3)
    line.legend(fontsize=7, loc="upper left", ncol=2)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
