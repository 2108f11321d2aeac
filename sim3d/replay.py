"""Paired open-loop replays: the same command history flown again on a fresh physics plant.

Two runs of the chaotic engine diverge within seconds, so two closed-loop missions compare
two different flights. :func:`record_mission` flies a mission and keeps every command the
physics plant received; :func:`replay` flies that history open loop on a fresh plant for
another scenario variant (the same seed: the same wind, GNSS and link draws), so the
difference is the variant's alone (docs/sitl.md, "The crab angle: what compensation buys").
"""

from __future__ import annotations

from typing import Any

from chaoswarm.mission import run_mission
from chaoswarm.plant import Commands
from chaoswarm.result import MissionResult
from chaoswarm.scenario import Scenario
from chaoswarm.setup import prepare

from .plant import PhysicsPlant

__all__ = ["CommandLog", "record_mission", "replay"]

#: (commands, tick length in s) in the order the plant received them
CommandLog = list[tuple[Commands, float]]


def record_mission(scenario: Scenario) -> tuple[MissionResult, CommandLog]:
    """Fly ``scenario`` closed loop (its plant must be the physics plant); keep its commands.

    The mission loop builds its plant by name, so the recording wraps
    :meth:`PhysicsPlant.step` for the duration of the call (restored on any exit).
    """
    log: CommandLog = []
    original = PhysicsPlant.step

    def recording(self: PhysicsPlant, commands: Commands, dt_s: float) -> Any:
        log.append((commands, dt_s))
        return original(self, commands, dt_s)

    PhysicsPlant.step = recording  # type: ignore[method-assign]
    try:
        result = run_mission(scenario)
    finally:
        PhysicsPlant.step = original  # type: ignore[method-assign]
    if not log:
        raise ValueError(f"scenario {scenario.name!r} did not fly the physics plant")
    return result, log


def replay(scenario: Scenario, log: CommandLog, seed: int | None = None) -> dict[str, float]:
    """Fly ``log`` open loop on a fresh plant for ``scenario``; its extra metrics.

    ``seed``: the draw of territory, launch and disturbances (default: the scenario's).
    """
    plant = PhysicsPlant.from_setup(prepare(scenario, seed))
    try:
        for commands, dt_s in log:
            plant.step(commands, dt_s)
        return plant.extra_metrics()
    finally:
        plant.close()
