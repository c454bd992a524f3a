"""Shared timing helper of the benchmark scripts (best and median of repeated runs)."""

import time

import numpy as np


def best(fn, reps):
    """(best, median) wall time in seconds of ``reps`` calls of ``fn()``."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))
