"""The one angle wrap: hand-derived values and the [−π, π) invariant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chaoswarm.core.angles import wrap_angle


@pytest.mark.parametrize(
    ("a", "expect"),
    [
        (0.0, 0.0),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (3 * math.pi / 2, -math.pi / 2),
        (-7 * math.pi / 2, math.pi / 2),
        (10.0, 10.0 - 4 * math.pi),
    ],
)
def test_hand_values(a: float, expect: float) -> None:
    assert float(wrap_angle(a)) == pytest.approx(expect, abs=1e-12)


def test_range_and_equivalence_on_many_angles() -> None:
    a = np.linspace(-50.0, 50.0, 10_001)
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
