"""How much of a next-best-view utility's completeness is lost to the fast judge's
two-view rule (no points from a track of two views outside the initial pair, as COLMAP's
``ignore_two_view_tracks``)? Judges each run of an ``experiment nbv`` output twice, with
the rule and without it (the other parameters unchanged, so the second judge is not a
calibrated one: a diagnostic, not a result).

    PYTHONPATH=src .venv/bin/python scripts/nbv_two_view_rule.py OUT/nbv [--terrains valley,slope]
        [--metrics fisher-matched,geometric] [--counts 10,20,30]

Prints the mean completeness at e_max 1 m per terrain, utility, count and judge.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", help="the nbv folder of an experiment output (TERRAIN/METRIC/sSEED inside)")
    p.add_argument("--terrains", default="valley,slope")
    p.add_argument("--metrics", default="fisher-matched,geometric")
    p.add_argument("--counts", default="10,20,30")
    a = p.parse_args(argv)
    from fisherview.camera import Camera
    from fisherview.jobs.common import make_fast_evaluator
    from fisherview.jobs.evaluate_job import load_views
    counts = [int(c) for c in a.counts.split(",")]
    for t in a.terrains.split(","):
        for m in a.metrics.split(","):
            res = {}
            for run in sorted((Path(a.root) / t / m).glob("s*")):
                cfg = yaml.safe_load((run / "config.yaml").read_text())
                P, R = load_views(run)
                for rule in (True, False):
                    ev = make_fast_evaluator(cfg, Camera(**cfg["camera"]), ignore_two_view_tracks=rule)
                    for n in counts:
                        res.setdefault((rule, n), []).append(
                            ev.evaluate(P, R, n_views=n, e_max=(1.0,))[0][0].completeness)
            if res:
                print(t, f"{m:26s}", "  ".join(f"C@{n} rule {np.mean(res[(True, n)]):.3f} / without "
                                               f"{np.mean(res[(False, n)]):.3f}" for n in counts), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
