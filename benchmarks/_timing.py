"""Timing helper shared by the benchmark scripts (run as ``python benchmarks/NAME.py``)."""

import time

import jax
import numpy as np


def median_time(fn, repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls of ``fn()`` after one warm-up call (the
    first run of a compiled executable, caches); JAX results are waited for."""
    jax.block_until_ready(fn())
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    return float(np.median(runs))
