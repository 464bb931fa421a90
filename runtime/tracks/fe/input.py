"""Checking a scenario's ``[track] model = "fe"`` table into an :class:`~runtime.tracks.fe.track.FETrack`:
every problem at once (a :class:`modelgen.errors.Collector`), nothing solved yet."""

from __future__ import annotations

import difflib
import math

from runtime.tracks.fe.track import FETrack, Layer, Zone

MAX_DOFS = 1_000_000  # a finer mesh is refused as bad input (memory)
DEFAULT_BEARING_WIDTH = 0.3  # m, a concrete monoblock sleeper's base is roughly this wide
ENDS = ("fixed", "rollers")

TRACK_KEYS = {"model": "", "length": "m", "element_size": "m", "width": "m", "modes": "1", "max_frequency": "Hz",
              "damping_ratio": "1", "rayleigh": "[1/s, s]", "ends": "", "rail": "", "pads": "", "sleepers": "",
              "layers": "", "zones": ""}
RAIL_KEYS = {"bending_stiffness": "N m^2", "mass_per_length": "kg/m"}
PAD_KEYS = {"stiffness": "N/m", "damping": "N s/m", "spacing": "m"}
SLEEPER_KEYS = {"mass": "kg", "bearing_width": "m"}
LAYER_KEYS = {"name": "", "thickness": "m", "youngs_modulus": "Pa", "poisson_ratio": "1", "density": "kg/m^3"}
ZONE_KEYS = {"layer": "", "start": "m", "end": "m", "youngs_modulus": "Pa", "poisson_ratio": "1",
             "density": "kg/m^3"}


def from_table(table: dict, c, path: str = "track", following: bool = False) -> FETrack | None:
    """Check a scenario's ``[track]`` table with ``model = "fe"``; problems go to the collector ``c``.

    Returns the track (no eigen-solve yet: the modes are computed or read from the cache on first
    use), or None when the collector holds a problem. On a following track (``following``) ``length`` is the
    segment's and optional (None when not given), the zones are in line coordinates, anywhere, and the mesh's
    size is checked per segment (:func:`segment`).
    """
    from modelgen.checks import join, known_keys, number, whole

    before = len(c.problems)
    required = {"element_size", "width", "ends", "rail", "pads", "sleepers", "layers"} | (set() if following else {"length"})
    if not known_keys(c, table, path, TRACK_KEYS, required=required):
        return None
    length = number(c, table, path, "length", "m", positive=True)
    h = number(c, table, path, "element_size", "m", positive=True)
    width = number(c, table, path, "width", "m", positive=True)
    ends = table.get("ends")
    if ends is not None and ends not in ENDS:
        c.add(join(path, "ends"), f"must be \"fixed\" or \"rollers\", got {ends!r}",
              "write ends = \"rollers\" (vertical sliding) or ends = \"fixed\"")
    modes = max_frequency = damping = rayleigh = None
    if _one_of(c, table, path, "modes", "max_frequency", "modes = 200 or max_frequency = 150.0"):
        if "modes" in table:
            modes = whole(c, table, path, "modes", minimum=1, maximum=MAX_DOFS,
                          fix="give the number of modes to keep, e.g. modes = 200")
        else:
            max_frequency = number(c, table, path, "max_frequency", "Hz", positive=True)
    if _one_of(c, table, path, "damping_ratio", "rayleigh", "damping_ratio = 0.05 or rayleigh = [alpha, beta]"):
        if "damping_ratio" in table:
            damping = number(c, table, path, "damping_ratio", "1", positive=True, allow_zero=True)
            if damping is not None and damping >= 1:
                c.add(join(path, "damping_ratio"), f"must be below 1 (critical damping), got {damping}",
                      "give a ratio of critical damping, e.g. 0.05")
                damping = None
        else:
            rayleigh = _rayleigh(c, table["rayleigh"], join(path, "rayleigh"))

    rail = _subtable(c, table, path, "rail", RAIL_KEYS, {"bending_stiffness": False, "mass_per_length": False})
    pads = _subtable(c, table, path, "pads", PAD_KEYS, {"stiffness": False, "damping": True, "spacing": False})
    sleepers = _subtable(c, table, path, "sleepers", SLEEPER_KEYS, {"mass": True, "bearing_width": False},
                         optional={"bearing_width"})
    spacing = pads and pads["spacing"]
    if spacing is not None and length is not None and spacing > length:
        c.add(join(path, "pads.spacing"), f"is longer than the section ({spacing} m > {length} m)",
              "give a spacing shorter than the section, e.g. 0.6")
    bearing = sleepers and sleepers.get("bearing_width", DEFAULT_BEARING_WIDTH)
    if bearing is not None and spacing is not None and bearing > spacing:
        c.add(join(path, "sleepers.bearing_width"), f"is wider than the sleeper spacing ({bearing} m > {spacing} m)",
              f"give bearing_width <= {spacing} m (its default is {DEFAULT_BEARING_WIDTH} m)")

    layers = _layers(c, table.get("layers"), join(path, "layers"))
    thin = [la for la in layers or () if la is not None and h is not None and la.thickness < h]
    if thin:
        c.add(join(path, "element_size"), f"is larger than layer {', '.join(repr(la.name) for la in thin)} "
              f"({min(la.thickness for la in thin)} m thick)",
              f"give element_size <= {min(la.thickness for la in thin)} m, or thicker layers")
    names = [t["name"] for t in table.get("layers") or () if isinstance(t, dict) and isinstance(t.get("name"), str)]
    zones = _zones(c, table.get("zones", []), join(path, "zones"), None if following else length,
                   names if layers else None)

    values = (length if not following else 0.0, h, width, ends if ends in ENDS else None, modes or max_frequency,
              damping if damping is not None else rayleigh, rail, pads, sleepers, layers, zones)
    if len(c.problems) > before or any(v is None for v in values) or None in layers or None in zones:
        return None
    track = FETrack(length, h, width, ends, modes, max_frequency, damping, rayleigh, rail["bending_stiffness"],
                    rail["mass_per_length"], pads["stiffness"], pads["damping"], spacing, sleepers["mass"], bearing,
                    tuple(layers), tuple(zones), source=c.source)
    return track if following else _sized(c, track, path)


def _sized(c, track: FETrack, path: str) -> FETrack | None:
    """The track, or None with a problem when its mesh is too large or has no more DOFs than the modes asked for."""
    from modelgen.checks import join

    depth = sum(la.thickness for la in track.layers)
    h, length = track.element_size, track.length
    estimate = 2 * (length / h + 2 * len(track.zones) + 2) * (depth / h + len(track.layers) + 1) \
        + 4 * length / track.sleeper_spacing + 4
    if estimate > MAX_DOFS:  # before any array is made
        c.add(join(path, "element_size"), f"gives a mesh of about {estimate:.3g} degrees of freedom, more than {MAX_DOFS}",
              "give a larger element_size or a shorter or shallower section")
        return None
    grid = track.grid  # cheap: node coordinates only
    if track.modes is not None and track.modes >= grid.free_dofs:
        c.add(join(path, "modes"), f"asks for {track.modes} modes but the mesh has {grid.free_dofs} free degrees of freedom",
              f"ask for at most {grid.free_dofs - 1} modes, or give a smaller element_size")
        return None
    return track


def segment(c, template: FETrack, length: float, path: str = "track") -> FETrack | None:
    """A following track's segment without zones (runtime/tracks/following.py): the template at ``length`` (a
    multiple of the sleeper spacing), its continuum elements a whole fraction of the sleeper spacing (no longer
    than element_size), so that the segments, which start on sleeper multiples, share their nodes; with
    ``max_frequency``, the number of modes below it in this segment, kept for every segment (the state has one
    size). None, with the problem in ``c``, when the mesh is too large."""
    import dataclasses

    a = template.sleeper_spacing
    h = a / math.ceil(a / template.element_size - 1e-9)
    plain = _sized(c, dataclasses.replace(template, length=length, element_size=h, zones=()), path)
    if plain is not None and template.max_frequency is not None:
        plain = dataclasses.replace(plain, modes=len(plain.omega), max_frequency=None)
    return plain


def _one_of(c, table, path, a, b, example) -> bool:
    from modelgen.checks import join

    if (a in table) == (b in table):
        c.add(join(path, a), f"give exactly one of '{a}' and '{b}'", f"write {example}")
        return False
    return True


def _rayleigh(c, value, where) -> tuple[float, float] | None:
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
                  for v in value))
    if not ok:
        c.add(where, f"must be two non-negative numbers [alpha, beta], got {value!r}",
              "write rayleigh = [alpha, beta] with C = alpha M + beta K, alpha in 1/s, beta in s")
        return None
    return float(value[0]), float(value[1])


def _subtable(c, table, path, key, units, allow_zero, optional=()) -> dict | None:
    """Check the numbers of a sub-table; every key is required unless listed in ``optional``."""
    from modelgen.checks import join, known_keys, number

    if key not in table:
        return None  # reported as missing by the caller's known_keys
    where = join(path, key)
    if not known_keys(c, table[key], where, units, required=set(units) - set(optional)):
        return None
    out = {k: number(c, table[key], where, k, units[k], positive=True, allow_zero=allow_zero[k])
           for k in units if k in table[key]}
    return None if any(v is None for v in out.values()) or not set(units) - set(optional) <= set(out) else out


def _poisson(c, table, where) -> float | None:
    from modelgen.checks import join, number

    nu = number(c, table, where, "poisson_ratio", "1")
    if nu is not None and not 0 < nu < 0.5:
        c.add(join(where, "poisson_ratio"), f"must lie strictly between 0 and 0.5, got {nu}",
              "give Poisson's ratio of the material, e.g. 0.3")
        return None
    return nu


def _layers(c, raw, where) -> list | None:
    from modelgen.checks import join, known_keys, number

    if raw is None:
        return None  # reported as missing
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        c.add(where, "must be one or more [[track.layers]] tables", "add one [[track.layers]] table per layer, top to bottom")
        return None
    layers, seen = [], set()
    for i, t in enumerate(raw):
        p = f"{where}[{i}]"
        known_keys(c, t, p, LAYER_KEYS, required=set(LAYER_KEYS))
        name = t.get("name")
        if "name" in t and (not isinstance(name, str) or not name or name in seen):
            c.add(join(p, "name"), f"must be a new, non-empty name, got {name!r}", "give each layer its own name, e.g. \"ballast\"")
            name = None
        seen.add(name)
        values = [number(c, t, p, k, LAYER_KEYS[k], positive=True) for k in ("thickness", "youngs_modulus")]
        values += [_poisson(c, t, p), number(c, t, p, "density", "kg/m^3", positive=True)]
        layers.append(Layer(name, *values) if None not in (name, *values) else None)
    return layers


def _zones(c, raw, where, length, names) -> list:
    from modelgen.checks import join, known_keys, number, zone_span, zone_tables

    tables = zone_tables(c, raw, where)
    if tables is None:
        return [None]
    zones = []
    for p, t in tables:
        known_keys(c, t, p, ZONE_KEYS, required={"layer", "start", "end"})
        layer = t.get("layer")
        if "layer" in t and names is not None and layer not in names:
            close = difflib.get_close_matches(str(layer), names, n=1, cutoff=0.6)
            c.add(join(p, "layer"), f"names no layer of the section: {layer!r}",
                  f"use one of {', '.join(names)}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            layer = None
        start, end = zone_span(c, t, p, length)
        props = [number(c, t, p, "youngs_modulus", "Pa", positive=True), _poisson(c, t, p),
                 number(c, t, p, "density", "kg/m^3", positive=True)]
        if not any(k in t for k in ("youngs_modulus", "poisson_ratio", "density")):
            c.add(p, "changes nothing", "give the zone's youngs_modulus, poisson_ratio and/or density")
        bad = any(v is None and k in t for v, k in zip(props, ("youngs_modulus", "poisson_ratio", "density")))
        zones.append(None if None in (layer, start, end) or bad else Zone(layer, start, end, *props))
    ordered = sorted((z for z in zones if z is not None), key=lambda z: (z.layer, z.start))
    for a, b in zip(ordered[:-1], ordered[1:]):
        if a.layer == b.layer and b.start < a.end:
            c.add(where, f"two zones of layer {a.layer!r} overlap ({a.start}-{a.end} m and {b.start}-{b.end} m)",
                  "merge them or make them disjoint")
    return zones
