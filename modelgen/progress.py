"""Progress of long work, on standard error: bars (steps and rate) and one-line stages.

Shown only while :func:`enabled` (the ``vtsgen`` command turns it on unless ``--quiet``; the
library is silent unless asked) and only when standard error is a terminal. A terminal that does
not report its size (a fresh pseudo-terminal reports 0 x 0, on which tqdm hides a bar as below
the last row) counts as 80 x 24.
"""

from __future__ import annotations

import contextlib
import shutil
import sys

_enabled = False


def enable(on: bool = True) -> None:
    global _enabled
    _enabled = on


@contextlib.contextmanager
def enabled(on: bool = True):
    """Progress on (or off) inside the block."""
    global _enabled
    before, _enabled = _enabled, on
    try:
        yield
    finally:
        _enabled = before


def shown() -> bool:
    return _enabled and sys.stderr.isatty()


def stage(text: str) -> None:
    """One line, ``vtsgen: <text>``, when progress is shown: a line of its own, above a bar that is drawn."""
    if shown():
        from tqdm import tqdm

        tqdm.write(f"vtsgen: {text}", file=sys.stderr)


def bar(total: int, unit: str, desc: str | None = None):
    """A tqdm bar over ``total`` ``unit``s (disabled unless progress is shown). Its rate and time left come
    from the latest interval only, and are shown once the bar has moved twice (and at its end): what runs before
    the first move (a compilation, a factorisation) is not the work's pace."""
    from tqdm import tqdm

    class Bar(tqdm):
        moves = 0
        monitor_interval = 0  # no monitor thread (a run forks a compiling process only when it has no other thread)

        def update(self, n=1):
            self.moves += 1
            if self.moves == 2:
                self.bar_format = None  # tqdm's default: with rate and time left
            return super().update(n)

        def close(self):
            if self.moves:  # the whole work's average at the end
                self.bar_format = None
            super().close()

    size = shutil.get_terminal_size((80, 24))
    return Bar(total=total, unit=unit, desc=desc, file=sys.stderr, disable=not shown(), ncols=min(size.columns or 80, 120),
               nrows=size.lines or 24, mininterval=0.25, unit_scale=True, smoothing=1.0,
               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}]")
