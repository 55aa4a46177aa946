"""Paired rate vs agl108 on the same seeds: t95, t90, precision, completeness at equal times."""
import csv, json, sys
from pathlib import Path
import numpy as np
root, terrain, budget = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
seeds = [int(s) for s in sys.argv[4].split(",")]
times = [float(t) for t in sys.argv[5].split(",")] if len(sys.argv) > 5 else []
def load(v, s):
    d = root / terrain / "a0.25" / v / f"s{s}"
    if not (d / "summary.json").is_file():
        return None
    j = json.loads((d / "summary.json").read_text())
    rows = list(csv.DictReader(open(d / "progress.csv")))
    t = np.array([float(r["time"]) for r in rows]); c = np.array([float(r["completeness@0.25"]) for r in rows])
    return j, t, c
for s in seeds:
    a, b = load("rate", s), load("agl108", s)
    if a is None or b is None:
        print(s, "missing"); continue
    f = lambda j, k: j.get(k)
    line = f"seed {s}: t95 rate {f(a[0],'time_to_95_s')} agl {f(b[0],'time_to_95_s')}; t90 {f(a[0],'time_to_90_s')} / {f(b[0],'time_to_90_s')}; P95 {f(a[0],'precision_at_95')} / {f(b[0],'precision_at_95')}; final C {a[0]['final_completeness']:.3f} / {b[0]['final_completeness']:.3f}"
    for T in times:
        line += f"; C@{T:g} {np.interp(T, a[1], a[2]):.3f} / {np.interp(T, b[1], b[2]):.3f}"
    print(line)
