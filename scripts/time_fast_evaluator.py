"""Time the fast evaluator: 100 views over the built-in valley, truth at 1 m.

    .venv/bin/python scripts/time_fast_evaluator.py

Prints the first call (Numba compilation from the cache included), one 100-view
evaluation, and a progress log of 10 evaluations (10, 20, ..., 100 views)."""

import time

import numpy as np

import fisherview as fv
from fisherview.evaluation import FastEvaluator
from fisherview.scenario import truth_terrain


def views(t, n=100, agl=100.0, seed=0):
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = t.roi_bounds
    out = []
    for _ in range(n):
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        pitch = rng.uniform(0, 35)
        out.append(fv.Viewpoint.from_rpy((x, y, float(t.height_at(x, y)) + agl), 0.0, pitch, rng.uniform(0, 360)))
    return np.stack([v.position for v in out]), np.stack([v.world_from_camera for v in out])


def main():
    truth = truth_terrain({"terrain": "valley", "resolution": 5.0, "evaluation": {"resolution": 1.0}})
    ev = FastEvaluator(truth, fv.PAPER_CAMERA)
    P, R = views(truth)
    t0 = time.perf_counter()
    ev.evaluate(P[:10], R[:10])
    t1 = time.perf_counter()
    ev2 = FastEvaluator(truth, fv.PAPER_CAMERA)
    t2 = time.perf_counter()
    mets, _, _ = ev2.evaluate(P, R)
    t3 = time.perf_counter()
    for n in range(10, 101, 10):
        ev2.evaluate(P, R, n_views=n)
    t4 = time.perf_counter()
    print(f"landmarks {len(ev.landmarks)}; first call {t1 - t0:.2f} s")
    print(f"100 views, one evaluation: {t3 - t2:.2f} s (completeness {mets[0].completeness:.3f}, "
          f"precision {mets[0].precision:.3f})")
    print(f"progress log, 10 evaluations up to 100 views: {t4 - t3:.2f} s")


if __name__ == "__main__":
    main()
