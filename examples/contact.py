"""Compatibility against Hertz contact over a dipped weld (docs/contact.md).

examples/dipped_weld.toml run twice: with the paper's displacement compatibility, which holds the leading
wheelset to the rail in tension through the dip, and with the Hertz spring, with which it leaves the rail and
lands on the dip's far side. Top: the leading wheelset's load along the track; bottom: its contact compression
(Hertz), below zero in flight. Writes contact.png into ./example_output (--out DIR), or into docs/ with
--docs, and prints the peak loads and the time off the rail. Usage: python examples/contact.py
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


def main():
    sc = scenario.load(HERE / "dipped_weld.toml")
    dip = sc.irregularity
    runs = {"compatibility (the paper)": simulate(sc.replaced({"contact.model": "compatibility"})),
            "Hertz": simulate(sc)}
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), layout="constrained", sharex=True)
    for name, ds in runs.items():
        x = ds.wheel_start_position.values[0] + sc.speed * ds.time.values
        load = ds.wheel_load.values[:, 0]
        summary = results.summary(ds)
        wheel = str(ds.wheel.values[0])
        lost = "off the rail" if summary["contact"] == "hertz" else "in tension (P < 0: compatibility cannot lose contact)"
        print(f"{name}: leading wheelset, load {load.min() / 1e3:.0f} to {load.max() / 1e3:.0f} kN, "
              f"{lost} for {summary['contact_loss'][wheel] * 1e3:.1f} ms")
        axes[0].plot(x, load / 1e3, lw=0.9, label=name)
        if "contact_compression" in ds:
            axes[1].plot(x, ds.contact_compression.values[:, 0] * 1e6, lw=0.9, color="C1")
    for ax in axes:
        ax.axvspan(dip.position - dip.length / 2, dip.position + dip.length / 2, color="0.9", zorder=0)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("leading wheelset load (kN)")
    axes[0].set_title(f"double-deck coach at {sc.speed * 3.6:.0f} km/h over a {dip.depth * 1e3:g} mm, "
                      f"{dip.length:g} m cosine dip (shaded)", fontsize=10)
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("Hertz contact compression (um)")
    axes[1].set_xlabel("position of the leading wheelset (m)")
    axes[1].set_xlim(dip.position - 4, dip.position + 6)
    fig.savefig(target("contact.png", __doc__), dpi=110)


if __name__ == "__main__":
    main()
