"""Field checks shared by the topology and scenario readers: each problem goes to a :class:`modelgen.errors.Collector`."""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path


MAX_INPUT_BYTES = 16 * 2**20  # a topology, scenario or profile file larger than this is refused


def read_text(c, path: Path, what: str, where: str = "") -> str | None:
    """The UTF-8 text of an input file, or None with the problem (missing, not a regular file, too large,
    unreadable, not UTF-8) in ``c`` at ``where``."""
    path = Path(path)
    try:
        if not path.is_file():
            fix = f"give the path of an existing {what} file"
            c.add(where, f"{path} is not a file" if path.exists() else f"cannot read the {what} ({path}: no such file)", fix)
            return None
        if path.stat().st_size > MAX_INPUT_BYTES:
            c.add(where, f"{path} is {path.stat().st_size / 2**20:.0f} MiB, larger than a {what} file can be "
                  f"({MAX_INPUT_BYTES // 2**20} MiB)", f"give the {what} file itself")
            return None
        data = path.read_bytes()
    except OSError as exc:
        c.add(where, f"cannot read the {what} ({exc.strerror})", f"give the path of an existing {what} file")
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        c.add(where, f"is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line})",
              f"save the {what} file as UTF-8")
        return None


def read_toml(c, path: Path, what: str) -> dict | None:
    """The tables of a TOML file, or None with the problem (unreadable, not UTF-8, not TOML) in ``c``."""
    text = read_text(c, path, what)
    if text is None:
        return None
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: an integer of over 4300 digits
        c.add("", f"is not valid TOML ({exc})", "correct the TOML syntax at the position named")
        return None


def known_keys(c, table: dict, path: str, allowed, required=()) -> bool:
    """Report unknown keys (with the closest known one) and missing required keys."""
    if not isinstance(table, dict):
        c.add(path, f"must be a table, got {type(table).__name__}", f"write [{path}] with its keys")
        return False
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.75)
            hint = f"did you mean '{close[0]}'?" if close else f"the keys allowed here are {', '.join(sorted(allowed))}"
            c.add(join(path, key), "is not a known key", f"remove it or correct the name ({hint})")
    for key in sorted(required):
        if key not in table:
            top = path in ("", "top level")
            c.add(join(path, key), "is missing", f"add a [{key}] table" if top else f"add '{key} = ...' to [{path}]")
    return True


def zone_tables(c, raw, where: str) -> list[tuple[str, dict]] | None:
    """The ``[[track.zones]]`` tables at ``where`` with their paths; None (said) when they are not tables."""
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        c.add(where, "must be [[track.zones]] tables", "write each zone as a [[track.zones]] table")
        return None
    return [(f"{where}[{i}]", t) for i, t in enumerate(raw)]


def zone_span(c, table: dict, path: str, length: float | None) -> tuple[float | None, float | None]:
    """A zone's (start, end) in m, start None when it is empty or reversed, or (on a section of ``length``; None on
    a following track's line, where a zone may lie anywhere) not inside the section."""
    start, end = (number(c, table, path, k, "m") for k in ("start", "end"))
    if start is None or end is None:
        return start, end
    if not start < end:
        c.add(path, f"spans {start} m to {end} m: empty or reversed", "give start < end (m)")
        return None, end
    if length is not None and not 0 <= start < end <= length:
        c.add(path, f"spans {start} m to {end} m, not inside the section 0 to {length} m",
              f"give 0 <= start < end <= {length}")
        return None, end
    return start, end


def join(path: str, key: str) -> str:
    return key if path in ("", "top level") else f"{path}.{key}"


def number(c, table: dict, path: str, key: str, unit: str, *, positive: bool = False, allow_zero: bool = False,
           default=None):
    """A finite number from ``table[key]``; ``positive`` asks > 0 (>= 0 with ``allow_zero``)."""
    if key not in table:
        return default
    value = table[key]
    where = join(path, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
        c.add(where, f"must be a finite number, got {_shown(value)}", f"give a number in {unit}")
        return None
    if positive and allow_zero and value < 0:
        c.add(where, f"must not be negative, got {value}", f"give a value >= 0 in {unit}")
        return None
    if positive and not allow_zero and value <= 0:
        c.add(where, f"must be positive, got {value}", f"give a positive value in {unit}")
        return None
    return float(value)


# The magnitudes a vehicle or a track can have, by unit: a value outside is a slip (a unit, an exponent), and it
# would otherwise surface as a time step of 1e-150 s or a state that overflows. Generous on both sides.
PLAUSIBLE = {"kg": (1e-3, 1e7), "kg m^2": (1e-3, 1e10), "N/m": (1.0, 1e12), "N s/m": (0.0, 1e10),
             "kg/m": (1.0, 1e6), "N m^2": (1e3, 1e13), "N/m^2": (0.0, 1e12)}


def plausible(c, where: str, value, unit: str) -> float | None:
    """``value`` when its magnitude is plausible for ``unit`` (PLAUSIBLE), else a problem with the range, and None."""
    if value is None or unit not in PLAUSIBLE:
        return value
    low, high = PLAUSIBLE[unit]
    if not (low <= value <= high or value == 0.0):  # zero where number() allowed it: an absent element, not a slip
        c.add(where, f"is {value:g} {unit}, outside the plausible range {low:g} to {high:g} {unit}",
              f"check the value and its unit (SI: {unit})")
        return None
    return value


def whole(c, table: dict, path: str, key: str, *, minimum: int, maximum: int, fix: str, default=None):
    """A whole number minimum <= value <= maximum from ``table[key]`` (``default`` when absent)."""
    if key not in table:
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        c.add(join(path, key), f"must be a whole number from {minimum} to {maximum}, got {_shown(value)}", fix)
        return None
    return value


def _finite(value) -> bool:
    """A float that is finite, or an int that a float can hold."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _shown(value) -> str:
    """The value for a message, a long one cut short (a 400-digit integer is not repeated whole)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}... ({len(text)} characters)"
