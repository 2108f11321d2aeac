"""Named, independent random streams derived from the scenario seed.

Every random number in chaoswarm comes from a :class:`numpy.random.Generator` made
here. Each component has its own stream, so adding draws to one component never
shifts the numbers another component sees.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stream(IntEnum):
    """One independent stream per component."""

    OBSTACLES = 1
    ENGINE = 2
    WIND = 3
    GNSS = 4
    LINK = 5
    GA = 6
    START = 7
    BASELINE = 8
    MISMATCH = 9  #: each drone's true mass, drag, kf, km about the nominal airframe
    MAPS = 10  #: generated territories (chaoswarm.mission.maps)
    TARGETS = 11  #: people to find: placement (index 0) and detection thresholds (index 1)


def rng_for(seed: int, stream: Stream, *index: int) -> np.random.Generator:
    """Return the generator for ``stream`` under ``seed``.

    Parameters
    ----------
    seed
        The scenario seed (or a trial seed derived from it), a non-negative integer.
    stream
        Which component the numbers are for.
    index
        Optional further keys, e.g. a trial number or a drone index.
    """
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream), *map(int, index)]))


def trial_seed(seed: int, trial: int) -> int:
    """Seed of trial ``trial`` of an experiment under scenario seed ``seed``.

    Derived through :class:`numpy.random.SeedSequence` so that neighbouring trials are
    statistically independent; returned as a plain 63-bit integer so it can be written
    to ``trials.csv`` and fed back to ``chaoswarm run --seed``.
    """
    ss = np.random.SeedSequence([int(seed), int(trial)])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
