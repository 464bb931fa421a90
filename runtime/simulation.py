"""Run a scenario: a train over a modal track, integrated by Newmark-beta, as an xarray Dataset.

Signals (all downward positive, SI units):

- ``carbody_acceleration(time, carbody)`` at the centre of every car body (``carbody`` "<vehicle index>:<vehicle
  name>", and for a vehicle of several car bodies "<vehicle index>:<vehicle name>.<body>", e.g.
  "2:articulated_pair.carbodies[1]"), and
  ``carbody_pitch_acceleration(time, carbody)`` (rad/s^2), for the acceleration at a point (Eq. 19);
- ``wheel_load(time, wheel)``: P of Eq. (8), compression positive, static load included;
- ``wheel_displacement(time, wheel)``: z_w, from static equilibrium on rigid smooth rail;
- with Hertz contact, ``contact_compression(time, wheel)``: delta of runtime/step/contact.py (m), <= 0 while the
  wheel is off the rail;
- ``wheel_unloading_rate(time, wheel)``: (P_static - P) / P_static, Eq. (20) with the sign that
  codes use (the paper prints P / P_static - 1, a load increase);
- ``rail_deflection(time, probe)``: sum_n A_n Phi_n(x_p), Eq. (21), plus the static correction
  sum_w R(x_p, x_w) P_w (the track's static flexibility that the modes leave out);
- ``displacement(time, dof)`` and ``modal_coordinate(time, mode)``;
- with an FE track and ``[output] subgrade_points``: ``subgrade_deflection(time, point)`` (m) and
  ``subgrade_stress(time, point)`` (Pa, vertical, compression positive), recovered like the rail:
  sum_n A_n shape_n(p) + sum_w R(p, x_w) P_w, with R the static response per unit rail load that
  the retained modes leave out (FETrack.continuum_residual), with the static correction on;
- ``in_window_wheel(time, wheel)``, ``in_window_carbody(time, carbody)`` (while all wheels of its vehicle are
  inside), ``in_window_probe(time)``: 1 where the sample counts for the indices (runtime/outputs/window.py),
  0 elsewhere.

The records keep every ``[output] every``-th step; the peaks, the tension and the loss of contact are taken
over every step all the same (runtime.outputs.results.Peaks, the attribute ``every_step``).
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
import xarray as xr
from threadpoolctl import threadpool_limits

from modelgen import version
from modelgen import atomic
from modelgen import progress as progress_module
from modelgen.atomic import atomic_path
from modelgen.errors import SimulationError
from runtime import scenario as scenario_module
from runtime.outputs.results import Peaks, to_netcdf
from runtime.step.coupling import Coupling, StructuredStepper
from runtime.step.newmark import Newmark


def build(sc: scenario_module.Scenario, track=None, origin: float = 0.0) -> tuple[Coupling, Newmark]:
    """The coupled system of a scenario (on ``track`` at line position ``origin``: a following track's segment;
    by default the scenario's track) and its Newmark scheme."""
    return (Coupling(sc.train, sc.track if track is None else track, sc.irregularity, sc.formulation, sc.correction,
                     sc.contact, origin), Newmark(sc.dt, sc.beta, sc.gamma))


CHUNK = 2000  # steps per call of a stepper's advance


def default_stepper(coupling, newmark):
    """The compiled structured step where the track's shapes can be compiled, else the NumPy one."""
    from runtime.step.compiled import CompiledStepper, track_kernel

    if track_kernel(coupling.track, correction=False) is not None:
        return CompiledStepper(coupling, newmark)
    return StructuredStepper(coupling, newmark)


def segments(sc) -> list:
    """The run's segments (runtime/tracks/following.py): one for a section, at origin 0."""
    from runtime.tracks.following import Segment

    if sc.following is None:
        return [Segment(0, 0.0, sc.track, 0, sc.steps)]
    return sc.following.segments(sc.speed, sc.dt, sc.steps)


class Steppers:
    """One stepper per distinct segment model of a run (its factors made once), moved to each segment's origin."""

    def __init__(self, sc, make):
        self.sc, self.make, self.made = sc, make, {}

    def __call__(self, segment):
        key = id(segment.track)
        if key not in self.made:
            if segment.track is not self.sc.track:  # a new model of the line (a zone): its modes must fit dt too
                scenario_module.check_segment(self.sc, segment.track, segment.origin)
            self.made[key] = self.make(*build(self.sc, segment.track, 0.0))
        return self.made[key].at(segment.origin)


BLOCK_BYTES = 64 * 2**20  # rows kept in memory before a block goes to disk, when streaming


def simulate(scenario, *, progress: bool = False, stepper=default_stepper, out=None) -> xr.Dataset:
    """Simulate a scenario (a path, TOML text, a dict, or a Scenario); see the module docstring.

    ``stepper(coupling, newmark)`` makes the stepper: the default, or runtime.step.coupling's
    StructuredStepper or DenseStepper (the naive baseline). With ``out`` (a path) the records
    stream to disk in blocks of about BLOCK_BYTES, so memory stays bounded however long the run;
    the file is written atomically and returned opened lazily. Without it the Dataset is in memory.
    On a following track the state crosses from segment to segment (runtime/tracks/following.py); the
    modal energy before and after each crossing is kept (``shift_*``).
    """
    from runtime.tracks.following import carry, modal_energy

    sc = scenario_module.load(scenario)
    plan = segments(sc)
    with contextlib.ExitStack() as stack:  # with ``out``: a temporary file, renamed onto out at the end
        if stepper is default_stepper:  # a first run compiles the stepper while it is set up (unless the command has)
            from runtime.step.compiled import compile_ahead

            stack.enter_context(compile_ahead(sc))
        steppers = Steppers(sc, stepper)
        step = steppers(plan[0])
        coupling = step.coupling
        nq, N = coupling.nq, coupling.N
        rates = bool(sc.sleeper_probes)  # the sleepers' outputs need the modal velocities and accelerations
        shifts = []
        sink = _Sink(sc, coupling.train, stack.enter_context(atomic_path(out)) if out is not None else None)
        stack.callback(sink.close)  # before the file goes (an error): its writer thread has ended
        u, v, a = coupling.initial_state(sc.initial)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(u))):
            raise SimulationError(f"{sc.source}: the initial state is not finite (step 0, t = 0 s); check "
                                  "the irregularity and the parameters")
        z, _, _, P = coupling.wheels(coupling.kinematics(0.0), u, v, a)
        first = {"u": u[None], "acc": a[None, :nq + N * rates], "vel": v[None, nq:nq + N * rates], "P": P[None],
                 "z": z[None]}
        if sc.contact is not None:
            first["delta"] = u[None, coupling.dynamic:]
        peaks = None

        def record(segment, rows, steps):  # every step into the peaks, every sc.every-th into the records
            nonlocal peaks
            full = _with_probes(sc, segment, rows, steps * sc.dt)
            block = {name: values for name, (_, values, _) in _variables(sc, coupling.train, full, steps * sc.dt).items()}
            peaks = peaks or Peaks(block, sc.carbody_points, sc.speed)
            peaks.update(block, steps * sc.dt)
            kept = steps % sc.every == 0
            sink.add(full if kept.all() else {key: value[kept] for key, value in full.items()})

        record(plan[0], first, np.zeros(1, dtype=np.int64))
        with threadpool_limits(limits=1), progress_module.enabled(progress), \
                progress_module.bar(sc.steps, "step", "simulate") as bar:
            for previous, segment in zip([None, *plan[:-1]], plan):
                if previous is not None:  # the state crosses to the next segment
                    before = modal_energy(u[nq:nq + N], v[nq:nq + N], previous.track.omega)
                    u, v, a = carry(sc.following.crossing(previous, segment), nq, u, v, a)
                    shifts.append((segment.first * sc.dt, segment.origin, before,
                                   modal_energy(u[nq:nq + N], v[nq:nq + N], segment.track.omega)))
                    step = steppers(segment)
                for i0 in range(segment.first, segment.last, CHUNK):
                    n = min(CHUNK, segment.last - i0)
                    try:
                        u, v, a, rows, failed = step.advance(i0, n, u, v, a, 1, rates)
                    except SimulationError as exc:  # a contact solve that did not converge: name the scenario
                        raise SimulationError(f"{sc.source}: {exc}") from None
                    if failed >= 0:
                        i = i0 + failed + 1
                        raise SimulationError(f"{sc.source}: the state became non-finite at step {i} "
                                              f"(t = {i * sc.dt:.6g} s); check the parameters, or reduce dt")
                    record(segment, rows, np.arange(i0 + 1, i0 + n + 1))
                    bar.update(n)
        result = sink.finish(_shift_variables(shifts) if sc.following is not None else None,
                             {"every_step": json.dumps(peaks.state())})
    return result if out is None else xr.open_dataset(atomic.location(out), engine="h5netcdf")


def _with_probes(sc, segment, rows: dict, time: np.ndarray) -> dict:
    """The recorded rows with the signals at the probes (the rail deflection, Eq. 21 plus the static correction
    sum_w R(x_p, x_w) P_w) and at the subgrade points, on this segment's track at its origin (zero at a point
    outside the segment), and the segment's start on the line."""
    track, origin = segment.track, segment.origin
    N = len(track.omega)
    modal = rows["u"][:, len(sc.train.dofs):len(sc.train.dofs) + N]
    x = sc.train.x0[None, :] + sc.speed * time[:, None] - origin  # track coordinates of the wheels
    P = rows["P"]
    out = dict(rows)
    probes = np.array(sc.probes, dtype=float) - origin
    rail = np.zeros((len(time), probes.size))
    if probes.size:
        rail = modal @ track.shapes(probes)[0]
        if sc.correction:
            rail += np.einsum("ptw,tw->tp", track.residual(probes, x.ravel()).reshape(probes.size, *x.shape), P)
    out["rail"] = rail
    if sc.subgrade_points:
        points = np.array(sc.subgrade_points, dtype=float) - [origin, 0.0]
        inside = (points[:, 0] >= 0) & (points[:, 0] <= track.length)
        deflection, stress = (np.zeros((len(time), len(points))) for _ in range(2))
        if inside.any():
            px, depth = points[inside].T
            shape_d, shape_s = track.continuum_shapes(px, depth)
            deflection[:, inside], stress[:, inside] = modal @ shape_d, modal @ shape_s
            if sc.correction:
                for total, R in zip((deflection, stress), track.continuum_residual(px, depth, x.ravel())):
                    total[:, inside] += np.einsum("ptw,tw->tp", R.reshape(len(px), *x.shape), P)
        out["subgrade_d"], out["subgrade_s"] = deflection, stress
    if sc.sleeper_probes:
        nq = len(sc.train.dofs)
        s = track.nearest_sleepers(np.array(sc.sleeper_probes) - origin)
        sleeper, ballast = track.support_shapes(s)
        y_s, y_b = modal @ sleeper, modal @ ballast
        if sc.correction:
            R_s, R_b = (R.reshape(len(s), *x.shape) for R in track.support_residual(s, x.ravel()))
            y_s += np.einsum("ptw,tw->tp", R_s, P)
            y_b += np.einsum("ptw,tw->tp", R_b, P)
        k_f, c_f = (np.where(s >= 0, track.values[key][np.maximum(s, 0)], 0.0)
                    for key in ("subgrade.stiffness", "subgrade.damping"))
        out["sleeper"] = y_s
        out["ballast_acc"] = rows["acc"][:, nq:nq + N] @ ballast
        out["subgrade_force"] = k_f * y_b + c_f * (rows["vel"] @ ballast)
        out["sleeper_position"] = np.where(s >= 0, track.sleepers[np.maximum(s, 0)] + origin, np.nan)[None].repeat(
            len(time), axis=0)
    out["origin"] = np.full(len(time), origin)
    return out


def _shift_variables(shifts) -> dict:
    """The crossings of a following track: time, the new segment's start, the modal energy before and after."""
    time, origin, before, after = (np.array(column, dtype=float).reshape(-1) for column in zip(*shifts)) if shifts \
        else (np.zeros(0),) * 4
    return {"shift_time": (("shift",), time, {"units": "s"}),
            "shift_segment_start": (("shift",), origin, {"units": "m", "long_name": "line position of the new segment's start"}),
            "shift_energy_before": (("shift",), before, {"units": "J", "long_name": "modal energy of the track before the crossing"}),
            "shift_energy_after": (("shift",), after, {"units": "J", "long_name": "modal energy of the track after it"})}


class _Sink:
    """Collects the recorded rows: in memory (``file`` None), or appended in blocks to ``file``, a NetCDF file
    whose time dimension is unlimited. A block is written by a thread of its own while the run goes on (the
    compiled stepper releases the GIL): one block at a time, in order, a failure raised at the next block or
    at the end. ``close`` waits for the thread."""

    def __init__(self, sc, train, file):
        self.sc, self.train, self.file = sc, train, file
        self.rows, self.count = [], 0
        self.writer, self.writing = None, None

    def add(self, rows):
        self.rows.append(rows)
        if self.file is not None and sum(r["u"].nbytes for r in self.rows) > BLOCK_BYTES:
            self._flush()

    def _block(self, rows, first) -> xr.Dataset:
        rows = {key: np.concatenate([r[key] for r in rows]) for key in rows[0]}
        time = np.arange(first, first + len(rows["u"])) * self.sc.every * self.sc.dt
        return _dataset(self.sc, self.train, rows, time)

    def _flush(self):
        """The rows so far to the writer thread, after the block before it is written."""
        from concurrent.futures import ThreadPoolExecutor

        rows, first = self.rows, self.count
        self.rows, self.count = [], first + sum(len(r["u"]) for r in rows)
        self._written()
        self.writer = self.writer or ThreadPoolExecutor(1, thread_name_prefix="vtsgen-records")
        self.writing = self.writer.submit(self._write, rows, first)

    def _written(self):
        if self.writing is not None:
            self.writing.result()
            self.writing = None

    def _write(self, rows, first):
        import h5netcdf

        block = self._block(rows, first)
        if first == 0:
            to_netcdf(block, self.file, unlimited_dims=["time"])
            return
        with h5netcdf.File(self.file, "a") as f:
            f.resize_dimension("time", first + block.sizes["time"])
            for name, variable in block.variables.items():
                if "time" in variable.dims:
                    f.variables[name][first:] = variable.values

    def close(self):
        if self.writer is not None:
            self.writer.shutdown(wait=True)

    def finish(self, extra: dict | None, attrs: dict) -> xr.Dataset | None:
        """The Dataset when in memory; else the last block goes to the file, and None. ``extra``: variables
        without a time dimension, ``attrs``: attributes, both known at the end (a following track's crossings,
        the peaks over every step)."""
        import h5netcdf

        if self.file is None:
            ds = self._block(self.rows, 0)
            ds = ds.assign(extra) if extra else ds
            ds.attrs.update(attrs)
            return ds
        if self.rows:
            self._flush()
        self._written()
        if extra:
            to_netcdf(xr.Dataset(extra), self.file, mode="a")
        with h5netcdf.File(self.file, "a") as f:
            f.attrs.update(attrs)
        return None


def _dataset(sc, train, out, time) -> xr.Dataset:
    """The Dataset of a block of rows: u (vehicle DOFs, modal coordinates, residual deflections), acc, P, z, the
    signals at the probes and subgrade points, the segment's start."""
    nq, N = len(train.dofs), len(sc.track.omega)
    vehicles = [f"{k}:{name}" for k, name in enumerate(m.NAME for m in sc.modules)]
    coords = {"time": ("time", time, {"units": "s"}), "vehicle": vehicles, "carbody": list(train.carbodies),
              "wheel": list(train.wheels),
              "probe": ("probe", np.array(sc.probes, dtype=float), {"units": "m"}), "dof": list(train.dofs),
              "mode": np.arange(1, N + 1)}
    if sc.sleeper_probes:
        coords["sleeper_probe"] = ("sleeper_probe", np.array(sc.sleeper_probes), {"units": "m"})
    if sc.subgrade_points:
        coords["point"] = [f"x={a:g} m, depth={b:g} m" for a, b in sc.subgrade_points]
        coords["point_x"] = ("point", np.array([a for a, _ in sc.subgrade_points], dtype=float), {"units": "m"})
        coords["point_depth"] = ("point", np.array([b for _, b in sc.subgrade_points], dtype=float), {"units": "m"})
    attrs = {"scenario": sc.text, "vtsgen_version": version(), "formulation": sc.formulation,
             "initial": sc.initial, "static_correction": int(sc.correction),
             "contact": "compatibility" if sc.contact is None else "hertz",
             "extent": "section" if sc.following is None else "following",
             "window_start": sc.window.start, "window_end": sc.window.end, "window": sc.window.label,
             "window_after": sc.window.after,
             "speed": sc.speed, "dt": sc.dt, "every": sc.every, "sperling_window": sc.sperling_window,
             "carbody_points": json.dumps(list(sc.carbody_points)),
             "vehicle_models": json.dumps({m.NAME: m.TOPOLOGY_SHA256 for m in sc.modules}, sort_keys=True),
             "vehicle_modules": json.dumps({m.NAME: m.MODULE_SHA256 for m in sc.modules}, sort_keys=True)}
    if sc.following is not None:
        f = sc.following
        attrs.update(segment_length=f.length, segment_margin=f.margin, segment_shift=f.shift)
    if sc.contact is not None:
        attrs.update(hertz_constant=sc.contact.constant, wheel_radius=sc.contact.wheel_radius)
    variables = _variables(sc, train, out, time)
    variables["displacement"] = (("time", "dof"), out["u"][:, :nq], {"units": "m or rad"})
    variables["modal_coordinate"] = (("time", "mode"), out["u"][:, nq:nq + N], {
        "units": "kg^0.5 m", "long_name": "modal coordinates of the track" + (
            " segment in use" if sc.following is not None else "")})
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def _variables(sc, train, out, time) -> dict:
    """The signals of a block of rows as (dims, values, attrs), all that runtime.outputs.results.Peaks reads."""
    from runtime.outputs import window

    acc, P = out["acc"], out["P"]
    x = train.x0[None, :] + train.speed * time[:, None]  # wheel positions (time, wheel)
    owner = np.array([int(w.split(":", 1)[0]) for w in train.wheels])
    inside = window.masks(sc.window, train.x0, train.speed, time, owner, len(sc.modules))
    flag = {"units": "1", "long_name": f"1 where the sample counts for the indices, window {sc.window.label}"}
    variables = {
        "carbody_acceleration": (("time", "carbody"), acc[:, train.carbody_dof], {"units": "m/s^2"}),
        "carbody_pitch_acceleration": (("time", "carbody"), acc[:, train.carbody_pitch_dof], {"units": "rad/s^2"}),
        "wheel_load": (("time", "wheel"), P, {"units": "N", "long_name": "wheel-rail force, compression positive"}),
        "wheel_unloading_rate": (("time", "wheel"), (train.static_load - P) / train.static_load,
                                 {"units": "1", "long_name": "(P_static - P) / P_static"}),
        "wheel_displacement": (("time", "wheel"), out["z"], {"units": "m", "long_name": "wheel displacement, "
                               "downward, from static equilibrium on rigid smooth rail"}),
        "wheel_position": (("time", "wheel"), x, {"units": "m", "long_name": "wheel position, line coordinate"}),
        "rail_deflection": (("time", "probe"), out["rail"], {"units": "m"}),
        "in_window_wheel": (("time", "wheel"), inside.wheel.astype(np.int8), flag),
        "in_window_carbody": (("time", "carbody"), inside.vehicle[:, train.carbody_vehicle].astype(np.int8), flag),
        "carbody_vehicle": (("carbody",), np.asarray(train.carbody_vehicle), {"long_name": "vehicle index of the car body"}),
        "in_window_probe": (("time",), inside.probe.astype(np.int8), flag),
        "static_wheel_load": (("wheel",), train.static_load, {"units": "N"}),
        "wheel_start_position": (("wheel",), train.x0, {"units": "m", "long_name": "wheel position at t = 0"}),
    }
    if sc.following is not None:
        variables["segment_start"] = (("time",), out["origin"], {"units": "m", "long_name": "line position of the "
                                      "start of the track segment in use"})
    if sc.contact is not None:
        variables["contact_compression"] = (("time", "wheel"), out["delta"], {
            "units": "m", "long_name": "compression of the wheel-rail contact, <= 0 off the rail"})
    if sc.sleeper_probes:
        note = "modes plus the static correction" if sc.correction else "the retained modes only"
        variables["sleeper_displacement"] = (("time", "sleeper_probe"), out["sleeper"], {
            "units": "m", "note": note, "long_name": "sleeper displacement, downward"})
        variables["ballast_acceleration"] = (("time", "sleeper_probe"), out["ballast_acc"], {
            "units": "m/s^2", "note": "the modes", "long_name": "acceleration of the ballast mass under the sleeper, "
            "downward"})
        variables["subgrade_force"] = (("time", "sleeper_probe"), out["subgrade_force"], {
            "units": "N", "note": f"k_f y_b ({note}) + c_f y_b' (the modes)",
            "long_name": "force on the subgrade under the sleeper, downward (compression)"})
        variables["sleeper_position"] = (("time", "sleeper_probe"), out["sleeper_position"], {
            "units": "m", "long_name": "line position of the sleeper nearest the probe (NaN: off the segment)"})
    if sc.subgrade_points:
        note = "modes plus the static correction" if sc.correction else "the retained modes only"
        variables["subgrade_deflection"] = (("time", "point"), out["subgrade_d"], {"units": "m", "note": note})
        variables["subgrade_stress"] = (("time", "point"), out["subgrade_s"], {
            "units": "Pa", "long_name": "vertical stress, compression positive", "note": note})
    return variables
