"""The timing helper the benchmark scripts share: the median wall time of a callable.

A benchmark prints medians and their ratios to a reference timed in the same run; this module
only measures. Imported as ``from timing import median_time`` (or ``median_times``) (the scripts' own folder is on
``sys.path`` when run as ``python benchmarks/bench_x.py``).
"""

from __future__ import annotations

import statistics
import time


def median_time(f, repeat: int, number: int = 1, warmup: bool = False) -> float:
    """Median over ``repeat`` rounds of the time (s) of one call of ``f``, each round timing
    ``number`` calls; ``warmup`` first calls ``f`` once untimed (first-call allocations, caches)."""
    if warmup:
        f()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            f()
        ts.append((time.perf_counter() - t0) / number)
    return float(statistics.median(ts))


def median_times(fs, repeat: int) -> list:
    """Median time (s) of each callable in ``fs``, timed in turn within each of ``repeat`` rounds
    (interleaved, so a slow phase of a shared machine affects all alike), after one untimed
    warm-up call each."""
    ts = [[] for _ in fs]
    for f in fs:
        f()
    for _ in range(repeat):
        for f, t in zip(fs, ts):
            t0 = time.perf_counter()
            f()
            t.append(time.perf_counter() - t0)
    return [float(statistics.median(t)) for t in ts]


def median_ms(f, repeat: int) -> float:
    """:func:`median_time` in ms, after one untimed warm-up call."""
    return 1e3 * median_time(f, repeat, warmup=True)
