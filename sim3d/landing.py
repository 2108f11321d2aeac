"""The autopilot's land mode: hold over the home point, descend, touch down, disarm.

On a land command (``Commands.land``, latched) a drone's autopilot stops flying the
ground station's track and speed and, through the same cascade:

* flies to its home point (its launch position, recorded at start) at
  min(:data:`HOLD_MAX_SPEED_MPS`, :data:`HOLD_GAIN_PER_S` · d);
* once within :data:`DESCEND_RADIUS_M` of it, descends: the altitude setpoint ramps down
  at :data:`chaoswarm.core.plant.DESCENT`'s rate for the navigation altitude (1.5 m/s,
  0.5 m/s below 3 m; the cascade's altitude P loop then tracks the ramp's rate, and its
  vertical speed is limited to 2 m/s down anyway); the setpoint never leads the
  altitude by more than :data:`MAX_LEAD_M`;
* at touchdown (the swarm's ``LANDED`` status: a ground contact slower than its crash
  limits) the drone is disarmed (motors off, taken out of the flight as ``disabled``,
  which is no crash) and an event ``landed`` is logged with ``touchdown_mps`` (the true
  vertical speed at the last autopilot step before the contact), ``hard_landing``
  (``touchdown_mps`` > :data:`HARD_LANDING_MPS`) and ``distance_from_launch_m`` (true).

A touch faster than the swarm's crash limit (2 m/s down) is a ``crash`` as before, with no
``landed`` event.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.plant import DESCENT, DescentProfile, Event

from .faults import EventLog
from .multirotor import DroneStatus, MultirotorSwarm, OutReason
from .navigation import Navigation, TrueState
from .telemetry import Telemetry

__all__ = [
    "DESCEND_RADIUS_M",
    "HARD_LANDING_MPS",
    "HOLD_GAIN_PER_S",
    "HOLD_MAX_SPEED_MPS",
    "MAX_LEAD_M",
    "LandMode",
]

HOLD_MAX_SPEED_MPS = 2.0  #: fastest a landing drone moves toward its home point, m/s
HOLD_GAIN_PER_S = 0.5  #: speed per metre off the home point, 1/s
DESCEND_RADIUS_M = 3.0  #: descend only within this horizontal distance of home, m
MAX_LEAD_M = 1.5  #: the altitude setpoint stays within this below the altitude, m
#: a touchdown faster than this (down) is flagged hard (PX4's land speed is 0.7 m/s;
#: the swarm's crash limit is 2 m/s), m/s
HARD_LANDING_MPS = 1.0

_LANDED = int(DroneStatus.LANDED)
_OUT = int(DroneStatus.OUT)


class LandMode:
    """The land mode of every drone of the swarm.

    Parameters
    ----------
    swarm
        The bodies (their status, :meth:`MultirotorSwarm.disable` to disarm); their
        positions now are the home points.
    autopilot_hz
        The rate :meth:`setpoints` is called at, Hz.
    log
        The plant's event log (``landed`` events go there).
    descent
        The descent profile.
    """

    def __init__(
        self,
        swarm: MultirotorSwarm,
        autopilot_hz: int,
        log: EventLog,
        descent: DescentProfile = DESCENT,
    ) -> None:
        n = swarm.n
        self._swarm = swarm
        self._log = log
        self.home_m = np.array(swarm.state()[0][:, :2], dtype=np.float64)  #: (n, 2) home, m
        self._dt = 1.0 / autopilot_hz
        self._descent = descent
        self.landing = np.zeros(n, dtype=bool)  #: (n,) in land mode
        self.active = False  #: some drone is in land mode
        self._alt_sp = np.zeros(n)
        self._vz_prev = np.zeros(n)

    def command(self, land: NDArray[np.bool_] | None, alive: NDArray[np.bool_]) -> None:
        """Latch the land commands of this tick (None: none)."""
        if land is None:
            return
        new = np.asarray(land, dtype=bool).reshape(-1) & alive & ~self.landing
        if new.any():
            self.landing |= new
            self._alt_sp[new] = np.inf  # set from the altitude at the first descent step
            self.active = True

    def setpoints(
        self,
        t_s: float,
        nav: Navigation,
        truth: TrueState,
        link: Telemetry,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """One autopilot step: the (n,) track, speed and altitude to fly (the delivered
        commands ``link.cmd_*``, the land mode's for the landing drones); touchdowns."""
        track, speed, alt = link.cmd_track, link.cmd_speed, link.cmd_alt
        if not self.active:
            return track, speed, alt
        self._touchdowns(t_s, truth)
        lnd = self.landing
        d = self.home_m - nav.pos[:, :2]
        dist = np.hypot(d[:, 0], d[:, 1])
        track = np.where(lnd, np.arctan2(d[:, 1], d[:, 0]), track)
        speed = np.where(lnd, np.minimum(HOLD_MAX_SPEED_MPS, HOLD_GAIN_PER_S * dist), speed)
        z = nav.pos[:, 2]
        down = lnd & (dist < DESCEND_RADIUS_M)
        sp = np.minimum(self._alt_sp, z)  # the first descent step starts at the altitude
        sp = np.maximum(sp - self._descent.rate_mps(z) * self._dt, z - MAX_LEAD_M)
        self._alt_sp = np.where(down, sp, self._alt_sp)
        alt = np.where(down, self._alt_sp, np.where(lnd, np.minimum(self._alt_sp, alt), alt))
        self._vz_prev = truth.vel[:, 2].copy()
        return track, speed, alt

    def _touchdowns(self, t_s: float, truth: TrueState) -> None:
        """Disarm the landing drones that touched down; drop those that are out."""
        status = self._swarm.status
        for i in np.flatnonzero(self.landing):
            if status[i] == _LANDED:
                v = max(0.0, -float(self._vz_prev[i]))
                off = truth.pos[i, :2] - self.home_m[i]
                detail = {
                    "touchdown_mps": round(v, 6),
                    "hard_landing": bool(v > HARD_LANDING_MPS),
                    "distance_from_launch_m": round(float(np.hypot(off[0], off[1])), 6),
                }
                self._log.events.append(Event(t_s, "landed", int(i), detail))
                self._swarm.disable(int(i), OutReason.DISABLED, "disarmed after landing")
                self.landing[i] = False
            elif status[i] == _OUT:  # crashed or empty on the way down: no landing
                self.landing[i] = False
        self.active = bool(self.landing.any())
