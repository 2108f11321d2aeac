"""Communication links: latency, jitter, loss and blackouts, as one small generic delay line.

Time is counted in integer steps of the caller's loop (``k``); the line converts its
delays from seconds once, at a given step period. An item pushed at step k is due at

    k + ceil((latency_s + J) / step_s),   J ~ Uniform[0, jitter_s],

rounded up so an item is never delivered earlier than its latency. With probability
``loss`` it is dropped instead, and everything pushed during a blackout window is lost.

Ordering: the line is FIFO: an item is never delivered before one pushed earlier, so a
jittered item waits for its predecessor (head-of-line blocking, as on a serial radio link
or MAVLink over a single stream). Items due at the same step come out in push order.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from chaoswarm.core.errors import ScenarioError

__all__ = ["DelayLine", "Link"]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Link:
    """Configuration of one link direction.

    Parameters
    ----------
    latency_s
        Fixed latency, s, >= 0.
    jitter_s
        Extra delay drawn uniformly from [0, jitter_s] per item, s, >= 0.
    loss
        Probability an item is lost, independently per item, in [0, 1].
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        for name in ("latency_s", "jitter_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ScenarioError(f"link.{name}", v, "a finite number >= 0 (seconds)")
        if not (isinstance(self.loss, int | float) and 0.0 <= self.loss <= 1.0):
            raise ScenarioError("link.loss", self.loss, "a probability in [0, 1]")

    def to_json(self) -> dict[str, float]:
        return {"latency_s": self.latency_s, "jitter_s": self.jitter_s, "loss": self.loss}


_NEVER = 2**62  #: DelayLine.next_due of an empty line


def _steps(delay_s: float, step_s: float) -> int:
    # Round up, but let k·step_s that is exact up to round-off stay k (0.1 s at 240 Hz = 24).
    return max(0, math.ceil(delay_s / step_s - 1e-9))


class DelayLine(Generic[T]):
    """Items in flight over a :class:`Link`, indexed by integer loop steps.

    Parameters
    ----------
    link
        Latency, jitter and loss.
    step_s
        Duration of one step k, s, > 0.
    rng
        Generator of the LINK stream. Each push draws exactly two numbers (loss and
        jitter), whether or not the item is lost, so deliveries are reproducible.

    Examples
    --------
    >>> line = DelayLine(Link(latency_s=0.2), step_s=0.1, rng=np.random.default_rng(0))
    >>> line.push(0, "a")
    True
    >>> line.pop_ready(1), line.pop_ready(2)
    ([], ['a'])
    """

    def __init__(
        self,
        link: Link,
        step_s: float,
        rng: np.random.Generator,
    ) -> None:
        if not (math.isfinite(step_s) and step_s > 0.0):
            raise ValueError(f"step_s must be > 0, got {step_s}")
        self.link = link
        self.step_s = float(step_s)
        self._rng = rng
        self._heap: list[tuple[int, int, T]] = []  # (due step, push sequence, item)
        self._seq = itertools.count()
        self._last_due = -(2**62)
        #: due step of the next item out (2**62 when empty): the receivers' cheap test
        self.next_due = _NEVER
        self._blackouts: list[tuple[float, float]] = []
        self.n_pushed = 0  #: items offered to the line
        self.n_lost = 0  #: items dropped (random loss or blackout)

    def add_blackout(self, from_s: float, to_s: float) -> None:
        """Lose every item pushed at a step whose time k·step_s is in [from_s, to_s)."""
        if not (math.isfinite(from_s) and to_s > from_s):
            raise ScenarioError("link.blackout.to_s", to_s, f"a time > from_s = {from_s}")
        self._blackouts.append((float(from_s), float(to_s)))

    def in_blackout(self, k: int) -> bool:
        """Whether step ``k`` lies in a blackout window."""
        t_s = k * self.step_s
        return any(a <= t_s < b for a, b in self._blackouts)

    def push(self, k: int, item: T) -> bool:
        """Send ``item`` at step ``k``; returns False if it was lost (random loss or blackout)."""
        self.n_pushed += 1
        # Two scalar draws: the values of random(2), in its order (the Generator fills an
        # array from the same stream), without building and unpacking a 2-array (~1 µs).
        u_loss = self._rng.random()
        u_jitter = self._rng.random()
        link = self.link
        if u_loss < link.loss or (self._blackouts and self.in_blackout(k)):
            self.n_lost += 1
            return False
        due = k + _steps(link.latency_s + u_jitter * link.jitter_s, self.step_s)
        due = max(due, self._last_due)  # FIFO: never before an earlier item
        self._last_due = due
        heapq.heappush(self._heap, (due, next(self._seq), item))
        self.next_due = self._heap[0][0]
        return True

    def pop_ready(self, k: int) -> list[T]:
        """Remove and return every item due at or before step ``k``, by due step then push order."""
        out: list[T] = []
        while self._heap and self._heap[0][0] <= k:
            out.append(heapq.heappop(self._heap)[2])
        self.next_due = self._heap[0][0] if self._heap else _NEVER
        return out

    def __len__(self) -> int:
        """Items in flight."""
        return len(self._heap)
