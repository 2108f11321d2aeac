"""Shared helper of the bench scripts: time methods in place, then put them back.

The bench scripts run as ``python bench/NAME.py``, so this module is importable as
``_timing`` (the script's directory is first on ``sys.path``).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def method_timers() -> Iterator[tuple[Callable[[type, str, str], None], dict[str, float]]]:
    """``with method_timers() as (wrap, acc):`` — ``wrap(cls, "method", "label")`` makes
    every call of ``cls.method`` add its wall time (s) to ``acc["label"]``; the original
    methods are restored on exit, even after an exception."""
    acc: dict[str, float] = defaultdict(float)
    saved: list[tuple[type, str, Callable]] = []

    def wrap(cls: type, name: str, label: str) -> None:
        f = getattr(cls, name)
        saved.append((cls, name, f))

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                acc[label] += time.perf_counter() - t0

        setattr(cls, name, timed)

    try:
        yield wrap, acc
    finally:
        for cls, name, f in reversed(saved):
            setattr(cls, name, f)
