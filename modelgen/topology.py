"""Declarative vehicle topology: read a TOML file, check every field, return a frozen description.

Geometry convention (vertical plane, z downward, offsets positive toward the front)::

        front  <-- x (offset s > 0)                      rear
        +-----------------------------------------------------+
        |              car body  (z_c, phi_c)                  |   point at s moves z_c + s*phi_c
        +-----------------------------------------------------+
             |  secondary (k2, c2)           |  secondary
        [ bogie (z_t, phi_t) ]          [ bogie ]                  bogie at offset l_t from the car-body centre
          |  primary (k1, c1) |           |       |
          O                   O           O       O              wheelsets at offset a from the bogie centre
        ===================== rail, z_w = track deflection + irregularity =========

A file describes one vehicle: one ``[carbody]`` on ``[[bogies]]`` (each with its ``wheelsets``),
or on ``[[wheelsets]]`` directly (a two-axle wagon without bogies), or an articulated unit:
several ``[[carbodies]]`` (each with an ``offset`` from the first car-body centre) and bogies
that name the car bodies they carry (``carbodies = [0, 1]``, a Jacobs bogie). All offsets of
bogies and top-level wheelsets are measured from the first car-body centre.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from modelgen.checks import join, known_keys, number, plausible, read_toml
from modelgen.errors import Collector

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,62}$")


@dataclass(frozen=True)
class Suspension:
    """A spring and a viscous damper in parallel, both sides of the vehicle together."""

    stiffness: float  # N/m
    damping: float  # N s/m


@dataclass(frozen=True)
class Carbody:
    path: str  # key path in the file: "carbody" or "carbodies[1]"
    offset: float  # m, centre from the first car-body centre
    mass: float  # kg
    pitch_inertia: float  # kg m^2


@dataclass(frozen=True)
class Wheelset:
    path: str  # "bogies[0].wheelsets[1]" or "wheelsets[0]"
    offset: float  # m from its bogie centre (in a bogie) or from the first car-body centre (top level)
    mass: float  # kg
    primary: Suspension | None  # top-level wheelsets only; in a bogie the bogie's primary applies
    carbody: int  # index of the car body a top-level wheelset is attached to


@dataclass(frozen=True)
class Bogie:
    path: str
    offset: float  # m from the first car-body centre
    mass: float
    pitch_inertia: float
    secondary: Suspension  # the whole bogie; shared equally between the car bodies it carries
    primary: Suspension  # per wheelset
    wheelsets: tuple[Wheelset, ...]
    carbodies: tuple[int, ...]  # indices of the car bodies it carries

    @property
    def pitches(self) -> bool:
        """A bogie pitches only when at least two wheelsets give its pitch a stiffness."""
        return len(self.wheelsets) >= 2


@dataclass(frozen=True)
class Topology:
    name: str
    description: str
    length: float  # m over couplers
    front: float  # m from the first car-body centre forward to the front end
    carbodies: tuple[Carbody, ...]
    bogies: tuple[Bogie, ...]
    wheelsets: tuple[Wheelset, ...]  # attached directly to a car body
    source: str  # file name, for messages
    sha256: str  # of the canonical content (sorted-key JSON of the parsed file)


def load(path: str | Path) -> Topology:
    """Read and check a topology file; raise :class:`modelgen.errors.InputError` listing every problem."""
    path = Path(path)
    c = Collector(str(path))
    data = read_toml(c, path, "topology")
    c.raise_if_any()
    return check(data, str(path))


def parse(text: str, source: str = "<topology>") -> Topology:
    """Check TOML text of a topology; see :func:`load`."""
    c = Collector(source)
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: an integer of over 4300 digits
        c.add("", f"is not valid TOML ({exc})", "correct the TOML syntax at the position named")
        c.raise_if_any()
    return check(data, source)


def check(data: dict, source: str) -> Topology:
    """Check the tables of a topology; raise :class:`modelgen.errors.InputError` listing every problem."""
    c = Collector(source)
    topology = _check(data, c, source)
    c.raise_if_any()
    return topology


def resolve(name_or_path: str | Path) -> Topology:
    """A bundled vehicle by name (``"double_deck_coach"``) or a topology file by path."""
    if isinstance(name_or_path, str) and name_or_path in bundled():
        return load(bundled()[name_or_path])
    return load(name_or_path)


def bundled_dir() -> Path:
    return Path(__file__).parent / "vehicles"


def bundled() -> dict[str, Path]:
    """The vehicles shipped with vtsgen: name -> topology file."""
    return {p.stem: p for p in sorted(bundled_dir().glob("*.toml"))}


def canonical_sha256(data: dict) -> str:
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


# --- checking -------------------------------------------------------------------------------------

_SUSPENSION_KEYS = {"stiffness": "N/m", "damping": "N s/m"}


def _keys(c: Collector, table, path: str, allowed: dict[str, bool]) -> bool:
    """``allowed`` maps each known key to whether it is required."""
    return known_keys(c, table, path or "top level", allowed, required={k for k, r in allowed.items() if r})


def _number(c: Collector, table: dict, path: str, key: str, unit: str, *, sign: str | None, default=None):
    """A finite number; ``sign`` is "positive", "nonnegative" or None."""
    value = plausible(c, join(path, key), number(c, table, path, key, unit, positive=sign is not None,
                                                 allow_zero=sign == "nonnegative"), unit)
    return default if value is None else value


def _suspension(c: Collector, table: dict, path: str, key: str) -> Suspension | None:
    where = join(path, key)
    if key not in table or not _keys(c, table[key], where, {k: True for k in _SUSPENSION_KEYS}):
        return None
    sub = table[key]
    k = _number(c, sub, where, "stiffness", "N/m", sign="positive")
    d = _number(c, sub, where, "damping", "N s/m", sign="nonnegative")
    return None if k is None or d is None else Suspension(k, d)


MAX_PARTS = {"carbodies": 32, "bogies": 64, "wheelsets": 64}  # per vehicle (wheelsets: per bogie or at the top)
MAX_WHEELSETS = 64  # per vehicle, in all its bogies


def _array(c: Collector, table: dict, path: str, key: str) -> list:
    if key not in table:
        return []
    value = table[key]
    if not isinstance(value, list) or not value:
        c.add(join(path, key), "must be a non-empty array of tables", f"write [[{join(path, key)}]] entries")
        return []
    if len(value) > MAX_PARTS[key]:
        c.add(join(path, key), f"has {len(value)} entries, more than a vehicle can ({MAX_PARTS[key]})",
              "model a long train as several vehicles in the scenario's [train] vehicles")
        return []
    return value


def _check(data: dict, c: Collector, source: str) -> Topology | None:
    _keys(c, data, "", {"vehicle": True, "carbody": False, "carbodies": False, "bogies": False, "wheelsets": False})

    vehicle = data.get("vehicle", {})
    name, description, length, front = None, "", None, None
    if _keys(c, vehicle, "vehicle", {"name": True, "description": False, "length": True, "front": False}):
        name = vehicle.get("name")
        if name is not None and (not isinstance(name, str) or not NAME_PATTERN.match(name)):
            c.add("vehicle.name", f"must match {NAME_PATTERN.pattern} (it becomes a module name), got {name!r}",
                  "use lower-case letters, digits and underscores, starting with a letter")
            name = None
        description = vehicle.get("description", "")
        if not isinstance(description, str):
            c.add("vehicle.description", f"must be a string, got {description!r}", "quote the text")
            description = ""
        length = _number(c, vehicle, "vehicle", "length", "m", sign="positive")
        front = _number(c, vehicle, "vehicle", "front", "m", sign="positive")

    carbodies = _check_carbodies(c, data)
    bogies = tuple(_check_bogie(c, b, f"bogies[{i}]", len(carbodies)) for i, b in enumerate(_array(c, data, "", "bogies")))
    wheelsets = tuple(_check_top_wheelset(c, w, f"wheelsets[{i}]", len(carbodies))
                      for i, w in enumerate(_array(c, data, "", "wheelsets")))
    if "bogies" not in data and "wheelsets" not in data:
        c.add("bogies", "the vehicle has no running gear", "add [[bogies]] with wheelsets, or [[wheelsets]] for a vehicle without bogies")

    total = sum(len(b.wheelsets) for b in bogies if b is not None) + len(wheelsets)
    if total > MAX_WHEELSETS:
        c.add("bogies", f"the vehicle has {total} wheelsets, more than one vehicle can ({MAX_WHEELSETS}; the "
              "derivation's cost grows with the cube of the DOFs: 256 wheelsets take about half a minute)",
              "model a long train as several vehicles in the scenario's [train] vehicles")
    if c.problems:
        return None
    if length is not None and front is None:
        front = 0.5 * length
    _check_geometry(c, carbodies, bogies, wheelsets, length, front)
    return Topology(name=name, description=description, length=length, front=front, carbodies=carbodies,
                    bogies=bogies, wheelsets=wheelsets, source=source, sha256=canonical_sha256(data))


def _check_carbodies(c: Collector, data: dict) -> tuple[Carbody, ...]:
    if "carbody" in data and "carbodies" in data:
        c.add("carbodies", "both [carbody] and [[carbodies]] are given", "use [carbody] for one car body, [[carbodies]] for an articulated unit")
        return ()
    if "carbody" in data:
        table = data["carbody"]
        if not _keys(c, table, "carbody", {"mass": True, "pitch_inertia": True}):
            return ()
        mass = _number(c, table, "carbody", "mass", "kg", sign="positive")
        inertia = _number(c, table, "carbody", "pitch_inertia", "kg m^2", sign="positive")
        return (Carbody("carbody", 0.0, mass, inertia),)
    result = []
    for i, table in enumerate(_array(c, data, "", "carbodies")):
        path = f"carbodies[{i}]"
        if not _keys(c, table, path, {"offset": i > 0, "mass": True, "pitch_inertia": True}):
            continue
        offset = _number(c, table, path, "offset", "m", sign=None, default=0.0)
        if i == 0 and offset != 0.0:
            c.add(f"{path}.offset", f"must be 0 (the first car-body centre is the reference), got {offset}",
                  "measure every offset from the first car-body centre and leave this one out")
        result.append(Carbody(path, offset, _number(c, table, path, "mass", "kg", sign="positive"),
                              _number(c, table, path, "pitch_inertia", "kg m^2", sign="positive")))
    if not result and "carbodies" not in data:
        c.add("carbody", "is missing", "add [carbody] with mass and pitch_inertia")
    return tuple(result)


def _carbody_refs(c: Collector, value, path: str, count: int) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        c.add(path, f"must be a non-empty array of car-body indices, got {value!r}", "write for example carbodies = [0, 1]")
        return (0,)
    bad = [v for v in value if not 0 <= v < max(count, 1)]
    if bad:
        c.add(path, f"names car bodies {bad} that do not exist (there are {count})", f"use indices 0 to {count - 1}")
    if len(set(value)) != len(value):
        c.add(path, "names a car body twice", "list each carried car body once")
    return tuple(value)


def _check_bogie(c: Collector, table, path: str, n_carbodies: int) -> Bogie | None:
    allowed = {"offset": True, "mass": True, "pitch_inertia": True, "secondary": True, "primary": True,
               "wheelsets": True, "carbodies": False}
    if not _keys(c, table, path, allowed):
        return None
    carried = _carbody_refs(c, table["carbodies"], f"{path}.carbodies", n_carbodies) if "carbodies" in table else (0,)
    wheelsets = []
    for i, w in enumerate(_array(c, table, path, "wheelsets")):
        wpath = f"{path}.wheelsets[{i}]"
        if _keys(c, w, wpath, {"offset": True, "mass": True}):
            wheelsets.append(Wheelset(wpath, _number(c, w, wpath, "offset", "m", sign=None),
                                      _number(c, w, wpath, "mass", "kg", sign="positive"), None, carried[0]))
    offsets = [w.offset for w in wheelsets if w.offset is not None]
    if len(set(offsets)) != len(offsets):
        c.add(f"{path}.wheelsets", f"two wheelsets at one offset ({sorted(offsets)})", "give each wheelset of the bogie its own offset")
    return Bogie(path, _number(c, table, path, "offset", "m", sign=None),
                 _number(c, table, path, "mass", "kg", sign="positive"),
                 _number(c, table, path, "pitch_inertia", "kg m^2", sign="positive"),
                 _suspension(c, table, path, "secondary"), _suspension(c, table, path, "primary"),
                 tuple(wheelsets), carried)


def _check_top_wheelset(c: Collector, table, path: str, n_carbodies: int) -> Wheelset | None:
    if not _keys(c, table, path, {"offset": True, "mass": True, "primary": True, "carbody": False}):
        return None
    carbody = 0
    if "carbody" in table:
        carbody = _carbody_refs(c, [table["carbody"]], f"{path}.carbody", n_carbodies)[0]
    return Wheelset(path, _number(c, table, path, "offset", "m", sign=None),
                    _number(c, table, path, "mass", "kg", sign="positive"),
                    _suspension(c, table, path, "primary"), carbody)


def _check_geometry(c: Collector, carbodies, bogies, wheelsets, length, front) -> None:
    """Every car body, bogie and wheelset inside the vehicle (between its front end, ``front`` ahead of
    the first car-body centre, and its rear end, ``length`` behind the front), wheelsets at distinct
    positions, and every car body supported at two distinct points at least."""
    if length is not None and front is not None:
        if not 0 < front < length:
            c.add("vehicle.front", f"puts the first car-body centre outside the vehicle (front = {front} m, "
                  f"length = {length} m)", f"give 0 < front < {length} (m from the first car-body centre to the front end)")
        else:
            parts = [(b.path, b.offset) for b in carbodies] + [(b.path, b.offset) for b in bogies]
            parts += [(w.path, b.offset + w.offset) for b in bogies for w in b.wheelsets]
            parts += [(w.path, w.offset) for w in wheelsets]
            for where, x in parts:
                if not front - length < x < front:
                    c.add(where, f"stands {x:g} m from the first car-body centre, outside the vehicle "
                          f"({front - length:g} to {front:g} m)",
                          "check the offset (bogies from the first car-body centre, wheelsets from their bogie), "
                          "or the vehicle's length and front")
    positions: dict[float, str] = {}
    for where, x in [(w.path, b.offset + w.offset) for b in bogies for w in b.wheelsets] + [(w.path, w.offset) for w in wheelsets]:
        key = round(x, 9)
        if key in positions:
            c.add(where, f"stands at the same position ({x} m) as {positions[key]}", "give each wheelset its own position along the vehicle")
        positions[key] = where
    for i, body in enumerate(carbodies):
        supports = {round(b.offset, 9) for b in bogies if i in b.carbodies} | {round(w.offset, 9) for w in wheelsets if w.carbody == i}
        if len(supports) < 2:
            c.add(body.path, f"rests on {len(supports)} support point(s) {sorted(supports)}: its pitch has no support",
                  "carry each car body on at least two bogies or wheelsets at different offsets")
