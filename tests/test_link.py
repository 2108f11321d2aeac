"""DelayLine and Link: latency, jitter bounds, loss, blackouts, ordering, reproducibility."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sim3d.link as link_mod
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for
from sim3d.link import DelayLine, Link

STEP_S = 1.0 / 240.0


def _line(link: Link, seed: int = 0) -> DelayLine[int]:
    return DelayLine(link, STEP_S, rng_for(seed, Stream.LINK))


def _deliveries(line: DelayLine[int], n_items: int, n_steps: int) -> dict[int, int]:
    """Push item k at step k for k < n_items; returns {item: delivery step}."""
    got: dict[int, int] = {}
    for k in range(n_steps):
        if k < n_items:
            line.push(k, k)
        for item in line.pop_ready(k):
            got[item] = k
    return got


def test_doctests() -> None:
    assert doctest.testmod(link_mod).failed == 0


def test_latency_in_three_lines() -> None:
    line = _line(Link(latency_s=0.1))  # 0.1 s at 240 Hz = 24 steps exactly
    line.push(10, 7)
    assert line.pop_ready(33) == [] and line.pop_ready(34) == [7] and line.pop_ready(99) == []


def test_zero_latency_delivers_the_same_step() -> None:
    line = _line(Link())
    line.push(5, 1)
    line.push(5, 2)
    assert line.pop_ready(5) == [1, 2]


def test_latency_rounds_up_never_early() -> None:
    line = DelayLine(Link(latency_s=0.25), 0.1, np.random.default_rng(0))
    line.push(0, 1)
    assert line.pop_ready(2) == [] and line.pop_ready(3) == [1]


def test_loss_fraction() -> None:
    line = _line(Link(loss=0.2))
    got = _deliveries(line, n_items=20000, n_steps=20000)
    assert 1.0 - len(got) / 20000 == pytest.approx(0.2, abs=0.01)
    assert line.n_pushed == 20000 and line.n_lost == 20000 - len(got)
    assert _deliveries(_line(Link(loss=1.0)), 100, 200) == {}
    assert len(_deliveries(_line(Link(loss=0.0)), 100, 200)) == 100


def test_fifo_never_reorders_and_stays_within_bounds() -> None:
    link = Link(latency_s=0.05, jitter_s=0.1)
    line = _line(link)
    out: list[int] = []
    steps: list[int] = []
    for k in range(5200):
        if k < 5000:
            line.push(k, k)
        ready = line.pop_ready(k)
        out += ready
        steps += [k] * len(ready)
    assert out == list(range(5000))
    delays = np.array(steps) - np.array(out)
    assert delays.min() >= 12 and delays.max() <= 36


def test_blackout_drops_everything_pushed_during_it() -> None:
    line = DelayLine(Link(latency_s=0.3), 0.1, rng_for(0, Stream.LINK))
    line.add_blackout(1.0, 2.0)  # steps 10..19
    got = _deliveries(line, n_items=30, n_steps=40)
    assert sorted(got) == [*range(10), *range(20, 30)]
    assert line.n_lost == 10
    # In flight before the blackout: still delivered (item 9 due at step 12).
    assert got[9] == 12


def test_same_seed_same_delivery() -> None:
    link = Link(latency_s=0.02, jitter_s=0.05, loss=0.3)
    a = _deliveries(_line(link, seed=3), 2000, 2100)
    b = _deliveries(_line(link, seed=3), 2000, 2100)
    c = _deliveries(_line(link, seed=4), 2000, 2100)
    assert a == b and a != c


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        ({"latency_s": -0.1}, "link.latency_s"),
        ({"jitter_s": -1.0}, "link.jitter_s"),
        ({"jitter_s": math.nan}, "link.jitter_s"),
        ({"loss": 1.5}, "link.loss"),
        ({"loss": -0.01}, "link.loss"),
    ],
)
def test_link_validation(kw: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        Link(**kw)
    assert e.value.key == key


def test_bad_blackout_and_step() -> None:
    with pytest.raises(ScenarioError):
        _line(Link()).add_blackout(2.0, 1.0)
    with pytest.raises(ValueError):
        DelayLine(Link(), 0.0, np.random.default_rng(0))


@settings(max_examples=40, deadline=None)
@given(
    latency_s=st.floats(0.0, 0.5),
    jitter_s=st.floats(0.0, 0.5),
    loss=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
)
def test_fifo_delivers_a_subsequence_within_the_delay_bounds(
    latency_s: float, jitter_s: float, loss: float, seed: int
) -> None:
    step_s = 0.02
    line = DelayLine(Link(latency_s, jitter_s, loss), step_s, np.random.default_rng(seed))
    lo = math.ceil(latency_s / step_s - 1e-9)
    hi = math.ceil((latency_s + jitter_s) / step_s - 1e-9)
    out: list[tuple[int, int]] = []
    for k in range(100 + hi):
        if k < 100:
            line.push(k, k)
        out += [(item, k) for item in line.pop_ready(k)]
    items = [i for i, _ in out]
    assert items == sorted(items) and len(set(items)) == len(items)
    assert all(lo <= k - i <= hi for i, k in out)
    assert len(line) == 0 and len(out) == line.n_pushed - line.n_lost


def test_next_due_is_the_head_of_the_line() -> None:
    """``next_due`` (the receivers' skip test) is the due step of the next item out: 0.2 s
    at 10 Hz is 2 steps; empty, it is never due."""
    line = DelayLine(Link(latency_s=0.2), step_s=0.1, rng=np.random.default_rng(0))
    assert line.next_due > 10**15
    line.push(0, "a")
    line.push(3, "b")
    assert line.next_due == 2
    assert line.pop_ready(1) == [] and line.next_due == 2
    assert line.pop_ready(2) == ["a"] and line.next_due == 5
    assert line.pop_ready(5) == ["b"] and line.next_due > 10**15
