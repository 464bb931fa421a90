"""Results on disk: NetCDF and JSON written atomically (temporary file, then rename), the summary
of peaks, and PNG time histories."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from modelgen.atomic import atomic_path


def write_netcdf(ds: xr.Dataset, path: str | Path) -> None:
    with atomic_path(path) as tmp:
        to_netcdf(ds, tmp)


def to_netcdf(ds: xr.Dataset, path, **options) -> None:
    """``ds.to_netcdf(path, engine="h5netcdf", **options)``. At every write xarray asks Dask for its scheduler,
    and that imports dask.distributed (a second or so, and jinja2) into a process that runs no cluster; where
    it is not loaded already (a sweep's worker has it), the write sees it as absent, as Dask and xarray allow."""
    if "distributed" in sys.modules:
        ds.to_netcdf(path, engine="h5netcdf", **options)
        return
    blocked = ("distributed", "dask.distributed")
    sys.modules.update(dict.fromkeys(blocked))  # None: "import distributed" raises ImportError during the write
    try:
        ds.to_netcdf(path, engine="h5netcdf", **options)
    finally:
        for name in blocked:
            del sys.modules[name]


def write_json(data, path: str | Path) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


BLOCK_ROWS = 1 << 16  # time samples read at once by summary (a file opened lazily stays on disk)


class Peaks:
    """The extremes of a run, block by block of its samples: per vehicle, wheel, probe, subgrade point and
    sleeper over the window (runtime/outputs/window.py), and per wheel the samples in tension (compatibility) or off the
    rail (Hertz contact), inside the window and outside it, with the first of each. runtime.simulate runs one
    over every step (``every_step``, whatever [output] every keeps); summary() reads it, or runs one over the
    records of a Dataset that has none."""

    SIGNALS = ("carbody_acceleration", "carbody_pitch_acceleration", "wheel_load", "wheel_unloading_rate",
               "rail_deflection", "in_window_wheel", "in_window_carbody", "in_window_probe", "wheel_start_position")

    def __init__(self, first, points, speed: float):
        """``first``: a block of the signals (name -> array, as in the results), ``points``: the car-body points'
        offsets (m), ``speed`` (m/s)."""
        self.points = list(points)
        self.hertz = "contact_compression" in first
        nv, nw = first["carbody_acceleration"].shape[1], first["wheel_load"].shape[1]
        self.peak = {"acc": np.full(nv, -np.inf), "point": np.full((nv, len(self.points)), -np.inf),
                     "unloading": np.full(nw, -np.inf), "rail": np.full(first["rail_deflection"].shape[1], -np.inf)}
        if "subgrade_deflection" in first:
            self.peak["subgrade_d"], self.peak["subgrade_s"] = (
                np.full(first["subgrade_deflection"].shape[1], -np.inf) for _ in range(2))
        if "sleeper_displacement" in first:
            self.peak["sleeper"], self.peak["ballast"], self.peak["force"] = (
                np.full(first["sleeper_displacement"].shape[1], -np.inf) for _ in range(3))
        self.lost = {"inside": np.zeros(nw, dtype=np.int64), "outside": np.zeros(nw, dtype=np.int64)}
        self.onset = {}  # wheel index: (time, position, inside the window)
        self.x0, self.speed = np.asarray(first["wheel_start_position"]), float(speed)

    def update(self, b, time: np.ndarray) -> None:
        """Take in a block of the signals (name -> array) at ``time`` (s)."""
        from runtime.outputs import indices

        def masked_max(values, mask):
            return np.where(mask, values, -np.inf).max(axis=0) if len(values) else -np.inf

        peak = self.peak
        in_vehicle, in_wheel = b["in_window_carbody"] == 1, b["in_window_wheel"] == 1
        in_probe = b["in_window_probe"][:, None] == 1
        acc, pitch = b["carbody_acceleration"], b["carbody_pitch_acceleration"]
        peak["acc"] = np.maximum(peak["acc"], masked_max(np.abs(acc), in_vehicle))
        for j, offset in enumerate(self.points):
            a_p = np.abs(indices.carbody_point_acceleration(acc, pitch, offset))
            peak["point"][:, j] = np.maximum(peak["point"][:, j], masked_max(a_p, in_vehicle))
        peak["unloading"] = np.maximum(peak["unloading"], masked_max(b["wheel_unloading_rate"], in_wheel))
        peak["rail"] = np.maximum(peak["rail"], masked_max(b["rail_deflection"], in_probe))
        for key, name, signed in (("sleeper", "sleeper_displacement", True), ("ballast", "ballast_acceleration", False),
                                  ("force", "subgrade_force", True), ("subgrade_d", "subgrade_deflection", True),
                                  ("subgrade_s", "subgrade_stress", True)):
            if key in peak:
                values = b[name] if signed else np.abs(b[name])
                peak[key] = np.maximum(peak[key], masked_max(values, in_probe))
        lost = (b["contact_compression"] <= 0) if self.hertz else (b["wheel_load"] < 0)
        self.lost["inside"] += (lost & in_wheel).sum(axis=0)
        self.lost["outside"] += (lost & ~in_wheel).sum(axis=0)
        for w in np.flatnonzero(lost.any(axis=0)):
            if w not in self.onset:
                i = int(np.argmax(lost[:, w]))
                t = float(time[i])
                self.onset[int(w)] = (t, float(self.x0[w] + self.speed * t), bool(in_wheel[i, w]))

    def state(self) -> dict:
        """As JSON: runtime.simulate stores it in the results' attribute ``every_step``."""
        return {"peak": {k: np.where(np.isfinite(v), v, None).tolist() for k, v in self.peak.items()},
                "lost": {k: v.tolist() for k, v in self.lost.items()}, "onset": {str(k): v for k, v in self.onset.items()}}

    @staticmethod
    def read(state: dict) -> tuple[dict, dict, dict]:
        peak = {k: np.array([np.nan if x is None else x for x in np.ravel(v)]).reshape(np.shape(v)) if np.size(v)
                else np.array(v, dtype=float) for k, v in state["peak"].items()}
        return ({k: np.where(np.isnan(v), -np.inf, v) for k, v in peak.items()},
                {k: np.array(v) for k, v in state["lost"].items()}, {int(k): tuple(v) for k, v in state["onset"].items()})


def summary(ds: xr.Dataset) -> dict:
    """The indices of a run over its window (runtime/outputs/window.py): peaks per vehicle, wheel, probe and
    subgrade point, the ride indices per vehicle, the time each wheel spends in tension with the
    compatibility contact, or off the rail with Hertz contact (``contact_loss``, s, inside the window;
    ``contact_loss_outside_window`` beyond it), and every index against the limits quoted in docs/validation.md
    (``assessment``: one row per item and limit). The peaks and the contact come from every step of the run
    (the results' ``every_step``) where the run kept it, else from the records; the ride indices from the
    records, read in blocks of time, so a long run on disk is never loaded whole. An item with no sample in the
    window has None."""
    from runtime.outputs import indices

    time = ds.time.values
    sample = float(time[1] - time[0]) if time.size > 1 else float(ds.attrs["every"] * ds.attrs["dt"])
    step = float(ds.attrs["dt"])
    points = json.loads(ds.attrs["carbody_points"])
    vehicles, wheels = [str(v) for v in ds.vehicle.values], [str(w) for w in ds.wheel.values]
    carbodies = [str(b) for b in ds.carbody.values]
    probes = [str(p) for p in ds.probe.values]
    subgrade = "subgrade_deflection" in ds
    sleepers = "sleeper_displacement" in ds
    hertz = "contact_compression" in ds
    if "every_step" in ds.attrs:
        peak, lost, onset = Peaks.read(json.loads(ds.attrs["every_step"]))
        per_sample = step  # s a counted sample stands for
    else:
        names = [n for n in (*Peaks.SIGNALS, "contact_compression", "sleeper_displacement", "ballast_acceleration",
                             "subgrade_force", "subgrade_deflection", "subgrade_stress") if n in ds]
        peaks = None
        for start in range(0, time.size, BLOCK_ROWS):
            b = ds[names].isel(time=slice(start, start + BLOCK_ROWS))
            block = {n: b[n].values for n in names}
            peaks = peaks or Peaks(block, points, float(ds.attrs["speed"]))
            peaks.update(block, b.time.values)
        peak, lost, onset = peaks.peak, peaks.lost, peaks.onset
        per_sample = sample
    tension, outside = lost["inside"], lost["outside"]
    onset = {wheels[w]: {"time": t, "position": x, "inside_window": inside} for w, (t, x, inside) in sorted(onset.items())}

    def listed(names, values):
        return {n: (float(v) if np.isfinite(v) else None) for n, v in zip(names, values)}

    record = float(ds.attrs["sperling_window"])
    window_label = str(ds.attrs["window"])
    ride, counted, warnings, reasons = {}, {}, [], {}
    for k, body in enumerate(carbodies):
        mask = ds.in_window_carbody.values[:, k] == 1
        a = ds.carbody_acceleration.values[mask, k]
        seconds = a.size * sample
        ride[body] = {"sperling_w": None, "wk_rms": None, "sperling_records": 0}
        if a.size < 2:
            vehicle = vehicles[int(ds.carbody_vehicle.values[k])]
            reasons[body] = (f"{vehicle} never has all its wheels inside the window {window_label}: give [output] "
                             "window, a longer [solver] duration or (on a section) a longer section")
            continue
        if 1.0 / sample < indices.RIDE_SAMPLING * (1 - 1e-9):
            why = (f"the records sample at {1 / sample:.3g} Hz, too coarse for the ride indices (Wk reaches "
                   f"{indices.WK['f2']:g} Hz; records of at least {indices.RIDE_SAMPLING:g} Hz): not counted (give "
                   f"[output] every <= {max(1, int(1 / (indices.RIDE_SAMPLING * step) + 1e-9))})")
            reasons[f"{body} sperling_w"] = reasons[f"{body} wk_rms"] = f"{body}: {why}"
            warnings.append(f"the ride indices of {body} not counted: {why}")
            continue
        ride[body]["wk_rms"] = indices.wk_rms(a, 1.0 / sample)  # over the whole window
        records = int(seconds // record + 1e-9)
        if records == 0:
            reasons[f"{body} sperling_w"] = (
                f"{body} is in the window for {seconds:.4g} s, shorter than one Sperling record of {record:g} s: "
                "not counted (give a longer [solver] duration; on a following track the window is the whole run)")
            warnings.append(f"Sperling W of {body} not counted: its {seconds:.4g} s in the window are shorter than "
                            f"one {record:g} s record")
            continue
        ride[body].update(sperling_w=indices.sperling(a, 1.0 / sample, window=record).value, sperling_records=records)
        counted[body] = records
    out = {
        "window": {"start": float(ds.attrs["window_start"]), "end": float(ds.attrs["window_end"]),
                   "label": str(ds.attrs["window"])},
        "vehicles": vehicles,
        "peak_carbody_acceleration": listed(carbodies, peak["acc"]),
        "peak_wheel_unloading_rate": listed(wheels, peak["unloading"]),
        "peak_rail_deflection": listed(probes, peak["rail"]),
        "peak_carbody_point_acceleration": {f"{v} at {p:g} m": (float(x) if np.isfinite(x) else None)
                                            for v, row in zip(carbodies, peak["point"]) for p, x in zip(points, row)},
        "ride": ride,
        "contact": "hertz" if hertz else "compatibility",
        "initial": str(ds.attrs["initial"]),
        "vehicle_modules": json.loads(ds.attrs.get("vehicle_modules", "{}")),  # SHA-256 of the code that ran
        "contact_loss": {w: float(n * per_sample) for w, n in zip(wheels, tension)},
        "contact_loss_outside_window": {w: float(n * per_sample) for w, n in zip(wheels, outside)},
        "contact_loss_onset": onset,
        "sperling": {"record_s": record, "records": min(counted.values(), default=0), "resolution_hz": 1.0 / record,
                     "band_hz": [0.5, 40.0], "value": "the largest W over the records"},
        "warnings": warnings,
        "not_counted": reasons,
    }
    if sleepers:
        names = [f"sleeper nearest {x:g} m" for x in ds.sleeper_probe.values]
        out["peak_sleeper_displacement"] = listed(names, peak["sleeper"])
        out["peak_ballast_acceleration"] = listed(names, peak["ballast"])
        out["peak_subgrade_force"] = listed(names, peak["force"])
    if subgrade:
        out["peak_subgrade_deflection"] = listed(ds.point.values, peak["subgrade_d"])
        out["peak_subgrade_stress"] = listed(ds.point.values, peak["subgrade_s"])
    out["assessment"] = _assessment(out, carbodies, points)
    return out


def _assessment(out: dict, carbodies: list[str], points: list[float]) -> list[dict]:
    """Every index against its limits, one row per limit (runtime.outputs.indices.assess). With the compatibility
    contact, rows of a wheel in tension, and of its vehicle, are ``"invalid"``: the model does not hold
    there (with Hertz contact a wheel that leaves the rail is part of the model)."""
    from runtime.outputs import indices

    lost = {w for w in out["contact_loss"] if out["contact"] == "compatibility"
            and out["contact_loss"][w] + out["contact_loss_outside_window"][w] > 0}  # the window is for indices only
    invalid = lost | {b for b in carbodies if any(w.split(":", 1)[0] == b.split(":", 1)[0] for w in lost)}
    items = []
    for body in carbodies:
        ride = out["ride"][body]
        items.append((body, body, {"sperling_w": ride["sperling_w"], "wk_rms": ride["wk_rms"],
                                   "carbody_acceleration_peak": out["peak_carbody_acceleration"][body]}))
        items += [(f"{body} at {p:g} m", body,
                   {"carbody_acceleration_peak": out["peak_carbody_point_acceleration"][f"{body} at {p:g} m"]})
                  for p in points]
    items += [(w, w, {"wheel_unloading_rate_peak": v}) for w, v in out["peak_wheel_unloading_rate"].items()]
    items += [(f"probe {p} m", None, {"rail_deflection_peak": v}) for p, v in out["peak_rail_deflection"].items()]
    items += [(f"subgrade {p}", None, {"subgrade_deflection_peak": v, "subgrade_stress_peak": out["peak_subgrade_stress"][p]})
              for p, v in out.get("peak_subgrade_deflection", {}).items()]
    items += [(s, None, {"sleeper_displacement_peak": v, "ballast_acceleration_peak": out["peak_ballast_acceleration"][s],
                         "subgrade_force_peak": out["peak_subgrade_force"][s]})
              for s, v in out.get("peak_sleeper_displacement", {}).items()]
    rows = []
    for item, owner, values in items:
        for row in indices.assess({k: v for k, v in values.items() if v is not None}):
            status = "no limit" if row["pass"] is None else ("pass" if row["pass"] else "fail")
            if owner in invalid:
                row["pass"], status = None, "invalid"
            rows.append({"item": item, **row, "status": status})
        rows += [{"item": item, "index": k, "value": None, "unit": indices.INDICES[k][0], "limit": None, "level": None,
                  "source": None, "pass": None, "graded": False, "grade": None,
                  "status": "invalid" if owner in invalid else "not counted", "reason": _reason(out, item, k)}
                 for k, v in values.items() if v is None]
    return rows


def _reason(out: dict, item: str, index: str) -> str:
    """Why an item's index was not counted, and the fix."""
    given = out["not_counted"]
    owner = item.split(" at ", 1)[0]
    return given.get(f"{item} {index}") or given.get(item) or given.get(owner) or (
        f"{item} has no sample inside the window {out['window']['label']}: give [output] window, a longer [solver] "
        "duration or (on a section) a longer section")


def format_summary(data: dict) -> str:
    """The assessment as a terminal table: item, index, value, limit, source, verdict; then the window,
    the Sperling records and a warning per wheel that lost contact."""
    head = ("item", "index", "value", "limit", "level / source", "")
    lines, previous, uncounted = [head], None, {}
    for r in data["assessment"]:
        if r["status"] == "not counted":  # one line per vehicle and reason below; every row is in --json
            owner = r["item"].split(":", 1)[0]
            key = data["vehicles"][int(owner)] if owner.isdigit() else "probes and points"
            uncounted.setdefault(key, []).append(r)
            continue
        scale, unit = {"m": (1e3, "mm"), "Pa": (1e-3, "kPa"), "N": (1e-3, "kN")}.get(r["unit"], (1.0, r["unit"]))
        limit = "-" if r["limit"] is None else f"{r['limit'] * scale:.3g}"
        verdict = {"pass": "pass", "fail": "FAIL", "invalid": "INVALID", "not counted": "not counted"}.get(r["status"], "")
        source = "" if r["source"] is None else r["level"] if r["graded"] else f"{r['level']}, {r['source']}"
        value = "-" if r["value"] is None else f"{r['value'] * scale:.4g}" + ("" if unit == "1" else f" {unit}")
        first = (r["item"], r["index"]) != previous  # item, index and value once per group of limits
        previous = (r["item"], r["index"])
        lines.append(((r["item"], r["index"], value) if first else ("", "", "")) + (limit, source, verdict))
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    text = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in lines]
    for key, rows in uncounted.items():  # the first row's reason is its vehicle's when the vehicle is never inside
        what = ", ".join(dict.fromkeys(r["index"] for r in rows))
        text.append(f"not counted, {key}: {what} ({len(rows)} row{'s' if len(rows) > 1 else ''}, all in --json): "
                    f"{rows[0]['reason']}")
    text.append(f"Indices over the window {data['window']['label']}: a wheel counts while inside it, a car body "
                "while all wheels of its vehicle are, a probe while any wheel is (docs/artefacts.md).")
    sp = data["sperling"]
    text.append(f"Sperling W over {sp['record_s']:g} s records ({sp['resolution_hz']:.3g} Hz resolution, "
                f"{sp['band_hz'][0]:g}-{sp['band_hz'][1]:g} Hz), {sp['value']}; at least {sp['records']} whole "
                "records of each car body counted.")
    if data.get("vehicle_modules"):
        text.append("Vehicle modules run (SHA-256 of their bytes): " + ", ".join(
            f"{name} {digest[:16]}" for name, digest in data["vehicle_modules"].items()) + ".")
    text += [f"WARNING: {w}" for w in data["warnings"]]
    if all(v is None for v in data["peak_wheel_unloading_rate"].values()):
        text.append("NOTE: nothing counted: no wheel is inside the window during the run; give [output] window, a "
                    "longer [solver] duration or a longer section")
    elif all(v is None for v in data["peak_carbody_acceleration"].values()):
        text.append("NOTE: no vehicle has all of its wheels inside the window at once; give [output] window, a "
                    "longer [solver] duration or a longer section")
    for wheel, first in data["contact_loss_onset"].items():
        inside, outside = data["contact_loss"][wheel], data["contact_loss_outside_window"][wheel]
        where = (f"first at t = {first['time']:.4g} s, x = {first['position']:.2f} m, "
                 f"{'inside' if first['inside_window'] else 'outside'} the window")
        seconds = f"{inside:.4g} s inside the window and {outside:.4g} s outside it"
        if first["time"] == 0.0 and data.get("initial") == "rest":
            where += ' (the rest start holds the wheels at z = 0, off the irregularity: [solver] initial = "static" '\
                     "starts them on the rail)"
        if data.get("contact") == "hertz":
            text.append(f"NOTE: wheel {wheel} leaves the rail (Hertz contact lost) for {seconds}, {where}")
        else:
            text.append(f"WARNING: wheel {wheel} is in tension (P < 0) for {seconds}, {where}: the compatibility model "
                        "(no loss of contact) does not hold there; its rows and its vehicle's are INVALID "
                        '(use [contact] model = "hertz")')
    return "\n".join(text)


DRAWN_POINTS = 20_000  # samples drawn per line at most: a longer series is drawn at every k-th sample


def ordinal(n: int) -> str:
    """1st, 2nd, 3rd, 4th, ..., 11th, 12th, 13th, 21st."""
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def plot(ds: xr.Dataset, directory: str | Path, peaks: dict | None = None) -> list[Path]:
    """PNG files in ``directory``, returned: the figures of :func:`figures` (``peaks``: the run's summary, when
    it is at hand) and the PSD of the car-body accelerations over the indices' band (from every sample of the
    window)."""
    import matplotlib.pyplot as plt

    from runtime.outputs import indices

    directory = Path(directory)
    written = []
    for name, fig in figures(ds, peaks):
        path = directory / f"{name}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        written.append(path)
    fs = 1.0 / float(ds.time.values[1] - ds.time.values[0])
    signals = {}
    for k, body in enumerate(str(b) for b in ds.carbody.values):
        inside = ds.in_window_carbody.values[:, k] == 1
        if inside.sum() >= 16:
            signals[body] = ds.carbody_acceleration.values[inside, k]
    if signals:
        segment = min(5.0, min(len(a) for a in signals.values()) / fs)
        path = directory / "carbody_acceleration_psd.png"
        indices.plot_acceleration_psd(signals, fs, path, segment=segment)
        written.append(path)
    return written


def figures(ds: xr.Dataset, peaks: dict | None = None):
    """(name, matplotlib Figure) of a run, each signal against time with the window shaded: per vehicle a
    panel of its wheels' loads and unloading rates, every car body's acceleration (dotted: not counted), the
    rail deflections, the sleepers' signals (ballasted track), the subgrade's deflection and stress (FE track
    with subgrade_points) in time and their peaks (the summary's, ``peaks`` or made here) against position
    with the zones. A long run is drawn at every k-th sample. Legends sit inside their panel or below the axes, never beside them."""
    import tomllib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stride = max(1, ds.sizes["time"] // DRAWN_POINTS)
    thin = ds.isel(time=slice(None, None, stride))
    time = thin.time.values
    vehicles = [str(v) for v in ds.vehicle.values]
    owner = np.array([int(str(w).split(":", 1)[0]) for w in ds.wheel.values])
    note = "" if stride == 1 else f" (every {ordinal(stride)} sample drawn)"
    ends = "" if ds.attrs.get("extent") == "following" else "; the section's ends spike outside it"

    def focus(ax, values, inside):
        """y-limits on the values inside the window (outside it the ends of the section spike)."""
        v = values[inside]
        if v.size and np.ptp(v) > 0:
            pad = 0.5 * np.ptp(v)
            ax.set_ylim(v.min() - pad, v.max() + pad)

    def shade(ax, inside, label="window"):
        """Shade the time span where ``inside`` (a 0/1 series on the drawn samples) counts."""
        if inside.any():
            ax.axvspan(time[np.argmax(inside)], time[len(inside) - 1 - np.argmax(inside[::-1])], color="0.92", zorder=0,
                       label=label)

    def below(fig, ax, count):
        """One legend under the axes, as many columns as fit."""
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=min(count, 3), fontsize=7)

    per_vehicle = [("wheel_load", 1e-3, "wheel load P (kN)"),
                   ("wheel_unloading_rate", 1.0, "unloading rate (P_s - P) / P_s")]
    for name, scale, label in per_vehicle:
        fig, axes = plt.subplots(len(vehicles), 1, figsize=(9, 1.2 + 2.1 * len(vehicles)), sharex=True, squeeze=False,
                                 layout="constrained")
        for k, (ax, vehicle) in enumerate(zip(axes[:, 0], vehicles)):
            wheels = np.flatnonzero(owner == k)
            inside = thin.in_window_wheel.values[:, wheels] == 1
            shade(ax, inside.all(axis=1), "all its wheels in the window")
            values = thin[name].values[:, wheels] * scale
            for w, v in zip(wheels, values.T):
                ax.plot(time, v, lw=0.8, label=str(ds.wheel.values[w]).split(":", 1)[1])
            focus(ax, values, inside)
            low, high = ax.get_ylim()
            ax.set_ylim(low, high + 0.3 * (high - low))  # room for the legend above the traces
            scaled = f"y range: the window's{ends}" if inside.any() else "never in the window: y range over the run"
            ax.set_title(f"{vehicle} ({scaled})", fontsize=8, loc="left")
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, ncol=min(len(wheels), 4), loc="upper right", framealpha=0.7)
        axes[-1, 0].set_xlabel("time (s)" + note)
        yield name, fig
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    inside = thin.in_window_carbody.values == 1
    for k, body in enumerate(str(b) for b in ds.carbody.values):
        counted = ds.in_window_carbody.values[:, k].any()
        ax.plot(time, thin.carbody_acceleration.values[:, k], lw=0.8 if counted else 0.6, ls="-" if counted else ":",
                label=body if counted else f"{body} (not counted)")
    shade(ax, inside.any(axis=1), "a car body counted")
    ax.set(xlabel="time (s)" + note, ylabel="car-body acceleration (m/s$^2$, downward +)")
    ax.set_title("every car body (dotted: not counted, never in the window); y range over all drawn data" + ends,
                 fontsize=8, loc="left")
    ax.grid(alpha=0.3)
    below(fig, ax, ds.sizes["carbody"] + 1)
    yield "carbody_acceleration", fig
    if ds.sizes["probe"]:
        fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
        for j, x in enumerate(ds.probe.values):
            ax.plot(time, thin.rail_deflection.values[:, j] * 1e3, lw=0.8, label=f"probe at {x:g} m")
        shade(ax, thin.in_window_probe.values == 1, "a wheel in the window")
        focus(ax, thin.rail_deflection.values * 1e3, np.repeat(thin.in_window_probe.values[:, None] == 1,
                                                                ds.sizes["probe"], axis=1))
        ax.set(xlabel="time (s)" + note, ylabel="rail deflection (mm, downward +)")
        ax.grid(alpha=0.3)
        below(fig, ax, ds.sizes["probe"] + 1)
        yield "rail_deflection", fig
    if "sleeper_displacement" in ds:  # the ballasted track: per sleeper probe, its three signals
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, layout="constrained")
        for name, scale, label, ax in (("sleeper_displacement", 1e3, "sleeper displacement (mm)", axes[0]),
                                       ("ballast_acceleration", 1.0, "ballast acceleration (m/s$^2$)", axes[1]),
                                       ("subgrade_force", 1e-3, "force on the subgrade (kN)", axes[2])):
            for j, x in enumerate(ds.sleeper_probe.values):
                ax.plot(time, thin[name].values[:, j] * scale, lw=0.8, label=f"sleeper nearest {x:g} m")
            shade(ax, thin.in_window_probe.values == 1, "a wheel in the window")
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time (s)" + note)
        below(fig, axes[0], ds.sizes["sleeper_probe"] + 1)
        yield "sleepers", fig
    if "subgrade_deflection" in ds:
        zones = tomllib.loads(ds.attrs["scenario"]).get("track", {}).get("zones", [])
        yield "subgrade", _subgrade_figure(plt, thin, time, note, zones, shade, peaks or summary(ds))


def _subgrade_figure(plt, thin, time, note, zones, shade, peaks):
    """The subgrade points' deflection and stress against time (top), and their peaks inside the window (the
    summary's, over every step) against position, one line per depth, with the zones shaded (bottom)."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), layout="constrained")
    inside = thin.in_window_probe.values == 1
    x, depth = thin.point_x.values, thin.point_depth.values
    for col, (name, scale, label) in enumerate((("subgrade_deflection", 1e3, "subgrade deflection (mm, downward +)"),
                                                ("subgrade_stress", 1e-3, "vertical stress (kPa, compression +)"))):
        values = thin[name].values * scale
        top, bottom = axes[0, col], axes[1, col]
        for j, point in enumerate(thin.point.values):
            top.plot(time, values[:, j], lw=0.8, label=str(point))
        shade(top, inside, "a wheel in the window")
        top.set(xlabel="time (s)" + note, ylabel=label)
        top.grid(alpha=0.3)
        found = peaks[f"peak_{name}"]
        highest = np.array([np.nan if found[str(p)] is None else found[str(p)] * scale for p in thin.point.values])
        for d in sorted(set(depth)):
            at = np.flatnonzero(depth == d)
            at = at[np.argsort(x[at])]
            bottom.plot(x[at], highest[at], "o-", ms=3, lw=0.8, label=f"depth {d:g} m")
        for i, zone in enumerate(zones):
            bottom.axvspan(zone["start"], zone["end"], color="0.9", zorder=0, label="zones" if i == 0 else None)
        bottom.set(xlabel="position x (m)", ylabel=f"peak {label}")
        bottom.set_title("peak while a wheel is in the window (the summary's, over every step)", fontsize=8, loc="left")
        bottom.grid(alpha=0.3)
        bottom.legend(fontsize=7, loc="best")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=7)
    return fig
