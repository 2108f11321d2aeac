"""The scenario's ``[[faults]]`` on the physics plant, and the plant's event log.

* drone loss: the drone is switched off at the first physics step at or after ``at_s``
  (an event ``drone_loss``);
* GNSS dropout: the drone's receiver gives no fix in [from_s, to_s) (``gnss_dropout``,
  logged at ``from_s``);
* link blackout: every packet sent in [from_s, to_s) on every link is lost
  (``link_blackout``, logged at ``from_s``).

:class:`EventLog` turns the swarm's exits into events (``crash``, ``battery_empty``) and
stops the run on a non-finite state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from chaoswarm.core.config import (
    DroneLoss,
    FaultConfig,
    GnssDropout,
    check_fault_drones,
)
from chaoswarm.core.errors import SimulationFailure
from chaoswarm.core.plant import Event

from .gnss import GnssReceiver
from .multirotor import MultirotorSwarm, OutReason
from .navigation import step_at
from .telemetry import Telemetry

__all__ = ["NO_FAULT_K", "EventLog", "FaultSchedule"]

NO_FAULT_K = 2**62  #: :meth:`FaultSchedule.next_k` when no fault is left


class FaultSchedule:
    """Drone losses by physics step; the other faults are set up in the sensors and links.

    Parameters
    ----------
    faults
        The scenario's faults.
    n, physics_hz
        Drones; the physics rate, Hz.
    receiver, telemetry
        Where a GNSS dropout and a link blackout are set up.

    Raises
    ------
    ScenarioError
        A fault naming a drone that does not exist.
    """

    def __init__(
        self,
        faults: Sequence[FaultConfig],
        n: int,
        physics_hz: int,
        receiver: GnssReceiver,
        telemetry: Telemetry,
    ) -> None:
        self.steps: dict[int, list[int]] = {}  #: physics step → drones lost there
        #: timed events of the faults, by time (moved to the log when their time comes)
        self.pending: list[Event] = []
        check_fault_drones(faults, n)
        for f in faults:
            if isinstance(f, DroneLoss):
                self.steps.setdefault(step_at(f.at_s, physics_hz), []).append(int(f.drone))
            elif isinstance(f, GnssDropout):
                receiver.set_dropout(int(f.drone), float(f.from_s), float(f.to_s))
                detail = {"to_s": float(f.to_s)}
                self.pending.append(Event(float(f.from_s), "gnss_dropout", int(f.drone), detail))
            else:
                telemetry.add_blackout(float(f.from_s), float(f.to_s))
                detail = {"to_s": float(f.to_s)}
                self.pending.append(Event(float(f.from_s), "link_blackout", None, detail))
        self.pending.sort(key=lambda e: e.t_s)

    def next_k(self, k: int) -> int:
        """The first drone-loss step after ``k`` (:data:`NO_FAULT_K` when none is left)."""
        later = [s for s in self.steps if s > k]
        return min(later) if later else NO_FAULT_K

    def inject(self, k: int, swarm: MultirotorSwarm, dt_s: float) -> list[Event]:
        """Switch off the drones lost at step ``k``; their ``drone_loss`` events."""
        out = []
        for drone in self.steps.pop(k):
            if swarm.alive[drone]:
                swarm.disable(drone, OutReason.DISABLED, "injected drone loss")
            out.append(Event(k * dt_s, "drone_loss", drone, {}))
        return out

    def due(self, t_s: float) -> list[Event]:
        """The faults' timed events due by ``t_s`` (removed from :attr:`pending`)."""
        out = []
        while self.pending and self.pending[0].t_s <= t_s + 1e-9:
            out.append(self.pending.pop(0))
        return out


class EventLog:
    """The plant's events since the last :meth:`drain`: faults, crashes, empty batteries."""

    def __init__(self) -> None:
        self.events: list[Event] = []
        self._n_crash_seen = 0

    def collect(self, swarm: MultirotorSwarm) -> None:
        """Turn the swarm's new exits into events.

        Raises
        ------
        SimulationFailure
            A non-finite state: NaN/inf is a numerical failure of a model, not a flight
            event. A physical divergence (inverted, runaway) takes only that drone out,
            like a crash, and the rest fly on.
        """
        crashes = swarm.crash_events
        for ce in crashes[self._n_crash_seen :]:
            if ce.reason is OutReason.NON_FINITE:
                raise SimulationFailure(
                    f"drone {ce.drone} non_finite at t = {ce.t_s:.3f} s: {ce.detail}"
                )
            if ce.reason is OutReason.DISABLED:
                continue  # reported as "drone_loss" when injected
            kind = "battery_empty" if ce.reason is OutReason.BATTERY_EMPTY else "crash"
            detail: dict[str, Any] = {"reason": ce.reason.value, "detail": ce.detail}
            if math.isfinite(ce.speed_mps):
                detail["speed_mps"] = round(float(ce.speed_mps), 6)
            self.events.append(Event(float(ce.t_s), kind, int(ce.drone), detail))
        self._n_crash_seen = len(crashes)

    def drain(self) -> list[Event]:
        """The events since the last call."""
        out, self.events = self.events, []
        return out
