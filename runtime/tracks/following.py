"""A track without ends under the train (``[track] extent = "following"``): a modal segment that moves with it.

The line is endless and the train runs along it in line coordinates x. What is modelled at any time is one
segment of the line, [X_k, X_k + L], a track model of its own (the beam, or the FE section with the line's
zones that fall inside it), pinned at its ends as a section is. The train never comes within ``margin`` of
those ends::

        X_k                                                                X_k + L
         |<- margin ->|<--------- train: wheel span S --------->|<- shift ->|<- margin ->|
         o===========[o-o---------o-o--- ... ---o-o---------o-o]=========================o
                      at the start of segment k                  the head may run `shift`

At the start of segment k the last wheel stands ``margin`` ahead of X_k; once the train has run ``shift``
metres (at the first step at or after that; by default half the margin), the next segment X_{k+1} = X_k + shift
takes over, so L = 2 margin + S + shift (+ one step's run, and rounded up to the track's spacing). The state crosses to
the new segment by the mass-orthogonal projection of the rail field of the old one (runtime/tracks/beam.py,
runtime/tracks/fe/transfer.py):

    A_new = T A_old,   T = Phi_new^T M P Phi_old,   P: the old field read at the new segment's points,
                                                          zero ahead of the old segment

for the displacements, the velocities and the accelerations alike (T is the same: the modes are
mass-normalised, and the projection is the one that keeps the kinetic energy of what the new modes carry).
The static correction (the wheels' residual deflection) is quasi-static and is solved anew in every step.
What it neglects: the field more than margin - shift behind the last wheel, left behind at each shift (the
train's wake), and the part of the field the new modes cannot carry. Both are measured: the modal energy
before and after every shift is in the results (``shift_energy_*``, docs/following.md).

A homogeneous line (the beam, an FE line without zones) has one segment model, shifted; an FE line with
zones has one per segment that holds part of a zone, each reduced once (and cached on disk); every
segment without a zone reuses the plain one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

EXTENTS = ("section", "following")
MARGIN = 60.0  # m kept between every wheel and the segment's ends (default; docs/following.md: why)
KEYS = {"extent": "", "margin": "m", "shift": "m"}
MODES_PER_METRE = 1.0  # the beam segment's default mode density: the shortest wavelength 2 m


@dataclass(frozen=True)
class Segment:
    """Segment k of a run: its start X_k on the line, its track model, and the steps it serves (first + 1 .. last)."""

    index: int
    origin: float  # m, line coordinate of the segment's start
    track: object  # a runtime.tracks.ModalTrack over 0 <= x - origin <= length
    first: int  # the state at step ``first`` is this segment's start (after the transfer)
    last: int  # ... and it steps up to step ``last``


@dataclass(frozen=True, eq=False)
class FollowingTrack:
    """The segments of a run on an endless line (module docstring). ``template`` is the segment's track model
    at the segment's length with no zone: the beam, or the FE section; ``zones`` the line's zones (FE)."""

    template: object
    zones: tuple  # FE zones in line coordinates
    margin: float  # m
    shift: float  # m
    length: float  # m, the segment's
    first: float  # m, X_0

    @property
    def extent(self) -> str:
        return "following"

    def origin(self, k: int) -> float:
        return self.first + k * self.shift

    def track(self, k: int):
        """The track model of segment k: the template, or with the zones that fall inside it (relative)."""
        if not self.zones:
            return self.template
        lo, hi = self.origin(k), self.origin(k) + self.length
        inside = tuple(dataclasses.replace(z, start=max(z.start, lo) - lo, end=min(z.end, hi) - lo)
                       for z in self.zones if z.end > lo and z.start < hi)
        return self._track(inside)

    def _track(self, zones: tuple):
        """One track object per distinct zone set (its modes are solved once, and cached on disk)."""
        cache = self.__dict__.setdefault("_tracks", {})
        if zones not in cache:
            cache[zones] = dataclasses.replace(self.template, zones=zones) if zones else self.template
        return cache[zones]

    def segments(self, speed: float, dt: float, steps: int) -> list[Segment]:
        """The segments of a run of ``steps`` steps: segment k takes over at the first step at which the train
        has run k shifts."""
        out, k, first = [], 0, 0
        while first < steps:
            last = min(steps, int(math.ceil((k + 1) * self.shift / (speed * dt) - 1e-9)))
            out.append(Segment(k, self.origin(k), self.track(k), first, last))
            k, first = k + 1, last
        return out

    def crossing(self, old: Segment, new: Segment) -> np.ndarray:
        """(N_new, N_old): A_new = T A_old from segment ``old`` to the next, ``new`` (the module docstring); made once
        for each pair of segment models (between two segments without a zone: once for the run)."""
        cache = self.__dict__.setdefault("_crossings", {})
        key = (id(old.track), id(new.track), new.origin - old.origin)
        if key not in cache:
            cache[key] = new.track.transfer_from(old.track, new.origin - old.origin)
        return cache[key]


def carry(T: np.ndarray, nq: int, *states):
    """The states (q, A, the rest) with their modal coordinates A carried by T; each a (size,) or (P, size) array."""
    N = T.shape[1]
    return tuple(np.concatenate([x[..., :nq], x[..., nq:nq + N] @ T.T, x[..., nq + N:]], axis=-1) for x in states)


def modal_energy(A, Ad, omega) -> float:
    """The energy of a mass-normalised modal state, (|A'|^2 + sum omega^2 A^2) / 2 (J)."""
    return 0.5 * float(np.dot(Ad, Ad) + np.dot(omega * A, omega * A))


# --- the scenario's [track] table -------------------------------------------------------------------------

def read(c, table: dict, path: str = "track"):
    """The extent keys of a ``[track]`` table: (extent, margin, shift, the rest of the table). ``margin`` and
    ``shift`` belong to a following track only."""
    from modelgen.checks import number

    table = dict(table)
    extent = table.pop("extent", "section")
    if extent not in EXTENTS:
        c.add(f"{path}.extent", f'must be "section" or "following", got {extent!r}',
              'write extent = "section" (one section, pinned at its ends: the default) or "following" (a track '
              "without ends, a segment that moves with the train)")
        extent = "section"
    margin = shift = None
    for key in ("margin", "shift"):
        if key in table and extent == "section":
            c.add(f"{path}.{key}", 'belongs to a following track', f'write extent = "following", or leave {key} out')
    if extent == "following":
        margin = number(c, table, path, "margin", "m", positive=True, default=MARGIN)
        shift = number(c, table, path, "shift", "m", positive=True, default=None)
    for key in ("margin", "shift"):
        table.pop(key, None)
    return extent, margin, shift, table


def build(c, make_segment, zones, margin: float, shift: float | None, given_length: float | None, span: float,
          rear: float, speed: float, dt: float, quantum: float, path: str = "track") -> FollowingTrack | None:
    """The FollowingTrack of a run: wheels spanning ``span`` (m) with the last at ``rear`` (m) at t = 0.
    ``make_segment(length)`` gives the segment's track model without zones. The segments start on multiples of
    ``quantum`` (the sleeper spacing of the FE track, 1 m for the beam), and so do the shifts (default: half the
    margin); the segment's length is the given one or the least that holds the margins, the wheel span, the
    shift and one step's run, rounded up to the quantum (a given length too). Problems go to the collector ``c``;
    returns None then."""
    shift = margin / 2 if shift is None else shift
    shift = max(quantum, round(shift / quantum) * quantum)
    first = math.floor((rear - margin) / quantum + 1e-9) * quantum
    least = rear + span + shift + speed * dt + margin - first
    length = math.ceil((least if given_length is None else given_length) / quantum - 1e-9) * quantum
    if length < least - 1e-9:
        c.add(f"{path}.length", f"{length:g} m is too short for a segment that follows this train: it must hold the "
              f"margins (2 x {margin:g} m), the wheel span ({span:.4g} m), the shift ({shift:g} m) and one step's run: "
              f"{least:.4g} m", f"leave length out (the least is taken), or give length >= {least:.4g}")
        return None
    template = make_segment(length)
    return None if template is None else FollowingTrack(template, tuple(zones), margin, shift, length, first)
