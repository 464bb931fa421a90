"""Compiled kernels timed alone: each called in a compiled loop, so that neither Python nor its call into
Numba is counted, the kernels taking turns, one BLAS thread."""

from __future__ import annotations

import time

import numba
from threadpoolctl import threadpool_limits


def looped(kernel):
    """A compiled loop(n, *args) that calls the compiled ``kernel(*args)`` n times."""

    @numba.njit
    def loop(n, *args):
        for _ in range(n):
            kernel(*args)

    return loop


def best_per_call(kernels: dict, calls: int, rounds: int = 7) -> dict:
    """Seconds a call of each kernel (name -> a function of the number of calls n that makes them): each run once
    first (compiling its loop), then ``rounds`` rounds of ``calls`` calls, the kernels taking turns; the best."""
    best = dict.fromkeys(kernels, float("inf"))
    with threadpool_limits(limits=1):
        for kernel in kernels.values():
            kernel(1)
        for _ in range(rounds):
            for name, kernel in kernels.items():
                start = time.perf_counter()
                kernel(calls)
                best[name] = min(best[name], (time.perf_counter() - start) / calls)
    return best
