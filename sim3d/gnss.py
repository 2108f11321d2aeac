"""GNSS receiver model: update rate, latency, white noise, Gauss–Markov bias and dropouts.

One :class:`GnssReceiver` serves n drones (each with its own independent errors). The
physics loop pushes the true state every step (:meth:`GnssReceiver.push_truth`) and
asks for the current fix (:meth:`GnssReceiver.measure`). A fix is produced only at the
receiver's epochs t_j = j / rate_hz; it reports the true state at t_j - lag_s
(linearly interpolated in the pushed history) plus errors:

    pos = p(t_j - lag) + b_j + ν_j,      ν_j ~ N(0, diag(σ_h², σ_h², σ_v²))
    vel = v(t_j - lag) + μ_j,            μ_j ~ N(0, diag(σ_vh², σ_vh², σ_vv²))
    b_{j+1} = e^{-Δt/τ} b_j + σ_b √(1 - e^{-2Δt/τ}) w_j,  w_j ~ N(0, I)   (per axis)

b is a first-order Gauss–Markov bias (the slowly wandering part of a consumer
receiver's error: ionosphere, multipath), started from its stationary distribution,
so its standard deviation is σ_b at every epoch. Between epochs the last fix is held.

Presets (derivations in docs/disturbances.md): ``consumer`` (u-blox M8/M9 class,
2.5 m CEP), ``rtk`` (≈2 cm) and ``perfect`` (truth at every call). PX4's stock SITL GPS
is mm–cm level, so it is no model for a consumer receiver.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from chaoswarm.core.config import GnssPreset
from chaoswarm.core.errors import ScenarioError

__all__ = [
    "CEP_PER_SIGMA",
    "GnssFix",
    "GnssParams",
    "GnssReceiver",
    "TruthHistory",
    "preset",
]

#: CEP (50 % radius) of a circular bivariate normal, in units of its per-axis σ: √(2 ln 2).
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # 1.1774

#: Share of the per-axis error that is white (fix-to-fix) in the noisy presets; the rest
#: of the variance is the Gauss–Markov bias. Real receivers' error is mostly correlated.
_WHITE_FRACTION_OF_SIGMA = 0.5


@dataclass(frozen=True, slots=True)
class GnssParams:
    """Error model of one receiver type. Per-axis standard deviations, SI units."""

    rate_hz: float | None  #: fix rate; None: a fix at every :meth:`GnssReceiver.measure` call
    lag_s: float  #: a fix reports the truth of lag_s ago
    sigma_m: float  #: white position noise per horizontal axis
    sigma_v_m: float  #: white position noise, vertical
    bias_sigma_m: float  #: stationary σ of the Gauss–Markov bias, per horizontal axis
    bias_sigma_v_m: float  #: stationary σ of the bias, vertical
    bias_tau_s: float  #: bias correlation time (math.inf allowed: constant bias)
    vel_sigma_mps: float  #: white velocity noise per horizontal axis
    vel_sigma_v_mps: float  #: white velocity noise, vertical
    dropout_prob: float = 0.0  #: probability a fix is lost, independently per drone and epoch

    def __post_init__(self) -> None:
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ScenarioError("gnss.rate_hz", self.rate_hz, "a number > 0 (or none: every step)")
        for name in (
            "lag_s",
            "sigma_m",
            "sigma_v_m",
            "bias_sigma_m",
            "bias_sigma_v_m",
            "vel_sigma_mps",
            "vel_sigma_v_mps",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ScenarioError(f"gnss.{name}", v, "a finite number >= 0")
        if not (isinstance(self.bias_tau_s, int | float) and self.bias_tau_s > 0):
            raise ScenarioError("gnss.bias_tau_s", self.bias_tau_s, "a number > 0 (inf allowed)")
        if not (isinstance(self.dropout_prob, int | float) and 0.0 <= self.dropout_prob <= 1.0):
            raise ScenarioError("gnss.dropout_prob", self.dropout_prob, "a number in [0, 1]")

    @property
    def total_sigma_m(self) -> float:
        """Per-horizontal-axis σ of the whole position error, √(σ² + σ_b²), m."""
        return math.hypot(self.sigma_m, self.bias_sigma_m)

    @property
    def total_sigma_v_m(self) -> float:
        """Vertical σ of the whole position error, m."""
        return math.hypot(self.sigma_v_m, self.bias_sigma_v_m)

    @property
    def cep_m(self) -> float:
        """Horizontal CEP (50 % radius) of the whole position error, m."""
        return CEP_PER_SIGMA * self.total_sigma_m

    def to_json(self) -> dict[str, Any]:
        return {
            k: (None if v is None or v == math.inf else float(v)) for k, v in asdict(self).items()
        }


def _split(total_sigma: float) -> tuple[float, float]:
    """(white σ, bias σ) whose root-sum-square is ``total_sigma``."""
    white = _WHITE_FRACTION_OF_SIGMA * total_sigma
    return white, math.sqrt(total_sigma**2 - white**2)


def _noisy(
    rate_hz: float, lag_s: float, sigma: tuple[float, float], vel_sigma: tuple[float, float]
) -> GnssParams:
    """A noisy receiver: fix rate, Hz; lag, s; (horizontal, vertical) total position σ, m,
    each split into white and Gauss–Markov bias (τ = 60 s); velocity σ, m/s."""
    white_h, bias_h = _split(sigma[0])
    white_v, bias_v = _split(sigma[1])
    return GnssParams(
        rate_hz=rate_hz,
        lag_s=lag_s,
        sigma_m=white_h,
        sigma_v_m=white_v,
        bias_sigma_m=bias_h,
        bias_sigma_v_m=bias_v,
        bias_tau_s=60.0,
        vel_sigma_mps=vel_sigma[0],
        vel_sigma_v_mps=vel_sigma[1],
    )


def _consumer() -> GnssParams:
    # 2.5 m CEP (u-blox M8/M9 datasheet, open sky) -> σ = 2.5 / 1.1774 = 2.12 m per axis
    # in total; vertical error 1.5x horizontal (typical VDOP/HDOP ratio).
    total_h = 2.5 / CEP_PER_SIGMA
    return _noisy(5.0, 0.15, (total_h, 1.5 * total_h), (0.1, 0.15))


def _rtk() -> GnssParams:
    # RTK fixed: ≈ 1 cm + 1 ppm horizontal; 2 cm per axis in total, vertical 1.5x.
    return _noisy(10.0, 0.05, (0.02, 0.03), (0.02, 0.03))


def _perfect() -> GnssParams:
    return GnssParams(
        rate_hz=None,
        lag_s=0.0,
        sigma_m=0.0,
        sigma_v_m=0.0,
        bias_sigma_m=0.0,
        bias_sigma_v_m=0.0,
        bias_tau_s=math.inf,
        vel_sigma_mps=0.0,
        vel_sigma_v_mps=0.0,
    )


_PRESETS = {GnssPreset.CONSUMER: _consumer, GnssPreset.RTK: _rtk, GnssPreset.PERFECT: _perfect}


def preset(name: GnssPreset, **overrides: Any) -> GnssParams:
    """The parameters of preset ``name`` (its value is accepted too) with any :class:`GnssParams` field overridden.

    Overriding ``sigma_m`` (or ``bias_sigma_m``) without its vertical counterpart scales
    the vertical value by the same factor, keeping the preset's vertical/horizontal ratio.

    Examples
    --------
    >>> preset(GnssPreset.CONSUMER, rate_hz=10.0).rate_hz
    10.0
    >>> round(preset(GnssPreset.CONSUMER).cep_m, 6)
    2.5

    Raises
    ------
    ScenarioError
        Unknown preset (key ``gnss.preset``), unknown field (``gnss.<field>``) or an
        invalid value.
    """
    try:
        base = _PRESETS[GnssPreset(str(name).lower())]()
    except ValueError:
        raise ScenarioError(
            "gnss.preset", name, f"one of {[p.value for p in GnssPreset]}"
        ) from None
    allowed = {f.name for f in fields(GnssParams)}
    for key in overrides:
        if key not in allowed:
            raise ScenarioError(f"gnss.{key}", overrides[key], f"a field of {sorted(allowed)}")
    over = dict(overrides)
    for h, v in (("sigma_m", "sigma_v_m"), ("bias_sigma_m", "bias_sigma_v_m")):
        if h in over and v not in over:
            base_h = getattr(base, h)
            ratio = getattr(base, v) / base_h if base_h > 0 else 1.0
            try:
                over[v] = float(over[h]) * ratio
            except (TypeError, ValueError):
                raise ScenarioError(f"gnss.{h}", over[h], "a finite number >= 0") from None
    return replace(base, **over)


@dataclass(frozen=True, slots=True)
class GnssFix:
    """What the receivers report at one :meth:`GnssReceiver.measure` call.

    Rows with ``valid`` False (no fix yet, or a dropout) hold NaN.
    """

    t_s: float  #: time of the call
    epoch_s: NDArray[
        np.float64
    ]  #: (n,) time each reported fix is valid at (t_fix - lag); NaN if none
    pos_m: NDArray[np.float64]  #: (n, 3) reported position, ENU
    vel_mps: NDArray[np.float64]  #: (n, 3) reported velocity, ENU
    valid: NDArray[np.bool_]  #: (n,) the row holds a usable fix (fresh or held)
    new: NDArray[np.bool_]  #: (n,) a fresh valid fix arrived at this call

    def to_json(self) -> dict[str, Any]:
        def clean(a: NDArray[np.float64]) -> list[Any]:
            return np.where(np.isnan(a), None, a).tolist()

        return {
            "t_s": self.t_s,
            "epoch_s": clean(self.epoch_s),
            "pos_m": clean(self.pos_m),
            "vel_mps": clean(self.vel_mps),
            "valid": self.valid.tolist(),
            "new": self.new.tolist(),
        }


class TruthHistory:
    """Recent true states, (n, 3) positions m and velocities m/s, kept ``keep_s`` back.

    The receiver interpolates its fix epochs in it, and the navigation filter the error
    of a fix at its epoch; both read it with :meth:`at`.
    """

    def __init__(self, keep_s: float) -> None:
        self.keep_s = keep_s
        self.t: deque[float] = deque()
        self.pos: deque[NDArray[np.float64]] = deque()
        self.vel: deque[NDArray[np.float64]] = deque()

    def push(self, t_s: float, pos: NDArray[np.float64], vel: NDArray[np.float64]) -> None:
        """Append the state at ``t_s`` (s, not before the newest); drop what is too old."""
        self.t.append(t_s)
        self.pos.append(pos)
        self.vel.append(vel)
        while len(self.t) > 2 and self.t[1] <= t_s - self.keep_s:
            self.t.popleft()
            self.pos.popleft()
            self.vel.popleft()

    def at(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Linear interpolation at ``t_s`` (held beyond both ends): (n, 3) m, (n, 3) m/s."""
        times = np.fromiter(self.t, dtype=np.float64, count=len(self.t))
        i = int(np.searchsorted(times, t_s, side="right"))
        if i == 0:
            return self.pos[0], self.vel[0]
        if i == len(times):
            return self.pos[-1], self.vel[-1]
        a = (t_s - times[i - 1]) / (times[i] - times[i - 1])
        return (
            (1 - a) * self.pos[i - 1] + a * self.pos[i],
            (1 - a) * self.vel[i - 1] + a * self.vel[i],
        )


class GnssReceiver:
    """n independent receivers of one type.

    Parameters
    ----------
    params
        The error model (see :func:`preset`).
    n
        Number of drones.
    rng
        Generator of the GNSS stream. Every epoch draws the same amount of randomness,
        whatever the dropouts, so a scheduled dropout does not shift later errors.
    """

    def __init__(self, params: GnssParams, n: int, rng: np.random.Generator) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.params = params
        self.n = int(n)
        self._rng = rng
        p = params
        self._sigma_pos = np.array([p.sigma_m, p.sigma_m, p.sigma_v_m])
        self._sigma_vel = np.array([p.vel_sigma_mps, p.vel_sigma_mps, p.vel_sigma_v_mps])
        self._sigma_bias = np.array([p.bias_sigma_m, p.bias_sigma_m, p.bias_sigma_v_m])
        # Keep enough history to look back lag_s from the newest push, plus slack for a
        # fix epoch that precedes the newest push by up to one fix period.
        period = 0.0 if p.rate_hz is None else 1.0 / p.rate_hz
        self._hist = TruthHistory(p.lag_s + period + 0.5)
        self._bias: NDArray[np.float64] | None = None  # (n, 3)
        self._last_epoch_idx: int | None = None  # j of the last fix epoch
        self._last_fix_t: float | None = None
        self._windows: list[tuple[int, float, float]] = []
        self._epoch = np.full(self.n, np.nan)
        self._pos = np.full((self.n, 3), np.nan)
        self._vel = np.full((self.n, 3), np.nan)
        self._valid = np.zeros(self.n, dtype=bool)

    def set_dropout(self, drone: int, from_s: float, to_s: float) -> None:
        """Lose every fix of ``drone`` whose epoch t_j lies in [from_s, to_s) (fault injection)."""
        if not (isinstance(drone, int | np.integer) and 0 <= drone < self.n):
            raise ScenarioError("gnss.dropout.drone", drone, f"an index in [0, {self.n})")
        if not (math.isfinite(from_s) and to_s > from_s):
            raise ScenarioError("gnss.dropout.to_s", to_s, f"a time > from_s = {from_s}")
        self._windows.append((int(drone), float(from_s), float(to_s)))

    def push_truth(self, t_s: float, pos_m: ArrayLike, vel_mps: ArrayLike) -> None:
        """Record the true state at ``t_s``: ``pos_m`` (n, 3) m and ``vel_mps`` (n, 3) m/s, ENU.

        Times must not decrease; a push at the newest time replaces it.
        """
        pos = np.array(pos_m, dtype=np.float64)
        vel = np.array(vel_mps, dtype=np.float64)
        if pos.shape != (self.n, 3) or vel.shape != (self.n, 3):
            raise ValueError(f"pos_m and vel_mps must have shape ({self.n}, 3)")
        h = self._hist
        if h.t and t_s < h.t[-1]:
            raise ValueError(f"push_truth time went backwards: {t_s} < {h.t[-1]}")
        if h.t and t_s == h.t[-1]:
            h.pos[-1], h.vel[-1] = pos, vel
            return
        h.push(float(t_s), pos, vel)

    def push_state(
        self, t_s: float, pos_m: NDArray[np.float64], vel_mps: NDArray[np.float64]
    ) -> None:
        """:meth:`push_truth` of arrays handed over: (n, 3) float64 the caller never writes
        again (the plant's per-step true state, a fresh copy of each read), kept without a
        copy or a shape check. A time not after the newest takes :meth:`push_truth`."""
        h = self._hist
        if h.t and t_s <= h.t[-1]:
            self.push_truth(t_s, pos_m, vel_mps)
            return
        h.push(float(t_s), pos_m, vel_mps)

    def _due_epoch(self, t_s: float) -> tuple[int, float] | None:
        """(j, t_j) of a fix epoch not yet produced at call time ``t_s``, else None."""
        if self.params.rate_hz is None:
            if self._last_fix_t is not None and t_s <= self._last_fix_t:
                return None
            j = 0 if self._last_epoch_idx is None else self._last_epoch_idx + 1
            return j, float(t_s)
        # Epsilon: t = j / rate must land on epoch j despite round-off.
        j = math.floor(t_s * self.params.rate_hz + 1e-9)
        if self._last_epoch_idx is not None and j <= self._last_epoch_idx:
            return None
        return j, j / self.params.rate_hz

    def _dropped(self, t_fix: float) -> NDArray[np.bool_]:
        out = np.zeros(self.n, dtype=bool)
        for drone, a, b in self._windows:
            if a <= t_fix < b:
                out[drone] = True
        return out

    def measure(self, t_s: float) -> GnssFix:
        """The receivers' output at time ``t_s`` (s): a fresh fix if an epoch fell due, else the held one.

        If several epochs elapsed since the last call, only the newest is produced
        (the bias still evolves over the whole interval).
        """
        if not self._hist.t:
            raise RuntimeError("GnssReceiver.measure called before any push_truth")
        new = np.zeros(self.n, dtype=bool)
        due = self._due_epoch(t_s)
        if due is not None:
            j, t_fix = due
            p = self.params
            shape = (self.n, 3)
            # Fixed draw order and count per epoch: bias step, position, velocity, dropout.
            w_bias = self._rng.standard_normal(shape)
            nu = self._rng.standard_normal(shape) * self._sigma_pos
            mu = self._rng.standard_normal(shape) * self._sigma_vel
            lost = self._rng.random(self.n) < p.dropout_prob
            if self._bias is None:
                self._bias = w_bias * self._sigma_bias  # stationary start
            else:
                assert self._last_fix_t is not None
                dt = t_fix - self._last_fix_t
                # b_{j+1} = e^{-Δt/τ} b_j + σ_b √(1 - e^{-2Δt/τ}) w_j
                phi = math.exp(-dt / p.bias_tau_s)
                self._bias = phi * self._bias + self._sigma_bias * math.sqrt(1 - phi**2) * w_bias
            epoch = t_fix - p.lag_s
            pos, vel = self._hist.at(epoch)
            ok = ~(lost | self._dropped(t_fix)) if self._windows else ~lost
            self._pos = np.where(ok[:, None], pos + self._bias + nu, np.nan)
            self._vel = np.where(ok[:, None], vel + mu, np.nan)
            self._epoch = np.where(ok, epoch, np.nan)
            self._valid = ok
            new = ok.copy()
            self._last_epoch_idx, self._last_fix_t = j, t_fix
        return GnssFix(
            t_s=float(t_s),
            epoch_s=self._epoch.copy(),
            pos_m=self._pos.copy(),
            vel_mps=self._vel.copy(),
            valid=self._valid.copy(),
            new=new,
        )

    @property
    def bias_m(self) -> NDArray[np.float64]:
        """(n, 3) current Gauss–Markov bias, m (zeros before the first fix); for diagnostics."""
        return np.zeros((self.n, 3)) if self._bias is None else self._bias.copy()
