"""The engine's values: events, the redirect, goal kinds and the fixed constants."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum, StrEnum
from typing import Any

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Event


class EventKind(StrEnum):
    """What an :class:`EngineEvent` records. Values are the mission's event ``kind`` strings."""

    ESCAPE = "escape"  #: a stuck drone starts an escape toward ``target_m``
    ESCAPE_REACHED = "escape_reached"  #: an escape ended: target reached or its cell scanned
    ESCAPE_TIMEOUT = "escape_timeout"  #: an escape ended at its deadline
    REDIRECT = "redirect"  #: the swarm-wide redirect was issued (drone is None)


@dataclass(frozen=True, slots=True)
class EngineEvent:
    """One engine event; ``drone`` is None for swarm-wide events."""

    t_s: float
    kind: EventKind
    drone: int | None
    target_m: tuple[float, float] | None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_s": round(float(self.t_s), 6), "kind": self.kind.value}
        if self.drone is not None:
            out["drone"] = int(self.drone)
        if self.target_m is not None:
            out["target_m"] = [float(self.target_m[0]), float(self.target_m[1])]
        return out

    def to_event(self) -> Event:
        """The mission-event form (:class:`chaoswarm.core.plant.Event`)."""
        detail = {} if self.target_m is None else {"target_m": list(map(float, self.target_m))}
        return Event(float(self.t_s), self.kind.value, self.drone, detail)


@dataclass(frozen=True, slots=True)
class Redirect:
    """The swarm-wide broadcast redirect: one global target in unscanned space.

    A value, so a lossy uplink can carry it and deliver it to a subset of drones
    through :meth:`ChaoticEngine.apply_redirect`.
    """

    t_s: float  #: mission time it was issued
    target_m: tuple[float, float]  #: (x, y) target, metres, ENU

    def to_json(self) -> dict[str, Any]:
        return {"t_s": float(self.t_s), "target_m": [float(v) for v in self.target_m]}


class GoalKind(IntEnum):
    """A drone's current goal: free exploration, an escape or a redirect."""

    NONE = 0
    ESCAPE = 1
    REDIRECT = 2


@dataclass(frozen=True, slots=True)
class EngineConstants:
    """Fixed engine constants (not adapted). The scenario's ``[engine]`` table maps onto these.

    Weights are dimensionless and relative to the unit vector of the selected heading
    (magnitude 1) and to eq. (3)'s scores (w_unscan · b ∈ [0, b]). docs/engine.md has the
    reasoning behind every default.
    """

    #: SAFE_DISTANCE, m: separation acts on neighbours closer than this. 15 m keeps two
    #: 40 m-wide footprints overlapping by at most ~60 % while leaving room for GNSS error.
    safe_distance_m: float = 15.0
    #: eq. (3) heading-change weight, dimensionless (paper: 0.15).
    w_head: float = 0.15
    #: alignment weight, dimensionless (paper: 0.35).
    w_align: float = 0.35
    #: heading EMA factor per tick, dimensionless in (0, 1] (paper: 0.25).
    alpha_s: float = 0.25
    #: ANTI_JAMMING_STUCK_THRESHOLD: length of the stuck window, in check intervals Δt_c.
    anti_jamming_stuck_threshold: int = 3
    #: SWARM_STUCK_CONSECUTIVE: consecutive checks above τ before a redirect (paper: 4).
    swarm_stuck_consecutive: int = 4
    #: look-ahead ray length beyond the drone's footprint edge, m.
    lookahead_m: float = 60.0
    #: most samples per ray, count; rays are sampled about once per cell up to this cap.
    ray_samples_max: int = 32
    #: weight of the area-vector preference cos(θ_k − φ), dimensionless (< w_head: soft).
    w_area: float = 0.10
    #: weight of the target-bearing preference during an escape/redirect, dimensionless.
    w_goal: float = 1.0
    #: penalty per unit blocked fraction of a candidate's ray, dimensionless.
    w_block: float = 1.0
    #: separation weight, dimensionless; the push per neighbour is SAFE/d − 1.
    w_sep: float = 1.0
    #: cap on the per-neighbour separation gain SAFE/d − 1, dimensionless.
    sep_gain_max: float = 10.0
    #: cohesion weight, dimensionless; multiplied by ξ and by |centroid − p| / radius ≤ 1.
    w_coh: float = 0.3
    #: neighbourhood radius for cohesion and alignment, m.
    neighbour_radius_m: float = 60.0
    #: centroid-leash weight, dimensionless.
    w_leash: float = 1.0
    #: centroid-leash EMA factor per tick, dimensionless in (0, 1].
    leash_alpha: float = 0.2
    #: an escape/redirect ends within this distance of its target, m.
    escape_arrival_m: float = 10.0
    #: an escape/redirect ends this long after it started if not reached, s.
    goal_timeout_s: float = 30.0
    #: fly escapes/redirects at the drone's max speed (True) or at cruise speed (False).
    goal_at_max_speed: bool = False
    #: scan events a drone's cell must have had to count as "already scanned" in the
    #: swarm-stuck check, count (1 would count the drone's own fresh pass).
    stuck_cell_visits_min: int = 2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            key = f"engine.{f.name}"
            if f.type in ("bool", bool):
                if not isinstance(v, bool):
                    raise ScenarioError(key, v, "true or false")
                continue
            if f.type in ("int", int):
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ScenarioError(key, v, "an integer >= 1")
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ScenarioError(key, v, "a finite number")
            if f.name in ("alpha_s", "leash_alpha"):
                if not 0.0 < v <= 1.0:
                    raise ScenarioError(key, v, "a number in (0, 1]")
            elif f.name.endswith("_m") or f.name.endswith("_s") or f.name == "sep_gain_max":
                if v <= 0.0:
                    raise ScenarioError(key, v, "a number > 0")
            elif v < 0.0:
                raise ScenarioError(key, v, "a number >= 0")

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
