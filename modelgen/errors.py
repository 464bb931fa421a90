"""One error type for bad input: every problem of a file, each with its key path and its fix.

The command line prints ``str(error)`` and exits with code 2; no traceback reaches the user.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One bad field: where it is (``bogies[1].primary.stiffness``), what is wrong, what to do."""

    path: str
    message: str
    fix: str

    def render(self, source: str) -> str:
        where = f"{source}: {self.path}" if self.path else source
        return f"{where}: {self.message}. Fix: {self.fix}"


class InputError(ValueError):
    """Bad user input, holding all problems found in one source (a file, a command-line option)."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = list(problems)
        super().__init__("\n".join(p.render(source) for p in self.problems))

    def __reduce__(self):  # pickled as its source and problems (a process pool hands it back to the caller)
        return type(self), (self.source, self.problems)


class Collector:
    """Gathers problems while a whole input is checked, then raises them together.

    >>> c = Collector("car.toml")
    >>> c.add("carbody.mass", "must be positive, got -1", "give the mass in kg")
    >>> c.raise_if_any()
    Traceback (most recent call last):
    ...
    modelgen.errors.InputError: car.toml: carbody.mass: must be positive, got -1. Fix: give the mass in kg
    """

    def __init__(self, source: str):
        self.source = source
        self.problems: list[Problem] = []

    def add(self, path: str, message: str, fix: str) -> None:
        self.problems.append(Problem(path, message, fix))

    def raise_if_any(self) -> None:
        if self.problems:
            raise InputError(self.source, self.problems)


class SimulationError(RuntimeError):
    """A run that could not go on (a non-finite state); the message names the step and time."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what the command kept (its message replaces the default "no output was changed")."""
