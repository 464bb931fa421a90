"""Scenario files: a train, a track, an irregularity, a solver and the outputs, checked in one pass.

A scenario is given as a path, as TOML text, or as a dict of the same tables::

    [train]       vehicles = [...] (front to back), speed_kmh, start
    [track]       model = "beam" | "fe" and that model's keys, static_correction = true | false
    [irregularity] kind = "none" | "harmonic" | "dip" | "psd" | "file" and its keys
    [contact]     model = "compatibility" | "hertz", wheel_radius, hertz_constant
    [solver]      dt, duration, formulation = "full" | "paper", initial = "static" | "rest", beta, gamma
    [output]      probes = [x, ...], every = N, carbody_points = [l_p, ...], sperling_window,
                  subgrade_points = [[x, depth], ...] (FE track), window = [x_start, x_end]
    [parameters]  "<vehicle name>.<PARAMETER>" = value   (overrides for every car of that type)

Every problem of the file is reported at once (:class:`modelgen.errors.InputError`).
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from modelgen.checks import known_keys, number, plausible, read_text, whole
from modelgen.errors import Collector, InputError, Problem
from runtime.irregularity import check_covers
from runtime.outputs import window as window_module
from runtime.train import assemble

TABLES = {"train": True, "track": True, "irregularity": False, "contact": False, "solver": True, "output": False,
          "parameters": False}
POINTS_PER_PERIOD = 10  # dt must resolve the highest retained track mode with this many steps
MAX_VEHICLES = 1000  # cars in a train
MAX_STEPS = 10**9  # steps of a run
MAX_RECORD_BYTES = 64 * 2**30  # the recorded time series of a run


@dataclass(frozen=True, eq=False)
class Scenario:
    data: dict  # the tables as read, for derived scenarios (sweeps, sensitivities)
    text: str  # the scenario as given (TOML), or its JSON for a dict
    source: str
    base_dir: Path
    vehicles: tuple[str, ...]  # as given in [train] vehicles
    modules: tuple  # generated NumPy module per car
    parameters: tuple[np.ndarray, ...]  # per car, overrides applied
    speed: float  # m/s
    start: float
    track: object  # a runtime.tracks.ModalTrack
    irregularity: object
    dt: float
    duration: float
    formulation: str  # "full" | "paper"
    initial: str  # "static" | "rest"
    correction: bool  # the static correction of the modal track (residual flexibility)
    contact: object  # None: displacement compatibility (the paper); else a runtime.step.contact.Hertz
    window: object  # runtime.outputs.window.Window: where the indices count
    beta: float
    gamma: float
    probes: tuple[float, ...]
    every: int
    carbody_points: tuple[float, ...]  # offsets from the car-body centre for the acceleration at a point (Eq. 19)
    subgrade_points: tuple[tuple[float, float], ...]  # (x, depth below the top of the continuum), FE track only
    sperling_window: float  # s, record length of the Sperling index
    following: object = None  # runtime.tracks.following.FollowingTrack of a track without ends; ``track`` is then
    # the model of its first segment
    sleeper_probes: tuple[float, ...] = ()  # the sleepers nearest these positions (ballasted track)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def step_seconds(self) -> float:
        """About the compiled step's cost on this kind of machine (benchmarks/simulate_steps.py: 95 us for 32 wheels
        and 200 modes): a constant, the W x W Gram matrices (3 W^2 N multiply-adds), the W x W solve (W^3) and the
        shapes at the wheels (W N)."""
        return step_cost(len(self.train.wheels), len(self.track.omega))

    @property
    def record_bytes(self) -> int:
        """About the size of the run's records (the time series of the results file), bytes."""
        columns = (len(self.train.dofs) + len(self.track.omega) + len(self.probes) + 5 * len(self.train.wheels)
                   + 2 * len(self.modules) + 3 * len(self.sleeper_probes) + 2 * len(self.subgrade_points))
        return 8 * (self.steps // self.every + 1) * columns

    @cached_property
    def train(self):
        """The cars placed nose to tail, their matrices stacked (runtime.train.Train)."""
        return assemble([m.NAME for m in self.modules], self.modules, self.parameters, self.speed, self.start)

    def run_positions(self) -> np.ndarray:
        """Track positions the wheels pass during the run, at the step's spacing V dt (m)."""
        x0 = self.train.x0
        spacing = self.speed * self.dt
        return np.arange(x0.min(), x0.max() + self.speed * self.duration + 0.5 * spacing, spacing)

    def replaced(self, changes: dict[str, object]) -> "Scenario":
        """A new scenario with dotted keys replaced (``"train.speed_kmh"``, ``"parameters.<vehicle>.<P>"``,
        ``"track.layers[0].youngs_modulus"``: an array of tables by its index)."""
        data = copy.deepcopy(self.data)
        for key, value in changes.items():
            table, _, rest = key.partition(".")
            if table == "parameters":
                data.setdefault("parameters", {})[rest] = value
                continue
            node = data.setdefault(table, {})
            *parents, last = rest.split(".")
            for part in parents:
                name, _, index = part.partition("[")
                node = node.setdefault(name, {}) if not index else node[name][int(index[:-1])]
            node[last] = value
        return from_dict(data, self.source, self.base_dir)


def load(scenario) -> Scenario:
    """A path, TOML text or dict; see the module docstring."""
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, dict):
        return from_dict(scenario, "<scenario>", Path.cwd())
    if isinstance(scenario, Path) or (isinstance(scenario, str) and "\n" not in scenario):
        path = Path(scenario)  # one line is a path (TOML text of a scenario has several)
        c = Collector(str(path))
        text = read_text(c, path, "scenario")
        c.raise_if_any()
        return from_text(text, str(path), path.parent)
    return from_text(scenario, "<scenario>", Path.cwd())


def from_text(text: str, source: str, base_dir: Path) -> Scenario:
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: an integer of over 4300 digits
        raise InputError(source, [Problem("", f"is not valid TOML ({exc})", "correct the TOML syntax at the position named")])
    return from_dict(data, source, base_dir, text)


def from_dict(data: dict, source: str, base_dir: Path, text: str | None = None) -> Scenario:
    c = Collector(source)
    known_keys(c, data, "", TABLES, required={k for k, r in TABLES.items() if r})
    train = data.get("train", {})
    modules, names = _train(c, train, base_dir)
    speed_kmh = number(c, train, "train", "speed_kmh", "km/h", positive=True) if isinstance(train, dict) else None
    start = number(c, train, "train", "start", "m", default=0.0) if isinstance(train, dict) else None
    parameters = _parameters(c, data.get("parameters", {}), modules, names)
    track, correction, extent = _track(c, data.get("track", {}))
    irregularity = _irregularity(c, data.get("irregularity", {"kind": "none"}), base_dir)
    contact = _contact(c, data.get("contact", {}))
    solver = _solver(c, data.get("solver", {}))
    if contact is not None and isinstance(data.get("solver"), dict) and data["solver"].get("formulation") == "paper":
        c.add("solver.formulation", '"paper" applies to the compatibility contact only: with Hertz contact the wheels '
              "are degrees of freedom and the moving contact point is exact", 'leave formulation out with [contact] '
              'model = "hertz", or use model = "compatibility" to reproduce the paper')
    probes, every, points, sperling_window, subgrade, window, sleepers = _output(c, data.get("output", {}), track,
                                                                                extent is not None)
    c.raise_if_any()

    speed = speed_kmh / 3.6
    dt, duration, formulation, initial, beta, gamma = solver
    assembled = assemble(names, modules, parameters, speed, start)
    _carbody_points(c, points, assembled)
    x0 = assembled.x0
    following = None
    if extent is not None:  # a track without ends: the segment that follows this train
        following = _following(c, track, extent, x0, speed, dt)
        c.raise_if_any()
        track = following.track(0)
    _time_step(c, dt, speed, track, irregularity, modules, parameters, contact, assembled)
    if duration is None and following is not None:
        c.add("solver.duration", "is needed on a following track: the line has no end",
              "give the duration of the run in s, e.g. duration = 10.0")
    elif duration is None:  # until the last wheel has left the section
        duration = (track.length - float(x0.min())) / speed
        if duration <= 0:
            c.add("train.start", "the train has left the track section at t = 0", "start the train before the section's end")
    c.raise_if_any()
    if hasattr(irregularity, "covering"):  # a random sample long enough for the run
        irregularity = irregularity.covering(float(x0.max() - x0.min()) + speed * duration)
    check_covers(irregularity, float(x0.min()), float(x0.max()) + speed * duration, c, "irregularity")
    steps = int(round(duration / dt)) if duration / dt < 2 * MAX_STEPS else 2 * MAX_STEPS
    size = 8 * (steps // every + 1) * (sum(len(m.DOFS) for m in modules) + len(track.omega) + len(probes)
                                       + 5 * len(x0) + 2 * len(modules) + 3 * len(sleepers) + 2 * len(subgrade))
    if steps > MAX_STEPS:
        c.add("solver.duration", f"asks for {steps:.3g} steps of {dt:g} s, more than {MAX_STEPS:.0e}",
              "give a larger dt or a shorter duration")
    elif size > MAX_RECORD_BYTES:
        c.add("output.every", f"would record {size / 2**30:.0f} GiB of time series, more than "
              f"{MAX_RECORD_BYTES // 2**30} GiB", "keep fewer samples (a larger every) or fewer modes and probes")
    else:
        _resources(c, track, assembled, steps, following is not None)
    if steps < 1:
        c.add("solver.duration", f"{duration:g} s is shorter than one step of {dt:g} s",
              "give a duration of at least one step, or leave it out (until the train has left the section)")
    elif every > steps:
        c.add("output.every", f"keeps every {every}-th step of a run of {steps} steps: only the initial state",
              f"give every <= {steps}, or a longer [solver] duration")
    if window is None and following is not None:
        window = window_module.default_following(x0, speed, duration, assembled)
    elif window is None:
        window = window_module.default(track.length, x0, speed, duration)
    elif 1 <= steps and every <= steps:  # a window given that leaves nothing to count is bad input; the default is noted
        window_module.check(c, window, x0, speed, np.arange(steps // every + 1) * every * dt,
              [f"{k}:{w}" for k, m in enumerate(modules) for w in m.WHEELS], [f"{k}:{n}" for k, n in enumerate(names)])
    c.raise_if_any()
    return Scenario(data=data, text=text if text is not None else json.dumps(data, sort_keys=True, indent=1),
                    source=source, base_dir=base_dir, vehicles=tuple(train["vehicles"]), modules=tuple(modules),
                    parameters=tuple(parameters), speed=speed, start=start, track=track, irregularity=irregularity,
                    dt=dt, duration=duration, formulation=formulation, initial=initial, correction=correction,
                    contact=contact,
                    window=window, beta=beta, gamma=gamma, probes=probes, every=every, carbody_points=points,
                    sperling_window=sperling_window, subgrade_points=subgrade, following=following,
                    sleeper_probes=sleepers)


MAX_SECONDS = 7 * 24 * 3600.0  # a run estimated to take longer is refused
MAX_DENSE_BYTES = 4 * 2**30  # the static start's dense system at most


def step_cost(wheels: int, modes: int) -> float:
    """s: about one compiled step (Scenario.step_seconds)."""
    return 5e-6 + 1.5e-10 * (3 * wheels**2 * modes + wheels**3) + 1e-9 * wheels * modes


def _resources(c: Collector, track, train, steps: int, following: bool) -> None:
    """Refuse before any work what would not finish or fit: the static start's dense system over every unknown
    (MAX_DENSE_BYTES), a run of more than MAX_SECONDS by the step's cost estimate."""
    modes = len(track.omega)  # known: the time step's check has read them
    unknowns = len(train.dofs) + modes + 2 * len(train.wheels)
    dense = 3 * 8 * unknowns**2
    if dense > MAX_DENSE_BYTES:
        c.add("track.modes", f"{modes} modes make the static start solve a dense system of {unknowns} unknowns, "
              f"about {dense / 2**30:.3g} GiB", "keep fewer modes ([track] modes), or a shorter train (the segment "
              "holds the whole train)" if following else "keep fewer modes, or a following track (extent = "
              "\"following\"), whose segment needs far fewer")
        return
    seconds = steps * step_cost(len(train.wheels), modes)
    if seconds > MAX_SECONDS:
        c.add("solver.duration", f"asks for about {steps:.3g} steps x {step_cost(len(train.wheels), modes) * 1e6:.3g} us "
              f"({len(train.wheels)} wheels, {modes} modes) = {seconds / 86400:.3g} days", "give a shorter run, a larger "
              "dt, fewer modes or a shorter train (a sweep spreads many runs over a cluster)")


def _time_step(c: Collector, dt: float, speed: float, track, irregularity, modules, parameters, contact,
               train) -> None:
    """The step resolves with POINTS_PER_PERIOD steps the highest retained track mode, the highest natural
    frequency of each vehicle on rigid track (its DOFs with the wheels held), with Hertz contact that of a
    wheel on its linearised contact spring over rigid rail, and the passage of a wheel over the shortest
    wavelength of the track (two mode spacings of the beam, two rail elements of the FE track) and of the
    irregularity."""
    import scipy.linalg

    fix = f"({POINTS_PER_PERIOD} steps per period)"
    periods = [(2 * math.pi / float(np.max(track.omega)), "the highest retained track mode", "or keep fewer modes")]
    for name in dict.fromkeys(m.NAME for m in modules):
        k = [m.NAME for m in modules].index(name)
        K, M = modules[k].stiffness_matrix(parameters[k]), modules[k].mass_matrix(parameters[k])
        omega = math.sqrt(float(scipy.linalg.eigh(K, M, eigvals_only=True).max()))
        periods.append((2 * math.pi / omega, f"the vehicle {name} on rigid track (its highest natural frequency)",
                        "or check its suspension values"))
    if contact is not None:
        from runtime.step.contact import contact_frequency

        periods.append((2 * math.pi / contact_frequency(contact, train.static_load, train.wheel_mass),
                        "a wheel on its Hertz contact spring over rigid rail", "or check contact.hertz_constant"))
    shortest = getattr(track, "shortest_wavelength", math.inf)
    periods.append((shortest / speed, f"a wheel's passage over the track's shortest wavelength ({shortest:.3g} m)",
                    "or lower the speed"))
    wave = getattr(irregularity, "shortest_wavelength", math.inf)
    periods.append((wave / speed, f"a wheel's passage over the irregularity's shortest wavelength ({wave:.3g} m)",
                    "or lower the speed"))
    for period, what, other in periods:
        if dt > period / POINTS_PER_PERIOD:
            c.add("solver.dt", f"{dt} s is too coarse for {what}: {1 / period:.1f} Hz, period {period:.3g} s",
                  f"use dt <= {period / POINTS_PER_PERIOD:.3g} s {fix}, {other}")


def check_segment(sc: Scenario, track, origin: float) -> None:
    """A following track's segment model met during the run (one that holds a zone): its highest retained mode
    must be resolved by the time step like the first segment's (InputError otherwise)."""
    c = Collector(sc.source)
    period = 2 * math.pi / float(np.max(track.omega))
    if sc.dt > period / POINTS_PER_PERIOD:
        c.add("solver.dt", f"{sc.dt} s is too coarse for the highest retained track mode of the segment from "
              f"{origin:g} m: {1 / period:.1f} Hz, period {period:.3g} s",
              f"use dt <= {period / POINTS_PER_PERIOD:.3g} s ({POINTS_PER_PERIOD} steps per period), or keep fewer modes")
    c.raise_if_any()


def _train(c: Collector, train, base_dir: Path):
    from runtime import vehicles

    if not known_keys(c, train, "train", {"vehicles": True, "speed_kmh": True, "start": False},
                      required={"vehicles", "speed_kmh"}):
        return [], []
    specs = train.get("vehicles", [])
    if not isinstance(specs, list) or not specs or not all(isinstance(s, str) for s in specs) \
            or len(specs) > MAX_VEHICLES:
        shown = repr(specs) if len(repr(specs)) < 80 else f"{repr(specs)[:60]}... ({len(specs)} entries)"
        c.add("train.vehicles", f"must be an array of 1 to {MAX_VEHICLES} vehicle names or topology paths, got {shown}",
              'write for example vehicles = ["china_star_power_car", "double_deck_coach"]')
        return [], []
    modules = []
    for i, spec in enumerate(specs):
        try:
            modules.append(vehicles.load(spec, base_dir))
        except InputError as exc:
            for p in exc.problems:
                where = f"train.vehicles[{i}]" + (f" ({exc.source}: {p.path})" if p.path else "")
                c.add(where, p.message, p.fix)
    if len(modules) != len(specs):
        return [], []
    first = {}
    for i, m in enumerate(modules):  # a name stands for one vehicle: overrides and results go by name
        j = first.setdefault(m.NAME, i)
        if modules[j].TOPOLOGY_SHA256 != m.TOPOLOGY_SHA256:
            c.add(f"train.vehicles[{i}]", f"{specs[i]!r} is a vehicle named {m.NAME!r}, like the different vehicle "
                  f"{specs[j]!r} of train.vehicles[{j}]", "give each vehicle its own vehicle.name in its topology file")
            return [], []
    return modules, [m.NAME for m in modules]


def _parameters(c: Collector, table, modules, names) -> list[np.ndarray]:
    values = [np.array(m.DEFAULTS, dtype=float) for m in modules]
    if not isinstance(table, dict):
        c.add("parameters", "must be a table", 'write [parameters] with keys "<vehicle>.<PARAMETER>" = value')
        return values
    for key, value in table.items():
        where = f'parameters."{key}"'
        vehicle, _, name = key.partition(".")
        if vehicle not in names:
            c.add(where, f"names vehicle '{vehicle}', which is not in the train ({', '.join(sorted(set(names)))})",
                  "use '<vehicle name>.<PARAMETER>' with a vehicle of [train] vehicles")
            continue
        module = modules[names.index(vehicle)]
        if name not in module.PARAMETERS:
            c.add(where, f"'{name}' is not a parameter of {vehicle}",
                  f"use one of: {', '.join(module.PARAMETERS)}")
            continue
        unit = module.UNITS[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            c.add(where, f"must be a finite number, got {value!r}", f"give the value in {unit}")
            continue
        if (unit != "m" and value <= 0 and unit != "N s/m") or value < 0 and unit == "N s/m":
            c.add(where, f"must be {'>= 0' if unit == 'N s/m' else 'positive'}, got {value}", f"give the value in {unit}")
            continue
        if plausible(c, where, float(value), unit) is None:
            continue
        for k, n in enumerate(names):
            if n == vehicle:
                values[k][module.PARAMETERS.index(name)] = float(value)
    if not c.problems:
        from runtime import vehicles

        for name in dict.fromkeys(names):  # each type once
            k = names.index(name)
            overridden = [key for key in table if key.partition(".")[0] == name]
            where = ", ".join(f'parameters."{key}"' for key in overridden) if overridden else f"train.vehicles[{k}]"
            vehicles.check(c, where, modules[k], values[k])
    return values


def _track(c: Collector, table):
    """(the modal track, whether the static correction is on, the extent): ``static_correction`` and the extent
    keys are read here (runtime/tracks/following.py), the model's own keys by its module. On a following track
    the model is a template whose length and modes are settled once the train is known (:func:`_following`),
    and the extent is (margin, shift, the given length or None, the given modes or None)."""
    from runtime.tracks import following

    if not isinstance(table, dict):
        c.add("track", "must be a table", 'write [track] with model = "beam" and its keys')
        return None, True, None
    table = dict(table)
    correction = table.pop("static_correction", True)
    if not isinstance(correction, bool):
        c.add("track.static_correction", f"must be true or false, got {correction!r}",
              "write static_correction = true (the wheels feel the track's whole static flexibility) or false "
              "(the retained modes only, as in the paper)")
        correction = True
    extent, margin, shift, table = following.read(c, table)
    moving = extent == "following"
    model = table.get("model")
    if model == "beam":
        from runtime.tracks import beam

        track = beam.from_table(table, c, "track", following=moving)
    elif model == "fe":
        from runtime.tracks import fe

        track = fe.from_table(table, c, "track", following=moving)
    elif model == "ballasted":
        from runtime.tracks import ballasted

        track = ballasted.from_table(table, c, "track", following=moving)
    else:
        c.add("track.model", f"must be \"beam\", \"fe\" or \"ballasted\", got {model!r}",
              'write model = "beam" (analytic), "fe" (the paper\'s FE section) or "ballasted" (rail, sleepers, ballast '
              'and subgrade)')
        return None, correction, None
    return track, correction, (margin, shift) if moving else None


def _following(c: Collector, template, extent, x0, speed: float, dt: float):
    """The FollowingTrack of a run (runtime/tracks/following.py): the segment's model at its length, with the
    beam's modes the given number or one per metre of the segment."""
    import dataclasses

    from runtime.tracks import following
    from runtime.tracks.beam import BeamTrack

    margin, shift = extent
    span, rear = float(x0.max() - x0.min()), float(x0.min())
    if isinstance(template, BeamTrack):
        def segment(length):
            modes = template.modes or max(1, math.ceil(following.MODES_PER_METRE * length))
            return dataclasses.replace(template, length=length, modes=modes)

        return following.build(c, segment, (), margin, shift, template.length, span, rear, speed, dt, 1.0)
    from runtime.tracks.ballasted import BallastedTrack
    from runtime.tracks.ballasted import segment as ballasted_segment
    from runtime.tracks.fe import input as fe_input

    make = (lambda length: ballasted_segment(template, length)) if isinstance(template, BallastedTrack) else \
        (lambda length: fe_input.segment(c, template, length))
    return following.build(c, make, template.zones, margin, shift, template.length, span, rear, speed, dt,
                           template.sleeper_spacing)


def _irregularity(c: Collector, table, base_dir: Path):
    from runtime import irregularity

    return irregularity.from_table(table, c, "irregularity", base_dir)


def _contact(c: Collector, table):
    from runtime.step import contact

    return contact.from_table(table, c, "contact")


def _solver(c: Collector, table):
    if not known_keys(c, table, "solver", {"dt": True, "duration": False, "formulation": False, "initial": False,
                                           "beta": False, "gamma": False}, required={"dt"}):
        return None, None, None, None, None, None
    dt = number(c, table, "solver", "dt", "s", positive=True)
    duration = number(c, table, "solver", "duration", "s", positive=True)
    formulation = table.get("formulation", "full")
    if formulation not in ("paper", "full"):
        c.add("solver.formulation", f"must be \"full\" or \"paper\", got {formulation!r}",
              'write "full" (the wheel follows the moving contact point, the default) or "paper" (Eqs. 11-14 as '
              'printed, for reproducing the paper)')
    initial = table.get("initial", "static")
    if initial not in ("static", "rest"):
        c.add("solver.initial", f"must be \"static\" or \"rest\", got {initial!r}",
              'write "static" (the train starts in the static equilibrium of the coupled system, the default) or '
              '"rest" (the loads applied as a step to an undeformed track)')
    beta = number(c, table, "solver", "beta", "1", positive=True, default=0.25)
    gamma = number(c, table, "solver", "gamma", "1", positive=True, default=0.5)
    # the unconditionally stable, second-order members of the Newmark family: gamma = 1/2, 1/4 <= beta <= 1/2
    if beta is not None and not 0.25 - 1e-12 <= beta <= 0.5 + 1e-12:
        c.add("solver.beta", f"beta = {beta} is outside 1/4 <= beta <= 1/2: below 1/4 the scheme is only conditionally "
              "stable, above 1/2 its period error grows without gain", "use beta = 0.25 (average acceleration, the "
              "default) or another value from 0.25 to 0.5")
    if gamma is not None and abs(gamma - 0.5) > 1e-12:
        c.add("solver.gamma", f"gamma = {gamma} is not 1/2: gamma > 1/2 damps the response numerically and makes the "
              "scheme first order, gamma < 1/2 makes it unstable", "use gamma = 0.5 (the default)")
    return dt, duration, formulation, initial, beta, gamma


def _carbody_points(c: Collector, points, train) -> None:
    """Each offset (from a car body's centre, positive toward the front) on every car body: within its vehicle."""
    bodies = dict.fromkeys((train.modules[k], body.split(":", 1)[1], float(centre)) for body, k, centre in
                           zip(train.carbodies, train.carbody_vehicle, train.carbody_offset))
    span = {body: (-(m.LENGTH - m.FRONT) - centre, m.FRONT - centre) for m, body, centre in bodies}
    for i, offset in enumerate(points):
        outside = [body for body, (low, high) in span.items() if not low <= offset <= high]
        if not math.isfinite(offset) or outside:
            c.add(f"output.carbody_points[{i}]", f"{offset} m is not on the car body {', '.join(outside) or 'of a vehicle'}",
                  "give offsets from each car body's centre within its vehicle (" + ", ".join(
                      f"{body} {low:g} to {high:g} m" for body, (low, high) in span.items()) + ")")
    c.raise_if_any()


def _output(c: Collector, table, track, line: bool = False):
    """The [output] table; on a following track (``line``) positions are line coordinates, anywhere."""
    if not known_keys(c, table, "output", {"probes": False, "every": False, "carbody_points": False,
                                           "sperling_window": False, "subgrade_points": False, "window": False,
                                           "sleeper_probes": False}):
        return (), 1, (), 5.0, (), None, ()
    probes = table.get("probes", [])
    if not isinstance(probes, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in probes):
        c.add("output.probes", f"must be an array of positions in m, got {probes!r}", "write for example probes = [60.0]")
        probes = []
    if track is not None:
        for i, x in enumerate(probes):
            if line and not math.isfinite(x):
                c.add(f"output.probes[{i}]", f"must be a finite position on the line, got {x}", "give it in m")
            elif not line and not 0.0 <= x <= track.length:
                c.add(f"output.probes[{i}]", f"{x} m is outside the track section 0..{track.length} m",
                      "put every probe on the section")
    every = whole(c, table, "output", "every", minimum=1, maximum=10**9, default=1,
                  fix="write every = 1 to keep every step") or 1
    points = table.get("carbody_points", [])
    if not isinstance(points, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in points):
        c.add("output.carbody_points", f"must be an array of offsets in m, got {points!r}",
              "write for example carbody_points = [8.0, -8.0] (from the car-body centre, positive toward the front)")
        points = []
    sperling = number(c, table, "output", "sperling_window", "s", positive=True, default=5.0)
    subgrade = table.get("subgrade_points", [])
    fix = "write for example subgrade_points = [[44.0, 0.35]] (x and depth below the top of the continuum, m)"
    if not isinstance(subgrade, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
            for p in subgrade):
        c.add("output.subgrade_points", f"must be an array of [x, depth] pairs, got {subgrade!r}", fix)
        subgrade = []
    elif subgrade and track is not None and not hasattr(track, "continuum_shapes"):
        c.add("output.subgrade_points", "needs a track with a subgrade", 'use [track] model = "fe", or leave the key out')
        subgrade = []
    elif track is not None:
        depth = sum(layer.thickness for layer in getattr(track, "layers", ()))
        for i, (x, d) in enumerate(subgrade):
            if not ((line and math.isfinite(x)) or 0.0 <= x <= track.length) or not 0.0 <= d <= depth:
                c.add(f"output.subgrade_points[{i}]", f"({x}, {d}) is outside the section (0..{track.length} m, "
                      f"depth 0..{depth:g} m)", fix)
    window = window_module.from_table(c, table, None if line else track) if track is not None else None
    sleepers = table.get("sleeper_probes", [])
    fix = "write for example sleeper_probes = [30.0] (m: the sleeper nearest each position)"
    if not isinstance(sleepers, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and math.isfinite(x) for x in sleepers):
        c.add("output.sleeper_probes", f"must be an array of finite positions in m, got {sleepers!r}", fix)
        sleepers = []
    elif sleepers and track is not None and not hasattr(track, "support_shapes"):
        c.add("output.sleeper_probes", "needs a track with sleepers and ballast", 'use [track] model = "ballasted", or '
              "leave the key out")
        sleepers = []
    elif track is not None and not line:
        for i, x in enumerate(sleepers):
            if not 0.0 <= x <= track.length:
                c.add(f"output.sleeper_probes[{i}]", f"{x} m is outside the track section 0..{track.length} m", fix)
    return (tuple(float(x) for x in probes), every, tuple(float(x) for x in points), sperling,
            tuple((float(x), float(d)) for x, d in subgrade), window, tuple(float(x) for x in sleepers))
