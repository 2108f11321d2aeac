"""Judge the default and the best grid table under adaptive_local on the 20 held-out maps.

Run from the folder holding ``maps/`` (``chaoswarm maps --count 26 --seed 0``) and the grid
study ``grid/``: ``python judge_local.py 3`` (paired trials per map). Writes
local_summary.json.
"""

import glob
import json
import sys
from pathlib import Path

import optuna

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.rules import default_rules
from chaoswarm.evaluation.executor import Execution
from chaoswarm.evaluation.tune import judge_rules, ruleset_from_params
from chaoswarm.mission.scenario import load_scenario

if __name__ == "__main__":
    k = int(sys.argv[1])
    study = optuna.load_study(study_name="tune-rules", storage="sqlite:///grid/study.db")
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    best = ruleset_from_params(max(done, key=lambda t: (t.value, -t.number)).params)
    maps = [load_scenario(f) for f in sorted(glob.glob("maps/map*.toml"))[6:26]]
    res = judge_rules(
        maps,
        {"best": best, "default": default_rules()},
        Path("local"),
        trials=k,
        mode=Mode("adaptive_local"),
        execution=Execution(jobs=2),
    )
    out = {n: {"judgement": j.to_json(), "firings": f} for n, (j, f) in res.items()}
    Path("local_summary.json").write_text(json.dumps(out, indent=1))
    for n, (j, _) in res.items():
        print(n, round(j.delta_pp, 3), j.lo_pp, j.hi_pp, j.p, j.a12, j.wins, j.losses)
