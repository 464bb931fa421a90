"""Presenting a sensitivity result (runtime/studies/sensitivities.py): the entries of each output, the terminal
table with the gradient's units, and the tornado chart of the elasticities."""

from __future__ import annotations

from modelgen.atomic import atomic_path
from runtime.studies.sensitivities import OUTPUTS, UNITS


def labels(sc) -> dict[str, list[str]]:
    """The entries of each output, as in runtime.simulate's Dataset: car body "k:body", wheel "k:wheel", probe "x m"."""
    by = {"carbody": list(sc.train.carbodies),
          "wheel": [f"{k}:{w}" for k, m in enumerate(sc.modules) for w in m.WHEELS],
          "probe": [f"{x:g} m" for x in sc.probes]}
    return {name: by[kind] for name, kind in OUTPUTS.items()}


TRACK_UNITS = {"length": "m", "bending_stiffness": "N m^2", "mass_per_length": "kg/m", "foundation_stiffness": "N/m^2",
               "damping_ratio": "1", "rayleigh[0]": "1/s", "rayleigh[1]": "s", "width": "m", "mass": "kg",
               "stiffness": "N/m", "damping": "N s/m", "youngs_modulus": "Pa", "poisson_ratio": "1",
               "density": "kg/m^3", "hertz_constant": "m/N^(2/3)", "wheel_radius": "m"}


def parameter_unit(sc, name: str) -> str:
    """The unit of a sensitivity parameter: km/h, a vehicle parameter's from its module, a track key's."""
    head, _, rest = name.partition(".")
    if name == "train.speed_kmh":
        return "km/h"
    if head in ("track", "contact"):
        return TRACK_UNITS.get(rest.rsplit(".", 1)[-1], "1")
    names = [m.NAME for m in sc.modules]
    return sc.modules[names.index(head)].UNITS.get(rest, "1") if head in names else "1"


def gradient_unit(output: str, parameter: str) -> str:
    """The unit of d(output)/d(parameter); "1" for a dimensionless one."""
    top = UNITS[output]
    if parameter == "1":
        return top
    return f"{top}/({parameter})" if " " in parameter or "/" in parameter or "^" in parameter else f"{top}/{parameter}"


def format_table(result: dict, sc, finite_difference=()) -> str:
    """One row per output entry and parameter: value, gradient (with its unit, output per parameter) and
    elasticity d ln(output) / d ln(parameter)."""
    names = labels(sc)
    rows = [("output", "entry", "value", "parameter", "gradient", "elasticity")]
    elasticity = lambda e: "undefined" if e is None else f"{e:+.5f}"  # noqa: E731
    number = lambda v, unit: "undefined" if v is None else f"{v:.6g}" + ("" if unit == "1" else f" {unit}")  # noqa: E731
    for output, values in result["value"].items():
        for i, value in enumerate(values):
            for k, (param, grad) in enumerate(result["gradient"][output].items()):
                label = param + (" (central FD)" if param in finite_difference else "")
                unit = gradient_unit(output, parameter_unit(sc, param))
                rows.append((output if i == k == 0 else "", names[output][i] if k == 0 else "",
                             number(value, UNITS[output]) if k == 0 else "", label,
                             number(grad[i], unit), elasticity(result["elasticity"][output][param][i])))
    widths = [max(len(r[j]) for r in rows) for j in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def plot_tornado(result: dict, path, sc) -> None:
    """A tornado chart of the elasticities, one panel per output, parameters with the largest on top:
    a bar over the spread of the parameter's elasticities across the output's entries (from the least
    to the greatest, not from zero), and a dot per entry coloured by its vehicle (probes in grey).
    Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = labels(sc)
    outputs = list(result["elasticity"])
    params = list(result["elasticity"][outputs[0]])
    vehicles = [f"{k}:{m.NAME}" for k, m in enumerate(sc.modules)]
    colours = {v: plt.get_cmap("tab10")(k % 10) for k, v in enumerate(vehicles)}
    fig, axes = plt.subplots(len(outputs), 1, figsize=(9, 1.4 + (0.45 * len(params) + 1.0) * len(outputs)),
                             squeeze=False, layout="constrained")
    for ax, output in zip(axes[:, 0], outputs):
        entries = names[output]
        owner = [next((v for v in vehicles if e.split(":", 1)[0] == v.split(":", 1)[0]), None) if ":" in e else None
                 for e in entries]
        values = {p: result["elasticity"][output][p] for p in params}
        order = sorted(params, key=lambda p: max((abs(e) for e in values[p] if e is not None), default=0.0))
        known_all = [0.0] + [e for p in params for e in values[p] if e is not None]
        low, high = min(known_all), max(known_all)
        pad = 0.08 * (high - low or 1.0)
        for y, p in enumerate(order):
            known = [e for e in values[p] if e is not None]
            if known:
                ax.barh(y, max(known) - min(known) or 1e-12, left=min(known), height=0.6, color="0.8", zorder=1)
            for e, o in zip(values[p], owner):
                if e is not None:
                    ax.plot(e, y, "o", ms=4, zorder=2, color=colours.get(o, "0.3"))
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlim(low - pad, high + pad)  # bars are sticky: margins() would clip the outermost dots
        ax.set_yticks(range(len(order)), order, fontsize=8)
        kind = OUTPUTS[output]
        ax.set_title(f"{output}: {len(entries)} {kind}{'s' if len(entries) > 1 else ''}; bar: the spread over them, "
                     "dot: each", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        shown = [v for v in vehicles if v in owner]
        handles = [plt.Line2D([], [], marker="o", ls="", color=colours[v], label=v) for v in shown]
        if None in owner:
            handles.append(plt.Line2D([], [], marker="o", ls="", color="0.3", label="probes"))
        ax.legend(handles=handles, fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("elasticity d ln(output) / d ln(parameter)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
