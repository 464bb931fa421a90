"""The ``vtsgen`` command: one subcommand per stage of the pipeline.

Bad input of any kind (an :class:`modelgen.errors.InputError`) is printed without a traceback
and ends the command with exit code 2; a run that cannot go on (a non-finite state) with exit code
1. Output paths are checked before any work, and a command's files are moved into place only when
the whole command has succeeded (modelgen.atomic.transaction): a failure leaves every output as it
was. A sweep writes each finished case as it comes (runtime/studies/sweep.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from modelgen import progress, version
from modelgen.atomic import check_target, immediate, transaction
from modelgen.errors import Collector, InputError, Problem, SimulationError

# the output options of each command: (option, attribute, a folder)
TARGETS = {"simulate": (("--out", "out", False), ("--summary", "summary", False), ("--plot", "plot", True)),
           "irregularity": (("--csv", "csv", False), ("--plot", "plot", False)),
           "sweep": (("--out", "out", True), ("--plot", "plot", True)),
           "sensitivity": (("--json", "json", False), ("--plot", "plot", False)),
           "generate": (("--out", "out", True),), "modes": (("--plot", "plot", False),),
           "verify": (("--report", "report", False),)}


def _check_targets(args) -> None:
    """Every output path of the command can be written, none is one of the command's input files (the scenario,
    its topology and profile files) or another output (compared as resolved paths): exit 2 before any work
    otherwise."""
    c = Collector(f"vtsgen {args.command}")
    outputs = []
    for option, attribute, folder in TARGETS.get(args.command, ()):
        value = getattr(args, attribute, None)
        if isinstance(value, str):
            check_target(c, option, value, folder=folder)
            outputs.append((option, Path(value)))
    inputs = _inputs(args)
    for i, (option, path) in enumerate(outputs):
        for what, source in inputs:
            if _same(path, source):
                c.add(option, f"{path} is {what}, an input of the command", "give the output another name")
        for other, earlier in outputs[:i]:
            if _same(path, earlier):
                c.add(option, f"{path} is also the {other} output", f"give {option} and {other} different paths")
    c.raise_if_any()


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError:  # a name too long, say: the command itself reports it
        return False


def _inputs(args) -> list[tuple[str, Path]]:
    """The files a command reads: the scenario and what it names (topology files, a profile), or the topology files."""
    found = []
    for name, what in (("scenario", "the scenario"), ("file", "a topology file")):
        value = getattr(args, name, None)
        for item in value if isinstance(value, list) else [value]:
            if isinstance(item, str) and _is_file(Path(item)):
                found.append((what, Path(item)))
    scenario = getattr(args, "scenario", None)
    if isinstance(scenario, str) and _is_file(Path(scenario)):
        import tomllib

        try:
            data = tomllib.loads(Path(scenario).read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeDecodeError):
            return found  # reported by the command itself
        base = Path(scenario).parent
        vehicles = data.get("train", {}).get("vehicles", []) if isinstance(data.get("train"), dict) else []
        for spec in vehicles if isinstance(vehicles, list) else []:
            if isinstance(spec, str) and _is_file(base / spec):
                found.append(("a topology file of the scenario", base / spec))
        profile = data.get("irregularity", {}).get("file") if isinstance(data.get("irregularity"), dict) else None
        if isinstance(profile, str) and _is_file(base / profile):
            found.append(("the scenario's profile file", base / profile))
    return found


def _same(a: Path, b: Path) -> bool:
    """Whether two paths name one file: the same file on disk, or the same resolved path (case folded where the
    file system folds it)."""
    import os

    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.normcase(str(a.resolve())) == os.path.normcase(str(b.resolve()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vtsgen", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vtsgen {version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    quiet = argparse.ArgumentParser(add_help=False)
    quiet.add_argument("--quiet", action="store_true",
                       help="no progress and no table (progress shows only on a terminal anyway)")

    p = sub.add_parser("derive", parents=[quiet], help="derive a vehicle's equations of motion by Lagrange's method")
    p.add_argument("file", help="topology file, or the name of a bundled vehicle")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--latex", action="store_true", help="print the equations as LaTeX")
    fmt.add_argument("--json", action="store_true", help="print DOFs, wheels and matrices as SymPy strings")
    p.set_defaults(run=_derive)

    p = sub.add_parser("simulate", parents=[quiet], help="run a train over a modal track (Newmark-beta) and write the results")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", metavar="RESULT.nc", help="write the results as NetCDF")
    p.add_argument("--summary", metavar="FILE.json", help="write the peak indices as JSON")
    p.add_argument("--plot", metavar="DIR", help="write PNG time histories into DIR")
    p.set_defaults(run=_simulate)

    p = sub.add_parser("irregularity", parents=[quiet], help="sample a scenario's track irregularity along the whole run")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--plot", metavar="FILE.png", help="the sample and its PSD against the target spectrum")
    p.add_argument("--csv", metavar="FILE", help="columns x, z, dz_dx, d2z_dx2 (m, m, 1, 1/m), downward positive")
    p.set_defaults(run=_irregularity)

    p = sub.add_parser("sweep", parents=[quiet], help="run a grid of cases (and irregularity seeds) on Dask")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=v1,v2,...",
                   help="a dotted scenario key (train.speed_kmh) or <vehicle>.<PARAMETER>; several make a grid")
    p.add_argument("--seeds", type=int, metavar="N", help="repeat each case for N irregularity seeds")
    p.add_argument("--out", required=True, metavar="DIR", help="cases/, summary.csv and manifest.json go here")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N", help="workers of the local cluster (default 2)")
    p.add_argument("--plot", metavar="DIR", help="draw each summary output against each varied key")
    p.add_argument("--restart", action="store_true",
                   help="remove the cases of the sweep DIR holds and run them anew (a changed scenario)")
    p.set_defaults(run=_sweep)

    p = sub.add_parser("sensitivity", parents=[quiet], help="gradients and elasticities of rms outputs by automatic differentiation")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--wrt", action="extend", nargs="+", required=True, metavar="NAME",
                   help="<vehicle name>.<PARAMETER>, track.<key> or train.speed_kmh (several, or --wrt again)")
    p.add_argument("--of", action="extend", nargs="+", required=True, metavar="OUTPUT",
                   help="carbody_acceleration_rms, wheel_unloading_rate_rms or rail_deflection_rms")
    p.add_argument("--json", metavar="FILE", help="write value, gradient and elasticity as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="a tornado chart of the elasticities")
    p.add_argument("--mode", choices=("auto", "forward", "reverse"), default="auto",
                   help="tangent or adjoint sweep (default: the cheaper, by the measured cost of a direction)")
    p.set_defaults(run=_sensitivity)

    p = sub.add_parser("optimize", parents=[quiet], help="design optimisation by IPOPT through CasADi, with the "
                       "sensitivities' derivatives")
    p.add_argument("scenario", help="scenario TOML file (its values are the start)")
    p.add_argument("--vary", action="append", required=True, metavar="NAME=LOW:HIGH",
                   help="a parameter of vtsgen sensitivity and its bounds (repeat for several)")
    p.add_argument("--minimize", required=True, metavar="OUTPUT[:AGG]",
                   help="an output of vtsgen sensitivity; AGG max (default), mean or an entry index")
    p.add_argument("--subject-to", action="append", default=[], metavar="OUTPUT[:AGG]<=VALUE",
                   help="a constraint (repeat for several)")
    p.add_argument("--seeds", type=int, metavar="N", help="optimise the mean over N irregularity samples (random track)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run each point's samples on this Dask scheduler")
    p.add_argument("--json", metavar="FILE", help="the result with the history of every iterate as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="the convergence history; with two parameters beside the "
                   "iterates over the objective on a 7 x 7 grid (49 more runs)")
    p.add_argument("--out", metavar="DIR", help="the simulation at the optimum: DIR/optimum.nc, DIR/summary.json")
    p.set_defaults(run=_optimize)

    p = sub.add_parser("generate", parents=[quiet], help="generate the NumPy and CasADi modules of vehicles")
    p.add_argument("file", nargs="*", help="topology files or bundled vehicle names (default: every bundled vehicle)")
    p.add_argument("--backend", choices=("numpy", "casadi", "both"), default="both", help="default: both")
    p.add_argument("--out", metavar="DIR", help="folder of the modules (default: the generated/ package)")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 naming each file that is stale or missing")
    p.set_defaults(run=_generate)

    p = sub.add_parser("modes", parents=[quiet], help="solve (or read from the cache) the modes of a scenario's FE track")
    p.add_argument("scenario", help="scenario TOML file with [track] model = \"fe\"")
    p.add_argument("--plot", metavar="FILE.png", help="write the first mode shapes as a PNG")
    p.add_argument("--count", type=int, default=6, metavar="N", help="mode shapes in the PNG (default 6)")
    p.set_defaults(run=_modes)

    p = sub.add_parser("verify", parents=[quiet], help="check the paper's printed equations against the derivation")
    p.add_argument("file", help="topology file, or the name of a bundled vehicle")
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per equation")
    p.add_argument("--report", metavar="FILE.md", help="also write a Markdown report, printed and derived forms side by side")
    p.set_defaults(run=_verify)

    args = parser.parse_args(argv)
    progress.enable(not args.quiet)
    try:
        _check_targets(args)
        if args.command == "sweep":
            return args.run(args) or 0
        with transaction():
            return args.run(args) or 0
    except InputError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except SimulationError as exc:  # a run that could not go on; nothing was written
        print(f"vtsgen {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # Ctrl-C: every temporary file is gone, every target as it was (or as it says)
        print(f"vtsgen {args.command}: {str(exc) or 'interrupted; no output was changed'}", file=sys.stderr)
        sys.unraisablehook = lambda _: None  # finalizers interrupted too (a cluster's closing connections): the line says all
        return 130
    except BrokenPipeError:  # the reader of the output left (`vtsgen derive --latex | head`): stop without a word
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # and the interpreter's last flush with it
        return 1
    except OSError as exc:
        import errno

        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise
        print(f"vtsgen {args.command}: no space left writing {exc.filename or 'an output'} ({exc.strerror}); no "
              "output was changed", file=sys.stderr)
        return 1


def _derive(args) -> int:
    import sympy as sp

    from modelgen import derivation, topology

    model = derivation.derive(topology.resolve(args.file))
    if args.json:
        matrix = lambda m: [[str(x) for x in m.row(i)] for i in range(m.rows)]  # noqa: E731
        print(json.dumps({
            "vehicle": model.name,
            "dofs": list(model.dofs),
            "coordinates": [str(s) for s in model.coordinates],
            "wheels": list(model.wheels),
            "wheel_coordinates": [str(s) for s in model.wheel_coordinates],
            "parameters": [{"name": p.name, "symbol": str(p.symbol), "default": p.default, "unit": p.unit}
                           for p in model.parameters],
            **{k: matrix(getattr(model, k)) for k in ("M", "C", "K", "Kc", "Cc")},
            "gravity_load": [str(x) for x in model.gravity_load],
            "wheel_offsets": [str(x) for x in model.wheel_offsets],
            "wheel_masses": [str(x) for x in model.wheel_masses],
            "wheel_primary_stiffness": [str(x) for x in model.wheel_primary_stiffness],
            "wheel_primary_damping": [str(x) for x in model.wheel_primary_damping],
            "static_wheel_loads_at_defaults": [float(x) for x in model.numeric()["static_wheel_loads"]],
            "notes": list(model.notes),
        }, indent=2))
        return 0
    names = derivation.latex_names(model)
    print(f"% {model.name}: {len(model.dofs)} DOFs, {len(model.wheels)} wheels" if args.latex
          else f"{model.name}: {len(model.dofs)} DOFs, {len(model.wheels)} wheels (z downward, pitch nose-down positive)")
    for label, eq in model.equations():
        if args.latex:
            print(f"% {label}\n\\begin{{equation}}\n{sp.latex(eq, symbol_names=names)}\n\\end{{equation}}")
        else:
            print(f"\n[{label}]\n  {sp.sstr(eq.lhs)}\n    = {sp.sstr(eq.rhs)}")
    wheels = model.numeric()
    label = "%" if args.latex else ""
    print(f"\n{label}symbols (_dot, _ddot: first and second time derivatives):")
    print("\n".join(f"{label}  {line}" for line in derivation.legend(model)))
    print(f"\n{label}static wheel loads at the file's values (N): "
          + ", ".join(f"{w} {p:.1f}" for w, p in zip(model.wheels, wheels["static_wheel_loads"])))
    for note in model.notes:
        print(f"{label}note: {note}")
    return 0


def _simulate(args) -> int:
    from runtime import scenario
    from runtime.step.compiled import compile_ahead

    sc = scenario.load(args.scenario)
    with compile_ahead(sc):  # a first run's stepper compiles while the rest is imported and set up
        from runtime.outputs import results
        from runtime.simulation import simulate

        for warning in sc.irregularity.warnings:
            print(f"warning: {warning}", file=sys.stderr)
        _check_room(sc.record_bytes, Path(args.out).parent if args.out else Path(tempfile.gettempdir()),
                    "--out" if args.out else "the scratch file (no --out)")
        seconds = sc.steps * sc.step_seconds
        if seconds > 60 and not args.quiet:  # a long run says up front what it will take
            print(f"vtsgen simulate: about {sc.steps:.3g} steps x {sc.step_seconds * 1e6:.3g} us = "
                  f"{seconds / 60:.3g} min (an estimate for this kind of machine); records about "
                  f"{sc.record_bytes / 2**30:.3g} GiB", file=sys.stderr)
        with tempfile.TemporaryDirectory(prefix="vtsgen-") as scratch:
            if args.out is None:  # stream to a scratch file all the same: memory stays bounded however long the run
                with immediate():
                    ds = simulate(sc, progress=not args.quiet, out=Path(scratch) / "run.nc")
            else:  # streams to --out, moved into place at the end of the command
                ds = simulate(sc, progress=not args.quiet, out=args.out)
            peaks = results.summary(ds)
            if args.summary:
                results.write_json(peaks, args.summary)
            if not args.quiet:  # the indices first: the figures take seconds more
                print(results.format_summary(peaks), flush=True)
            if args.plot:
                results.plot(ds, args.plot, peaks)
            ds.close()
    return 0


def _check_room(size: int, folder: Path, what: str) -> None:
    """Refuse, before any work, a run whose records cannot be written where they go: more than the free space
    there, or than the process may write into one file (``ulimit -f``)."""
    import resource
    import shutil

    folder = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
    room, why = shutil.disk_usage(folder).free, f"free at {folder}"
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if limit != resource.RLIM_INFINITY and limit < room:
        room, why = limit, "the largest file this process may write (ulimit -f)"
    if 1.05 * size > room:
        raise InputError("vtsgen simulate", [Problem(what, f"the run records about {size / 2**20:.4g} MiB, and "
                                                     f"{room / 2**20:.4g} MiB is {why}",
                                                     "keep fewer samples ([output] every), a shorter run, or "
                                                     "write somewhere with room")])


def _irregularity(args) -> int:
    from runtime import irregularity, scenario

    sc = scenario.load(args.scenario)
    x = sc.run_positions()
    for warning in sc.irregularity.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if args.csv:
        irregularity.write_csv(sc.irregularity, x, args.csv)
    if args.plot:
        irregularity.plot_sample(sc.irregularity, x, args.plot)
    z = sc.irregularity.profile(x)[0]
    print(f"{sc.irregularity.label}: {x.size} points from x = {x[0]:.2f} to {x[-1]:.2f} m, "
          f"rms {np.sqrt(np.mean(z**2)) * 1e3:.3f} mm")
    return 0


def _sweep(args) -> int:
    from runtime.studies import sweep

    summary = sweep.sweep(args.scenario, args.vary, args.out, seeds=args.seeds, scheduler=args.scheduler,
                          workers=args.workers, progress=not args.quiet, restart=args.restart)
    print(f"summary: {summary}")
    if args.plot:
        sweep.plot(args.out, args.plot)
    return 0


def _sensitivity(args) -> int:
    from runtime import scenario
    from runtime.outputs import results
    from runtime.studies import sensitivities, sensitivity_report

    sc = scenario.load(args.scenario)
    result = sensitivities.sensitivity(sc, args.wrt, args.of, mode=args.mode, progress=not args.quiet)
    if args.json:
        results.write_json(result, args.json)
    if args.plot:
        sensitivity_report.plot_tornado(result, args.plot, sc)
    if not args.quiet:
        fd = [p.name for p in sensitivities.resolve(sc, args.wrt, args.of)[0] if p.kind == "fd"]
        print(sensitivity_report.format_table(result, sc, fd))
    return 0


def _optimize(args) -> int:
    from pathlib import Path

    from runtime import scenario
    from runtime.outputs import results
    from runtime.simulation import simulate
    from runtime.studies import optimize
    from runtime.studies.design import scenario_at
    from runtime.studies.sweep import scenario_key

    sc = scenario.load(args.scenario)
    design = optimize.parse(sc, args.vary, args.minimize, args.subject_to, args.seeds)
    client = None
    if args.scheduler:
        from dask.distributed import Client, LocalCluster

        from runtime.studies.sweep import _connect

        client = _connect(Client, LocalCluster, args.scheduler, None)
    try:
        result = optimize.optimize(sc, design, client=client)
        grid = optimize.contour(sc, design, client=client) if args.plot and len(design.names) == 2 else None
    finally:
        if client is not None:
            client.close()
    at_optimum = scenario_at(sc, {scenario_key(n, sc): v for n, v in result["optimum"].items()})
    ds = simulate(at_optimum)  # the optimum's own simulation: its true peaks beside the smooth stand-ins
    peaks = results.summary(ds)
    result["summary_at_optimum"] = peaks
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        results.to_netcdf(ds, out / "optimum.nc")
        results.write_json(peaks, out / "summary.json")
    if args.json:
        results.write_json(result, args.json)
    if args.plot:  # with two parameters over the objective's contours on a coarse grid (49 more runs)
        optimize.plot(result, args.plot, grid)
    if not args.quiet:
        shown = {f"peak {k}": max(peaks[f"peak_{k}"].values()) for k in
                 ("carbody_acceleration", "wheel_unloading_rate", "rail_deflection") if peaks.get(f"peak_{k}")}
        print(optimize.format_table(result, shown))
    return 0 if result["success"] else 1


def _generate(args) -> int:
    """Check every topology first (all problems at once), render every module, only then write."""
    from pathlib import Path

    import generated
    from modelgen import derivation, emit, topology

    topologies, errors = [], []
    for spec in args.file or list(topology.bundled()):
        try:
            topologies.append(topology.resolve(spec))
        except InputError as exc:
            errors.append(str(exc))
    c = Collector("vtsgen generate")
    names = [t.name for t in topologies]
    for name in sorted({n for n in names if names.count(n) > 1}):
        c.add("FILE", f"two files define the vehicle '{name}' (one module name)",
              "give each vehicle its own vehicle.name, or generate them with different --out folders")
    if args.out is None:  # generated/ holds the bundled vehicles' modules: a file may not take their names
        bundled = topology.bundled()
        for topo in topologies:
            if topo.name in bundled and Path(topo.source).resolve() != bundled[topo.name].resolve():
                c.add(topo.source, f"names its vehicle '{topo.name}', a bundled vehicle's name: its modules would "
                      "replace the bundled ones in generated/", "give it another vehicle.name, or write with --out DIR")
    errors += [p.render(c.source) for p in c.problems]
    if errors:
        print("\n".join(errors), file=sys.stderr)
        return 2
    backends = emit.BACKENDS if args.backend == "both" else (args.backend,)
    files = {}
    for topo in topologies:
        files |= emit.generate(derivation.derive(topo), backends)
    out = Path(args.out) if args.out else Path(generated.__file__).parent
    if args.check:
        stale = emit.stale(out, files)
        for path, state in stale:
            print(f"{state}: {path}")
        print(f"{len(stale)} of {len(files)} generated files stale or missing in {out}"
              + (" (run the same command without --check to regenerate)" if stale else ""))
        return 1 if stale else 0
    try:
        written = emit.write(out, files)
    except OSError as exc:
        c.add("--out", f"cannot write into {out} ({exc.strerror})", "give a folder you can write to")
        c.raise_if_any()
    for path in written:
        print(f"wrote {path}")
    print(f"{len(files) - len(written)} of {len(files)} generated files already up to date in {out}")
    return 0


def _modes(args) -> int:
    """Check only the scenario's [track] table, print the modes, plot the first ones."""
    from pathlib import Path

    from modelgen.checks import read_toml
    from runtime.tracks import ballasted, fe

    c = Collector(args.scenario)
    data = read_toml(c, Path(args.scenario), "scenario")
    c.raise_if_any()
    table = data.get("track")
    track, module = None, {"fe": fe, "ballasted": ballasted}.get(table.get("model") if isinstance(table, dict) else None)
    if module is None:
        c.add("track.model", "vtsgen modes needs an FE or a ballasted track",
              'write [track] with model = "fe" or "ballasted" and its keys')
    elif table.get("extent", "section") != "section":
        c.add("track.extent", "vtsgen modes shows a section: a following track's segment depends on the train",
              "run it on the scenario with extent left out and a length, or see the segment in simulate's results")
    else:
        track = module.from_table(table, c)
    if args.count < 1:
        c.add("--count", f"must be at least 1, got {args.count}", "give the number of mode shapes to plot")
    c.raise_if_any()
    print(module.describe(track))
    if args.plot:
        module.plot_modes(track, args.plot, args.count)
        print(f"wrote {args.plot}")
    return 0


def _verify(args) -> int:
    from modelgen import derivation, topology, verify
    from modelgen.atomic import atomic_path

    model = derivation.derive(topology.resolve(args.file))
    results = verify.verify(model)
    if args.report:
        with atomic_path(args.report) as tmp:
            tmp.write_text(verify.markdown(results, model), encoding="utf-8")
    print(verify.dumps(results) if args.json else verify.table(results, f"{model.name}: the paper's equations against the derivation"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
