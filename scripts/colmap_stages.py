"""Where COLMAP loses features, per terrain-slope class (session 16): each keypoint of
COLMAP's database is placed on the truth through the true pose and the fast judge's
z-buffer; per class of the ground's slope it prints the keypoints per m² (summed over the
images), the share with a verified match (two_view_geometries) and the share that ends in
a 3D point of the largest model.

    .venv/bin/python scripts/colmap_stages.py RUN      # after `fisherview evaluate RUN --evaluator colmap --image-scale 0.5`
"""
import sys, sqlite3
import numpy as np, pycolmap
from pathlib import Path
from fisherview.jobs.evaluate_job import judged_config, load_views
from fisherview.jobs.common import make_fast_evaluator
from fisherview.scenario import camera_from_config
d = Path(sys.argv[1])
cfg = judged_config(d); P, R = load_views(d)
cam = camera_from_config(cfg["camera"]).scaled(0.5)
ev = make_fast_evaluator(cfg, cam)
depth = ev._render(P, R)
t = ev.truth
slope = np.degrees(np.arccos(np.clip(t.normals[..., 2], -1, 1)))
db = sqlite3.connect(str(d / "colmap/scale0.5/database.db"))
names = {iid: int(nm[3:8]) for iid, nm in db.execute("select image_id, name from images")}
kps = {}
for iid, rows, cols, data in db.execute("select image_id, rows, cols, data from keypoints"):
    kps[iid] = np.frombuffer(data, np.float32).reshape(rows, cols)[:, :2].astype(float)
matched = {i: np.zeros(len(k), bool) for i, k in kps.items()}
M = 2147483647
for pid, rows, cols, data in db.execute("select pair_id, rows, cols, data from two_view_geometries"):
    if not rows: continue
    a, b = pid // M, pid % M
    m = np.frombuffer(data, np.uint32).reshape(rows, cols)
    matched[a][m[:, 0]] = True; matched[b][m[:, 1]] = True
m = sorted((d / "colmap/scale0.5").glob("mapped_*"))[-1]
rec = pycolmap.Reconstruction(str(m / "models/0"))
tri = {i: np.zeros(len(k), bool) for i, k in kps.items()}
for img in rec.images.values():
    for j, p2 in enumerate(img.points2D):
        if p2.has_point3D():
            tri[img.image_id][j] = True
edges = [0, 20, 30, 40, 90]
tot = np.zeros((3, 4))
for iid, k in kps.items():
    v = names[iid]
    s = ev.config.depth_buffer_scale
    Hb, Wb = depth.shape[1:]
    ui = np.clip((k[:, 0] * s).astype(int), 0, Wb - 1); vi = np.clip((k[:, 1] * s).astype(int), 0, Hb - 1)
    z = depth[v, vi, ui]
    c = np.column_stack([(k[:, 0] - cam.width / 2) / cam.focal_px * z, (k[:, 1] - cam.height / 2) / cam.focal_px * z, z])
    X = P[v] + c @ R[v].T
    i = np.floor((X[:, 0] - t.x0) / t.resolution).astype(int); j = np.floor((X[:, 1] - t.y0) / t.resolution).astype(int)
    ok = np.isfinite(z) & (i >= 0) & (j >= 0) & (i < t.shape[1]) & (j < t.shape[0])
    ok[ok] &= t.roi_mask[j[ok], i[ok]]
    sl = np.full(len(k), np.nan); sl[ok] = slope[j[ok], i[ok]]
    cls = np.digitize(sl, edges) - 1
    for q in range(4):
        w = ok & (cls == q)
        tot[0, q] += w.sum(); tot[1, q] += (w & matched[iid]).sum(); tot[2, q] += (w & tri[iid]).sum()
area = np.array([(t.roi_mask & (slope >= a) & (slope < b)).sum() * t.resolution ** 2 for a, b in zip(edges[:-1], edges[1:])])
for q in range(4):
    print(f"slope {edges[q]}-{edges[q+1]}: keypoints per m2 per image-sum {tot[0,q]/area[q]:.2f}; matched {tot[1,q]/tot[0,q]:.2f}; in a 3D point {tot[2,q]/tot[0,q]:.2f}; 3D obs per m2 {tot[2,q]/area[q]:.3f}")
