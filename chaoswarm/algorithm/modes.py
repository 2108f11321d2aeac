"""The ways a swarm can be driven: the paper's two and the classic baselines."""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    """How the swarm is driven."""

    ADAPTIVE = "adaptive"  #: chaotic engine + adaptive controller (the paper's method)
    FIXED = "fixed"  #: chaotic engine with the Table 1 baseline θ, no adaptation
    LAWNMOWER = "lawnmower"  #: boustrophedon baseline that re-plans a lost drone's strips
    RANDOM = "random"  #: random-walk baseline
    LEVY = "levy"  #: Lévy-walk baseline
    FRONTIER = "frontier"  #: greedy nearest-frontier baseline
    #: chaotic engine + one adaptive controller per drone on its neighbourhood's profile
    ADAPTIVE_LOCAL = "adaptive_local"
    #: the lawnmower's plan without its re-plan (a lost drone's strips stay unflown)
    LAWNMOWER_STATIC = "lawnmower_static"
    #: random billiard: a random heading kept until the free area ends ahead (Koopman's searcher)
    RANDOM_SEARCH = "random_search"
