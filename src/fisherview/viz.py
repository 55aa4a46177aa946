"""Pictures (matplotlib, headless). Imported lazily by the CLI; not part of the math core."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def hillshade(elevation: np.ndarray, resolution: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0):
    """Hillshade in [0, 1] of a south-up grid."""
    h = np.where(np.isfinite(elevation), elevation, np.nanmean(elevation))
    gy, gx = np.gradient(h, resolution)
    slope = np.arctan(np.hypot(gx, gy))
    aspect = np.arctan2(-gx, -gy)
    az = np.radians(90.0 - azimuth_deg)
    alt = np.radians(altitude_deg)
    shade = np.sin(alt) * np.cos(slope) + np.cos(alt) * np.sin(slope) * np.cos(az - aspect)
    return np.clip(shade, 0, 1)


def save_figure(fig, path) -> Path:
    """Save atomically (temporary file, then rename)."""
    from .io.runs import atomic_path
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight")
    finally:
        _plt().close(fig)
    return path


def plot_bound_map(terrain, bounds: np.ndarray, path, positions: np.ndarray | None = None,
                   path_xy: np.ndarray | None = None, title: str = "Cramér-Rao bound", sigma_max: float = 1.0):
    """Top view: hillshade, ROI bound map (m), optional flight path and image positions."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    xmin, ymin, xmax, ymax = terrain.bounds
    ext = (xmin, xmax, ymin, ymax)
    ax.imshow(hillshade(terrain.elevation, terrain.resolution), origin="lower", extent=ext, cmap="gray",
              vmin=0, vmax=1)
    im = ax.imshow(np.ma.masked_invalid(bounds), origin="lower", extent=ext, cmap="turbo", vmin=0,
                   vmax=sigma_max, alpha=0.85)
    fig.colorbar(im, ax=ax, label="bound σ (m), clamped at σ_max", shrink=0.8)
    if path_xy is not None and len(path_xy):
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color="white", lw=1.2, label="flight path")
    if positions is not None and len(positions):
        ax.plot(positions[:, 0], positions[:, 1], "o", ms=3.5, mfc="black", mec="white", mew=0.6, label="images")
    rx0, ry0, rx1, ry1 = terrain.roi_bounds
    pad = 0.35 * max(rx1 - rx0, ry1 - ry0)
    if path_xy is not None and len(path_xy):
        lo = np.minimum(path_xy.min(axis=0), [rx0, ry0]) - 30
        hi = np.maximum(path_xy.max(axis=0), [rx1, ry1]) + 30
        ax.set_xlim(max(lo[0], xmin), min(hi[0], xmax))
        ax.set_ylim(max(lo[1], ymin), min(hi[1], ymax))
    else:
        ax.set_xlim(max(rx0 - pad, xmin), min(rx1 + pad, xmax))
        ax.set_ylim(max(ry0 - pad, ymin), min(ry1 + pad, ymax))
    ax.set_xlabel(f"easting (m, {terrain.crs or 'local'})")
    ax.set_ylabel("northing (m)")
    ax.set_title(title)
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(axis="x", labelrotation=30)
    if (positions is not None and len(positions)) or (path_xy is not None and len(path_xy)):
        ax.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path)


def plot_nbv_progress(rows, path, title=""):
    """Curves of a next-best-view run: uncertainty, coverage, precision/completeness."""
    plt = _plt()
    n = [r["n_views"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    axes[0].plot(n, [r["uncertainty"] for r in rows], "-")
    axes[0].set_ylabel("map uncertainty (m, eq. 19)")
    axes[1].plot(n, [r["observed"] for r in rows], "-", label="seen by 2+ views")
    axes[1].set_ylabel("fraction of ROI")
    ev = [(r["n_views"], r.get("precision"), r.get("completeness")) for r in rows if r.get("precision") not in (None, "")]
    if ev:
        e = np.array(ev, dtype=float)
        axes[2].plot(e[:, 0], e[:, 1], "o-", label="precision")
        axes[2].plot(e[:, 0], e[:, 2], "s-", label="completeness")
        axes[2].legend()
    axes[2].set_ylim(0, 1.02)
    axes[2].set_ylabel("fast evaluator, e_max = 1 m")
    for a in axes:
        a.set_xlabel("number of views")
        a.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_survey_progress(rows, path, title=""):
    plt = _plt()
    mapped = [r for r in rows if r.get("uncertainty") not in (None, "")]   # refined rows: the judge only
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    axes[0].plot([r["time"] for r in mapped], [r["uncertainty"] for r in mapped], "-o", ms=3)
    axes[0].set_ylabel("map uncertainty (m)")
    ev = [(r["time"], r.get("precision"), r.get("completeness")) for r in rows if r.get("precision") not in (None, "")]
    if ev:
        e = np.array(ev, dtype=float)
        axes[1].plot(e[:, 0], e[:, 1], "o-", ms=3, label="precision")
        axes[1].plot(e[:, 0], e[:, 2], "s-", ms=3, label="completeness")
        axes[1].legend()
    axes[1].set_ylim(0, 1.02)
    for a in axes:
        a.set_xlabel("flight time (s)")
        a.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_error_map(truth, err, path, e_max=1.0, judge="fast evaluator"):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 6))
    xmin, ymin, xmax, ymax = truth.bounds
    ext = (xmin, xmax, ymin, ymax)
    ax.imshow(hillshade(truth.elevation, truth.resolution), origin="lower", extent=ext, cmap="gray")
    im = ax.imshow(np.ma.masked_invalid(err), origin="lower", extent=ext, cmap="turbo", vmin=0, vmax=e_max)
    fig.colorbar(im, ax=ax, label="|z_rec - z_true| (m)", shrink=0.8)
    rx0, ry0, rx1, ry1 = truth.roi_bounds
    ax.set_xlim(rx0 - 20, rx1 + 20)
    ax.set_ylim(ry0 - 20, ry1 + 20)
    ax.set_title(f"reconstruction error ({judge})")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(axis="x", labelrotation=30)
    return save_figure(fig, path)


def plot_calibration(calib, path, rho, frac, evaluator):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4.2))
    if calib:
        b = [c["bound_mean"] for c in calib]
        r = [c["rms_error"] for c in calib]
        ax.plot(b, r, "o-", label=f"{evaluator} evaluator")
        lim = max(max(b), max(r)) * 1.1
        ax.plot([0, lim], [0, lim], "k--", lw=0.8, label="error = bound")
        ax.set_xlim(0, lim)
        ax.set_ylim(0, lim)
    ax.set_xlabel("predicted Cramér-Rao bound (m)")
    ax.set_ylabel("observed RMS vertical error (m)")
    ax.set_title(f"Spearman ρ = {rho:.2f}; bound<0.5 m reconstructed: {frac:.1%}", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_experiment_nbv(rows, path, kind="nbv"):
    """Paper Fig. 5 / 7 layout: completeness and precision vs number of images."""
    plt = _plt()
    terrains = sorted({r["terrain"] for r in rows})
    fig, axes = plt.subplots(len(terrains), 2, figsize=(10, 3.3 * len(terrains)), squeeze=False)
    keys = sorted({(r["metric"], r["width"]) for r in rows})
    for ti, terrain in enumerate(terrains):
        for ki, key in enumerate(("completeness", "precision")):
            ax = axes[ti, ki]
            for metric, width in keys:
                rs = [r for r in rows if r["terrain"] == terrain and r["metric"] == metric and r["width"] == width
                      and r[key] not in ("", None)]
                if not rs:
                    continue
                ns = sorted({int(r["n_views"]) for r in rs})
                m = [np.mean([float(r[key]) for r in rs if int(r["n_views"]) == n]) for n in ns]
                s = [np.std([float(r[key]) for r in rs if int(r["n_views"]) == n]) for n in ns]
                label = metric if kind == "nbv" else f"{metric} {width}px"
                ax.errorbar(ns, m, yerr=s, marker="o", ms=3, capsize=2, label=label)
            _style_fraction_axis(ax, "number of images", key, terrain, ti == 0 and ki == 0, 7)
    fig.tight_layout()
    return save_figure(fig, path)


def _style_fraction_axis(ax, xlabel, key, terrain, legend, fontsize):
    """A panel of the experiment figures: a fraction (0-1) against ``xlabel``."""
    ax.set_ylim(0, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{key} (e_max 1 m)")
    ax.set_title(terrain)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(fontsize=fontsize)


def plot_experiment_survey(curves, path):
    """Paper Fig. 8 layout: completeness and precision over flight time."""
    plt = _plt()
    terrains = sorted({r["terrain"] for r in curves})
    fig, axes = plt.subplots(len(terrains), 2, figsize=(10, 3.3 * max(1, len(terrains))), squeeze=False)
    for ti, terrain in enumerate(terrains):
        for ki, key in enumerate(("completeness", "precision")):
            ax = axes[ti, ki]
            for planner in sorted({r["planner"] for r in curves}):
                for seed in sorted({r["seed"] for r in curves}):
                    rs = [r for r in curves if r["terrain"] == terrain and r["planner"] == planner
                          and r["seed"] == seed and r[key] not in ("", None)]
                    if rs:
                        ax.plot([float(r["time"]) for r in rs], [float(r[key]) for r in rs], "-",
                                color="C0" if planner == "active" else "C1", alpha=0.6,
                                label=planner if seed == 0 else None)
            _style_fraction_axis(ax, "flight time (s)", key, terrain, ti == 0 and ki == 0, 8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_fair_curves(curves, path):
    """``experiment survey-fair``: completeness at the requirement over flight time, one
    panel per terrain (rows) and requirement (columns); per planner the median over
    seeds (line, each seed's curve held at its last value) and the range (band)."""
    plt = _plt()
    terrains = sorted({r["terrain"] for r in curves})
    accs = sorted({float(r["accuracy_m"]) for r in curves})
    fig, axes = plt.subplots(max(1, len(terrains)), max(1, len(accs)), figsize=(4.2 * max(1, len(accs)),
                             3.2 * max(1, len(terrains))), squeeze=False)
    colors = {"active": "C0", "tuned": "C1", "paper": "C2"}
    for ti, terrain in enumerate(terrains):
        for ai, acc in enumerate(accs):
            ax = axes[ti, ai]
            sel = [r for r in curves if r["terrain"] == terrain and float(r["accuracy_m"]) == acc]
            t_end = max((float(r["time"]) for r in sel), default=1.0)
            grid = np.linspace(0, t_end, 200)
            for planner in ("active", "tuned", "paper"):
                per_seed = []
                for seed in sorted({r["seed"] for r in sel if r["planner"] == planner}):
                    rs = sorted(((float(r["time"]), float(r["completeness"])) for r in sel
                                 if r["planner"] == planner and r["seed"] == seed))
                    if rs:
                        t, c = np.array(rs).T
                        per_seed.append(np.interp(grid, np.r_[0.0, t], np.r_[0.0, c]))
                if per_seed:
                    Y = np.array(per_seed)
                    ax.plot(grid, np.median(Y, axis=0), color=colors[planner], label=planner)
                    ax.fill_between(grid, Y.min(axis=0), Y.max(axis=0), color=colors[planner], alpha=0.2, lw=0)
            ax.axhline(0.95, color="k", lw=0.6, ls=":")
            ax.set_ylim(0, 1.02)
            ax.set_xlabel("flight time (s)")
            ax.set_ylabel(f"completeness (e_max {acc:g} m)")
            ax.set_title(f"{terrain}, {acc:g} m")
            ax.grid(alpha=0.3)
            if ti == 0 and ai == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
