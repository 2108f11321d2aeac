"""Judge the default and the best grid table (adaptive) on the PHYSICS plant, 20 held-out maps.

Run from the folder holding ``maps/`` (``chaoswarm maps --count 26 --seed 0 --base scenarios/paper.toml``):
``python judge_physics.py 10 [jobs]``. Writes physics_summary.json.
"""

import glob
import json
import sys
from pathlib import Path

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.rules import default_rules, load_rules
from chaoswarm.evaluation.executor import Execution
from chaoswarm.evaluation.tune import judge_rules
from chaoswarm.mission.scenario import PlantKind, load_scenario

if __name__ == "__main__":
    k = int(sys.argv[1])
    jobs = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    best = load_rules(Path(__file__).with_name("grid_best_rules.toml"))  # the grid study's best
    maps = [load_scenario(f) for f in sorted(glob.glob("maps/map*.toml"))[6:26]]
    res = judge_rules(
        maps,
        {"default": default_rules(), "best": best},
        Path("physics"),
        trials=k,
        mode=Mode.ADAPTIVE,
        plant=PlantKind.PHYSICS,
        execution=Execution(jobs=jobs, progress=True),
    )
    out = {n: {"judgement": j.to_json(), "firings": f} for n, (j, f) in res.items()}
    Path("physics_summary.json").write_text(json.dumps(out, indent=1))
    for n, (j, _) in res.items():
        print(n, round(j.delta_pp, 3), j.lo_pp, j.hi_pp, j.p, j.a12, j.wins, j.losses)
