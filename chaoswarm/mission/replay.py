"""Paired open-loop replays: the same command history flown again on a fresh plant.

Two runs of the chaotic engine diverge within seconds, so two closed-loop missions compare
two different flights. :func:`record_mission` flies a mission and keeps every command its
plant received; :func:`replay` flies that history open loop on a fresh plant for another
scenario variant (the same seed: the same wind, GNSS and link draws), so the difference is
the variant's alone (docs/sitl.md, "The crab angle: what compensation buys").

Both take the plant through :func:`chaoswarm.mission.loop.run_mission`'s ``plant_factory``
argument: the recording wraps the plant the factory builds, and nothing is patched.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.plant import Commands, Event, Observation, Plant, PlantSpec, Truth
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import load_plant_factory, run_mission
from chaoswarm.mission.result import MissionResult
from chaoswarm.mission.scenario import PlantKind, Scenario

__all__ = ["CommandLog", "PlantWrapper", "RecordingPlant", "record_mission", "replay"]

#: (commands, tick length in s) in the order the plant received them
CommandLog = list[tuple[Commands, float]]


@dataclass
class PlantWrapper:
    """A plant that is ``inner`` in every respect; subclasses override what they record.

    Both wrappers a mission is flown through (:class:`RecordingPlant` here and
    ``chaoswarm.app.series.SeriesRecorder``) delegate the whole
    :class:`~chaoswarm.core.plant.Plant` protocol, so the delegation lives once.
    """

    inner: Plant

    @property
    def name(self) -> str:
        return self.inner.name

    @property
    def n_drones(self) -> int:
        return self.inner.n_drones

    @property
    def observes_truth(self) -> bool:
        return self.inner.observes_truth

    @property
    def nav_sigma_m(self) -> float:
        return self.inner.nav_sigma_m

    def observe(self) -> Observation:
        return self.inner.observe()

    def step(self, commands: Commands, dt_s: float) -> Observation:
        return self.inner.step(commands, dt_s)

    def truth(self) -> Truth:
        return self.inner.truth()

    def drain_events(self) -> list[Event]:
        return self.inner.drain_events()

    def extra_metrics(self) -> dict[str, float]:
        return self.inner.extra_metrics()

    def series(self) -> dict[str, NDArray[np.float64]]:
        return self.inner.series()

    def close(self) -> None:
        self.inner.close()


@dataclass
class RecordingPlant(PlantWrapper):
    """A plant that keeps every command it is stepped with, and otherwise is ``inner``."""

    log: CommandLog = field(default_factory=list)

    def step(self, commands: Commands, dt_s: float) -> Observation:
        self.log.append((commands, dt_s))
        return self.inner.step(commands, dt_s)


def record_mission(scenario: Scenario) -> tuple[MissionResult, CommandLog]:
    """Fly ``scenario`` closed loop on the physics plant; keep its commands.

    Raises
    ------
    ValueError
        The scenario's plant is not the physics plant (a grid replay measures nothing).
    """
    if scenario.mission.plant is not PlantKind.PHYSICS:
        raise ValueError(f"scenario {scenario.name!r} does not fly the physics plant")
    inner = load_plant_factory(PlantKind.PHYSICS)
    recorders: list[RecordingPlant] = []

    def factory(spec: PlantSpec) -> Plant:
        recorders.append(RecordingPlant(inner(spec)))
        return recorders[-1]

    result = run_mission(scenario, plant_factory=factory)
    return result, recorders[0].log


def replay(scenario: Scenario, log: CommandLog, seed: int | None = None) -> dict[str, float]:
    """Fly ``log`` open loop on a fresh physics plant for ``scenario``; its extra metrics.

    ``seed``: the draw of territory, launch and disturbances (default: the scenario's).
    """
    plant = load_plant_factory(PlantKind.PHYSICS)(prepare(scenario, seed).plant_spec())
    try:
        for commands, dt_s in log:
            plant.step(commands, dt_s)
        return plant.extra_metrics()
    finally:
        plant.close()
