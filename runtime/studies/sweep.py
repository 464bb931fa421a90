"""Parameter sweeps and Monte Carlo runs on Dask.

A sweep is the full grid of the ``--vary`` values (times ``--seeds`` irregularity seeds). Each case
is a scenario with some dotted keys replaced; its id is a hash of those replacements, so the same
command finds the same cases again. A worker runs one case and writes ``cases/<id>.nc``
atomically (or ``cases/<id>.error.json`` when it fails); a case is finished when its file is whole
(it opens, and names its case), so a killed client or worker loses no finished case, a worker
killed while writing leaves only a hidden temporary file (removed at the next write), and a
truncated case file is run again. A worker first looks for the case's file, so a case that Dask
hands out again (its worker died after finishing it) is not computed twice. The client keeps
``summary.csv`` from the rows the workers return (the case files are read once, when a sweep
resumes), one row per finished or failed case in grid order, rewritten at most once a second while
the sweep runs and at its end. Running the same command again skips the finished cases.

A sweep's identity is everything that determines a case's result besides its changes: the scenario as
parsed, the bytes of its vehicle modules, the content of its profile file and the vtsgen version
(``identity``, in manifest.json and in every case file). A folder that holds a sweep of another identity is
refused (``--restart`` empties it first); a case file whose bytes do not match the checksum written beside
it (``cases/<id>.sha256``), or that belongs to another sweep, runs again. Ctrl-C keeps the finished cases
and records the interrupted ones as nothing: they run on the next call.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.atomic import atomic_path, remove_stale
from modelgen.errors import Collector, InputError, Interrupted, Problem
from runtime import scenario as scenario_module
from runtime.outputs import results

SCENARIO_TABLES = ("train", "track", "irregularity", "solver", "output")
MAX_WORKERS = 256
MAX_CASES = 100_000  # cases of one sweep
SUMMARY_INTERVAL = 1.0  # s between rewrites of summary.csv while a sweep runs (and once at its end)


@dataclass(frozen=True)
class Case:
    id: str
    changes: dict  # dotted key -> value


def parse_vary(items: list[str], sc: scenario_module.Scenario, seeds: int | None) -> tuple[dict, list[Case]]:
    """``KEY=v1,v2`` options -> (grid, cases); every case is checked as a scenario before anything runs,
    and every problem of the options is reported at once."""
    c = Collector("--vary")
    grid: dict[str, list] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            c.add(item, "is not KEY=v1,v2,...", "write for example --vary train.speed_kmh=200,300")
            continue
        try:
            values = tomllib.loads(f"v = [{text}]")["v"]
        except (tomllib.TOMLDecodeError, ValueError):
            c.add(key, f"the values '{text}' do not parse", 'give numbers, or quoted strings: --vary irregularity.spectrum="fra5","fra6"')
            continue
        if not values:
            c.add(key, "has no values", "give at least one value")
        repeated = sorted({json.dumps(v) for v in values if values.count(v) > 1})
        if repeated:
            c.add(key, f"repeats the value{'s' if len(repeated) > 1 else ''} {', '.join(repeated)}",
                  "give each value once (a case runs once)")
        try:
            dotted = scenario_key(key, sc)
        except InputError as exc:
            c.problems += exc.problems
            continue
        if dotted in grid:
            c.add(key, "is given in two --vary options", "give all its values in one option: --vary KEY=v1,v2,v3")
        grid[dotted] = values
    if not grid and not seeds and not c.problems:
        c.add("", "the grid is empty", "give at least one --vary KEY=v1,v2,... or --seeds N")
    if seeds is not None and seeds < 1:
        c.add("--seeds", f"must be >= 1, got {seeds}", "give the number of irregularity seeds per case")
    count = math.prod(len(v) for v in grid.values()) * (seeds or 1)
    if count > MAX_CASES:  # before anything is enumerated
        c.add("--vary" if not seeds else "--seeds", f"the grid has {count:.3g} cases, more than {MAX_CASES:g} (at a "
              "few seconds a case that is days of computing, and their files)", "give fewer values or seeds")
        c.raise_if_any()
    elif seeds:
        if sc.data.get("irregularity", {}).get("kind") != "psd":
            c.add("--seeds", "needs a random irregularity", 'use [irregularity] kind = "psd" in the scenario')
        else:
            grid["irregularity.seed"] = irregularity_seeds(sc, seeds)
    keys = list(grid)
    cases = []
    for combination in itertools.product(*(grid[k] for k in keys)):
        changes = dict(zip(keys, combination))
        cases.append(Case(case_id(changes), changes))
    for case in cases:  # bad keys or values of the options that parsed: every one now, nothing written
        try:
            sc.replaced(case.changes)
        except InputError as exc:
            for p in exc.problems:
                c.add(p.path, f"{p.message} (in the case {json.dumps(case.changes)})", p.fix)
    c.raise_if_any()
    return grid, cases


def scenario_key(key: str, sc: scenario_module.Scenario) -> str:
    """A ``--vary`` key as a dotted scenario key: ``train.speed_kmh`` stays, a vehicle parameter
    ``<vehicle>.<PARAMETER>`` becomes ``parameters.<vehicle>.<PARAMETER>``."""
    head = key.split(".", 1)[0]
    if head in SCENARIO_TABLES or head == "parameters":
        return key
    names = {m.NAME for m in sc.modules}
    if head in names:
        return f"parameters.{key}"
    raise InputError("--vary", [Problem(key, "is neither a scenario key nor a vehicle parameter",
                                         f"use a dotted key of the tables {', '.join(SCENARIO_TABLES)} (e.g. "
                                         f"train.speed_kmh), or '<vehicle>.<PARAMETER>' with a vehicle of "
                                         f"{', '.join(sorted(names))}")])


def irregularity_seeds(sc: scenario_module.Scenario, count: int) -> list[int]:
    """The seeds of ``count`` irregularity samples: the scenario's own and the next ones."""
    base = int(sc.data.get("irregularity", {}).get("seed", 0))
    return [base + i for i in range(count)]


def case_id(changes: dict) -> str:
    return hashlib.sha256(json.dumps(changes, sort_keys=True).encode()).hexdigest()[:16]


def identity(sc: scenario_module.Scenario) -> dict:
    """What determines a case's result besides its changes, and its hash (``key``): the scenario as parsed, the
    SHA-256 of each vehicle module's bytes, of the profile file (a measured irregularity) and the vtsgen version."""
    from modelgen import version

    table = sc.data.get("irregularity", {})
    profile = None
    if table.get("kind") == "file":
        profile = hashlib.sha256((Path(sc.base_dir) / table["file"]).read_bytes()).hexdigest()
    parts = {"scenario": sc.data, "vehicle_modules": {m.NAME: m.MODULE_SHA256 for m in sc.modules},
             "profile": profile, "vtsgen": version()}
    return {**parts, "key": hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()}


def run_case(data: dict, source: str, base_dir: str, case: Case, directory: str, key: str) -> dict:
    """On a worker: the summary row of one case, from its file when that is whole and of this sweep (``key``, its
    identity), else simulated and written atomically (``cases/<id>.nc`` with its checksum ``cases/<id>.sha256``,
    or ``cases/<id>.error.json`` when it fails)."""
    from runtime.simulation import simulate

    cases = Path(directory) / "cases"
    row = finished_row(Path(directory), case, key)
    if row is not None:
        return row
    try:
        sc = scenario_module.from_dict(data, source, Path(base_dir)).replaced(case.changes)
        ds = simulate(sc)
        peaks = results.summary(ds)
        ds.attrs.update(case_id=case.id, case=json.dumps(case.changes, sort_keys=True), sweep=key,
                        summary=json.dumps(peaks, sort_keys=True))
        file = cases / f"{case.id}.nc"
        import dask

        with dask.config.set(scheduler="synchronous"):  # a local file lock, not one held through the scheduler
            results.write_netcdf(ds, file)
        with atomic_path(cases / f"{case.id}.sha256") as tmp:  # after the file: a case without it runs again
            tmp.write_text(hashlib.sha256(file.read_bytes()).hexdigest() + "\n")
        (cases / f"{case.id}.error.json").unlink(missing_ok=True)
        return {"case_id": case.id, **case.changes, "status": "done", **summary_columns(peaks)}
    except Exception as exc:  # a failing case is recorded and does not stop the others
        if _closing():  # the sweep was interrupted and its worker is going: not the case's failure
            raise
        error = f"{type(exc).__name__}: {exc}"
        results.write_json({"case": case.changes, "error": error, "traceback": traceback.format_exc()},
                           cases / f"{case.id}.error.json")
        return {"case_id": case.id, **case.changes, "status": "failed", "error": error}


def _closing() -> bool:
    """Whether this process is a Dask worker that is shutting down."""
    try:
        from distributed import get_worker
        from distributed.core import Status

        return get_worker().status != Status.running
    except (ImportError, ValueError):  # not on a worker
        return False


def finished_row(directory: Path, case: Case, key: str) -> dict | None:
    """The summary row of a finished case from its file, or None: missing, damaged (its bytes do not match the
    checksum beside it, or it has none), not whole (cut short by a kill), another case's or another sweep's; in
    which case it is removed, so the case runs again."""
    import xarray as xr

    path = directory / "cases" / f"{case.id}.nc"
    checksum = path.with_suffix(".sha256")
    if not path.exists():
        return None
    try:
        if checksum.read_text().strip() != hashlib.sha256(path.read_bytes()).hexdigest():
            raise ValueError("its bytes do not match its checksum")
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            if ds.attrs.get("case_id") != case.id or ds.attrs.get("sweep") != key:
                raise ValueError("another case's or another sweep's file")
            peaks = json.loads(ds.attrs["summary"])
    except Exception as exc:  # noqa: BLE001 - any unreadable file is run again
        reason = exc.strerror if isinstance(exc, OSError) else exc
        print(f"vtsgen sweep: {path} is not a whole case file of this sweep ({reason}): the case runs again",
              file=sys.stderr)
        path.unlink(missing_ok=True)
        checksum.unlink(missing_ok=True)
        return None
    return {"case_id": case.id, **case.changes, "status": "done", **summary_columns(peaks)}


def failed_row(directory: Path, case: Case) -> dict | None:
    error = directory / "cases" / f"{case.id}.error.json"
    try:
        return {"case_id": case.id, **case.changes, "status": "failed", "error": json.loads(error.read_text())["error"]}
    except (OSError, ValueError, KeyError):
        return None


def sweep(scenario, vary: list[str], out: str | Path, *, seeds: int | None = None, scheduler: str | None = None,
          workers: int | None = None, progress: bool = True, restart: bool = False) -> Path:
    """Run every unfinished case of the grid on Dask; returns the path of summary.csv. ``restart``: first remove
    the cases, the summary and the manifest of the sweep ``out`` holds."""
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    from modelgen import progress as progress_module

    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise InputError("--workers", [Problem("", f"must be from 1 to {MAX_WORKERS}, got {workers}",
                                               "give the number of local worker processes, e.g. --workers 2")])
    sc = scenario_module.load(scenario)
    grid, cases = parse_vary(vary, sc, seeds)
    out = Path(out)
    ident = identity(sc)
    if not restart:
        _same_sweep(out, ident)
    client = _connect(Client, LocalCluster, scheduler, workers)  # before anything is written
    if restart:
        _clear(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    remove_stale(out / "cases", "*")  # the temporary files of workers killed while writing
    key = ident["key"]
    rows = {case.id: finished_row(out, case, key) or failed_row(out, case) for case in cases}  # a resumed sweep's rows
    todo = [case for case in cases if rows[case.id] is None or rows[case.id]["status"] != "done"]
    results.write_json(_manifest(sc, grid, cases, ident), out / "manifest.json")
    print(f"dask dashboard: {client.dashboard_link}", file=sys.stderr)
    try:
        futures = [client.submit(run_case, sc.data, sc.source, str(sc.base_dir), case, str(out), key,
                                 key=f"case-{case.id}", pure=False) for case in todo]
        with progress_module.enabled(progress), progress_module.bar(len(cases), "case", "sweep") as bar:
            bar.update(len(cases) - len(todo))
            written = time.monotonic()
            for future in as_completed(futures):
                row = future.result()
                rows[row["case_id"]] = row
                bar.update()
                if time.monotonic() - written > SUMMARY_INTERVAL:  # the file at most once a second: a constant cost a case
                    write_summary(out, grid, cases, rows)
                    written = time.monotonic()
    except KeyboardInterrupt:  # Ctrl-C: the finished cases are kept, the interrupted ones are nothing
        logging.getLogger("distributed").setLevel(logging.CRITICAL)  # the cluster's shutdown, not the user's concern
        interrupted = True
    else:
        interrupted = False
    finally:
        cluster = client.cluster if scheduler is None else None
        client.close()
        if cluster is not None:
            cluster.close()
    if interrupted:  # the local workers are gone now: what they finished is on disk, what they left half is removed
        remove_stale(out / "cases", "*")
        rows = {case.id: finished_row(out, case, key) or failed_row(out, case) for case in cases}
        write_summary(out, grid, cases, rows)
        done = sum(1 for r in rows.values() if r is not None and r["status"] == "done")
        raise Interrupted(f"interrupted; {done} of {len(cases)} cases finished, kept in {out}; the same command "
                          "runs the others")
    return write_summary(out, grid, cases, rows)


CONNECT_TIMEOUT = "5s"  # to reach a given scheduler


def _connect(Client, LocalCluster, scheduler, workers):
    if scheduler is None:
        import logging
        import signal
        import threading

        # the worker processes start with Ctrl-C ignored (a terminal sends it to them too): the client stops them
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            # the workers' own log, warnings and errors alike, is Dask's: a case's failure reaches its row through
            # the case's error file, and a heartbeat that meets the scheduler already closing is no one's concern
            cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   silence_logs=logging.CRITICAL)
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
        return Client(cluster)
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", [Problem(scheduler, f"no Dask scheduler answers there ({exc})",
                                                  "start one (dask scheduler), or leave --scheduler out to run locally")])


def _same_sweep(out: Path, ident: dict) -> None:
    """Refuse a folder that holds a sweep of another identity (or case files of an unknown one)."""
    manifest, cases = out / "manifest.json", out / "cases"
    if not manifest.exists() and not (cases.is_dir() and any(cases.iterdir())):
        return  # a new sweep
    try:
        old = json.loads(manifest.read_text(encoding="utf-8"))["identity"]
    except (OSError, ValueError, KeyError, TypeError):
        old = {}
    if old.get("key") == ident["key"]:
        return
    differs = [name for name in ("scenario", "vehicle_modules", "profile", "vtsgen") if old.get(name) != ident[name]]
    raise InputError(str(out), [Problem("--out", f"holds a sweep of another scenario (its {', '.join(differs)} "
                                        "differ)" if old else "holds case files of a sweep without a manifest",
                                        "use a new --out, or --restart to remove its cases and run them anew")])


def _clear(out: Path) -> None:
    """What a sweep writes in ``out``, removed: its case files, checksums and errors, the summary and manifest."""
    for pattern in ("*.nc", "*.sha256", "*.error.json"):
        for file in (out / "cases").glob(pattern):
            file.unlink()
    for name in ("summary.csv", "manifest.json"):
        (out / name).unlink(missing_ok=True)


def _manifest(sc, grid, cases, ident) -> dict:
    from importlib.metadata import version as package_version

    from modelgen import version

    return {"scenario": sc.text, "source": sc.source, "grid": grid, "identity": ident,
            "cases": {case.id: case.changes for case in cases},
            "versions": {"vtsgen": version(), **{p: package_version(p) for p in ("numpy", "scipy", "xarray", "dask",
                                                                                  "distributed")}}}


def write_summary(out: Path, grid: dict, cases: list[Case], rows: dict) -> Path:
    """summary.csv: one row per finished or failed case (``rows`` by case id, None for the others), in grid order."""
    present = [rows[case.id] for case in cases if rows.get(case.id) is not None]
    columns = list(dict.fromkeys(["case_id", *grid, "status", "error", *(k for r in present for k in r if k != "notes"),
                                  "notes"]))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(present)
    path = out / "summary.csv"
    with atomic_path(path) as tmp:
        tmp.write_text(buffer.getvalue(), encoding="utf-8")
    return path


# the summary's scalar outputs: kind -> (label, unit, scale to the unit shown, "largest" or "smallest" is the worst)
OUTPUT_KINDS = {
    "peak_carbody_acceleration": ("peak car-body acceleration", "m/s^2", 1.0),
    "peak_carbody_point_acceleration": ("peak car-body acceleration at a point", "m/s^2", 1.0),
    "peak_wheel_unloading_rate": ("peak wheel unloading rate", "1", 1.0),
    "peak_rail_deflection": ("peak rail deflection", "mm", 1e3),
    "peak_subgrade_deflection": ("peak subgrade deflection", "mm", 1e3),
    "peak_subgrade_stress": ("peak subgrade stress", "kPa", 1e-3),
    "peak_sleeper_displacement": ("peak sleeper displacement", "mm", 1e3),
    "peak_ballast_acceleration": ("peak ballast acceleration", "m/s^2", 1.0),
    "peak_subgrade_force": ("peak force on the subgrade", "kN", 1e-3),
    "sperling_w": ("Sperling W", "1", 1.0),
    "wk_rms": ("Wk-weighted rms car-body acceleration", "m/s^2", 1.0),
}


def summary_columns(summary: dict) -> dict:
    """The scalar outputs of a run's summary as ``output[item]`` columns."""
    columns = {f"{kind}[{name}]": value for kind in OUTPUT_KINDS if kind in summary and kind not in ("sperling_w", "wk_rms")
               for name, value in summary[kind].items()}
    columns.update({f"{index}[{vehicle}]": value for vehicle, ride in summary["ride"].items()
                    for index, value in ride.items()})
    columns["notes"] = "; ".join(summary.get("not_counted", {}).values())  # why an empty cell is empty
    return columns


def plot(out: str | Path, directory: str | Path) -> list[Path]:
    """From summary.csv, for each varied key and each kind of output, the worst item of that kind (the
    largest over the vehicles, wheels, probes or points) against the key, one line per combination of
    the other varied keys; PNG files in ``directory``, returned."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    manifest = json.loads((out / "manifest.json").read_text())
    with open(out / "summary.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "done"]
    if not rows:
        return []
    grid = list(manifest["grid"])
    kinds = {kind: [c for c in rows[0] if c.startswith(kind + "[")] for kind in OUTPUT_KINDS}
    directory = Path(directory)
    written = []
    for key in grid:
        try:
            xs = np.array([float(r[key]) for r in rows])
        except ValueError:
            continue  # a key of text values (a spectrum's name): no axis to draw it on
        others = [k for k in grid if k != key]
        groups: dict[tuple, list[int]] = {}
        for i, r in enumerate(rows):
            groups.setdefault(tuple(r[k] for k in others), []).append(i)
        for kind, columns in kinds.items():
            values = [[float(r[c]) if r[c] not in ("", "None") else -np.inf for c in columns] for r in rows]
            if not columns or not all(np.isfinite(v).any() for v in values):
                continue
            label, unit, scale = OUTPUT_KINDS[kind]
            worst = np.array([max(v) for v in values]) * scale
            items = [columns[int(np.argmax(v))][len(kind) + 1:-1] for v in values]  # the item each worst is of
            fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
            for combination, members in groups.items():
                members = sorted(members, key=lambda i: xs[i])
                name = ", ".join(f"{float(v):g}" if _number(v) else v for v in combination) or None
                ax.plot(xs[members], worst[members], "o-", lw=1, ms=4, label=name)
                if len(set(items)) > 1:  # say at each point whose value it is
                    for i in members:
                        ax.annotate(items[i], (xs[i], worst[i]), xytext=(3, 3), textcoords="offset points", fontsize=6)
            whose = f": {items[0]} throughout" if len(set(items)) == 1 else ", named at each point"
            ax.set_xlabel(textwrap.fill(_label(key, manifest), 70), fontsize=9)
            ax.set_ylabel(textwrap.fill(f"{label} ({unit}), largest of {len(columns)}{whose}", 55), fontsize=9)
            ax.grid(alpha=0.3)
            if others:
                title = ", ".join(_label(k, manifest) for k in others)
                ax.legend(fontsize=7, title="\n".join(textwrap.wrap(title, 50)), title_fontsize=7)
            name = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in f"{kind}__vs__{key}") + ".png"
            path = directory / name
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format="png", dpi=110)
            plt.close(fig)
            written.append(path)
    return written


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _label(key: str, manifest: dict) -> str:
    """A varied key as the axes and the legends name it: the key and its unit."""
    return f"{key} ({_unit(key, manifest)})"


def _unit(key: str, manifest: dict) -> str:
    """The unit of a varied key: from its name (..._kmh) or the vehicle module's UNITS; '1' when none is known."""
    if key.endswith("_kmh"):
        return "km/h"
    table, _, rest = key.partition(".")
    if table == "parameters":
        from runtime import vehicles

        vehicle, _, name = rest.partition(".")
        try:
            return vehicles.load(vehicle).UNITS.get(name, "1")
        except InputError:
            return "1"
    units = {"dt": "s", "duration": "s", "length": "m", "amplitude": "m", "wavelength": "m", "start": "m",
             "bending_stiffness": "N m^2", "mass_per_length": "kg/m", "foundation_stiffness": "N/m^2",
             "wavelength_min": "m", "wavelength_max": "m", "phase": "rad"}
    return units.get(key.rsplit(".", 1)[-1], "1")
