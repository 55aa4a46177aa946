"""Issue 17's speed target: select and order 200 multirotor views from 2,000 candidates
over a 1 km² ROI at 5 m cells, <= 10 s.

The case is ``fisherview tour``'s Fisher planner as ``jobs/tour_job.py`` runs it (a Mavic
3E with its gimbal, accuracy 0.1 m, obliques up to 30°, hover capture, take-off at the
ROI's south-west corner, clearance 30 m, ceiling 120 m, fence margin 100 m) on the
generated 1 km² valley of ``run.py``'s scaling rows (``terrain_of_area``). Timed: the
candidates, their visibility, the leg times and safety (:class:`TourLegs`), the greedy
selection by gain per second (``max_views`` 200, batteries as needed) and the OR-Tools
ordering. Not timed: the information map and the safety checker, which every planner
builds. A warm-up on a small terrain first compiles (or loads) every Numba kernel and
imports OR-Tools.

The selection recomputes, after each commit, only the gains of the candidates that share
a cell with the committed view (``select_views``). References, measured in the same run
at the final map and extrapolated to the run's number of steps: every step's gains of
all candidates recomputed from scratch (visibility included: ``InformationMap.gains_arrays``,
checked equal to the cached gains), reference = set-up + ordering + steps x from-scratch
step; and every step's gains of all candidates from the cached visibility (the selection
before it recomputed only the changed ones), set-up + ordering + steps x cached step.

Three more lines time one run each of ``--metric fisher-matched`` (the matched
information, :mod:`fisherview.matching`), of the same with 1 s interval photos committed
with each view (``--photo-interval 1``, :mod:`fisherview.planners.interval`) and of ``--selection insertion``
(:mod:`fisherview.planners.insertion`) on the same case, against every step's gains of all
candidates at the final map.

``python benchmarks/tour_bench.py [--quick]`` runs it alone.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

ACCURACY_M = 0.1
TARGET_S = 10.0


def _case(terrain):
    """(camera, vehicle, checker, home, imap, agl range) of the benchmark's tour."""
    from fisherview.information import InformationMap
    from fisherview.jobs.tour_job import takeoff_point
    from fisherview.multirotor import Multirotor
    from fisherview.presets import camera_from_preset, camera_gimbal
    from fisherview.requirement import height_for_accuracy
    from fisherview.safety import SafetyChecker, SafetyLimits
    camera, g = camera_from_preset("dji-mavic3e"), camera_gimbal("dji-mavic3e")
    vehicle = Multirotor(gimbal_pitch_min_deg=g["pitch_min_deg"], gimbal_pitch_max_deg=g["pitch_max_deg"])
    limits = SafetyLimits(clearance_m=30.0, max_agl_m=120.0, geofence_margin_m=100.0)
    checker = SafetyChecker(terrain, limits)
    home = takeoff_point(terrain, vehicle, checker)
    h = height_for_accuracy(ACCURACY_M, camera.height, camera.sigma_px, 0.8)
    hi = min(limits.max_agl_m - 20.0, h)
    agl = (max(limits.clearance_m + 5.0, 0.6 * hi), hi)
    imap = InformationMap(terrain, camera, "E", 2.0 * ACCURACY_M, 30.0, True)
    return camera, vehicle, checker, home, imap, agl


def plan_once(terrain, n_candidates, n_views, batteries=4, seed=0, metric="fisher", selection="nearest",
              photo_interval_s=None):
    """One timed planning: returns (stage times in s, the planning's objects)."""
    from fisherview.planners.insertion import insert_views
    from fisherview.planners.interval import IntervalPhotos
    from fisherview.planners.tour import TourLegs, gimbal_candidates, order_batteries, select_views
    from fisherview.utilities import make_utility
    camera, vehicle, checker, home, imap, agl = _case(terrain)
    utility = make_utility(metric, imap, seed)
    select_views_ = insert_views if selection == "insertion" else select_views
    calls = [0]
    gains = utility.gains

    def counted(obs):
        calls[0] += 1
        return gains(obs)
    utility.gains = counted
    t0 = time.perf_counter()
    P, R, heading, pitch, _ = gimbal_candidates(terrain, vehicle, n_candidates, seed, agl, 30.0)
    obs = imap.observations((P, R))
    legs = TourLegs(vehicle, checker, home, P, heading)
    t1 = time.perf_counter()
    if photo_interval_s is None:
        sel = select_views_(utility, obs, legs, batteries, ACCURACY_M, 1.0, n_views)
    else:       # the interval photos of each leg committed with its view
        sel = select_views(utility, obs, legs, batteries, ACCURACY_M, 1.0, n_views,
                           photos=IntervalPhotos(imap, legs, heading, pitch, photo_interval_s))
    t2 = time.perf_counter()
    routes, times, solver = order_batteries(legs, sel.batteries, batteries, "auto")
    t3 = time.perf_counter()
    stages = {"setup": t1 - t0, "select": t2 - t1, "order": t3 - t2, "total": t3 - t0}
    return stages, dict(imap=imap, obs=obs, P=P, R=R, routes=routes, times=times, solver=solver,
                        steps=calls[0], gains=gains, utility=utility)


def _variant_line(terrain, metric, selection, label, photo_interval_s=None):
    """One timed run of a variant of the case; reference: every step's gains of all
    candidates (the variant's utility, cached visibility) at the final map."""
    stages, last = plan_once(terrain, 2000, 200, metric=metric, selection=selection,
                             photo_interval_s=photo_interval_s)
    obs, g, u = last["obs"], last["gains"], last["utility"]
    ts = []
    for _ in range(3):
        if hasattr(u, "_version"):       # the matched utility keeps its last gains until a commit
            u._version += 1
        t0 = time.perf_counter()
        g(obs)
        ts.append(time.perf_counter() - t0)
    ref = stages["setup"] + stages["order"] + last["steps"] * statistics.median(ts)
    n = sum(map(len, last["routes"]))
    state = "ok" if stages["total"] <= TARGET_S else "OVER TARGET"
    print(f"{label + f' ({n} views)':58s} {stages['total']:10.2f} s  (one run; target <= {TARGET_S:g} s: {state}); "
          f"selection {stages['select']:.2f} s; all gains each step {ref:.1f} s -> x{ref / stages['total']:.1f}")
    return stages["total"], ref


def bench_tour(results: dict, repeats: int = 3, terrain_of_area=None, ref_steps: int = 3) -> dict:
    """Add ``tour_*`` keys to ``results``; one human line (and a breakdown) on stdout."""
    if terrain_of_area is None:
        sys.path.insert(0, str(Path(__file__).parent))
        from run import terrain_of_area
    plan_once(terrain_of_area(0.04, 5.0), 200, 20, 2)            # warm-up: Numba kernels, OR-Tools
    terrain = terrain_of_area(1.0, 5.0)
    runs = [plan_once(terrain, 2000, 200) for _ in range(repeats)]
    tot = [s["total"] for s, _ in runs]
    med = statistics.median(tot)
    stages, last = runs[tot.index(med)] if med in tot else runs[0]
    n = sum(map(len, last["routes"]))
    # reference: each step's gains from scratch, at the final map (warmed up, checked equal)
    imap, obs, P, R = last["imap"], last["obs"], last["P"], last["R"]
    fast = last["gains"](obs)
    slow = imap.gains_arrays(P, R)
    ok = np.isfinite(fast) & np.isfinite(slow)
    assert np.allclose(fast[ok], slow[ok], rtol=1e-9, atol=1e-15), "cached and from-scratch gains disagree"
    tf, ts = [], []
    for _ in range(ref_steps):
        t0 = time.perf_counter()
        last["gains"](obs)
        tf.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        imap.gains_arrays(P, R)
        ts.append(time.perf_counter() - t0)
    step_fast, step_slow = statistics.median(tf), statistics.median(ts)
    fixed = stages["setup"] + stages["order"]
    ref = fixed + last["steps"] * step_slow
    ref_all = fixed + last["steps"] * step_fast
    state = "ok" if med <= TARGET_S else "OVER TARGET"
    name = f"tour: select + order {n} of 2000 views, 1 km² at 5 m"
    print(f"{name:58s} {med:10.2f} s  (min {min(tot):.2f}, max {max(tot):.2f}; target <= {TARGET_S:g} s: {state})"
          f"; gains from scratch each step {ref:.1f} s -> x{ref / med:.1f}; all cached gains each step "
          f"{ref_all:.1f} s -> x{ref_all / med:.1f}")
    print(f"  median run: candidates + visibility + legs {stages['setup']:.2f} s, selection {stages['select']:.2f} s "
          f"({last['steps']} steps; all gains {step_fast * 1e3:.1f} ms cached / {step_slow * 1e3:.0f} ms from "
          f"scratch at the end), ordering ({last['solver']}) {stages['order']:.2f} s; "
          f"{len(last['routes'])} batteries, {', '.join(f'{t:.0f} s' for t in last['times'])}")
    results.update({"tour_200_of_2000_1km2_5m_s": med, "tour_200_of_2000_1km2_5m_s_min": min(tot),
                    "tour_200_of_2000_1km2_5m_s_max": max(tot), "tour_ratio_vs_gains_from_scratch": ref / med,
                    "tour_ratio_vs_all_cached_gains": ref_all / med,
                    "tour_select_s": stages["select"], "tour_order_s": stages["order"],
                    "tour_setup_s": stages["setup"], "tour_views": n, "tour_solver": last["solver"]})
    for metric, selection, key, pi in (("fisher-matched", "nearest", "tour_matched", None),
                                       ("fisher-matched", "nearest", "tour_matched_photos_1s", 1.0),
                                       ("fisher", "insertion", "tour_insertion", None)):
        label = f"tour: {metric}, {selection} selection" + (f", {pi:g} s interval photos" if pi else "")
        t, ref = _variant_line(terrain, metric, selection, label, pi)
        results.update({f"{key}_s": t, f"{key}_ratio_vs_all_gains": ref / t})
    return results


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one timed run")
    a = ap.parse_args()
    bench_tour({}, 1 if a.quick else 3)
