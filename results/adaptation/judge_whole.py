"""Whole-mission judgement on the grid: the default and the learned table against fixed.

``python results/adaptation/judge_whole.py WORK [trials] [jobs] [mode]`` (from the
repository root; WORK is a scratch folder; mode adaptive, or adaptive_local). Makes ``WORK/maps`` (``chaoswarm maps --count 26 --seed 0
--base results/adaptation/whole_base.toml``: the coverage study's 26 territories as whole
search missions) if missing, flies held-out maps 6–25 × ``trials`` paired trials per
table (rows cached in ``WORK/whole/runs``: a rerun flies only what is missing), and
judges every objective on the same missions: time to 90 % (censored at duration_s), POD
at the end and at 0.1, 0.25, 0.5 × duration_s, true coverage at the end. Writes
``results/adaptation/whole_summary.json`` (``whole_local_summary.json`` for adaptive_local:
judgements, firings, censored trials per table).
"""

import glob
import json
import sys
import time
from pathlib import Path

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.rules import default_rules, load_rules
from chaoswarm.app.cli import main as cli
from chaoswarm.evaluation.executor import Execution, ResultStore, fingerprint_of
from chaoswarm.evaluation.objectives import POD_AT_FRACS, objective, pod_at
from chaoswarm.evaluation.tune import judge_rules
from chaoswarm.mission.scenario import load_scenario

HERE = Path(__file__).parent


def censored(runs: Path, tables: dict, mode: Mode) -> dict[str, list[int]]:
    """Per table (and fixed): [trials that never reached 90 %, trials]."""
    store = ResultStore(runs, fingerprint_of({"kind": "tune-rules-runs", "plant": "grid"}))
    prefix = {
        "fixed": "fixed/",
        **{n: f"rules={rs.fingerprint()[:16]}/mode={mode.value}/" for n, rs in tables.items()},
    }
    out = {}
    for name, p in prefix.items():
        rows = [r for r in store.rows() if r["key"].startswith(p)]
        out[name] = [sum(r["time_to_90_s"] is None for r in rows), len(rows)]
    return out


if __name__ == "__main__":
    work = Path(sys.argv[1])
    k = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    jobs = int(sys.argv[3]) if len(sys.argv) > 3 else 2
    mode = Mode(sys.argv[4]) if len(sys.argv) > 4 else Mode.ADAPTIVE
    if not (work / "maps" / "maps.csv").exists():
        base = str(HERE / "whole_base.toml")
        assert (
            cli(
                [
                    "maps",
                    "--count",
                    "26",
                    "--seed",
                    "0",
                    "--base",
                    base,
                    "--out",
                    str(work / "maps"),
                ]
            )
            == 0
        )
    maps = [load_scenario(f) for f in sorted(glob.glob(str(work / "maps" / "map*.toml")))[6:26]]
    tables = {"best": load_rules(HERE / "grid_best_rules.toml"), "default": default_rules()}
    objectives = [
        objective("time_to_90"),
        objective("pod"),
        *map(pod_at, POD_AT_FRACS),
        objective("coverage"),
    ]
    out: dict = {"maps": [m.name for m in maps], "trials": k, "mode": mode.value, "objectives": {}}
    t0 = time.process_time()
    for obj in objectives:
        res = judge_rules(
            maps,
            tables,
            work / "whole",
            trials=k,
            mode=mode,
            objective=obj,
            execution=Execution(jobs=jobs, progress=obj.name == "time_to_90"),
        )
        out["objectives"][obj.name] = {
            "unit": obj.unit,
            "words": f"{obj.words}, {obj.diff_words}",
            **{n: {"judgement": j.to_json(), "firings": f} for n, (j, f) in res.items()},
        }
        for n, (j, _) in res.items():
            print(
                obj.name,
                obj.unit,
                n,
                round(j.delta_pp, 3),
                j.lo_pp,
                j.hi_pp,
                j.p,
                j.a12,
                j.wins,
                j.losses,
            )
    out["censored_t90"] = censored(work / "whole" / "runs", tables, mode)
    out["parent_cpu_s"] = time.process_time() - t0
    name = "whole_summary.json" if mode is Mode.ADAPTIVE else "whole_local_summary.json"
    (HERE / name).write_text(json.dumps(out, indent=1) + "\n")
    print("censored (never 90 %):", out["censored_t90"])
