"""Session 26: the active planner's vertical mode at a requirement, on CALIBRATION seeds.
Usage: calib.py OUT ACC NAME JSON TERRAIN... (runs seeds 100, 101 of the protocol's cells)."""
import json, os, sys
from pathlib import Path
from fisherview.config import ExperimentConfig, merge
from fisherview.jobs import fair_job as fj
from fisherview.jobs.experiment_job import presets
from fisherview.jobs.sweep import run_tasks


def main():
    out, acc, name, over = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3], json.loads(sys.argv[4])
    p = presets()["paper"]["survey-fair"]
    tasks = []
    for tname, spec, roi in fj.fair_terrains(sys.argv[5:])[0]:
        base, terrain = fj.cell_scenario(p, spec, roi)
        h = fj.requirement_height(base, acc)
        budget = fj.budget_s(p, base, terrain, h)
        print(tname, "height", h, "budget", budget, flush=True)
        for s in [int(x) for x in os.environ.get("SEEDS", ",".join(map(str, p["tune_seeds"]))).split(",")]:
            tc = merge(fj.task_config(p, spec, roi, s, acc, budget, "active"), over)
            tasks.append({"kind": "survey", "cfg": tc, "dir": str(out / tname / f"a{acc:g}" / name / f"s{s}")})
    run_tasks(tasks, ExperimentConfig(workers=2), f"calib {name}", False)
    print("done", name, flush=True)


if __name__ == '__main__':
    main()
