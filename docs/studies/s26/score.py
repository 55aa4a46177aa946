import json, sys
from pathlib import Path
budgets = {"valley": 1110.0, "slope": 1480.0, "hinwil": 850.0}
root = Path(sys.argv[1])
res = {}
for t in ("valley", "slope", "hinwil"):
    for v in ("rate", "agl108"):
        ts = []
        for s in (100, 101):
            m = root / t / "a0.25" / v / f"s{s}" / "summary.json"
            if not m.is_file():
                ts.append(None); continue
            d = json.loads(m.read_text())
            ts.append((d.get("time_to_95_s"), d.get("time_to_90_s"), d.get("final_completeness"), d.get("precision_at_95")))
        res[(t, v)] = ts
        print(t, v, ts)
means = {}
for v in ("rate", "agl108"):
    ms = []
    for t in budgets:
        ts = res[(t, v)]
        if None in ts: continue
        vals = [budgets[t] if x[0] is None else x[0] for x in ts]
        ms.append(sum(vals) / len(vals)); print(v, t, "mean t95", round(ms[-1], 1))
    means[v] = ms
print({v: round(sum(m) / len(m), 1) if m else None for v, m in means.items()})
