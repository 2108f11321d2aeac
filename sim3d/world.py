"""The PyBullet world: one headless client, a fixed physics rate, gravity, ground, obstacles.

:class:`World` owns exactly one PyBullet client (``p.connect(p.DIRECT)``) and passes
``physicsClientId`` on every call, so several worlds can live in one process (tests,
Dask workers) without sharing state. Frames: the world is local ENU (x east, y north,
z up, metres); the ground is the plane z = 0.

Obstacles are the scenario's circular obstacles (:class:`chaoswarm.algorithm.territory.Obstacles`)
extruded into static vertical cylinders standing on the ground, ``obstacle_height_m``
tall (60 m by default: higher than any mission altitude, so a drone cannot fly over one).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
from collections.abc import Sequence
from types import ModuleType, TracebackType

import numpy as np

from chaoswarm.core import limits as L
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles


def _import_pybullet() -> ModuleType:
    """``import pybullet`` without its "pybullet build time: ..." banner.

    The C module prints the banner on file descriptor 2 when it loads, which made every
    physics error two lines; fd 2 is pointed at /dev/null for the import and restored in
    ``finally`` (an import error is then reported on the real stderr).
    """
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
            import pybullet
        finally:
            os.dup2(saved, 2)
            os.close(devnull)
    finally:
        os.close(saved)
    return pybullet


p = _import_pybullet()

__all__ = ["DEFAULT_PHYSICS_HZ", "DEFAULT_SUBSTEPS", "G_MPS2", "World", "check_rates"]

log = logging.getLogger(__name__)

try:  # the contract puts the constant in chaoswarm.core.airframes; fall back while it is being written
    from chaoswarm.core.airframes import G_MPS2
except ImportError:  # pragma: no cover - only before the airframe module exists
    G_MPS2 = 9.80665

DEFAULT_PHYSICS_HZ = 240
#: PyBullet integrator sub-steps per physics step (forces held over them): 2 halves the
#: semi-implicit Euler attitude error to ≤ 2 % at 240 Hz (docs/physics.md, step accuracy)
DEFAULT_SUBSTEPS = 2
_DEFAULT_RATE_KEYS = ("physics.autopilot_hz", "physics.engine_hz")


def check_rates(
    physics_hz: int, *rates_hz: float, keys: Sequence[str] | None = None
) -> tuple[int, ...]:
    """Check that every rate divides the physics rate; return the step ratios.

    Parameters
    ----------
    physics_hz
        Physics rate, Hz; a positive integer.
    *rates_hz
        The slower loop rates (autopilot, engine, ...), Hz.
    keys
        Scenario keys naming each rate in an error; by default ``physics.autopilot_hz``,
        ``physics.engine_hz``, then ``physics.rates_hz[i]``.

    Returns
    -------
    tuple of int
        ``physics_hz // rate`` for each rate: the number of physics steps per tick.

    Raises
    ------
    ScenarioError
        ``physics_hz`` is not a positive integer, or a rate is not a positive integer
        divisor of it, e.g. ``physics.autopilot_hz = 50: expected an integer divisor of
        physics_hz = 240``.

    Examples
    --------
    >>> check_rates(240, 48, 10)
    (5, 24)
    """
    if not _is_positive_int(physics_hz):
        raise ScenarioError("physics.physics_hz", physics_hz, "an integer >= 1")
    ratios = []
    for i, rate in enumerate(rates_hz):
        if keys is not None and i < len(keys):
            key = keys[i]
        elif i < len(_DEFAULT_RATE_KEYS):
            key = _DEFAULT_RATE_KEYS[i]
        else:
            key = f"physics.rates_hz[{i}]"
        if not _is_positive_int(rate) or int(physics_hz) % int(rate) != 0:
            raise ScenarioError(key, rate, f"an integer divisor of physics_hz = {int(physics_hz)}")
        ratios.append(int(physics_hz) // int(rate))
    return tuple(ratios)


def _is_positive_int(x: object) -> bool:
    if isinstance(x, bool):
        return False
    try:
        xf = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False
    return math.isfinite(xf) and xf >= 1 and xf == int(xf)


class World:
    """One headless PyBullet client with a fixed time step.

    Parameters
    ----------
    physics_hz
        Physics rate, Hz (a positive integer; default 240, PyBullet's own default).
    gravity_mps2
        Magnitude of gravity along −z, m/s².
    ground
        Add the ground plane z = 0 (a static collision plane).
    obstacles
        Circular obstacles to extrude into static cylinders (centres and radii in metres).
    obstacle_height_m
        Height of every obstacle cylinder, metres.
    substeps
        PyBullet integrator sub-steps per physics step (1..16): the rigid body is
        integrated at ``substeps * physics_hz`` with the applied forces held.

    Notes
    -----
    Use as a context manager, or call :meth:`close`. The constructor only configures the
    client; it never draws random numbers.
    """

    def __init__(
        self,
        physics_hz: int = DEFAULT_PHYSICS_HZ,
        *,
        gravity_mps2: float = G_MPS2,
        ground: bool = True,
        obstacles: Obstacles | None = None,
        obstacle_height_m: float = 60.0,
        substeps: int = DEFAULT_SUBSTEPS,
    ) -> None:
        check_rates(physics_hz)
        if isinstance(substeps, bool) or substeps not in range(1, L.MAX_SUBSTEPS + 1):
            raise ScenarioError(
                "physics.substeps", substeps, f"an integer in [1, {L.MAX_SUBSTEPS}]"
            )
        if not (math.isfinite(gravity_mps2) and gravity_mps2 >= 0):
            raise ScenarioError("physics.gravity_mps2", gravity_mps2, "a finite number >= 0")
        if not (math.isfinite(obstacle_height_m) and obstacle_height_m > 0):
            raise ScenarioError("physics.obstacle_height_m", obstacle_height_m, "a number > 0")
        self.physics_hz = int(physics_hz)
        self.dt_s = 1.0 / self.physics_hz
        self.gravity_mps2 = float(gravity_mps2)
        self.obstacle_height_m = float(obstacle_height_m)
        self._cid: int = p.connect(p.DIRECT)
        if self._cid < 0:  # pragma: no cover - DIRECT never fails short of out-of-memory
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        self._closed = False
        self._step_count = 0
        cid = self._cid
        p.setTimeStep(self.dt_s, physicsClientId=cid)
        p.setGravity(0.0, 0.0, -self.gravity_mps2, physicsClientId=cid)
        # Deterministic solver settings, stated explicitly so that a change of PyBullet's
        # defaults cannot silently change trajectories: fixed iterations, and `substeps`
        # integrator steps of dt / substeps per stepSimulation (external forces are applied
        # over every sub-step; 0 and 1 both mean one).
        self.substeps = int(substeps)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt_s,
            numSubSteps=0 if self.substeps == 1 else self.substeps,
            numSolverIterations=50,
            physicsClientId=cid,
        )
        self.ground_id: int | None = None
        if ground:
            shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
            self.ground_id = p.createMultiBody(
                baseMass=0.0, baseCollisionShapeIndex=shape, physicsClientId=cid
            )
        self.obstacle_ids: tuple[int, ...] = ()
        if obstacles is not None and len(obstacles):
            self.add_obstacles(obstacles)

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def cid(self) -> int:
        """The PyBullet client id; pass it as ``physicsClientId`` on every call."""
        return self._cid

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if not self._closed:
            self._closed = True
            p.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> World:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten close() must not leak a client
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()

    # -- contents -------------------------------------------------------------------------
    def add_obstacles(self, obstacles: Obstacles) -> tuple[int, ...]:
        """Add static vertical cylinders for ``obstacles``; return their body ids.

        Each cylinder stands on the ground: its axis is vertical through the obstacle's
        centre, from z = 0 to z = ``obstacle_height_m``.
        """
        cid = self._cid
        h = self.obstacle_height_m
        ids = []
        for (cx, cy), r in zip(
            np.asarray(obstacles.center_m, dtype=np.float64),
            np.asarray(obstacles.radius_m, dtype=np.float64),
            strict=True,
        ):
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=float(r), height=h, physicsClientId=cid
            )
            ids.append(
                p.createMultiBody(
                    baseMass=0.0,
                    baseCollisionShapeIndex=shape,
                    basePosition=[float(cx), float(cy), h / 2.0],
                    physicsClientId=cid,
                )
            )
        self.obstacle_ids = (*self.obstacle_ids, *ids)
        log.debug("added %d obstacle cylinders (height %.1f m)", len(ids), h)
        return tuple(ids)

    # -- time -----------------------------------------------------------------------------
    @property
    def step_count(self) -> int:
        """Physics steps taken so far."""
        return self._step_count

    @property
    def t_s(self) -> float:
        """Simulated time, seconds (step_count · dt_s, exact in steps)."""
        return self._step_count * self.dt_s

    def step(self) -> None:
        """Advance the physics by one fixed step of ``dt_s``.

        External forces applied since the previous step act during this one; PyBullet
        clears them afterwards.
        """
        p.stepSimulation(self._cid)  # positional: keyword parsing costs ~0.2 µs a step
        self._step_count += 1
