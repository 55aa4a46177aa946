"""``fisherview report DIR``: one self-contained, interactive HTML page (plotly, offline).

DIR is a run folder (a survey, a next-best-view run or a multirotor tour) or an
experiment folder. The page holds: the terrain in 3D with the flown path and camera
frusta, the predicted bound map and the evaluator's error map side by side, the progress
curves of every method, and the summary table. A tour (``fisherview tour``) is shown per
battery in 3D instead (:func:`tour_figure`). plotly.js is embedded, so the page needs no
network.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from .errors import InputError
from .io.runs import atomic_write_text, read_config, read_csv, run_information_map


def _run_dirs(root: Path) -> list[Path]:
    if (root / "config.yaml").is_file() and (root / "views.csv").is_file():
        return [root]
    runs = sorted({p.parent for p in root.rglob("views.csv") if (p.parent / "config.yaml").is_file()})
    return runs


def _label(d: Path, cfg: dict) -> str:
    if cfg.get("command") == "tour":
        return f"{Path(str(cfg['scenario']['terrain'])).stem} · tour {cfg['planner']} · seed {cfg['scenario']['seed']}"
    if cfg.get("command") == "survey":
        return f"{Path(str(cfg['terrain'])).stem} · {cfg['planner']} · seed {cfg['seed']}"
    return f"{Path(str(cfg['terrain'])).stem} · {cfg.get('metric')} · {cfg['camera']['width']} px · seed {cfg['seed']}"


def _frustum_lines(P, R, camera, depth=25.0):
    """Line segments (x, y, z lists with None breaks) of small camera frusta."""
    xs, ys, zs = [], [], []
    th, tv = camera.tan_half_h, camera.tan_half_v
    corners = np.array([[-th, -tv, 1], [th, -tv, 1], [th, tv, 1], [-th, tv, 1]]) * depth
    for p, Rw in zip(P, R):
        c = corners @ Rw.T + p
        for a in range(4):
            for q in (p, c[a]):
                xs.append(q[0]); ys.append(q[1]); zs.append(q[2])
            xs.append(None); ys.append(None); zs.append(None)
        for a in range(5):
            q = c[a % 4]
            xs.append(q[0]); ys.append(q[1]); zs.append(q[2])
        xs.append(None); ys.append(None); zs.append(None)
    return xs, ys, zs


#: one colour per battery (cycled)
BATTERY_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                   "#bcbd22", "#7f7f7f"]


def tour_figure(d: Path):
    """A tour run in 3D: the terrain surface, and one trace per battery in its own colour:
    the flight from the take-off point (transits included, as the missions fly it), a
    marker at each view and a line from it along the gimbal's direction (half-way to the
    ground); the geofence on the ground and the take-off point."""
    import plotly.graph_objects as go

    from .io.tour_export import tour_missions
    from .multirotor import world_from_camera_gimbal
    from .scenario import terrain_from_spec
    cfg = read_config(d)
    sc = cfg["scenario"]
    t = terrain_from_spec(sc["terrain"], sc["resolution"], sc.get("roi"), sc.get("terrain_seed", 0),
                          sc.get("origin"), geofence_margin_m=cfg.get("safety", {}).get("geofence_margin_m", 100.0))
    views = read_csv(d / "views.csv")
    missions = tour_missions(d)
    x0, y0 = t.bounds[0], t.bounds[1]
    step = max(1, int(round(max(t.shape) / 160)))
    fig = go.Figure(go.Surface(x=t.centers_x[::step] - x0, y=t.centers_y[::step] - y0, z=t.elevation[::step, ::step],
                               colorscale="Greys", showscale=False, opacity=0.85, name="terrain", hoverinfo="skip"))
    home = missions[0].takeoff_xyz
    for b, m in enumerate(missions, start=1):
        rows = [r for r in views if int(r["battery"]) == b]
        agl = iter(float(r["agl"]) for r in rows)
        xs, ys, zs, size, text = [home[0]], [home[1]], [home[2]], [0], ["take-off"]
        for k, (p, h, g, shot) in enumerate(zip(m.positions, m.heading_deg, m.gimbal_pitch_deg, m.capture)):
            xs.append(p[0]); ys.append(p[1]); zs.append(p[2])
            size.append(5 if shot else 0)
            text.append(f"battery {b}: heading {h:.0f}°, gimbal {g:.0f}°" if shot else f"battery {b}: transit")
        xs.append(home[0]); ys.append(home[1]); zs.append(home[2]); size.append(0); text.append("landing")
        for p, h, g, shot in zip(m.positions, m.heading_deg, m.gimbal_pitch_deg, m.capture):
            if not shot:
                continue
            axis = world_from_camera_gimbal(float(h), float(g))[:, 2]
            q = p + axis * 0.5 * next(agl) / max(-axis[2], 0.5)
            for v in (None, p, q):       # a break, then the gimbal's direction from the view
                xs.append(None if v is None else v[0]); ys.append(None if v is None else v[1])
                zs.append(None if v is None else v[2]); size.append(0); text.append("gimbal direction")
        c = BATTERY_COLOURS[(b - 1) % len(BATTERY_COLOURS)]
        fig.add_trace(go.Scatter3d(x=[v - x0 if v is not None else None for v in xs],
                                   y=[v - y0 if v is not None else None for v in ys], z=zs, mode="lines+markers",
                                   name=f"battery {b}", text=text, hoverinfo="text", line=dict(color=c, width=4),
                                   marker=dict(color=c, size=size), connectgaps=False))
    if (d / "geofence.csv").is_file():
        f = np.array([[float(r["x"]), float(r["y"])] for r in read_csv(d / "geofence.csv")])
        if len(f):
            f = np.vstack([f, f[:1]])
            fig.add_trace(go.Scatter3d(x=f[:, 0] - x0, y=f[:, 1] - y0, z=t.height_at(f[:, 0], f[:, 1]), mode="lines",
                                       name="geofence", line=dict(color="black", width=2, dash="dash")))
    fig.add_trace(go.Scatter3d(x=[home[0] - x0], y=[home[1] - y0], z=[home[2]], mode="markers", name="take-off",
                               marker=dict(color="black", size=7, symbol="diamond")))
    s = json.loads((d / "summary.json").read_text())
    fig.update_layout(title=f"{_label(d, cfg)}: {s['views']} views, {len(missions)} batteries (a colour each; "
                            "lines: the gimbal's direction)", height=650,
                      scene=dict(aspectmode="data", xaxis_title="east (m)", yaxis_title="north (m)",
                                 zaxis_title="elevation (m)"), margin=dict(l=0, r=0, t=40, b=0))
    return fig


def build_report(root: Path) -> Path:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from .jobs.evaluate_job import load_views
    from .scenario import camera_from_config, terrain_from_spec, truth_terrain
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root} is not a folder")
    runs = _run_dirs(root)
    if not runs:
        raise InputError(f"{root} holds no fisherview run (no config.yaml with views.csv)")
    figs = []
    # --- 3D view and maps of the first run of each method (planner or metric)
    shown = {}
    for d in runs:
        cfg = read_config(d)
        if cfg.get("command") == "tour":
            if len(figs) < 4:
                figs.append(tour_figure(d))
            continue
        key = (str(cfg["terrain"]), cfg.get("planner") or cfg.get("metric"))
        shown.setdefault(key, d)
    for (terrain_spec, method), d in list(shown.items())[:4]:
        cfg = read_config(d)
        t = terrain_from_spec(cfg["terrain"], cfg["resolution"], cfg.get("roi"), cfg.get("terrain_seed", 0),
                          cfg.get("origin"))
        cam = camera_from_config(cfg["camera"])
        P, R = load_views(d)
        step = max(1, int(round(max(t.shape) / 160)))
        Z = t.elevation[::step, ::step]
        X, Y = t.centers_x[::step], t.centers_y[::step]
        x0, y0 = t.bounds[0], t.bounds[1]
        imap = run_information_map(d, cfg, t, cam)
        imap.add((P, R))
        bound = imap.bounds()
        f3 = go.Figure()
        # the ROI coloured by the bound, the rest of the map in grey
        sc = np.where(np.isnan(bound[::step, ::step]), -0.25, bound[::step, ::step])
        scale = [[0.0, "#b0b0b0"], [0.1999, "#b0b0b0"]] + [[0.2 + 0.8 * k / 10, c] for k, c in enumerate(
            ["#30123b", "#4145ab", "#4675ed", "#39a2fc", "#1bcfd4", "#24eca6", "#61fc6c", "#a4fc3b", "#d1e834",
             "#f3c63a", "#fe9b2d"])]
        f3.add_trace(go.Surface(x=X - x0, y=Y - y0, z=Z, surfacecolor=sc, colorscale=scale, cmin=-0.25, cmax=1.0,
                                colorbar=dict(title="bound (m)", tickvals=[0, 0.25, 0.5, 0.75, 1.0]),
                                name="terrain", showscale=True, opacity=0.97))
        if (d / "trajectory.csv").is_file():
            tr = np.array([[float(r[c]) for c in ("x", "y", "z")] for r in read_csv(d / "trajectory.csv")])
            f3.add_trace(go.Scatter3d(x=tr[:, 0] - x0, y=tr[:, 1] - y0, z=tr[:, 2], mode="lines", name="flight path",
                                      line=dict(color="white", width=4)))
        fx, fy, fz = _frustum_lines(P, R, cam)
        f3.add_trace(go.Scatter3d(x=[v - x0 if v is not None else None for v in fx],
                                  y=[v - y0 if v is not None else None for v in fy], z=fz, mode="lines",
                                  name="camera frusta", line=dict(color="black", width=2)))
        f3.update_layout(title=f"{_label(d, cfg)}: terrain, path and cameras (coloured by the bound)", height=600,
                         scene=dict(aspectmode="data", xaxis_title="east (m)", yaxis_title="north (m)",
                                    zaxis_title="elevation (m)"), margin=dict(l=0, r=0, t=40, b=0))
        figs.append(f3)
        err = None
        for ev in ("colmap", "fast"):
            if (d / f"error_{ev}.npy").is_file():
                err, err_name = np.load(d / f"error_{ev}.npy"), ev
                break
        cols = 2 if err is not None else 1
        fm = make_subplots(rows=1, cols=cols, subplot_titles=["predicted Cramér-Rao bound (m)"] +
                           ([f"{err_name} evaluator: |z_rec - z_true| (m)"] if err is not None else []))
        fm.add_trace(go.Heatmap(z=bound, x=t.centers_x - x0, y=t.centers_y - y0, colorscale="Turbo", zmin=0, zmax=1,
                                colorbar=dict(x=0.45 if cols == 2 else 1.0)), 1, 1)
        if err is not None:
            tt = truth_terrain(cfg)
            s2 = max(1, int(round(max(tt.shape) / 400)))
            fm.add_trace(go.Heatmap(z=err[::s2, ::s2], x=tt.centers_x[::s2] - x0, y=tt.centers_y[::s2] - y0,
                                    colorscale="Turbo", zmin=0, zmax=1), 1, 2)
        rx0, ry0, rx1, ry1 = t.roi_bounds
        for c in range(1, cols + 1):
            fm.update_xaxes(range=[rx0 - x0 - 20, rx1 - x0 + 20], title="east (m)", row=1, col=c)
            fm.update_yaxes(range=[ry0 - y0 - 20, ry1 - y0 + 20], title="north (m)", scaleanchor=f"x{c}" if c > 1
                            else "x", row=1, col=c)
        fm.update_layout(height=480, title=_label(d, cfg))
        figs.append(fm)
    # --- progress curves of every run
    fc = make_subplots(rows=1, cols=2, subplot_titles=["completeness (e_max 1 m)", "precision (e_max 1 m)"])
    table_rows = []
    for d in runs:
        cfg = read_config(d)
        if cfg.get("command") == "tour":       # predicted completion and the fast judge, if asked
            s = json.loads((d / "summary.json").read_text())
            table_rows.append([_label(d, cfg), s["views"], f"{s['uncertainty_m']:.3f}", s.get("fast_precision"),
                               s.get("fast_completeness"), s.get("time_to_complete_s"), None])
            continue
        if not (d / "progress.csv").is_file():
            continue
        rows = read_csv(d / "progress.csv")
        xkey = "time" if cfg.get("command") == "survey" else "n_views"
        ev = [r for r in rows if r.get("completeness") not in ("", None)]
        if ev:
            for c, key in ((1, "completeness"), (2, "precision")):
                fc.add_trace(go.Scatter(x=[float(r[xkey]) for r in ev], y=[float(r[key]) for r in ev],
                                        mode="lines+markers", name=_label(d, cfg), legendgroup=str(d),
                                        showlegend=c == 1), 1, c)
        last = rows[-1]
        s = {}
        if (d / "summary.json").is_file():
            s = json.loads((d / "summary.json").read_text())
        table_rows.append([_label(d, cfg), last.get("n_images", last.get("n_views")),
                           f"{float(last['uncertainty']):.3f}",
                           last.get("precision") and f"{float(last['precision']):.3f}",
                           last.get("completeness") and f"{float(last['completeness']):.3f}",
                           s.get("time_to_95_s"), s.get("clearance_violations")])
    fc.update_xaxes(title="flight time (s) / number of images")
    fc.update_yaxes(range=[0, 1.02])
    fc.update_layout(height=420, title="progress of every run")
    if fc.data or not any(read_config(d).get("command") == "tour" for d in runs):
        figs.append(fc)           # a folder of tours alone has no evaluated progress to show
    head = ["run", "images", "uncertainty (m)", "precision", "completeness", "time to 95 % (s)", "violations"]
    table = "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(
        "<tr>" + "".join(f"<td>{html.escape('' if v is None else str(v))}</td>" for v in r) + "</tr>"
        for r in table_rows) + "</table>"
    parts = []
    for k, f in enumerate(figs):
        parts.append(f.to_html(full_html=False, include_plotlyjs=(k == 0), config={"displaylogo": False}))
    md = ""
    if (root / "survey_fair.png").is_file():   # experiment survey-fair: completeness over time per terrain
        import base64
        png = base64.b64encode((root / "survey_fair.png").read_bytes()).decode("ascii")
        md += ('<h3>survey-fair: completeness at the requirement over flight time</h3>'
               f'<img alt="survey-fair curves" style="max-width:100%" src="data:image/png;base64,{png}">')
    for name in ("survey_fair_summary.md", "survey_summary.md", "nbv_summary.md", "resolution_summary.md",
                 "timing_summary.md"):
        if (root / name).is_file():
            md += f"<h3>{name}</h3><pre>{html.escape((root / name).read_text())}</pre>"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>fisherview report: {html.escape(root.name)}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:1400px}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;font-size:13px}} pre{{background:#f6f6f6;padding:8px}}</style>
</head><body><h1>fisherview report: {html.escape(root.name)}</h1>
<p>{len(runs)} run(s). Bound: predicted Cramér-Rao bound of each cell from the run's images;
error: the evaluator's reconstruction error; completeness and precision as in the paper (eq. 20-21).</p>
<h2>Summary</h2>{table}{md}
<h2>Figures</h2>{''.join(parts)}
</body></html>
"""
    return atomic_write_text(root / "report.html", page)
