"""The radio links between the ground station and the drones, and what they carry.

One :class:`~sim3d.link.DelayLine` per drone per direction (stream ``Stream.LINK``, index
(direction, drone)), at physics-step resolution, FIFO:

* **uplink**, at every mission tick: one command packet per live drone, (track, speed,
  altitude), plus, with the neighbour guard on, the ground station's newest reports of
  every drone (the relay, :data:`sim3d.guards.PeerView`). A lost command leaves the drone
  flying its last one. The engine's swarm-wide redirect is not a packet of its own: it
  changes the per-drone commands, which go up every tick.
* **downlink**, at every mission tick: one telemetry packet per live drone, its
  navigation solution ``(t, x, y, v_e, v_n, fix_age_s)``. The ground station takes the
  newest packet that arrived during the tick; one whose fix is older than the timeout
  says 'no fix' and updates nothing (the drone is not ``reporting``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.config import LinkConfig
from chaoswarm.core.plant import Commands, Observation
from chaoswarm.core.rng import Stream, rng_for

from .guards import PeerView
from .link import DelayLine, Link

__all__ = ["HEADING_MIN_SPEED_MPS", "Telemetry"]

HEADING_MIN_SPEED_MPS = 0.5  #: below this reported speed the reported heading is held
_UP, _DOWN = 0, 1  #: link directions (the LINK stream's first index)


class Telemetry:
    """Both links of every drone, the commands delivered and the ground station's reports.

    Parameters
    ----------
    lc
        The scenario's ``[link]`` table.
    n
        Drones.
    physics_hz
        Resolution of the delay lines, Hz.
    tick_s
        Mission tick, s (how many ticks of commands can be in the air).
    seed
        Mission seed (``Stream.LINK``).
    start_heading_rad, altitude_m
        The command held before the first packet arrives (speed 0).
    timeout_s
        A report whose fix is older than this says 'no fix', s.
    relay
        Command packets relay the swarm's telemetry (the neighbour guard's view).
    """

    def __init__(
        self,
        lc: LinkConfig,
        n: int,
        physics_hz: int,
        tick_s: float,
        seed: int,
        start_heading_rad: NDArray[np.float64],
        altitude_m: float,
        *,
        timeout_s: float,
        relay: bool,
    ) -> None:
        self._n = n
        self._dt = 1.0 / physics_hz
        self.timeout_s = float(timeout_s)
        self.relay = bool(relay)
        link = Link(latency_s=lc.latency_s, jitter_s=lc.jitter_s, loss=lc.loss)
        self.uplink = [
            DelayLine(link, self._dt, rng_for(seed, Stream.LINK, _UP, i)) for i in range(n)
        ]
        self.downlink = [
            DelayLine(link, self._dt, rng_for(seed, Stream.LINK, _DOWN, i)) for i in range(n)
        ]
        in_air = math.ceil((lc.latency_s + lc.jitter_s) / tick_s + 1e-9) + 1
        self.recent_speed = np.zeros((in_air, n))  #: speeds of the last commands sent, m/s
        #: the command each drone holds: track (rad), speed (m/s), altitude (m)
        self.cmd_track = np.array(start_heading_rad, dtype=np.float64).copy()
        self.cmd_speed = np.zeros(n)
        self.cmd_alt = np.full(n, float(altitude_m))
        self.deliveries: list[list[int]] = [[] for _ in range(n)]  #: physics steps, per drone
        #: the ground station's newest usable report of each drone: time (s), position (m),
        #: velocity (m/s) and the heading derived from it (rad)
        self.rep_t = np.zeros(n)
        self.rep_pos = np.zeros((n, 2))
        self.rep_vel = np.zeros((n, 2))
        self.rep_heading = np.array(start_heading_rad, dtype=np.float64).copy()
        self.n_no_fix = 0  #: telemetry packets received with a fix older than the timeout

    def add_blackout(self, from_s: float, to_s: float) -> None:
        """Every packet sent in [from_s, to_s) on either link is lost."""
        for line in (*self.uplink, *self.downlink):
            line.add_blackout(from_s, to_s)

    def snapshot(self, active: NDArray[np.bool_]) -> PeerView:
        """The ground station's newest reports of every drone, as a command packet relays them.

        Python lists: the neighbour guard's plain-Python scan reads them, and one snapshot
        is shared by the packets of one tick (read only). ``active``: (n,) flying drones.
        """
        return (
            self.rep_t.tolist(),
            self.rep_pos.tolist(),
            self.rep_vel.tolist(),
            active.tolist(),
        )

    def uplink_send(
        self, k: int, commands: Commands, alive: NDArray[np.bool_], active: NDArray[np.bool_]
    ) -> None:
        """One command packet per live drone at step ``k``; the redirect rides in them.

        ``alive``: (n,) drones that can receive; ``active``: (n,) what the ground station
        believes is flying (relayed with the reports).
        """
        n = self._n
        hdg = np.asarray(commands.heading_rad, dtype=np.float64)
        spd = np.asarray(commands.speed_mps, dtype=np.float64)
        alt = np.asarray(commands.altitude_m, dtype=np.float64)
        if hdg.shape != (n,) or spd.shape != (n,) or alt.shape != (n,):
            raise ValueError(f"commands must have shape ({n},)")
        recent = self.recent_speed  # shift in place (np.roll costs ~25 µs a call)
        recent[1:] = recent[:-1]  # numpy buffers the overlapping copy
        recent[0] = spd
        rows = zip(hdg.tolist(), spd.tolist(), alt.tolist(), strict=True)
        if self.relay:  # every command packet relays the swarm's telemetry
            snap = self.snapshot(active)
            for i, (h, s, a) in enumerate(rows):
                if alive[i]:
                    self.uplink[i].push(k, (h, s, a, snap))
            return
        for i, (h, s, a) in enumerate(rows):
            if alive[i]:
                self.uplink[i].push(k, (h, s, a))

    def uplink_receive(self, k: int, views: list[PeerView | None]) -> None:
        """Take the commands due at step ``k`` (the newest counts) into the held command.

        With the relay on, the packet's reports go into ``views`` (per drone).
        """
        for i, line in enumerate(self.uplink):
            if line.next_due <= k:  # else nothing is due: no pop_ready call (48 Hz × n)
                got = line.pop_ready(k)
                if got:
                    if self.relay:  # the packet also relays the others' telemetry
                        pkt = got[-1]
                        self.cmd_track[i], self.cmd_speed[i], self.cmd_alt[i] = pkt[:3]
                        views[i] = pkt[3]
                    else:
                        self.cmd_track[i], self.cmd_speed[i], self.cmd_alt[i] = got[-1]
                    self.deliveries[i].append(k)

    def fastest_speed(
        self, fly_speed: NDArray[np.float64], v_top: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(n,) the fastest speed each drone can fly this tick, m/s: the one it flies or any
        command still in the uplink, capped at its top speed ``v_top``."""
        return np.minimum(np.maximum(fly_speed, self.recent_speed.max(axis=0)), v_top)

    def downlink_send(
        self,
        k: int,
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        fix_t_s: NDArray[np.float64],
        alive: NDArray[np.bool_],
    ) -> None:
        """One telemetry packet per live drone: its navigation solution and the fix's age.

        ``pos``, ``vel``: (n, 3) the nav solution at step ``k``, m and m/s; ``fix_t_s``:
        (n,) when the newest fix reached the filter, s.
        """
        t = k * self._dt
        age = (t - fix_t_s).tolist()
        alive_l = alive.tolist()
        for i, ((x, y, _z), (ve, vn, _vz)) in enumerate(
            zip(pos.tolist(), vel.tolist(), strict=True)
        ):
            if alive_l[i]:
                self.downlink[i].push(k, (t, x, y, ve, vn, age[i]))

    def downlink_receive(self, k: int) -> NDArray[np.bool_]:
        """Pop the telemetry due at step ``k``; returns (n,) whether a usable report arrived.

        The newest packet counts. One whose fix is older than :attr:`timeout_s` is the
        autopilot saying 'no fix' (a GNSS dropout): it updates nothing and the drone is
        not reporting, so the engine dead-reckons it and no coverage is claimed.
        """
        arrived = np.zeros(self._n, dtype=bool)
        for i, line in enumerate(self.downlink):
            if line.next_due <= k:
                got = line.pop_ready(k)
                if got:
                    _t, x, y, ve, vn, age = got[-1]
                    if age > self.timeout_s + 1e-9:
                        self.n_no_fix += 1
                        continue
                    self.rep_pos[i] = (x, y)
                    self.rep_vel[i] = (ve, vn)
                    self.rep_t[i] = _t
                    arrived[i] = True
        return arrived

    def observation(
        self,
        t_s: float,
        arrived: NDArray[np.bool_],
        active: NDArray[np.bool_],
        energy_wh: NDArray[np.float64],
        wind_est_mps: NDArray[np.float64] | None = None,
    ) -> Observation:
        """What the ground station sees at ``t_s``: the newest reports (``arrived``: (n,)
        a usable one came this tick; ``active``: (n,) flying; ``wind_est_mps``: (n, 2) the
        drones' wind estimates, m/s, or None). Heading from the reported velocity, held
        below :data:`HEADING_MIN_SPEED_MPS`."""
        speed = np.hypot(self.rep_vel[:, 0], self.rep_vel[:, 1])
        moving = arrived & (speed >= HEADING_MIN_SPEED_MPS)
        self.rep_heading[moving] = np.arctan2(self.rep_vel[moving, 1], self.rep_vel[moving, 0])
        return Observation(
            t_s=t_s,
            pos_m=self.rep_pos.copy(),
            heading_rad=self.rep_heading.copy(),
            speed_mps=speed,
            active=active,
            reporting=arrived & active,
            energy_wh=energy_wh,
            wind_est_mps=wind_est_mps,
        )

    def counts(self) -> dict[str, Any]:
        """Packets sent, lost and delivered on both links."""
        up_sent = sum(line.n_pushed for line in self.uplink)
        up_lost = sum(line.n_lost for line in self.uplink)
        dn_sent = sum(line.n_pushed for line in self.downlink)
        dn_lost = sum(line.n_lost for line in self.downlink)
        return {
            "uplink_sent": int(up_sent),
            "uplink_lost": int(up_lost),
            "uplink_delivered": int(sum(len(d) for d in self.deliveries)),
            "uplink_loss_measured": float(up_lost / up_sent) if up_sent else 0.0,
            "downlink_sent": int(dn_sent),
            "downlink_lost": int(dn_lost),
            "downlink_loss_measured": float(dn_lost / dn_sent) if dn_sent else 0.0,
        }
