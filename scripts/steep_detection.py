"""Detection on steep ground (session 16): nadir views of planes of the built-in texture
tilted towards the slope terrain's facing (azimuth -89 deg, the sun at -135 deg), Mavic 3E
camera at half resolution, AGL metres above the plane (default 80): COLMAP's SIFT
keypoints per image (uncapped, median of 3 views) against the fast judge's expected
features per image (``FastEvaluator.view_features``, no cap), each as a share of level
ground's. Needs the renderer (EGL) and pycolmap; about a minute.

    .venv/bin/python scripts/steep_detection.py [AGL]
"""
import math, sys
import numpy as np
import fisherview as fv
from fisherview.evaluation.render import TerrainRenderer
from fisherview.evaluation.texture import _uncapped_sift, _keypoint_locations
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig
from fisherview.presets import camera_from_preset
cam = camera_from_preset("dji-mavic3e").scaled(0.5)
agl = float(sys.argv[1]) if len(sys.argv) > 1 else 80.0
sift = _uncapped_sift()
X, Y = np.meshgrid(np.arange(0, 401.0), np.arange(0, 401.0))
az = math.radians(-89.0)
base = None
for tilt in (0, 20, 30, 40, 50):
    t = math.radians(tilt)
    n = np.array([math.sin(t) * math.cos(az), math.sin(t) * math.sin(az), math.cos(t)])
    Z = -(n[0] * (X - 200) + n[1] * (Y - 200)) / n[2]
    ter = fv.Terrain(Z, 1.0, 0.0, 0.0)
    rend = TerrainRenderer(ter, cam, None, crop_m=None)
    counts = []
    try:
        for ox, oy in ((-20, -10), (0, 0), (20, 10)):
            z = float(ter.height_at(200 + ox, 200 + oy))
            v = fv.Viewpoint.nadir((200.0 + ox, 200.0 + oy, z + agl), 0.0)
            img = rend.render(v.position, v.world_from_camera)
            counts.append(len(_keypoint_locations(sift, img)))
    finally:
        rend.release()
    ev = FastEvaluator(ter, cam, FastEvaluatorConfig(max_features_per_image=1e12))
    P = np.array([fv.Viewpoint.nadir((200.0, 200.0, float(ter.height_at(200, 200)) + agl), 0.0).position])
    R = np.array([fv.Viewpoint.nadir((200.0, 200.0, 0.0), 0.0).world_from_camera])
    judge = float(ev.view_features(P, R)[0])
    c = float(np.median(counts))
    if base is None:
        base = (c, judge)
    print(f"tilt {tilt:2d}: SIFT {c:8.0f} ({c / base[0]:.2f} of level)  judge {judge:8.0f} ({judge / base[1]:.2f} of level)", flush=True)
