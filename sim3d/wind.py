"""Wind fields: the velocity of the air mass at each drone, in the local ENU frame.

Every model implements :class:`WindField`. The physics plant asks for the air velocity
at the drones' true positions once per physics step and computes the aerodynamic drag
from the velocity of each body relative to the air.

Conventions (see docs/disturbances.md):

* The output is the velocity of the air, ENU, m/s: ``(+1, 0, 0)`` is air moving east.
* Wind *direction* is given the meteorological way: ``from_rad`` is the compass bearing
  (clockwise from north) the wind blows FROM, exactly as the scenario key ``from_deg``.
  A wind from the north (bearing 0) moves the air toward -y; from the east (bearing
  π/2) toward -x. :func:`wind_velocity_enu` does the conversion. This is *not* the ENU
  heading convention of :mod:`chaoswarm.core.plant` (0 = east, CCW positive).
* Heights are ENU ``z`` above the ground plane (z = 0).

Models: :class:`NoWind`, :class:`ConstantWind`, :class:`DiscreteGust` (MIL-F-8785C
"1 - cos" gust), :class:`DrydenWind` (MIL-F-8785C / MIL-HDBK-1797 low-altitude Dryden
turbulence), the :class:`ShearedWind` power-law wrapper, and the :func:`make_wind`
factory used by the scenario loader.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.linalg
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from chaoswarm.core.config import WindConfig, WindModel
from chaoswarm.core.errors import ScenarioError

__all__ = [
    "FT_PER_M",
    "ConstantWind",
    "DiscreteGust",
    "DrydenParams",
    "DrydenWind",
    "GustShape",
    "NoWind",
    "ShearedWind",
    "WindField",
    "dryden_params",
    "make_wind",
    "wind_from_config",
    "wind_velocity_enu",
]

FT_PER_M = 1.0 / 0.3048  #: feet per metre (exact international foot)
_LOW_ALT_MAX_FT = 1000.0  #: MIL-F-8785C low-altitude model: h < 1000 ft
_LOW_ALT_MIN_FT = 10.0  #: the spec's formulas are not meant for h -> 0; clip as MATLAB does
_W20_HEIGHT_M = 6.096  #: W20 is the wind speed measured at 20 ft


def _as_positions(pos_m: ArrayLike) -> NDArray[np.float64]:
    pos = np.asarray(pos_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos_m must have shape (n, 3), got {pos.shape}")
    return pos


def _require(key: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise :class:`ScenarioError` for ``key`` unless ``value`` is finite and > 0 (>= 0)."""
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not (math.isfinite(value) and ok):
        raise ScenarioError(key, value, "a number >= 0" if allow_zero else "a number > 0")


def wind_velocity_enu(speed_mps: float, from_rad: float) -> NDArray[np.float64]:
    """ENU air velocity of a wind of ``speed_mps`` blowing FROM compass bearing ``from_rad``.

    Parameters
    ----------
    speed_mps
        Wind speed, m/s, >= 0.
    from_rad
        Compass bearing the wind comes from, rad, clockwise from north.

    Returns
    -------
    (3,) array, m/s: ``speed * (-sin β, -cos β, 0)``; the air moves toward β + π.

    Examples
    --------
    >>> wind_velocity_enu(5.0, 0.0)  # from the north: the air moves south
    array([ 0., -5.,  0.])
    >>> bool(np.allclose(wind_velocity_enu(5.0, math.pi / 2), [-5.0, 0.0, 0.0]))  # from the east
    True
    """
    v = np.array([-math.sin(from_rad), -math.cos(from_rad), 0.0], dtype=np.float64) * speed_mps
    return v + 0.0  # + 0.0 turns -0.0 into 0.0, for tidy output


@runtime_checkable
class WindField(Protocol):
    """A field of air velocity over space and time."""

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        """(3,) the constant mean air velocity, ENU, m/s (what :class:`ShearedWind` scales)."""
        ...

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Air velocity at mission time ``t_s`` (s) at ``pos_m`` (n, 3), ENU m; returns (n, 3) m/s."""
        ...

    def reset(self) -> None:
        """Return to the initial state, so the same series plays again (no-op if stateless)."""
        ...


@dataclass(frozen=True, slots=True)
class NoWind:
    """Still air."""

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        return np.zeros(3)

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.zeros_like(_as_positions(pos_m))

    def reset(self) -> None:
        return None


@dataclass(frozen=True, slots=True)
class ConstantWind:
    """A uniform, steady horizontal wind.

    Parameters
    ----------
    speed_mps
        Wind speed, m/s, >= 0.
    from_rad
        Compass bearing the wind blows FROM, rad, clockwise from north (meteorological).
    """

    speed_mps: float
    from_rad: float = 0.0
    #: the constant air velocity, computed once (the physics asks for it every tick)
    _mean: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and self.speed_mps >= 0.0):
            raise ScenarioError("wind.speed_mps", self.speed_mps, "a finite number >= 0")
        if not math.isfinite(self.from_rad):
            raise ScenarioError("wind.from_deg", math.degrees(self.from_rad), "a finite angle")
        mean = wind_velocity_enu(self.speed_mps, self.from_rad)
        mean.setflags(write=False)
        object.__setattr__(self, "_mean", mean)

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        return self._mean.copy()

    @property
    def downwind_unit(self) -> NDArray[np.float64]:
        """(3,) horizontal unit vector the air moves toward (defined even at zero speed)."""
        return wind_velocity_enu(1.0, self.from_rad)

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        pos = _as_positions(pos_m)
        out = np.empty(pos.shape)
        out[:] = self._mean
        return out

    def reset(self) -> None:
        return None


class GustShape(StrEnum):
    """Shape of the discrete gust, over the distance x the gust front has travelled."""

    #: MIL-F-8785C §3.7.4: (V_m/2)(1 - cos(πx/d_m)) for 0 <= x <= d_m, then V_m (holds).
    RAMP_HOLD = "ramp_hold"
    #: Full wave (the FAR/CS-25 tuned-gust form): (V_m/2)(1 - cos(πx/d_m)) for
    #: 0 <= x <= 2 d_m, zero before and after; the peak V_m is at x = d_m.
    FULL_WAVE = "full_wave"


@dataclass(frozen=True, slots=True)
class DiscreteGust:
    """A MIL-F-8785C discrete "1 - cos" gust over a constant mean wind.

    The gust is a frozen front convected downwind at ``travel_speed_mps``. A drone at
    horizontal position p is reached ``d / V_t`` seconds after the front passes the
    ``origin_m``, with d = (p - origin)·ê the distance downstream along the mean wind's
    direction ê. The distance the gust has travelled into that drone is

        x = V_t (t - start_s) - d,

    and the gust speed is g(x) of :class:`GustShape` (d_m = ``length_m``, V_m =
    ``amplitude_mps``), added along ``direction_enu`` to the mean wind. With no mean
    wind, ê is undefined and every drone sees the gust at the same time (d = 0).

    Parameters
    ----------
    mean
        The mean wind under the gust.
    amplitude_mps
        Peak gust speed V_m, m/s, >= 0.
    length_m
        d_m, the distance over which the gust builds up from 0 to V_m, m, > 0.
    start_s
        Time the gust front passes ``origin_m``, s.
    direction_enu
        (3,) direction of the gust velocity (normalised here); None: downwind of the
        mean wind (the gust strengthens the mean wind).
    travel_speed_mps
        V_t, speed of the front, m/s, > 0; None: the mean wind speed.
    shape
        :class:`GustShape`; default the MIL-F-8785C ramp-and-hold.
    origin_m
        (2,) horizontal ENU point the front passes at ``start_s``, m.
    """

    mean: ConstantWind
    amplitude_mps: float
    length_m: float
    start_s: float = 0.0
    direction_enu: Sequence[float] | None = None
    travel_speed_mps: float | None = None
    shape: GustShape = GustShape.RAMP_HOLD
    origin_m: Sequence[float] = (0.0, 0.0)
    _dir: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _travel_dir: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _vt: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _require("wind.gust_amplitude_mps", self.amplitude_mps, allow_zero=True)
        _require("wind.gust_length_m", self.length_m)
        if not math.isfinite(self.start_s):
            raise ScenarioError("wind.gust_start_s", self.start_s, "a finite time in s")
        vt = self.mean.speed_mps if self.travel_speed_mps is None else self.travel_speed_mps
        if not (math.isfinite(vt) and vt > 0.0):
            raise ScenarioError(
                "wind.gust_travel_speed_mps", vt, "a number > 0 (required when the mean wind is 0)"
            )
        if self.direction_enu is None:
            direction = self.mean.downwind_unit
        else:
            direction = np.asarray(self.direction_enu, dtype=np.float64).reshape(3)
            norm = float(np.linalg.norm(direction))
            if not (math.isfinite(norm) and norm > 0.0):
                raise ScenarioError(
                    "wind.gust_direction", self.direction_enu, "a non-zero 3-vector"
                )
            direction = direction / norm
        # The front travels with the mean flow; with no mean flow it has no direction
        # and reaches every drone at once (documented in the class docstring).
        travel = self.mean.downwind_unit if self.mean.speed_mps > 0.0 else np.zeros(3)
        object.__setattr__(self, "_dir", direction)
        object.__setattr__(self, "_travel_dir", travel[:2])
        object.__setattr__(self, "_vt", float(vt))
        object.__setattr__(self, "shape", GustShape(self.shape))

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        return self.mean.mean_mps

    def gust_speed(self, x_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """g(x): gust speed, m/s, after the front has travelled ``x_m`` (any shape) into a point."""
        x = np.asarray(x_m, dtype=np.float64)
        d_m, v_m = self.length_m, self.amplitude_mps
        ramp = 0.5 * v_m * (1.0 - np.cos(np.pi * x / d_m))
        if self.shape is GustShape.RAMP_HOLD:
            return np.where(x < 0.0, 0.0, np.where(x <= d_m, ramp, v_m))
        return np.where((x >= 0.0) & (x <= 2.0 * d_m), ramp, 0.0)

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        pos = _as_positions(pos_m)
        downstream_m = (pos[:, :2] - np.asarray(self.origin_m, dtype=np.float64)) @ self._travel_dir
        x_m = self._vt * (t_s - self.start_s) - downstream_m  # (n,)
        return self.mean._mean + self.gust_speed(x_m)[:, None] * self._dir

    def reset(self) -> None:
        return None


@dataclass(frozen=True, slots=True)
class DrydenParams:
    """Low-altitude Dryden scale lengths and intensities at one height (SI)."""

    altitude_m: float  #: height used (after clipping to the model's range)
    L_u_m: float  #: longitudinal scale length
    L_v_m: float  #: lateral scale length
    L_w_m: float  #: vertical scale length
    sigma_u_mps: float  #: longitudinal intensity (RMS)
    sigma_v_mps: float  #: lateral intensity
    sigma_w_mps: float  #: vertical intensity

    def to_json(self) -> dict[str, float]:
        return asdict(self)


def dryden_params(altitude_m: float, w20_mps: float) -> DrydenParams:
    """MIL-F-8785C / MIL-HDBK-1797 low-altitude (h < 1000 ft) Dryden parameters.

    The spec is written in feet; this converts h to ft, evaluates

        L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2          (ft)
        σ_w = 0.1 W20,  σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

    and returns SI values. (σ ratios are unit-free, so W20 may be in m/s.)

    Parameters
    ----------
    altitude_m
        Height above ground, m; clipped below at 10 ft (3.048 m), where the spec's
        boundary-layer fit stops being meaningful. Must be < 1000 ft (304.8 m): the
        medium/high-altitude model is not implemented.
    w20_mps
        Mean wind speed at 20 ft (6.1 m), m/s, >= 0.
    """
    if not (math.isfinite(altitude_m) and altitude_m * FT_PER_M < _LOW_ALT_MAX_FT):
        raise ScenarioError("wind.altitude_m", altitude_m, "a height < 304.8 m (1000 ft)")
    _require("wind.turbulence_w20_mps", w20_mps, allow_zero=True)
    h_ft = max(altitude_m * FT_PER_M, _LOW_ALT_MIN_FT)
    base = 0.177 + 0.000823 * h_ft
    l_uv_ft = h_ft / base**1.2
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / base**0.4
    return DrydenParams(
        altitude_m=h_ft / FT_PER_M,
        L_u_m=l_uv_ft / FT_PER_M,
        L_v_m=l_uv_ft / FT_PER_M,
        L_w_m=h_ft / FT_PER_M,
        sigma_u_mps=sigma_uv,
        sigma_v_mps=sigma_uv,
        sigma_w_mps=sigma_w,
    )


# The Dryden spectra are one-sided in ω (rad/s): Φ(ω) = |H(jω)|², ∫_0^∞ Φ dω = σ².
# Driving H with continuous white noise η of two-sided spectral density π,
# E[η(t) η(t+τ)] = π δ(τ), gives an output of variance σ² (checked in the tests).
_NOISE_INTENSITY = math.pi


def _dryden_tfs(p: DrydenParams, airspeed_mps: float) -> list[tuple[list[float], list[float]]]:
    """Numerator/denominator (descending powers of s) of H_u, H_v, H_w / σ (MIL-F-8785C).

    Unit-intensity forms; the caller multiplies the outputs by σ_u, σ_v, σ_w.
    """
    v = airspeed_mps
    tau_u, tau_v, tau_w = p.L_u_m / v, p.L_v_m / v, p.L_w_m / v
    # H_u(s) = σ_u √(2 L_u/(π V)) / (1 + (L_u/V) s)
    k_u = math.sqrt(2.0 * p.L_u_m / (math.pi * v))
    # H_v(s) = σ_v √(L_v/(π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²   (H_w alike)
    k_v = math.sqrt(p.L_v_m / (math.pi * v))
    k_w = math.sqrt(p.L_w_m / (math.pi * v))
    sq3 = math.sqrt(3.0)
    return [
        ([k_u], [tau_u, 1.0]),
        ([k_v * sq3 * tau_v, k_v], [tau_v**2, 2.0 * tau_v, 1.0]),
        ([k_w * sq3 * tau_w, k_w], [tau_w**2, 2.0 * tau_w, 1.0]),
    ]


def _psd_factor(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A matrix F with F Fᵀ = cov for a symmetric positive semi-definite ``cov``."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    return v * np.sqrt(np.clip(w, 0.0, None))


class DrydenWind:
    """Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797, low altitude) over a constant mean wind.

    Each drone has its own filter state, so each sees an independent turbulence time
    series (a frozen field flown through at ``airspeed_mps``; turbulence is not
    spatially coherent between drones). The longitudinal component u is along the mean
    wind's downwind direction, v is horizontal to its left (ẑ × ê_u), w is up.

    The shaping filters H_u, H_v, H_w are discretised *exactly* at ``dt_s``: with the
    state-space form ẋ = A x + B η, the step is x_{k+1} = e^{A dt} x_k + w_k,
    w_k ~ N(0, Q_d), Q_d = ∫_0^dt e^{As} B π Bᵀ e^{Aᵀs} ds (Van Loan's method). This
    gives the continuous process's covariance at the sample instants for any dt, e.g.
    corr(u_k, u_{k+1}) = exp(-V dt / L_u). The state starts from its stationary
    distribution (no transient). Between samples the turbulence is held: ``velocity``
    returns sample floor(t / dt_s).

    Parameters
    ----------
    mean
        Mean wind (its speed is also the default W20).
    altitude_m
        Nominal height, m, at which σ and L are evaluated (the mission altitude); the
        model does not follow each drone's height.
    airspeed_mps
        Nominal airspeed V, m/s, > 0 (e.g. the cruise speed); sets the time scale L/V.
    dt_s
        Turbulence sample period, s, > 0.
    rng
        Generator for the driving white noise. The field owns it: :meth:`reset` rewinds it.
    w20_mps
        Wind speed at 20 ft, m/s; None: ``mean.speed_mps``.
    """

    def __init__(
        self,
        mean: ConstantWind,
        *,
        altitude_m: float,
        airspeed_mps: float,
        dt_s: float,
        rng: np.random.Generator,
        w20_mps: float | None = None,
    ) -> None:
        _require("wind.airspeed_mps", airspeed_mps)
        _require("wind.dt_s", dt_s)
        self.mean = mean
        self.airspeed_mps = float(airspeed_mps)
        self.dt_s = float(dt_s)
        self.params = dryden_params(altitude_m, mean.speed_mps if w20_mps is None else w20_mps)
        self._rng = rng
        self._rng_state0 = copy.deepcopy(rng.bit_generator.state)

        # Block-diagonal 5-state system: [u | v1 v2 | w1 w2].
        blocks_a, blocks_b, blocks_c = [], [], []
        for num, den in _dryden_tfs(self.params, self.airspeed_mps):
            a, b, c, _d = scipy.signal.tf2ss(num, den)  # strictly proper: D = 0
            blocks_a.append(a)
            blocks_b.append(b)
            blocks_c.append(c)
        a = scipy.linalg.block_diag(*blocks_a)
        b = scipy.linalg.block_diag(*blocks_b)  # (5, 3): one noise input per channel
        sigma = np.array(
            [self.params.sigma_u_mps, self.params.sigma_v_mps, self.params.sigma_w_mps]
        )
        self._c = sigma[:, None] * scipy.linalg.block_diag(*blocks_c)  # (3, 5)
        qc = _NOISE_INTENSITY * (b @ b.T)
        n_x = a.shape[0]
        # Van Loan: expm([[-A, Qc], [0, Aᵀ]] dt) = [[., Φ⁻¹Q_d], [0, Φᵀ]].
        m = np.zeros((2 * n_x, 2 * n_x))
        m[:n_x, :n_x] = -a
        m[:n_x, n_x:] = qc
        m[n_x:, n_x:] = a.T
        em = scipy.linalg.expm(m * self.dt_s)
        self._phi = em[n_x:, n_x:].T
        self._qd_factor = _psd_factor(self._phi @ em[:n_x, n_x:])
        p_inf = scipy.linalg.solve_continuous_lyapunov(a, -qc)
        self._p_inf = 0.5 * (p_inf + p_inf.T)
        self._p0_factor = _psd_factor(self._p_inf)

        e_u = mean.downwind_unit
        e_v = np.array([-e_u[1], e_u[0], 0.0])  # ẑ × ê_u
        self._axes = np.stack([e_u, e_v, np.array([0.0, 0.0, 1.0])])  # rows: u, v, w in ENU
        self._x: NDArray[np.float64] | None = None  # (n, 5) filter state
        self._k = -1  # sample index of the state

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        return self.mean.mean_mps

    @property
    def stationary_sigma_mps(self) -> NDArray[np.float64]:
        """(3,) standard deviations of (u, v, w) implied by the discretised filters, m/s."""
        return np.sqrt(np.diag(self._c @ self._p_inf @ self._c.T))

    def reset(self) -> None:
        self._rng.bit_generator.state = copy.deepcopy(self._rng_state0)
        self._x = None
        self._k = -1

    def _advance_to(self, k: int, n: int) -> None:
        if self._x is None:
            self._x = self._rng.standard_normal((n, self._phi.shape[0])) @ self._p0_factor.T
            self._k = k
            return
        if self._x.shape[0] != n:
            raise ValueError(f"DrydenWind was started with {self._x.shape[0]} drones, got {n}")
        if k < self._k:
            raise ValueError("DrydenWind time went backwards; call reset() to restart")
        for _ in range(k - self._k):
            z = self._rng.standard_normal(self._x.shape)
            self._x = self._x @ self._phi.T + z @ self._qd_factor.T
        self._k = k

    def turbulence_uvw(self, t_s: float, n: int) -> NDArray[np.float64]:
        """(n, 3) turbulence (u, v, w) in the mean-wind axes at time ``t_s``, m/s."""
        # The small epsilon keeps t = k·dt from falling to sample k-1 by round-off.
        self._advance_to(math.floor(t_s / self.dt_s + 1e-9), n)
        assert self._x is not None
        return self._x @ self._c.T

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        pos = _as_positions(pos_m)
        return self.mean._mean + self.turbulence_uvw(t_s, pos.shape[0]) @ self._axes


class ShearedWind:
    """Power-law wind shear around another field.

    The horizontal part of the inner field's mean wind is scaled by (h / h_ref)^α, with
    h = max(z, ``min_height_m``); the rest of the inner field (gusts, turbulence,
    vertical mean) passes unchanged:

        v(t, p) = inner(t, p) + ((h/h_ref)^α - 1) · [mean_e, mean_n, 0].

    Parameters
    ----------
    inner
        The field whose mean is given at ``ref_height_m``.
    ref_height_m
        Reference height of the inner mean, m (> 0; 10 m is the meteorological standard).
    exponent
        α, >= 0; 1/7 is the classic neutral-stability, open-terrain value.
    min_height_m
        Heights below this are clipped to it, m (> 0), so a drone on or below the ground
        plane sees a small but defined wind.
    """

    def __init__(
        self,
        inner: WindField,
        ref_height_m: float = 10.0,
        exponent: float = 1.0 / 7.0,
        min_height_m: float = 0.1,
    ) -> None:
        _require("wind.shear_ref_height_m", ref_height_m)
        _require("wind.shear_exponent", exponent, allow_zero=True)
        _require("wind.shear_min_height_m", min_height_m)
        self.inner = inner
        self.ref_height_m = float(ref_height_m)
        self.exponent = float(exponent)
        self.min_height_m = float(min_height_m)

    @property
    def mean_mps(self) -> NDArray[np.float64]:
        """The inner mean, i.e. the mean at the reference height."""
        return self.inner.mean_mps

    def scale(self, height_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(h / h_ref)^α for heights ``height_m`` (any shape), after clipping."""
        h = np.maximum(np.asarray(height_m, dtype=np.float64), self.min_height_m)
        return (h / self.ref_height_m) ** self.exponent

    def velocity(self, t_s: float, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        pos = _as_positions(pos_m)
        mean_h = self.inner.mean_mps * np.array([1.0, 1.0, 0.0])
        return self.inner.velocity(t_s, pos) + (self.scale(pos[:, 2]) - 1.0)[:, None] * mean_h

    def reset(self) -> None:
        self.inner.reset()


def make_wind(
    model: WindModel,
    *,
    rng: np.random.Generator,
    speed_mps: float = 0.0,
    from_deg: float = 0.0,
    gust_amplitude_mps: float = 0.0,
    gust_length_m: float = 30.0,
    gust_start_s: float = 0.0,
    altitude_m: float = 30.0,
    airspeed_mps: float = 10.0,
    dt_s: float = 0.02,
    shear_exponent: float | None = None,
    shear_ref_height_m: float = 10.0,
) -> WindField:
    """Build the wind field a scenario's ``[wind]`` table describes (degrees at this boundary).

    Parameters
    ----------
    model
        :class:`chaoswarm.core.config.WindModel` (its value is accepted too).
    rng
        Generator of the WIND stream (used by ``"dryden"`` only).
    speed_mps, from_deg
        Mean wind speed (m/s, >= 0) and the compass bearing it blows FROM (deg).
    gust_amplitude_mps, gust_length_m, gust_start_s
        :class:`DiscreteGust` parameters (a ramp-and-hold gust along the mean wind,
        travelling with it).
    altitude_m, airspeed_mps, dt_s
        :class:`DrydenWind` parameters (nominal height, nominal airspeed, sample period;
        W20 = ``speed_mps``).
    shear_exponent, shear_ref_height_m
        If ``shear_exponent`` is given, wrap the field in :class:`ShearedWind`.

    Raises
    ------
    ScenarioError
        Unknown model, negative speed or any other invalid value; the key names the
        offending ``wind.*`` entry.
    """
    try:
        kind = WindModel(model)
    except ValueError:
        raise ScenarioError("wind.model", model, f"one of {[m.value for m in WindModel]}") from None
    if not math.isfinite(from_deg):
        raise ScenarioError("wind.from_deg", from_deg, "a finite angle in degrees")
    mean = ConstantWind(float(speed_mps), math.radians(from_deg))
    wind: WindField
    if kind is WindModel.NONE:
        wind = NoWind()
    elif kind is WindModel.CONSTANT:
        wind = mean
    elif kind is WindModel.GUST:
        wind = DiscreteGust(
            mean,
            amplitude_mps=float(gust_amplitude_mps),
            length_m=float(gust_length_m),
            start_s=float(gust_start_s),
        )
    else:
        wind = DrydenWind(
            mean,
            altitude_m=float(altitude_m),
            airspeed_mps=float(airspeed_mps),
            dt_s=float(dt_s),
            rng=rng,
        )
    if shear_exponent is not None:
        wind = ShearedWind(wind, ref_height_m=shear_ref_height_m, exponent=shear_exponent)
    return wind


def wind_from_config(
    wc: WindConfig, *, rng: np.random.Generator, altitude_m: float, dt_s: float
) -> WindField:
    """The wind field of a scenario's ``[wind]`` table (:func:`make_wind`).

    ``rng``: the WIND stream; ``altitude_m``: the mission altitude (Dryden's nominal
    height), m; ``dt_s``: the autopilot period (Dryden's sample period), s.
    """
    return make_wind(
        wc.model,
        rng=rng,
        speed_mps=wc.speed_mps,
        from_deg=wc.from_deg,
        gust_amplitude_mps=wc.gust_amplitude_mps,
        gust_length_m=wc.gust_length_m,
        gust_start_s=wc.gust_start_s,
        altitude_m=float(altitude_m),
        airspeed_mps=wc.turbulence_airspeed_mps,
        dt_s=dt_s,
        shear_exponent=wc.shear_exponent if wc.shear_exponent > 0 else None,
        shear_ref_height_m=wc.shear_ref_height_m,
    )
