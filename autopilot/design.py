"""Gain design for the cascade, from the airframe's own parameters, with python-control.

Every loop is designed and verified on a *discrete-time* linear model at the autopilot
rate: the continuous plant (first-order motor lag, then integrators) is discretised with
a zero-order hold at Ts = 1/autopilot_hz and preceded by ``delay_periods`` pure delays
z⁻¹ (one control period by default: the command computed from the sample at step k acts
from step k+1). Gains are in *normalised* units (accelerations), so the inertia and the
mass enter where the cascade turns them into torque and thrust (τ = J α, T = m a);
the motor lag and the rate fix how fast each loop can be; the rotor constants fix the
limits (integrator bounds, thrust and torque authority).

Axis structure (roll, pitch, yaw, altitude share it; y = angle or z, r = its rate)::

    r_ref = ka (y_ref - y)                           outer P
    e     = r_ref - r
    I    += e Ts                                     integral, clamped (anti-windup)
    u     = kp e + ki I - kd (r - r_prev) / Ts       inner PID, D on the measurement
    plant:  u -> 1/(τ s + 1) -> 1/s -> r -> 1/s -> y   (ZOH, z⁻¹ delay)

Horizontal velocity: a_cmd = kp_v e_v + ki_v I_v, tilt θ_ref = a_cmd / g, through the
closed attitude loop, then v' = g θ.

Design procedure (loop shaping by a one-parameter search; never per-airframe tuning):

* inner axes: the loop broken at the actuator is parametrised by its crossover ωc with
  fixed shape ratios: ka = ωc / outer_ratio (the outer angle loop sits that factor below
  the rate loop's crossover), PI zero at ωc / integral_ratio, optional D zero at
  d·ωc for d in ``derivative_ratios`` (roll/pitch only); kp makes |L(e^{jωcTs})| = 1.
  The largest ωc on a log grid up to ``max_crossover_fraction``·π/Ts whose margins
  meet the spec *plus a reserve* and whose closed loop is stable is chosen.
* yaw: the roll/pitch shape at ``yaw_ratio``·ωc (yaw torque authority is small).
* altitude: PI only (the vertical speed comes from GNSS), ωc capped at the attitude ωc;
  its plant has the rotors' heave damping (``VehicleParams.heave_damping_n_per_mps``).
* velocity: PI with crossover = (closed attitude loop -3 dB bandwidth) / outer_ratio.

Verification: ``ct.stability_margins`` on the loop's frequency response (dense grid up to
the Nyquist frequency) must give PM >= min_pm_deg and |GM| >= min_gm_db for both the
gain-increase margin and, where the loop is conditionally stable, the gain-reduction
margin; otherwise :class:`DesignError`. An infinite margin is ``math.inf`` in Python
and ``null`` in JSON.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray

from autopilot.mixer import Mixer
from autopilot.vehicle import VehicleParams

log = logging.getLogger(__name__)

LOOPS = ("rate", "attitude", "yaw", "altitude", "velocity", "velocity_wind_ff")  #: margins keys


class DesignError(RuntimeError):
    """No gain set meets the margin specification for this airframe and rate."""


# ------------------------------------------------------------------------ value objects
@dataclass(frozen=True, slots=True, kw_only=True)
class DesignSpec:
    """The fixed procedure; the same for every airframe."""

    min_pm_deg: float = 45.0  #: required phase margin
    min_gm_db: float = 6.0  #: required gain margin (both directions)
    reserve_pm_deg: float = 5.0  #: the search aims this much above min_pm_deg
    reserve_gm_db: float = 2.0  #: the search aims this much above min_gm_db
    outer_ratio: float = 4.0  #: outer-loop crossover = inner-loop bandwidth / outer_ratio
    integral_ratio: float = 10.0  #: PI zero at crossover / integral_ratio
    #: the horizontal velocity loop's PI zero when the wind estimate is fed forward
    #: (``vel_xy_wind_ff``): crossover / this. The integrator then only trims the
    #: estimator's residual; docs/autopilot.md, "Two velocity integrators".
    wind_ff_integral_ratio: float = 40.0
    derivative_ratios: tuple[float, ...] = (1.0, 2.0, 4.0)  #: candidate D zeros, × ωc
    yaw_ratio: float = 0.5  #: yaw crossover / roll-pitch crossover
    max_crossover_fraction: float = 0.25  #: crossover <= this × Nyquist (π/Ts)
    delay_periods: int = 1  #: pure delay in the plant model, control periods
    n_grid: int = 48  #: crossover candidates per structure
    rate_i_fraction: float = 0.3  #: rate integral bound, × max angular accel at hover
    vel_i_fraction: float = 0.5  #: velocity integral bound, × g tan(max_tilt)
    vz_i_fraction: float = 0.3  #: vertical-speed integral bound, × g

    def __post_init__(self) -> None:
        checks = {
            "min_pm_deg": 0 < self.min_pm_deg < 90,
            "min_gm_db": self.min_gm_db > 0,
            "reserve_pm_deg": self.reserve_pm_deg >= 0,
            "reserve_gm_db": self.reserve_gm_db >= 0,
            "outer_ratio": self.outer_ratio > 1,
            "integral_ratio": self.integral_ratio > 1,
            "wind_ff_integral_ratio": self.wind_ff_integral_ratio > 1,
            "derivative_ratios": all(d > 0 for d in self.derivative_ratios),
            "yaw_ratio": 0 < self.yaw_ratio <= 1,
            "max_crossover_fraction": 0 < self.max_crossover_fraction < 1,
            "delay_periods": self.delay_periods >= 0,
            "n_grid": self.n_grid >= 8,
        }
        for key, ok in checks.items():
            if not ok:
                raise ValueError(f"DesignSpec.{key} = {getattr(self, key)!r} is out of range")


@dataclass(frozen=True, slots=True)
class PidGains:
    """One loop's gains. Units per loop are listed on :class:`GainSet`.

    ``i_limit`` bounds the integral term's *output* |ki · ∫e| (same units as the loop's
    output), so the integrator state is clamped to ±i_limit / ki.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    i_limit: float = 0.0

    def to_json(self) -> dict[str, float]:
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "i_limit": self.i_limit}


@dataclass(frozen=True, slots=True)
class LoopMargins:
    """Verified margins of one loop (python-control, discrete-time model)."""

    gm_db: float  #: gain-increase margin, dB (> 0; math.inf if the phase never hits -180°)
    gm_low_db: float  #: gain-reduction margin, dB (< 0; -math.inf if not conditionally stable)
    pm_deg: float  #: phase margin, degrees
    crossover_radps: float  #: gain-crossover frequency, rad/s

    def to_json(self) -> dict[str, float | None]:
        fin = lambda x: float(x) if math.isfinite(x) else None
        return {
            "gm_db": fin(self.gm_db),
            "gm_low_db": fin(self.gm_low_db),
            "pm_deg": fin(self.pm_deg),
            "crossover_radps": fin(self.crossover_radps),
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class GainSet:
    """Gains of the whole cascade for one airframe at one autopilot rate.

    Units (normalised; the cascade multiplies by J or m):

    * ``angle_rp``, ``angle_yaw``: kp in (rad/s)/rad.
    * ``rate_rp``, ``rate_yaw``: kp in (rad/s²)/(rad/s), ki in (rad/s²)/rad,
      kd in (rad/s²)/(rad/s²), i_limit in rad/s².
    * ``alt``: kp in (m/s)/m. ``vz``, ``vel_xy`` and ``vel_xy_wind_ff``: kp in
      (m/s²)/(m/s), ki in (m/s²)/m, i_limit in m/s².

    ``vel_xy_wind_ff`` is the horizontal velocity loop the cascade flies when it feeds a
    wind estimate forward (crab compensation on): the same crossover with the PI zero
    ``wind_ff_integral_ratio / integral_ratio`` times lower, its margins verified as
    ``velocity_wind_ff``.
    """

    autopilot_hz: float
    angle_rp: PidGains
    rate_rp: PidGains
    angle_yaw: PidGains
    rate_yaw: PidGains
    alt: PidGains
    vz: PidGains
    vel_xy: PidGains
    vel_xy_wind_ff: PidGains
    margins: Mapping[
        str, Mapping[str, float]
    ]  #: loop -> {"gm_db", "gm_low_db", "pm_deg", "crossover_radps"}
    motor_tau_s: float  #: the motor lag the design assumed
    delay_periods: int  #: the pure delay the design assumed
    spec: DesignSpec = field(default_factory=DesignSpec)

    @property
    def dt_s(self) -> float:
        """The control period the gains are valid for, s."""
        return 1.0 / self.autopilot_hz

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON form; infinite margins become null."""
        fin = lambda x: float(x) if math.isfinite(x) else None
        loops = (
            "angle_rp", "rate_rp", "angle_yaw", "rate_yaw", "alt", "vz", "vel_xy",
            "vel_xy_wind_ff",
        )  # fmt: skip
        return {
            "autopilot_hz": self.autopilot_hz,
            "motor_tau_s": self.motor_tau_s,
            "delay_periods": self.delay_periods,
            "gains": {name: getattr(self, name).to_json() for name in loops},
            "margins": {
                loop: {k: fin(v) for k, v in m.items()} for loop, m in self.margins.items()
            },
        }


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class PredictedResponse:
    """A linear closed-loop prediction; unpacks as ``t, y = response``."""

    t_s: NDArray[np.float64]  #: (m,) time, s
    y: NDArray[np.float64]  #: (m,) response (m or m/s)
    quantity: str  #: e.g. "altitude_m"

    def __iter__(self) -> Iterator[NDArray[np.float64]]:
        yield self.t_s
        yield self.y


# ------------------------------------------------------------------------ linear models
@dataclass(frozen=True, slots=True)
class _Plant:
    """Discrete single-axis plant u -> (r, y[, v]) with ZOH and input delay."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]  # (nx, 1)
    c_r: NDArray[np.float64]  # (1, nx)
    c_y: NDArray[np.float64] | None
    c_v: NDArray[np.float64] | None
    ts: float


def _plant(
    tau_s: float,
    ts: float,
    delay: int,
    velocity_gain: float | None,
    *,
    rate_only: bool = False,
    damping_per_s: float = 0.0,
) -> _Plant:
    """Continuous x = [achieved u, r, y(, v)]: u' = (u_cmd - u)/τ, r' = u − d r, y' = r,
    v' = g y, d = ``damping_per_s`` (the altitude axis: heave damping / mass, 1/s).

    ``rate_only`` drops y (and v): the rate loop alone, without an uncontrolled integrator.
    """
    nx = 2 if rate_only else (3 if velocity_gain is None else 4)
    a_c = np.zeros((nx, nx))
    a_c[0, 0] = -1.0 / tau_s
    a_c[1, 0] = 1.0
    a_c[1, 1] = -damping_per_s
    if nx > 2:
        a_c[2, 1] = 1.0
    if nx > 3:
        a_c[3, 2] = velocity_gain
    b_c = np.zeros((nx, 1))
    b_c[0, 0] = 1.0 / tau_s
    disc = ct.c2d(ct.ss(a_c, b_c, np.eye(nx), np.zeros((nx, 1))), ts, method="zoh")
    ad, bd = np.asarray(disc.A), np.asarray(disc.B)
    # input delay chain: d states, u_cmd enters the last one and reaches the plant d steps later
    n = nx + delay
    a = np.zeros((n, n))
    a[:nx, :nx] = ad
    b = np.zeros((n, 1))
    if delay == 0:
        b[:nx] = bd
    else:
        a[:nx, nx : nx + 1] = bd
        for i in range(delay - 1):
            a[nx + i, nx + i + 1] = 1.0
        b[n - 1, 0] = 1.0
    row = lambda i: np.eye(n)[i : i + 1]
    return _Plant(a, b, row(1), row(2) if nx > 2 else None, row(3) if nx > 3 else None, ts)


def _altitude_plant(vehicle: VehicleParams, ts: float, delay: int) -> _Plant:
    """The altitude axis: the rotors' heave damping slows the climb rate (1/s)."""
    d = vehicle.heave_damping_n_per_mps / vehicle.mass_kg
    return _plant(vehicle.motor_tau_s, ts, delay, None, damping_per_s=d)


@dataclass(frozen=True, slots=True)
class _Ctrl:
    """The axis controller as a discrete state space; inputs [y_ref, y, r], output u."""

    a: NDArray[np.float64]  # (2, 2) states [I, r_prev]
    b: NDArray[np.float64]  # (2, 3)
    c: NDArray[np.float64]  # (1, 2)
    d: NDArray[np.float64]  # (1, 3)


def _ctrl(ka: float, kp: float, ki: float, kd: float, ts: float) -> _Ctrl:
    # e = ka y_ref - ka y - r; I' = I + Ts e; u = kp e + ki I' - kd (r - r_prev)/Ts
    kpi = kp + ki * ts
    return _Ctrl(
        a=np.array([[1.0, 0.0], [0.0, 0.0]]),
        b=np.array([[ts * ka, -ts * ka, -ts], [0.0, 0.0, 1.0]]),
        c=np.array([[ki, kd / ts]]),
        d=np.array([[kpi * ka, -kpi * ka, -kpi - kd / ts]]),
    )


def _axis_closed(p: _Plant, k: _Ctrl) -> tuple[NDArray, NDArray]:
    """Closed axis loop (A, B) from y_ref; states [plant (n), controller (2)]."""
    c_meas = np.vstack([p.c_y, p.c_r])
    a_cl = np.block([[p.a + p.b @ k.d[:, 1:] @ c_meas, p.b @ k.c], [k.b[:, 1:] @ c_meas, k.a]])
    b_cl = np.vstack([p.b * k.d[0, 0], k.b[:, :1]])
    return a_cl, b_cl


def _pad(c: NDArray, extra: int) -> NDArray:
    return np.hstack([c, np.zeros((c.shape[0], extra))])


def _actuator_loop(p: _Plant, k: _Ctrl, rate_only: bool = False) -> ct.StateSpace:
    """L(z) broken at the actuator: u_in -> plant -> controller -> -u_out (y_ref = 0)."""
    n = p.a.shape[0]
    cols = [2] if rate_only else [1, 2]
    c_meas = p.c_r if rate_only else np.vstack([p.c_y, p.c_r])
    a = np.block([[p.a, np.zeros((n, 2))], [k.b[:, cols] @ c_meas, k.a]])
    b = np.vstack([p.b, np.zeros((2, 1))])
    c = -np.hstack([k.d[:, cols] @ c_meas, k.c])
    return ct.ss(a, b, c, np.zeros((1, 1)), p.ts)


def _freq(a: NDArray, b: NDArray, c: NDArray, d: float, omega: NDArray, ts: float) -> NDArray:
    """Frequency response c (zI - a)⁻¹ b + d at z = e^{jωTs}, (m,) complex; numpy, for the search."""
    z = np.exp(1j * omega * ts)
    eye = np.eye(a.shape[0])
    x = np.linalg.solve(z[:, None, None] * eye - a, np.broadcast_to(b, (len(z), *b.shape)))
    return (c @ x)[:, 0, 0] + d


def _margins_np(resp: NDArray, omega: NDArray) -> LoopMargins:
    """Margins from a dense frequency response (used inside the search only)."""
    mag = np.abs(resp)
    lm = np.log(mag)
    lw = np.log(omega)
    pm, wc = math.inf, math.nan
    for i in np.flatnonzero(np.sign(lm[:-1]) != np.sign(lm[1:])):
        f = lm[i] / (lm[i] - lm[i + 1])
        val = resp[i] + f * (resp[i + 1] - resp[i])
        m = (math.degrees(np.angle(val)) + 180.0 + 180.0) % 360.0 - 180.0
        if abs(m) < abs(pm):
            pm, wc = m, math.exp(lw[i] + f * (lw[i + 1] - lw[i]))
    im = resp.imag
    up, low = math.inf, -math.inf
    for i in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        f = im[i] / (im[i] - im[i + 1])
        val = resp[i] + f * (resp[i + 1] - resp[i])
        if val.real >= 0:
            continue
        g_db = -20.0 * math.log10(abs(val.real))
        if g_db > 0:
            up = min(up, g_db)
        else:
            low = max(low, g_db)
    return LoopMargins(up, low, pm, wc)


def _verify(loop: ct.StateSpace, omega: NDArray) -> LoopMargins:
    """Margins of record: ``ct.stability_margins`` on the loop's frequency response."""
    fr = ct.frequency_response(loop, omega)
    mag = np.asarray(fr.magnitude).ravel()
    phase_deg = np.degrees(np.asarray(fr.phase).ravel())
    gm, pm, _sm, _wpc, wgc, _wms = ct.stability_margins((mag, phase_deg, omega), returnall=True)
    gm_db = 20.0 * np.log10(np.asarray(gm, dtype=float))
    up = float(gm_db[gm_db > 0].min()) if np.any(gm_db > 0) else math.inf
    low = float(gm_db[gm_db < 0].max()) if np.any(gm_db < 0) else -math.inf
    pm = np.asarray(pm, dtype=float)
    if pm.size:
        i = int(np.argmin(np.abs(pm)))
        return LoopMargins(up, low, float(pm[i]), float(np.asarray(wgc)[i]))
    return LoopMargins(up, low, math.inf, math.nan)


def _meets(m: LoopMargins, pm_deg: float, gm_db: float) -> bool:
    return m.pm_deg >= pm_deg and m.gm_db >= gm_db and m.gm_low_db <= -gm_db


def _stable(a: NDArray) -> bool:
    return bool(np.max(np.abs(np.linalg.eigvals(a))) < 1.0 - 1e-9)


def _closed_a(loop: ct.StateSpace) -> NDArray:
    """State matrix of the loop closed at its break point, u_in = -L_out (D = 0): A - B C."""
    return np.asarray(loop.A) - np.asarray(loop.B) @ np.asarray(loop.C)


def _omega_grid(ts: float, low: float, n: int = 500) -> NDArray:
    """Log-spaced frequencies from ``low`` to just below the Nyquist frequency π/Ts, rad/s."""
    return np.geomspace(low, 0.999 * math.pi / ts, n)


# ------------------------------------------------------------------------ axis design
@dataclass(frozen=True, slots=True)
class _AxisDesign:
    wc: float
    ka: float
    kp: float
    ki: float
    kd: float
    d_ratio: float | None  # D zero at d_ratio · wc; None: PI only


def _axis_gains(p: _Plant, wc: float, d_ratio: float | None, spec: DesignSpec) -> _AxisDesign:
    """Fixed-shape gains at crossover wc, with kp normalising |L(ωc)| to 1."""
    ka = wc / spec.outer_ratio
    zi = wc / spec.integral_ratio
    kd_per_kp = 0.0 if d_ratio is None else 1.0 / (d_ratio * wc)
    shape = _ctrl(ka, 1.0, zi, kd_per_kp, p.ts)
    loop = _actuator_loop(p, shape)
    at_wc = _freq(
        np.asarray(loop.A), np.asarray(loop.B), np.asarray(loop.C), 0.0, np.array([wc]), p.ts
    )
    kp = 1.0 / abs(at_wc[0])
    return _AxisDesign(
        float(wc), float(ka), float(kp), float(kp * zi), float(kp * kd_per_kp), d_ratio
    )


def _axis_ok(p: _Plant, g: _AxisDesign, omega: NDArray, pm: float, gm: float) -> bool:
    k = _ctrl(g.ka, g.kp, g.ki, g.kd, p.ts)
    loop = _actuator_loop(p, k)
    resp = _freq(np.asarray(loop.A), np.asarray(loop.B), np.asarray(loop.C), 0.0, omega, p.ts)
    return _meets(_margins_np(resp, omega), pm, gm) and _stable(_closed_a(loop))


def _search_axis(
    name: str,
    p: _Plant,
    spec: DesignSpec,
    d_ratios: tuple[float | None, ...],
    wc_max: float,
) -> _AxisDesign:
    """Largest crossover on the grid whose design meets spec + reserve (ties: no D)."""
    target_pm = spec.min_pm_deg + spec.reserve_pm_deg
    target_gm = spec.min_gm_db + spec.reserve_gm_db
    wc_grid = np.geomspace(wc_max / 100.0, wc_max, spec.n_grid)
    omega = _omega_grid(p.ts, wc_grid[0] / 300.0)
    best: _AxisDesign | None = None
    for d in d_ratios:  # a handful of structures
        for wc in wc_grid[::-1]:  # from fast to slow: the first feasible is this structure's best
            g = _axis_gains(p, float(wc), d, spec)
            if _axis_ok(p, g, omega, target_pm, target_gm):
                if best is None or g.wc > best.wc * (1 + 1e-9):
                    best = g
                break
    if best is None:
        raise DesignError(
            f"{name}: no crossover in [{wc_grid[0]:.3g}, {wc_max:.3g}] rad/s reaches "
            f"PM >= {target_pm:g} deg and |GM| >= {target_gm:g} dB "
            f"(Ts = {p.ts:.4g} s; the motor lag or the autopilot period is too large)"
        )
    return best


def _verified(name: str, loop: ct.StateSpace, omega: NDArray, spec: DesignSpec) -> LoopMargins:
    m = _verify(loop, omega)
    if not _stable(_closed_a(loop)):
        raise DesignError(f"{name}: the closed loop is unstable")
    if not _meets(m, spec.min_pm_deg, spec.min_gm_db):
        raise DesignError(
            f"{name}: PM = {m.pm_deg:.1f} deg, GM = {m.gm_db:.1f} / {m.gm_low_db:.1f} dB; "
            f"required PM >= {spec.min_pm_deg:g} deg and |GM| >= {spec.min_gm_db:g} dB"
        )
    return m


# ------------------------------------------------------------------------ velocity loop
def _velocity_closed(
    p_v: _Plant, att: _Ctrl, kp_v: float, ki_v: float, g: float
) -> tuple[NDArray, NDArray, NDArray]:
    """Closed velocity loop (A, B, C_v) from v_ref; attitude loop inside."""
    a_in, b_in = _axis_closed(p_v, att)
    c_v = _pad(p_v.c_v, 2)
    ts = p_v.ts
    kpi = (kp_v + ki_v * ts) / g
    a = np.block([[a_in - b_in @ (kpi * c_v), b_in * (ki_v / g)], [-ts * c_v, np.ones((1, 1))]])
    b = np.vstack([b_in * kpi, [[ts]]])
    return a, b, _pad(c_v, 1)


def _velocity_loop(p_v: _Plant, att: _Ctrl, kp_v: float, ki_v: float, g: float) -> ct.StateSpace:
    """L_v broken at the acceleration command: PI(z) · T_{θref→v}(z) / g."""
    a_in, b_in = _axis_closed(p_v, att)
    c_v = _pad(p_v.c_v, 2)
    ts = p_v.ts
    n = a_in.shape[0]
    # a_in_cmd -> θ_ref = a/g -> inner -> v -> e = -v -> PI -> a_out; L = -a_out/a_in
    a = np.block([[a_in, np.zeros((n, 1))], [-ts * c_v, np.ones((1, 1))]])
    b = np.vstack([b_in / g, [[0.0]]])
    c = -np.hstack([-(kp_v + ki_v * ts) * c_v, [[ki_v]]])
    return ct.ss(a, b, c, np.zeros((1, 1)), ts)


def _bandwidth(a: NDArray, b: NDArray, c: NDArray, ts: float) -> float:
    """First frequency where |T| drops below 1/√2 (T(1) normalised), rad/s."""
    omega = _omega_grid(ts, 1e-3)
    mag = np.abs(_freq(a, b, c, 0.0, omega, ts))
    dc = np.abs(_freq(a, b, c, 0.0, np.array([1e-6]), ts))[0]
    below = np.flatnonzero(mag < dc / math.sqrt(2.0))
    return float(omega[below[0]]) if below.size else float(omega[-1])


# ------------------------------------------------------------------------ public API
def _velocity_pi(
    p_vel: _Plant, att: _Ctrl, wc_v: float, integral_ratio: float, g: float, ts: float
) -> tuple[float, float]:
    """(kp, ki) of the velocity PI: crossover ``wc_v`` (|L_v(ωc_v)| = 1), PI zero at
    ``wc_v / integral_ratio``."""
    zi_v = wc_v / integral_ratio
    shape = _velocity_loop(p_vel, att, 1.0, zi_v, g)
    at_wc = _freq(
        np.asarray(shape.A), np.asarray(shape.B), np.asarray(shape.C), 0.0, np.array([wc_v]), ts
    )
    kp = float(1.0 / abs(at_wc[0]))
    return kp, kp * zi_v


def _gain_set(
    vehicle: VehicleParams,
    autopilot_hz: float,
    spec: DesignSpec,
    axes: tuple[_AxisDesign, _AxisDesign, _AxisDesign],
    vel: tuple[tuple[float, float], tuple[float, float]],
    margins: dict[str, LoopMargins],
) -> GainSet:
    """The designed gains of the axes (roll/pitch, yaw, altitude) and the velocity PIs
    (plain, wind feed-forward), with the integrator bounds from the airframe's authority."""
    rp, yw, al = axes
    (kp_v, ki_v), (kp_vf, ki_vf) = vel
    g = vehicle.gravity_mps2
    mixer = Mixer.from_vehicle(vehicle)
    tau_max = mixer.max_torque_at_hover_nm(vehicle.weight_n)
    alpha_max = tau_max / np.diag(vehicle.inertia_kgm2)
    tilt_acc = g * math.tan(vehicle.max_tilt_rad)
    return GainSet(
        autopilot_hz=float(autopilot_hz),
        angle_rp=PidGains(kp=rp.ka),
        rate_rp=PidGains(
            kp=rp.kp,
            ki=rp.ki,
            kd=rp.kd,
            i_limit=spec.rate_i_fraction * float(min(alpha_max[0], alpha_max[1])),
        ),
        angle_yaw=PidGains(kp=yw.ka),
        rate_yaw=PidGains(
            kp=yw.kp, ki=yw.ki, kd=yw.kd, i_limit=spec.rate_i_fraction * float(alpha_max[2])
        ),
        alt=PidGains(kp=al.ka),
        vz=PidGains(kp=al.kp, ki=al.ki, i_limit=spec.vz_i_fraction * g),
        vel_xy=PidGains(kp=kp_v, ki=ki_v, i_limit=spec.vel_i_fraction * tilt_acc),
        vel_xy_wind_ff=PidGains(kp=kp_vf, ki=ki_vf, i_limit=spec.vel_i_fraction * tilt_acc),
        # plain dicts (not MappingProxyType) so that a GainSet pickles to process pools
        margins={
            k: {
                "gm_db": m.gm_db,
                "gm_low_db": m.gm_low_db,
                "pm_deg": m.pm_deg,
                "crossover_radps": m.crossover_radps,
            }
            for k, m in margins.items()
        },
        motor_tau_s=vehicle.motor_tau_s,
        delay_periods=spec.delay_periods,
        spec=spec,
    )


def design_gains(
    vehicle: VehicleParams, autopilot_hz: float, spec: DesignSpec | None = None
) -> GainSet:
    """Design and verify the whole cascade for one airframe at one autopilot rate.

    Parameters
    ----------
    vehicle
        The airframe (mass, inertia, rotor constants, motor lag, limits).
    autopilot_hz
        Rate at which the cascade step runs, Hz.
    spec
        The design procedure's constants; the default is used for every airframe.

    Returns
    -------
    GainSet
        Gains and verified margins (keys ``rate``, ``attitude``, ``yaw``, ``altitude``,
        ``velocity``).

    Raises
    ------
    DesignError
        When no design meets the margins (e.g. an autopilot rate too slow for the motor
        lag), or a verified margin falls short.
    """
    spec = spec or DesignSpec()
    if not (math.isfinite(autopilot_hz) and autopilot_hz > 0):
        raise ValueError(f"autopilot_hz = {autopilot_hz!r}: expected a number > 0")
    ts = 1.0 / autopilot_hz
    tau = vehicle.motor_tau_s
    g = vehicle.gravity_mps2
    wc_cap = spec.max_crossover_fraction * math.pi / ts

    p_axis = _plant(tau, ts, spec.delay_periods, None)
    p_vel = _plant(tau, ts, spec.delay_periods, g)
    d_rp: tuple[float | None, ...] = (None, *spec.derivative_ratios)

    # roll/pitch: search over the crossover and the D structure
    rp = _search_axis("attitude", p_axis, spec, d_rp, wc_cap)
    # yaw: same shape, yaw_ratio slower
    yw = _axis_gains(p_axis, spec.yaw_ratio * rp.wc, rp.d_ratio, spec)
    # altitude: PI only (vertical speed is a GNSS/estimator quantity), no faster than attitude
    p_alt = _altitude_plant(vehicle, ts, spec.delay_periods)
    al = _search_axis("altitude", p_alt, spec, (None,), rp.wc)

    att_ctrl = _ctrl(rp.ka, rp.kp, rp.ki, rp.kd, ts)
    bw_att = _bandwidth(*_axis_closed(p_axis, att_ctrl), _pad(p_axis.c_y, 2), ts)
    wc_v = bw_att / spec.outer_ratio

    kp_v, ki_v = _velocity_pi(p_vel, att_ctrl, wc_v, spec.integral_ratio, g, ts)
    kp_vf, ki_vf = _velocity_pi(p_vel, att_ctrl, wc_v, spec.wind_ff_integral_ratio, g, ts)

    # verification of record with python-control
    omega = _omega_grid(ts, min(rp.wc, yw.wc, al.wc, wc_v) / 1000.0)
    p_rate = _plant(tau, ts, spec.delay_periods, None, rate_only=True)
    yaw_ctrl = _ctrl(yw.ka, yw.kp, yw.ki, yw.kd, ts)
    alt_ctrl = _ctrl(al.ka, al.kp, al.ki, 0.0, ts)
    loops = {
        "rate": _actuator_loop(p_rate, att_ctrl, rate_only=True),
        "attitude": _actuator_loop(p_axis, att_ctrl),
        "yaw": _actuator_loop(p_axis, yaw_ctrl),
        "altitude": _actuator_loop(p_alt, alt_ctrl),
        "velocity": _velocity_loop(p_vel, att_ctrl, kp_v, ki_v, g),
        "velocity_wind_ff": _velocity_loop(p_vel, att_ctrl, kp_vf, ki_vf, g),
    }
    margins = {name: _verified(name, loop, omega, spec) for name, loop in loops.items()}

    gains = _gain_set(
        vehicle, autopilot_hz, spec, (rp, yw, al), ((kp_v, ki_v), (kp_vf, ki_vf)), margins
    )
    log.debug("designed gains at %.1f Hz: %s", autopilot_hz, gains.to_json())
    return gains


def _response(
    a: NDArray, b: NDArray, c: NDArray, ts: float, step: float, t_s: Any, name: str
) -> PredictedResponse:
    t = np.asarray(t_s, dtype=float)
    if t.ndim == 0:
        t = np.arange(0.0, float(t) + 0.5 * ts, ts)
    sys = ct.ss(a, b, c, np.zeros((1, 1)), ts)
    t_grid = np.arange(0.0, t[-1] + 0.5 * ts, ts)
    res = ct.forced_response(sys, T=t_grid, U=np.full(t_grid.shape, float(step)))
    y = np.interp(t, res.time, np.asarray(res.outputs).ravel())
    return PredictedResponse(t, y, name)


def predicted_altitude_step(
    vehicle: VehicleParams, gains: GainSet, step_m: float, t_s: float | NDArray[np.float64]
) -> PredictedResponse:
    """Linear closed-loop altitude response to a setpoint step, from the design model.

    Parameters
    ----------
    vehicle, gains
        The airframe and its designed gains.
    step_m
        Setpoint step, m (the linear model ignores the climb-rate and thrust limits, so
        compare with a step small enough not to saturate: |kz · step| < max climb rate).
    t_s
        Either a duration (s; the output is sampled every control period) or the times
        (m,) to sample at.

    Returns
    -------
    PredictedResponse
        ``t, z = predicted_altitude_step(...)``: altitude change from the initial value, m.
    """
    ts = gains.dt_s
    p = _altitude_plant(vehicle, ts, gains.delay_periods)
    k = _ctrl(gains.alt.kp, gains.vz.kp, gains.vz.ki, gains.vz.kd, ts)
    a, b = _axis_closed(p, k)
    return _response(a, b, _pad(p.c_y, 2), ts, step_m, t_s, "altitude_m")


def predicted_velocity_step(
    vehicle: VehicleParams,
    gains: GainSet,
    step_mps: float,
    t_s: float | NDArray[np.float64],
    *,
    wind_feedforward: bool = False,
) -> PredictedResponse:
    """Linear closed-loop horizontal-velocity response to a setpoint step (one axis).

    Small-angle model (a = g θ), no drag; see :func:`predicted_altitude_step` for ``t_s``.
    ``wind_feedforward``: predict the loop the cascade flies when it feeds a wind estimate
    forward (``gains.vel_xy_wind_ff``) instead of ``gains.vel_xy``.
    Returns ``t, v``: the velocity change, m/s.
    """
    ts = gains.dt_s
    g = vehicle.gravity_mps2
    p = _plant(vehicle.motor_tau_s, ts, gains.delay_periods, g)
    att = _ctrl(gains.angle_rp.kp, gains.rate_rp.kp, gains.rate_rp.ki, gains.rate_rp.kd, ts)
    vel = gains.vel_xy_wind_ff if wind_feedforward else gains.vel_xy
    a, b, c = _velocity_closed(p, att, vel.kp, vel.ki, g)
    return _response(a, b, c, ts, step_mps, t_s, "velocity_mps")
