"""Where planning time goes: a stopwatch the planner's steps report into (for benchmarks)."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager


class Stopwatch:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    @contextmanager
    def __call__(self, label: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[label] += time.perf_counter() - t0


@contextmanager
def _untimed(label: str) -> Iterator[None]:
    yield


def timer(stopwatch: Stopwatch | None):
    return stopwatch if stopwatch is not None else _untimed
