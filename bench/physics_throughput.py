"""Throughput of the PyBullet stack: full stack vs bare PyBullet, measured in the same run.

Usage::

    python bench/physics_throughput.py --drones 30 --json
    python bench/physics_throughput.py --drones 3 --model matrice300 --seconds 20

Full stack (what the physics plant runs): World at 240 Hz, N bodies of ``--model`` through
:class:`sim3d.multirotor.MultirotorSwarm` (motor lag, thrust, drag on the airspeed,
power, contacts; ``aero_every`` = physics/autopilot ratio), the autopilot cascade at
48 Hz (one vectorised :class:`autopilot.cascade.Cascade` for all N), the wind estimator,
a wind field (:mod:`sim3d.wind`, constant 5 m/s or Dryden) and a consumer GNSS receiver
(:mod:`sim3d.gnss`: the truth pushed every tick, a fix taken at each 5 Hz epoch, as the
plant does). The drones fly east at 5 m/s, 30 m up, 6 m apart.

Navigation (``--nav``): ``plant`` (default) is the physics plant's onboard navigation
(sim3d/plant.py): truth plus the error of the last GNSS fix, baro-like altitude (0.05 m
white noise), the wind estimator updated on each new fix. ``raw`` feeds the lagged 5 Hz
fixes themselves to the cascade, which then saturates the mixer on almost every tick
(a stress case: the saturation stages are the cascade's most expensive path).

Bare: the same URDF bodies in another World, moving east at the same 5 m/s, stepped with
only one applyExternalForce and one applyExternalTorque per body per step (a constant
hover force), called the same way as the swarm calls them (positional client id).
Sleeping is disabled in both, as in MultirotorSwarm (a body at rest would be cheaper for
Bullet and flatter the bare figure).

Prints JSON: ``{"drones", "drone_steps_per_s", "bare_pybullet_drone_steps_per_s", "ratio"
(the median of the interleaved paired ratios), "ratio_min", "ratio_max", "ratio_iqr", "rtf", ...}`` plus a per-component cost breakdown (µs per autopilot tick), the swarm's own
overhead per physics step, a physics-only ratio, and the load average before and after
(the machine may be shared: say so when quoting the figures).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import platform
import sys
import time
from typing import Any

import numpy as np
import pybullet as p

from autopilot.cascade import Cascade, CascadeCommand, EstimatedState
from autopilot.wind_estimator import (
    ScaledWindEstimator,
    air_velocity_from_specific_force,
    steady_flight,
    thrust_over_period,
)
from chaoswarm.core.airframes import G_MPS2, load_airframe
from chaoswarm.core.rng import Stream, rng_for
from sim3d.autopilots import (
    WIND_MAX_ACCEL_MPS2,
    WIND_MAX_TILT_RATE_RADPS,
    WIND_MIN_AIRSPEED_MPS,
    WIND_NOISE,
)
from sim3d.flight_test import designed_gains
from sim3d.gnss import GnssReceiver
from sim3d.gnss import preset as gnss_preset
from sim3d.multirotor import MultirotorSwarm, load_body
from sim3d.vehicle_adapter import vehicle_params
from sim3d.wind import ConstantWind, make_wind
from sim3d.world import DEFAULT_SUBSTEPS, World, check_rates

PHYSICS_HZ = 240
AUTOPILOT_HZ = 48
SPACING_M = 6.0
ALT_M = 30.0
SPEED_MPS = 5.0


def _start_positions(n: int) -> np.ndarray:
    side = math.ceil(math.sqrt(n))
    idx = np.arange(n)
    return np.column_stack([(idx % side) * SPACING_M, (idx // side) * SPACING_M, np.full(n, ALT_M)])


#: the parts of one autopilot tick, in order (µs per tick in the JSON)
_PARTS = ("state_read", "gnss", "navigation_wind_estimator", "cascade", "wind_field", "swarm_step")


def _machine() -> dict[str, Any]:
    """CPU, core count and library versions, for quoting the figures."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pybullet": importlib.metadata.version("pybullet"),
    }


def full_stack(
    n: int,
    model: str,
    seconds: float,
    wind_model: str,
    aero_every: int | None,
    seed: int,
    nav: str = "plant",
    substeps: int = DEFAULT_SUBSTEPS,
) -> dict[str, Any]:
    """Run the full stack for ``seconds`` of simulated time; return timings."""
    (ap_every,) = check_rates(PHYSICS_HZ, AUTOPILOT_HZ)
    af = load_airframe(model)
    vehicle = vehicle_params(af)
    cascade = Cascade.build(vehicle, designed_gains(model, AUTOPILOT_HZ))
    dt_ap = 1.0 / AUTOPILOT_HZ
    if wind_model == "dryden":
        wind = make_wind(
            "dryden", rng=rng_for(seed, Stream.WIND), speed_mps=5.0, altitude_m=ALT_M, dt_s=dt_ap
        )
    else:
        wind = ConstantWind(5.0, math.radians(270.0))
    gnss = GnssReceiver(gnss_preset("consumer"), n, rng_for(seed, Stream.GNSS))
    baro_rng = rng_for(seed, Stream.GNSS, 1)  # as the plant's onboard altitude
    # The plant's estimator (sim3d.autopilots.Autopilots): the scaled filter, updated once
    # per fix, fed the air velocity of the specific-force balance with the nominal drag.
    fix_period_s = 1.0 / (gnss.params.rate_hz or AUTOPILOT_HZ)
    estimator = ScaledWindEstimator(n, fix_period_s, WIND_NOISE)
    drag_per_mass = af.drag_coeff_xy_n_per_mps2 / af.mass_kg
    n_steps = round(seconds * AUTOPILOT_HZ) * ap_every
    n_ticks = n_steps // ap_every
    stamps: list[tuple[float, ...]] = []  # perf_counter at each boundary, per tick
    saturated: list[np.ndarray] = []  # per tick, counted after the timed loop
    with World(PHYSICS_HZ, substeps=substeps) as world:
        swarm = MultirotorSwarm(
            world,
            [af] * n,
            _start_positions(n),
            initial_rotor_speed_radps=cascade.hover_rotor_speed_radps(n),
            aero_every=ap_every if aero_every is None else aero_every,
        )
        pos, vel, _q, om = swarm.state()
        cstate = cascade.initial_state(EstimatedState(pos, vel, swarm.rotation(), om))
        thrust_world = np.tile([0.0, 0.0, vehicle.weight_n], (n, 1))
        prev_vel = vel.copy()
        err_pos, err_vel = np.zeros((n, 3)), np.zeros((n, 3))
        fix_hz = gnss.params.rate_hz or AUTOPILOT_HZ
        next_fix_t = 0.0
        cmd = CascadeCommand(np.zeros(n), np.full(n, SPEED_MPS), np.full(n, ALT_M))
        pc = time.perf_counter
        t_start = pc()
        for tick in range(n_ticks):
            t = tick * ap_every * world.dt_s
            t0 = pc()
            pos, vel, _q, om = swarm.state()
            rot = swarm.rotation()
            t1 = pc()
            gnss.push_truth(t, pos, vel)
            if t >= next_fix_t - 1e-9:  # the receiver's epochs, as the plant asks for them
                fix = gnss.measure(t)
                next_fix_t = (math.floor(t * fix_hz + 1e-9) + 1) / fix_hz
                new = fix.new
                fresh = bool(new.any())
            else:
                fresh = False
            t2 = pc()
            if nav == "raw":  # the lagged fixes themselves (held between epochs)
                nav_pos = np.where(fix.valid[:, None], fix.pos_m, pos)
                nav_vel = np.where(fix.valid[:, None], fix.vel_mps, vel)
            else:  # the plant's onboard navigation: truth + the last fix's error, baro z
                if fresh:
                    t_fix = float(fix.epoch_s[np.flatnonzero(new)[0]])
                    pos_e, vel_e = gnss._hist.at(t_fix)  # truth at the fix epoch
                    err_pos[new] = fix.pos_m[new] - pos_e[new]
                    err_vel[new] = fix.vel_mps[new] - vel_e[new]
                nav_pos = pos + err_pos
                nav_pos[:, 2] = pos[:, 2] + 0.05 * baro_rng.standard_normal(n)
                nav_vel = vel + err_vel
            if fresh or nav == "raw":  # z = v_ground - v_air on each new fix (raw: every tick)
                accel = (vel - prev_vel) / dt_ap
                v_air, ok = air_velocity_from_specific_force(
                    thrust_over_period(thrust_world, rot[:, :, 2]),
                    accel,
                    drag_per_mass,
                    G_MPS2,
                    min_airspeed_mps=WIND_MIN_AIRSPEED_MPS,
                )
                ok &= steady_flight(accel, om, WIND_MAX_ACCEL_MPS2, WIND_MAX_TILT_RATE_RADPS)
                estimator.update(nav_vel[:, :2], v_air, ok if nav == "raw" else ok & new)
            prev_vel = vel
            t3 = pc()
            out, cstate = cascade.step(
                cstate,
                EstimatedState(nav_pos, nav_vel, rot, om),
                cmd,
                estimator.estimate_mps,
                dt_ap,
            )
            thrust_world = out.thrust_world_n
            t4 = pc()
            wind_now = wind.velocity(t, pos)
            t5 = pc()
            # Zero-order hold of the autopilot output over ap_every physics steps.
            swarm.step(out.rotor_speed_radps, wind_now, ap_every)
            stamps.append((t0, t1, t2, t3, t4, t5, pc()))
            saturated.append(out.mixer_saturated)  # bench bookkeeping: keep it cheap
        wall = pc() - t_start
        saturated_ticks = sum(bool(s.any()) for s in saturated)
        alive = int(swarm.alive.sum())
    parts = np.diff(np.array(stamps), axis=1).mean(axis=0) * 1e6
    return {
        "wall_s": wall,
        "steps": n_steps,
        "alive_at_end": alive,
        "us_per_tick": dict(zip(_PARTS, parts.tolist(), strict=True)),
        "mixer_saturated_tick_fraction": saturated_ticks / n_ticks,
    }


def bare_pybullet(
    n: int, model: str, seconds: float, substeps: int = DEFAULT_SUBSTEPS
) -> dict[str, Any]:
    """The same bodies, one applyExternalForce + one applyExternalTorque per body per step."""
    af = load_airframe(model)
    n_steps = round(seconds * PHYSICS_HZ)
    with World(PHYSICS_HZ, substeps=substeps) as world:
        cid = world.cid
        ids = []
        for xyz in _start_positions(n):
            # The swarm's own body settings, and the same motion (east at the full
            # stack's speed): a resting body would be cheaper for Bullet.
            b = load_body(cid, af, xyz)
            p.resetBaseVelocity(b, [SPEED_MPS, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
            ids.append(b)
        force = [0.0, 0.0, af.mass_kg * world.gravity_mps2]
        zero = [0.0, 0.0, 0.0]
        apply_f, apply_t, frame, step = (
            p.applyExternalForce,
            p.applyExternalTorque,
            p.LINK_FRAME,
            p.stepSimulation,
        )
        t0 = time.perf_counter()
        for _ in range(n_steps):
            for b in ids:
                apply_f(b, -1, force, zero, frame, cid)
                apply_t(b, -1, zero, frame, cid)
            step(cid)
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": n_steps}


def run(
    n: int,
    model: str = "matrice300",
    seconds: float = 10.0,
    wind_model: str = "constant",
    aero_every: int | None = None,
    seed: int = 0,
    repeat: int = 7,
    nav: str = "plant",
    substeps: int = DEFAULT_SUBSTEPS,
) -> dict[str, Any]:
    """Both measurements, interleaved ``repeat`` times in alternating order; paired ratios.

    Each repeat times the bare loop and the full stack back to back (bare first on even
    repeats, full first on odd ones), so both sides of one ratio see the same load. The
    headline ``ratio`` is the median of the ``repeat`` paired ratios, with their spread
    (``ratio_min``, ``ratio_max``, ``ratio_iqr``): on a shared machine a best-of-R of each
    side taken at different moments could pair a quiet bare run with a busy full one.
    The best run of each side is kept for the per-component breakdown.
    """
    load_before = os.getloadavg()[0]
    bare_runs, full_runs = [], []
    for k in range(repeat):
        full_args = (n, model, seconds, wind_model, aero_every, seed, nav, substeps)
        if k % 2 == 0:
            bare_runs.append(bare_pybullet(n, model, seconds, substeps))
            full_runs.append(full_stack(*full_args))
        else:
            full_runs.append(full_stack(*full_args))
            bare_runs.append(bare_pybullet(n, model, seconds, substeps))
    paired = np.array(
        [
            (f["steps"] / f["wall_s"]) / (b["steps"] / b["wall_s"])
            for b, f in zip(bare_runs, full_runs, strict=True)
        ]
    )
    q1, q3 = np.percentile(paired, [25, 75])
    bare = min(bare_runs, key=lambda r: r["wall_s"] / r["steps"])
    ap_every = PHYSICS_HZ // AUTOPILOT_HZ
    full = min(full_runs, key=lambda r: r["wall_s"] / r["steps"])
    full_rate = n * full["steps"] / full["wall_s"]
    bare_rate = n * bare["steps"] / bare["wall_s"]
    sim_s = full["steps"] / PHYSICS_HZ
    parts = full["us_per_tick"]
    bare_tick_us = 1e6 * bare["wall_s"] / bare["steps"] * ap_every
    swarm_us = parts["swarm_step"] + parts["state_read"]
    return {
        "drones": n,
        "drone_steps_per_s": full_rate,
        "bare_pybullet_drone_steps_per_s": bare_rate,
        "ratio": float(np.median(paired)),
        "ratio_min": float(paired.min()),
        "ratio_max": float(paired.max()),
        "ratio_iqr": float(q3 - q1),
        "ratio_of_best_runs": full_rate / bare_rate,
        "rtf": sim_s / full["wall_s"],
        "bare_rtf": bare["steps"] / PHYSICS_HZ / bare["wall_s"],
        "model": model,
        "physics_hz": PHYSICS_HZ,
        "substeps": substeps,
        "autopilot_hz": AUTOPILOT_HZ,
        "aero_every": PHYSICS_HZ // AUTOPILOT_HZ if aero_every is None else aero_every,
        "wind": wind_model,
        "gnss": "consumer",
        "nav": nav,
        "sim_seconds": sim_s,
        "repeat": repeat,
        "ratios_all": [float(r) for r in paired],
        # The swarm alone (its steps and state reads, no autopilot/GNSS/wind), from the
        # breakdown: bare time for the same steps over the swarm's time.
        "physics_only_ratio": bare_tick_us / swarm_us,
        # What MultirotorSwarm.step adds to the bare PyBullet calls, per physics step
        # (block numpy work, force lists, contact query; the state read not included).
        "swarm_overhead_us_per_physics_step": (parts["swarm_step"] - bare_tick_us) / ap_every,
        "bare_us_per_tick": bare_tick_us,
        "us_per_tick": parts,
        "us_per_tick_total": sum(parts.values()),
        "mixer_saturated_tick_fraction": full["mixer_saturated_tick_fraction"],
        "alive_at_end": full["alive_at_end"],
        "load_avg_1min_before": load_before,
        "load_avg_1min_after": os.getloadavg()[0],
        **_machine(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--drones", type=int, default=30)
    ap.add_argument("--model", default="matrice300")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (full stack)")
    ap.add_argument("--wind", choices=("constant", "dryden"), default="constant")
    ap.add_argument(
        "--aero-every",
        type=int,
        default=None,
        help="state-read period in physics steps (default 5)",
    )
    ap.add_argument(
        "--nav",
        choices=("plant", "raw"),
        default="plant",
        help="plant: the physics plant's onboard navigation; raw: the lagged fixes (stress)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--repeat", type=int, default=7, help="paired (bare, full) repeats; the median ratio"
    )
    ap.add_argument(
        "--substeps",
        type=int,
        default=DEFAULT_SUBSTEPS,
        help=f"PyBullet integrator sub-steps, both sides (default {DEFAULT_SUBSTEPS})",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON line only")
    args = ap.parse_args(argv)
    if args.drones < 1 or args.seconds <= 0 or args.repeat < 1:
        ap.error("--drones and --repeat must be >= 1 and --seconds > 0")
    out = run(
        args.drones,
        args.model,
        args.seconds,
        args.wind,
        args.aero_every,
        args.seed,
        args.repeat,
        args.nav,
        args.substeps,
    )
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
