"""Timing helper shared by the benchmark scripts (run as ``python benchmarks/NAME.py``)."""

import time

import jax
import numpy as np


def median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median time (s) of ``repeats`` calls of ``fn()`` after one warm-up call (the first
    run of a compiled executable, caches); JAX results are waited for. ``clock``: wall time
    by default, ``time.process_time`` for this process's CPU time (steadier on a shared box)."""
    jax.block_until_ready(fn())
    runs = []
    for _ in range(repeats):
        t0 = clock()
        jax.block_until_ready(fn())
        runs.append(clock() - t0)
    return float(np.median(runs))
