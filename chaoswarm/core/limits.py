"""Upper and lower bounds on every user input, in one place (SI units).

The scenario schema (:mod:`chaoswarm.mission.scenario`, :mod:`chaoswarm.core.config`) and
the command line read their bounds from here, so a bound is stated once and
``docs/scenarios.md`` can list them. Bounds are generous but physical: a multirotor
swarm does not fly at 1e308 m/s, and a value beyond a bound is far more likely a typo
than an experiment. Resource limits (file size, grid cells, ticks, memory) keep a bad
input from running out of memory or time before it is refused.
"""

from __future__ import annotations

import math

from chaoswarm.core.errors import ScenarioError

# --- files and documents -----------------------------------------------------------------

#: Largest scenario file read, bytes (1 MiB; the bundled ones are under 3 KiB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of arrays and tables below the document root (holes need 3).
MAX_NESTING = 6
#: Largest integer anywhere in a scenario (TOML's own int64 range).
MAX_INT = 2**63 - 1
#: Longest scenario name, characters (it becomes part of an output folder name).
MAX_NAME_CHARS = 100
#: Longest description, characters.
MAX_DESCRIPTION_CHARS = 10_000

# --- time --------------------------------------------------------------------------------

#: Longest mission, s (24 h).
MAX_DURATION_S = 86_400.0
#: Shortest mission tick, s.
MIN_TICK_S = 1e-3
#: Longest mission tick, s.
MAX_TICK_S = 10.0
#: Most mission ticks (duration_s / tick_s; ~500 B each in the result).
MAX_TICKS = 5_000_000
#: Largest link latency, link jitter and GNSS lag, s.
MAX_LATENCY_S = 60.0
#: Longest time constant (GNSS bias τ, engine goal timeout, controller caps), s.
MAX_TIME_CONSTANT_S = MAX_DURATION_S

# --- space -------------------------------------------------------------------------------

#: Largest |coordinate| of a polygon vertex, obstacle centre or launch point, m.
MAX_COORD_M = 1e6
#: Most vertices of the territory (outer ring and holes together).
MAX_POLYGON_VERTICES = 10_000
#: Most holes (no-fly rings).
MAX_HOLES = 1_000
#: Most fixed obstacles.
MAX_OBSTACLES = 10_000
#: Most random obstacles per trial (placed by rejection sampling: quadratic in the count).
MAX_RANDOM_OBSTACLES = 100
#: Smallest and largest coverage cell, m.
MIN_CELL_SIZE_M = 0.01
MAX_CELL_SIZE_M = 10_000.0
#: Largest region edge for region coverage, cells.
MAX_REGION_CELLS = 1_000
#: Largest distance-like engine and launch constant (look-ahead, spacing, radii), m.
MAX_DISTANCE_M = 10_000.0
#: Largest scan (footprint) width, m.
MAX_SCAN_WIDTH_M = 1_000.0
#: Flight altitude and obstacle height, m (the troposphere's order of magnitude).
MAX_ALTITUDE_M = 10_000.0

# --- vehicles ----------------------------------------------------------------------------

#: Most drones in a scenario (all fleet groups together).
MAX_DRONES = 10_000
#: Largest cruise or top speed, m/s.
MAX_SPEED_MPS = 100.0
#: Largest turn rate, deg/s (ten turns a second).
MAX_TURN_RATE_DEG_S = 3_600.0
#: Largest battery, Wh (100 kWh: well beyond any multirotor).
MAX_BATTERY_WH = 1e5

# --- disturbances ------------------------------------------------------------------------

#: Largest mean wind or gust amplitude, m/s (a category-1 hurricane is 33 m/s).
MAX_WIND_MPS = 60.0
#: largest ``physics.model_mismatch``: a true parameter may be half or 1.5 times nominal
MAX_MODEL_MISMATCH = 0.5
#: Largest |wind direction|, degrees.
MAX_ANGLE_DEG = 360.0
#: Largest GNSS position σ, m.
MAX_GNSS_SIGMA_M = 100.0
#: Slowest and fastest GNSS fix rate, Hz.
MIN_GNSS_RATE_HZ = 0.01
MAX_GNSS_RATE_HZ = 100.0
#: Fastest physics rate, Hz.
MAX_PHYSICS_HZ = 10_000
MAX_SUBSTEPS = 16
#: Most scheduled faults.
MAX_FAULTS = 10_000

# --- engine --------------------------------------------------------------------------------

#: Largest dimensionless engine weight or gain.
MAX_WEIGHT = 1_000.0
#: Largest engine count (stuck windows, consecutive checks, visits).
MAX_ENGINE_COUNT = 10_000
#: Most look-ahead samples per ray.
MAX_RAY_SAMPLES = 1_024

# --- resources ---------------------------------------------------------------------------

#: Most coverage-grid cells (at ~200 B a cell with plots, 4 GiB).
MAX_GRID_CELLS = 20_000_000
#: Largest estimated memory of one mission, bytes (4 GiB).
MAX_MEMORY_BYTES = 4 << 30

# --- the flight-test command ---------------------------------------------------------------

#: Longest ``chaoswarm flight-test --duration-s``, s (the physics runs at 240 Hz).
MAX_FLIGHT_TEST_S = 3_600.0


def check_range(
    key: str,
    v: float,
    lo: float | None,
    hi: float | None,
    *,
    strict_lo: bool = False,
    unit: str = "",
) -> None:
    """Raise ScenarioError unless ``v`` is finite and in [lo, hi] (or (lo, hi] if ``strict_lo``).

    Parameters
    ----------
    key
        Dotted key named in the error.
    v
        The value, any real number.
    lo, hi
        Bounds, in the key's unit; None = unbounded on that side.
    strict_lo
        Exclude ``lo`` itself.
    unit
        Unit printed after the bounds, e.g. ``" m/s"``.
    """
    try:
        fine = math.isfinite(v)
    except OverflowError:  # an int too large for a float
        fine = False
    below = lo is not None and fine and (v <= lo if strict_lo else v < lo)
    above = hi is not None and fine and v > hi
    if fine and not below and not above:
        return
    left = "" if lo is None else f"{'>' if strict_lo else '>='} {lo:g}"
    right = "" if hi is None else f"<= {hi:g}"
    bounds = " and ".join(s for s in (left, right) if s)
    what = "a finite number" if not fine else "a number"
    raise ScenarioError(key, v, f"{what} {bounds}{unit}".rstrip())


# Memory of a mission by what it scales with, bytes; measured with the peak RSS of
# ``chaoswarm run`` (docs/reliability.md) and rounded up: 3.4 M cells cost 67 B a cell
# without plots and 100 B more with them; 10^5 ticks cost 430 B a tick (series, JSON).
BYTES_PER_CELL = 200  #: grids (claimed + truth), analyser, plots
BYTES_PER_TICK = 500  #: the coverage series and their JSON
BYTES_PER_SAMPLE = 300  #: one drone's trajectory sample, array and JSON
BYTES_PER_WINDOW_CELL = 24  #: one footprint-window cell of one drone, per tick
BYTES_PER_STENCIL_CELL = 16  #: one padded stencil cell
BYTES_PER_PAIR = 24  #: one drone pair (neighbour queries, guards)
BYTES_PER_DRONE_OBSTACLE = 32  #: one drone-obstacle pair (guards)
BYTES_PER_PACKET = 200  #: one packet in flight, per link
BYTES_PER_PHYSICS_DRONE = 1 << 20  #: one PyBullet body with its buffers


def mission_memory_bytes(
    *,
    nx: int,
    ny: int,
    n_ticks: int,
    n_drones: int,
    n_obstacles: int,
    footprint_half_cells: int,
    trajectory_every: int,
    in_flight_ticks: int,
    physics: bool,
) -> dict[str, float]:
    """Worst-case memory of one mission by term, bytes (sum them for the total).

    Parameters
    ----------
    nx, ny
        Grid size, cells.
    n_ticks
        Mission ticks.
    n_drones, n_obstacles
        Counts.
    footprint_half_cells
        Half-width w of a drone's footprint window, cells (the window is (2w + 1)²).
    trajectory_every
        One trajectory sample every this many ticks.
    in_flight_ticks
        Ticks a packet can be in flight (latency + jitter over the tick, plus one).
    physics
        The physics plant (PyBullet bodies, a second grid).

    Returns
    -------
    dict
        ``grid``, ``footprint``, ``ticks``, ``trajectory``, ``pairs``, ``links`` and
        ``drones`` terms, bytes (floats: a term may exceed any integer size).
    """
    w = float(footprint_half_cells)
    n = float(n_drones)
    return {
        "grid": float(nx) * ny * BYTES_PER_CELL,
        "footprint": n * (2 * w + 1) ** 2 * BYTES_PER_WINDOW_CELL
        + (nx + 4 * w + 4) * (ny + 4 * w + 4) * BYTES_PER_STENCIL_CELL,
        "ticks": float(n_ticks) * BYTES_PER_TICK,
        "trajectory": (n_ticks / trajectory_every + 2) * n * BYTES_PER_SAMPLE,
        "pairs": n * n * BYTES_PER_PAIR + n * n_obstacles * BYTES_PER_DRONE_OBSTACLE,
        "links": 2.0 * in_flight_ticks * n * BYTES_PER_PACKET,
        "drones": n * BYTES_PER_PHYSICS_DRONE if physics else 0.0,
    }


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human figure: ``"74 GiB"``, ``"512 MiB"``."""
    for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


__all__ = [name for name in dir() if name.isupper()] + ["check_range", "format_bytes"]
