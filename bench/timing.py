"""Small timing helpers shared by the benchmarks (timeit-style)."""

from __future__ import annotations

import statistics
import timeit
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """Seconds per call over ``repeat`` repeats of ``number`` calls each."""

    median: float
    best: float
    repeat: int
    number: int


def time_calls(fn: Callable[[], object], *, inner: int = 1, repeat: int = 7,
               min_time: float = 0.2) -> Timing:
    """Time ``fn`` like ``timeit``: pick a loop count whose run takes at least
    ``min_time`` seconds, repeat it ``repeat`` times, and return the median and
    best time per call. ``inner``: how many calls of interest one ``fn()`` makes
    (its result is divided by it).
    """
    timer = timeit.Timer(fn)
    number = 1
    while True:
        t = timer.timeit(number)
        if t >= min_time:
            break
        number = max(number * 2, int(number * min_time / max(t, 1e-9) * 1.1))
    runs = timer.repeat(repeat=repeat, number=number)
    per = [r / number / inner for r in runs]
    return Timing(statistics.median(per), min(per), repeat, number)
