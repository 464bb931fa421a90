"""What ``vtsgen modes`` prints and draws of an FE section: the mesh, each mode's frequency and
damping, the static deflection under a test load (full FE, modes alone, modes plus the static
correction) and PNG plots of the first modes with the zones marked."""

from __future__ import annotations

import numpy as np

from modelgen.atomic import atomic_path

TEST_LOAD = 1.0e5  # N on the track model, which is both rails: half of it per rail


def describe(track) -> str:
    """The mesh, each mode's frequency and damping, and at the quarter points and the zones' centres the static
    rail deflection under TEST_LOAD: the full FE solution, the share the modes carry, and the modes with
    the static correction (equal to the full solution but for rounding)."""
    g = track.grid
    cached = track.cache_file.exists()
    omega, xi = track.omega, track.damping_ratio
    depth = g.depth[-1]
    lines = [f"FE track {track.length:g} m x {depth:g} m, {len(g.x) - 1} x {len(g.depth) - 1} elements, "
             f"{g.free_dofs} free DOFs, {len(g.sleeper_x)} sleepers, ends {track.ends}",
             f"{len(omega)} modes " + ("read from the cache" if cached else "solved and cached") + f": {track.cache_file}",
             "   mode   f (Hz)   damping ratio (pads)"]
    lines += [f"  {n:5d} {w / (2 * np.pi):8.3f}   {z:.4f} ({p:.4f})"
              for n, (w, z, p) in enumerate(zip(omega, xi, track.pad_damping_ratio), start=1)]
    kn = TEST_LOAD / 1e3
    lines.append(f"static rail deflection under {kn:g} kN on the track model (both rails: {kn / 2:g} kN per rail):")
    lines.append("      x (m)   full FE (mm)   modes alone (mm, share)   modes + static correction (mm)")
    quarters = list(np.array([0.25, 0.5, 0.75]) * track.length)
    for x in quarters + [0.5 * (z.start + z.end) for z in track.zones]:
        direct = float(track.static_rail_deflection([x], [TEST_LOAD], [x])[0])
        modal = TEST_LOAD * float(np.sum((track.shapes([x])[0][:, 0] / omega) ** 2))
        corrected = modal + TEST_LOAD * float(track.residual([x], [x])[0, 0])
        where = "" if x in quarters else "  (a zone's centre)"
        lines.append(f"  {x:9.2f}   {direct * 1e3:12.4f}   {modal * 1e3:10.4f} ({100 * modal / direct:5.1f} %)"
                     f"        {corrected * 1e3:12.4f}{where}")
    lines.append("The simulation uses the modes with the static correction ([track] static_correction, default true).")
    return "\n".join(lines)


def plot_modes(track, path, count: int = 6) -> None:
    """PNG of the first ``count`` modes: the rail deflections, then each mode's vertical displacement
    in the section (mass-normalised, 1/sqrt(kg)), the zones outlined. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g, mesh = track.grid, track.mesh
    count = min(count, len(track.omega))
    fig, axes = plt.subplots(count + 1, 1, figsize=(10, 1.2 + 1.9 * (count + 1)), layout="constrained")
    xs = np.linspace(0, track.length, 20 * len(g.rail_x))
    phi = track.shapes(xs)[0]
    for n in range(count):
        axes[0].plot(xs, phi[n], label=f"mode {n + 1}: {track.omega[n] / (2 * np.pi):.2f} Hz")
    axes[0].set(xlabel="x (m)", ylabel="rail deflection (1/sqrt(kg))", title="mode shapes at the rail (downward +)")
    low, high = axes[0].get_ylim()
    axes[0].set(xlim=(0, track.length), ylim=(low, high + 0.6 * (high - low)))  # the sections' x; room for the legend
    axes[0].legend(fontsize="small", ncol=3, loc="upper right", framealpha=0.7)
    tops = np.concatenate([[0.0], np.cumsum([layer.thickness for layer in track.layers])])
    for z in track.zones:
        axes[0].axvspan(z.start, z.end, color="0.9", zorder=0)
    for n, ax in enumerate(axes[1:]):
        u = track.eigen[1][n, mesh.ud].T  # (depth, x)
        lim = np.abs(u).max()
        image = ax.pcolormesh(g.x, g.depth, u, shading="gouraud", cmap="RdBu_r", vmin=-lim, vmax=lim)
        ax.set(xlabel="x (m)", ylabel="depth (m)", title=f"mode {n + 1}: {track.omega[n] / (2 * np.pi):.2f} Hz, "
               "vertical displacement (downward +); zones outlined")
        for z in track.zones:
            k = [layer.name for layer in track.layers].index(z.layer)
            ax.add_patch(matplotlib.patches.Rectangle((z.start, tops[k]), z.end - z.start, tops[k + 1] - tops[k],
                                                      fill=False, ls="--", lw=0.8, color="k"))
        ax.invert_yaxis()
        fig.colorbar(image, ax=ax, label="1/sqrt(kg)", fraction=0.03, pad=0.01)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
