"""A small strip territory as a scenario file, shared by the tuning tests.

One Matrice over a w × 80 m strip, w = 100 + 20 k m for map k (so maps differ and are cheap).
"""

from __future__ import annotations

from pathlib import Path

STRIP = """
name = "{name}"
seed = {seed}
[territory]
outer = [[0.0, 0.0], [{w}, 0.0], [{w}, 80.0], [0.0, 80.0]]
cell_size_m = 10.0
[mission]
{mission}
[[fleet]]
model = "matrice300"
count = 1
cruise_speed_mps = 12.0
scan_width_m = 20.0
battery_wh = 593.0
{extra}
"""


def strip_map(tmp_path: Path, prefix: str, k: int, mission: str, extra: str = "") -> str:
    """Write map ``k`` as ``tmp_path/{prefix}{k}.toml`` with the ``[mission]`` lines given;
    ``extra``: more tables after the fleet. Returns the path."""
    p = tmp_path / f"{prefix}{k}.toml"
    text = STRIP.format(name=f"{prefix}{k}", seed=k, w=100.0 + 20 * k, mission=mission, extra=extra)
    p.write_text(text, encoding="utf-8")
    return str(p)
