"""Onboard navigation: GNSS fixes and a baro altitude → the autopilot's navigation solution.

* :class:`TrueState`: the true state of the swarm at a physics step, read once per step
  and pushed into the GNSS receiver (which interpolates linearly between pushes) and into
  a short history (to get a fix's error at its epoch).
* :class:`Navigation`: attitude and body rates are the true ones (IMU + attitude filter).
  Horizontal position and velocity are the last GNSS fix propagated to *now* by the IMU,
  as a delayed-state EKF (PX4 EKF2) produces: the fix's noise and bias stay, its lag does
  not, and its velocity error integrates over the time since the fix's epoch (a few cm
  between fixes; the dead-reckoning drift in a GNSS dropout, linear in time). Altitude:
  the truth plus a white baro-like noise of :data:`BARO_SIGMA_M`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from chaoswarm.core.config import GnssConfig
from chaoswarm.core.rng import Stream, rng_for

from .gnss import GnssParams, GnssReceiver, TruthHistory
from .gnss import preset as gnss_preset
from .multirotor import MultirotorSwarm

__all__ = [
    "BARO_SIGMA_M",
    "Navigation",
    "TrueState",
    "gnss_params_from_config",
    "step_at",
]

_F8 = NDArray[np.float64]
BARO_SIGMA_M = 0.05  #: white noise of the onboard altitude (baro-like), m
NAV_TIMEOUT_FIXES = 2.5  #: telemetry says 'no fix' once the fix is older than this many periods
NAV_TIMEOUT_MIN_S = 0.5  #: ... but never sooner than this (fast or 'perfect' receivers)


def step_at(t_s: float, physics_hz: int) -> int:
    """The first physics step at or after ``t_s``."""
    return max(0, math.ceil(t_s * physics_hz - 1e-9))


def gnss_params_from_config(gc: GnssConfig) -> GnssParams:
    """The receiver model of a scenario's ``[gnss]`` table.

    ``sigma_m`` in a scenario is the *total* per-axis horizontal σ (white noise and
    Gauss–Markov bias together, what ``nav_sigma_m`` reports and the 3σ inflation uses):
    the preset's white and bias parts are scaled together to reach it (for ``perfect``,
    which has neither, half of σ is white and the rest bias, as in the noisy presets).
    ``rate_hz``, ``lag_s`` and ``bias_tau_s`` replace the preset's values.
    """
    over: dict[str, Any] = {}
    for key in ("rate_hz", "lag_s", "bias_tau_s"):
        v = getattr(gc, key)
        if v is not None:
            over[key] = float(v)
    base = gnss_preset(gc.preset, **over)
    if gc.sigma_m is None:
        return base
    sigma = float(gc.sigma_m)
    total = base.total_sigma_m
    if total > 0:
        white, bias = base.sigma_m * sigma / total, base.bias_sigma_m * sigma / total
        return gnss_preset(gc.preset, **over, sigma_m=white, bias_sigma_m=bias)
    white = 0.5 * sigma
    bias = math.sqrt(max(sigma * sigma - white * white, 0.0))
    return gnss_preset(
        gc.preset,
        **over,
        sigma_m=white,
        sigma_v_m=1.5 * white,
        bias_sigma_m=bias,
        bias_sigma_v_m=1.5 * bias,
        bias_tau_s=over.get("bias_tau_s", 60.0),
    )


@njit(cache=True)
def _propagate_kernel(
    t_s: float, tp: _F8, tv: _F8, ep: _F8, ev: _F8, epoch: _F8, baro: _F8, pos: _F8, vel: _F8
) -> None:  # pragma: no cover - compiled
    """The last fix propagated to ``t_s`` into ``pos``, ``vel`` (n, 3): x, y = (truth + the
    fix's error) + its velocity error × (t − epoch); z = the truth (+ ``baro`` (n,); none if
    it is empty); v = truth + the fix's velocity error. The numpy expressions' operations
    in their order (one call instead of eight: ~10 µs an autopilot step). ``tp``, ``tv``: true
    position and velocity; ``ep``, ``ev``: the fix's errors, (n, 3); ``epoch``: (n,) its epoch."""
    for i in range(tp.shape[0]):
        age = t_s - epoch[i]
        for c in range(2):
            pos[i, c] = (tp[i, c] + ep[i, c]) + ev[i, c] * age
        pos[i, 2] = tp[i, 2] + baro[i] if baro.shape[0] else tp[i, 2]
        for c in range(3):
            vel[i, c] = tv[i, c] + ev[i, c]


class TrueState:
    """The swarm's true state at the last physics step read, pushed into the GNSS.

    Attributes ``pos``, ``vel`` ((n, 3) m, m/s), ``omega_b`` ((n, 3) body rates, rad/s)
    and ``rot`` ((n, 3, 3) body → world) hold the state at step :attr:`k`.
    """

    def __init__(self, swarm: MultirotorSwarm, dt_s: float, sinks: tuple[Any, ...]) -> None:
        self._swarm = swarm
        self._dt = dt_s
        self._sinks = sinks  # receivers of push_state(t, pos, vel) / push(t, pos, vel)
        self.k = -1
        self.pos = self.vel = self.omega_b = np.zeros((0, 3))
        self.rot = np.zeros((0, 3, 3))

    def read(self, k: int) -> None:
        """Read the true state at step ``k`` (once) and record it for the GNSS."""
        if self.k == k:
            return
        pos, vel, self.omega_b, self.rot = self._swarm.true_state()
        self.pos, self.vel = pos, vel
        t = k * self._dt
        for push in self._sinks:
            push(t, pos, vel)
        self.k = k


class Navigation:
    """GNSS receivers and baro of the fleet, and the navigation solution they give.

    Parameters
    ----------
    params
        The receiver model (:func:`gnss_params_from_config`).
    swarm
        The bodies whose true state the sensors measure.
    physics_hz, autopilot_hz
        The loop's rates, Hz (the autopilot rate divides the physics rate).
    seed
        Mission seed: the receivers draw from ``Stream.GNSS``, the baro from
        ``(Stream.GNSS, 1)``.
    """

    def __init__(
        self,
        params: GnssParams,
        swarm: MultirotorSwarm,
        physics_hz: int,
        autopilot_hz: int,
        seed: int,
    ) -> None:
        n = swarm.n
        self.params = params
        self.physics_hz, self.autopilot_hz = physics_hz, autopilot_hz
        self._dt = 1.0 / physics_hz
        self._ap_every = physics_hz // autopilot_hz
        #: per-axis σ of the position the swarm sees (the mission's optional 3σ inflation)
        self.nav_sigma_m = float(params.total_sigma_m)
        self.receiver = GnssReceiver(params, n, rng_for(seed, Stream.GNSS))
        self._baro_rng = rng_for(seed, Stream.GNSS, 1)
        # Baro noise drawn a second of autopilot steps at a time: the Generator fills a
        # (rows, n) block in the order of successive (n,) draws, so the values are the
        # same as one draw per step, for one numpy call in 48.
        self._baro_block = np.empty((0, n))
        self._baro_row = 0
        rate = params.rate_hz
        self.every_ap = rate is None  #: 'perfect': a fix at every autopilot step
        #: the fix period, s (the autopilot period for 'perfect')
        self.period_s = 1.0 / autopilot_hz if rate is None else 1.0 / rate
        self._history = TruthHistory(params.lag_s + self.period_s + 0.5)
        # push_state: the state's arrays are fresh copies of each read, never written again
        self.truth = TrueState(swarm, self._dt, (self.receiver.push_state, self._history.push))
        self._err_pos = np.zeros((n, 3))
        self._err_vel = np.zeros((n, 3))
        self.fresh = np.zeros(n, dtype=bool)  #: a fix since the last wind-estimate update
        self.any_fresh = False  #: = fresh.any(), kept without a numpy reduction
        self._fix_epoch_s = np.zeros(n)  # epoch (truth time) of each drone's last fix
        self.fix_t_s = np.zeros(n)  #: when each drone's last fix reached the filter, s
        self.next_fix_k = 0  #: the physics step of the next GNSS epoch
        #: telemetry whose fix is older than this reports 'no fix' (reporting False)
        self.timeout_s = (
            NAV_TIMEOUT_MIN_S if rate is None else max(NAV_TIMEOUT_MIN_S, NAV_TIMEOUT_FIXES / rate)
        )
        #: the last navigation solution, (n, 3) m and m/s (baro z)
        self.pos, self.vel = np.zeros((n, 3)), np.zeros((n, 3))
        self._no_baro = np.zeros(0)  # the kernel's 'no baro' (true z)

    def epoch(self, k: int) -> None:
        """Ask the receivers for a fix at step ``k``; a new fix resets that drone's nav error."""
        self.truth.read(k)
        t = k * self._dt
        fix = self.receiver.measure(t)
        rate = self.params.rate_hz
        if rate is None:
            self.next_fix_k = (k // self._ap_every + 1) * self._ap_every
        else:
            j = math.floor(t * rate + 1e-9) + 1
            self.next_fix_k = step_at(j / rate, self.physics_hz)
        new = fix.new
        if not np.count_nonzero(new):  # = not new.any(), a third of its cost
            return
        epoch = float(fix.epoch_s[np.flatnonzero(new)[0]])
        pos_e, vel_e = self._history.at(epoch)
        rows: NDArray[np.bool_] | slice = new
        if np.count_nonzero(new) == new.size:  # every drone: whole rows, no mask (same values)
            rows = slice(None)
            self._err_pos[:] = fix.pos_m - pos_e
            self._err_vel[:] = fix.vel_mps - vel_e
        else:
            self._err_pos[new] = fix.pos_m[new] - pos_e[new]
            self._err_vel[new] = fix.vel_mps[new] - vel_e[new]
        self.fresh[rows] = True
        self.any_fresh = True
        self._fix_epoch_s[rows] = epoch
        self.fix_t_s[rows] = t

    def horizontal(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The navigation solution at step ``k`` (truth read there), z untouched.

        The last fix propagated to now by the IMU (a delayed-state EKF): the fix's
        position and velocity errors stay, its lag does not, and the velocity error
        integrates over the time since the fix's epoch. Returns (n, 3) position (true z)
        and (n, 3) velocity, m and m/s.
        """
        return self._propagated(k, None)

    def solve(self, k: int) -> None:
        """The autopilot's solution at step ``k`` into :attr:`pos`, :attr:`vel` (baro z)."""
        self.pos, self.vel = self._propagated(k, self.baro_noise())

    def _propagated(
        self, k: int, baro: NDArray[np.float64] | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`horizontal` (``baro`` None) or :meth:`solve`'s solution with the (n,) baro
        noise added to the true z, in one compiled call (:func:`_propagate_kernel`)."""
        truth = self.truth
        truth.read(k)
        n = truth.pos.shape[0]
        pos, vel = np.empty((n, 3)), np.empty((n, 3))
        _propagate_kernel(
            k * self._dt, truth.pos, truth.vel, self._err_pos, self._err_vel, self._fix_epoch_s,
            self._no_baro if baro is None else baro, pos, vel,
        )  # fmt: skip
        return pos, vel

    def baro_noise(self) -> NDArray[np.float64]:
        """(n,) this autopilot step's baro altitude noise, m (see ``_baro_block``)."""
        if self._baro_row == self._baro_block.shape[0]:
            draw = self._baro_rng.standard_normal((self.autopilot_hz, self._err_pos.shape[0]))
            self._baro_block = BARO_SIGMA_M * draw
            self._baro_row = 0
        row = self._baro_block[self._baro_row]
        self._baro_row += 1
        return row
