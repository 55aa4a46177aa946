"""Real photogrammetry judge: rendered images -> COLMAP (pycolmap, CPU) -> surface -> metrics.

Stages, each resumable (hloc style: outputs named and kept under ``RUN_DIR/colmap/``,
work already done is skipped):

1. render the views of the textured terrain (:mod:`.render`) -> ``images/img00000.png``
2. SIFT extraction into ``database.db`` (one shared PINHOLE camera with the true
   intrinsics)
3. matching: exhaustive up to ``exhaustive_max`` images, else the pairs whose camera
   centres are close enough for their footprints to overlap
4. triangulation with the known poses (``pycolmap.triangulate_points``) for every
   evaluated prefix of the images -> ``sparse_N/``
5. the points' 2.5D Delaunay surface (:mod:`.surface`) against the truth -> metrics
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..io.runs import atomic_dir, atomic_path, atomic_write_text
from ..terrain import Terrain
from .metrics import metrics_from_errors
from .surface import rasterize_points

__all__ = ["ColmapPipeline", "colmap_available"]


def colmap_available() -> tuple[bool, str]:
    try:
        import pycolmap  # noqa: F401
    except ImportError:
        return False, "the Python package pycolmap is missing (make install provides it)"
    return True, ""


class ColmapPipeline:
    def __init__(self, work_dir: Path, truth: Terrain, camera: Camera, ortho=None, ortho_bounds=None,
                 exhaustive_max: int = 40, max_edge_m: float = 8.0, quiet: bool = True):
        ok, why = colmap_available()
        if not ok:
            raise InputError(f"COLMAP evaluation unavailable: {why}")
        self.dir = Path(work_dir)
        self.truth = truth
        self.camera = camera
        self.ortho, self.ortho_bounds = ortho, ortho_bounds
        self.exhaustive_max = exhaustive_max
        self.max_edge_m = max_edge_m
        self.origin = np.array([(truth.bounds[0] + truth.bounds[2]) / 2, (truth.bounds[1] + truth.bounds[3]) / 2, 0.0])
        self.images = self.dir / "images"
        self.db = self.dir / "database.db"
        import pycolmap
        pycolmap.set_random_seed(0)  # RANSAC and triangulation: same images, same result
        if quiet:
            try:
                pycolmap.logging.minloglevel = 2
            except Exception:  # pragma: no cover - older pycolmap
                pass

    @staticmethod
    def name(k: int) -> str:
        return f"img{k:05d}.png"

    # --------------------------------------------------------------- stage 1
    def render(self, P, R, on_image=None) -> int:
        """Render missing images; returns how many were rendered now."""
        from PIL import Image

        from .render import TerrainRenderer
        self.images.mkdir(parents=True, exist_ok=True)
        todo = [k for k in range(len(P)) if not (self.images / self.name(k)).is_file()]
        if not todo:
            return 0
        r = TerrainRenderer(self.truth, self.camera, self.ortho, self.ortho_bounds)
        try:
            for k in todo:
                img = r.render(P[k], R[k])
                with atomic_path(self.images / self.name(k)) as tmp:
                    Image.fromarray(img).save(tmp, format="PNG")
                if on_image:
                    on_image(k)
        finally:
            r.release()
        return len(todo)

    # --------------------------------------------------------------- stage 2-3
    def _db_image_names(self):
        import pycolmap
        if not self.db.is_file():
            return set()
        with pycolmap.Database.open(str(self.db)) as db:
            return {im.name for im in db.read_all_images()}

    def features_and_matches(self, P, R):
        import pycolmap
        n = len(P)
        names = [self.name(k) for k in range(n)]
        stamp = self.dir / f"matched_{n}.done"
        have = self._db_image_names()
        if stamp.is_file() and set(names) <= have:
            return
        if have and not have <= set(names):
            self.db.unlink()  # a database of other images: start it again
            have = set()
        cam = self.camera
        ro = pycolmap.ImageReaderOptions()
        ro.camera_model = "PINHOLE"
        ro.camera_params = f"{cam.focal_px},{cam.focal_px},{cam.width / 2},{cam.height / 2}"
        eo = pycolmap.FeatureExtractionOptions()
        eo.use_gpu = False
        eo.num_threads = 2
        # one image per call, in name order: the database ids (and so every later step)
        # are the same on every run, and an interrupted extraction keeps what it finished
        for name in names:
            if name in have:
                continue
            if self.db.is_file():  # every image shares the one camera
                with pycolmap.Database.open(str(self.db)) as db:
                    cams = db.read_all_cameras()
                if cams:
                    ro.existing_camera_id = cams[0].camera_id
            pycolmap.extract_features(str(self.db), str(self.images), image_names=[name],
                                      camera_mode=pycolmap.CameraMode.SINGLE, reader_options=ro,
                                      extraction_options=eo, device=pycolmap.Device.cpu)
        mo = pycolmap.FeatureMatchingOptions()
        mo.use_gpu = False
        mo.num_threads = 1  # one thread: the same matches every time
        vo = pycolmap.TwoViewGeometryOptions()
        vo.ransac.random_seed = 0
        vo.ransac.num_threads = 1
        if n <= self.exhaustive_max:
            pycolmap.match_exhaustive(str(self.db), matching_options=mo, verification_options=vo,
                                      device=pycolmap.Device.cpu)
        else:
            pairs = self.pairs_from_poses(P, R)
            pf = self.dir / "pairs.txt"
            atomic_write_text(pf, "".join(f"{self.name(a)} {self.name(b)}\n" for a, b in pairs))
            po = pycolmap.ImportedPairingOptions()
            po.match_list_path = str(pf)
            pycolmap.match_image_pairs(str(self.db), matching_options=mo, pairing_options=po,
                                       verification_options=vo, device=pycolmap.Device.cpu)
        atomic_write_text(stamp, "ok\n")

    def pairs_from_poses(self, P, R):
        """Pairs whose ground footprints can overlap: the optical axes' ground points
        within a footprint diagonal of each other."""
        t = self.truth
        cam = self.camera
        g = []
        for k in range(len(P)):
            d = R[k][:, 2]
            h = P[k, 2] - float(t.height_at(P[k, 0], P[k, 1]) if np.isfinite(t.height_at(P[k, 0], P[k, 1]))
                                else np.nanmean(t.elevation))
            s = max(h, 10.0) / max(-d[2], 0.2)
            g.append(P[k, :2] + s * d[:2])
        g = np.array(g)
        ground = t.height_at(P[:, 0], P[:, 1])
        hgt = np.maximum(P[:, 2] - np.where(np.isfinite(ground), ground, np.nanmean(t.elevation)), 10.0)
        reach = np.hypot(*cam.footprint_m(1.0)) * hgt
        pairs = []
        for a in range(len(P)):
            for b in range(a + 1, len(P)):
                if np.hypot(*(g[a] - g[b])) < 0.5 * (reach[a] + reach[b]):
                    pairs.append((a, b))
        return pairs

    # --------------------------------------------------------------- stage 4
    def triangulate(self, P, R, n: int):
        """3D points (m, 3) world frame from the first ``n`` images with known poses."""
        import pycolmap
        out_dir = self.dir / f"sparse_{n}"
        pts_file = out_dir / "points.npy"
        if pts_file.is_file():
            return np.load(pts_file)
        rec = pycolmap.Reconstruction()
        wanted = {self.name(k): k for k in range(n)}
        with pycolmap.Database.open(str(self.db)) as db:
            for c in db.read_all_cameras():
                rec.add_camera(c)
            for rg in db.read_all_rigs():
                rec.add_rig(rg)
            images = [im for im in db.read_all_images() if im.name in wanted]
            by_frame = {im.frame_id: im for im in images}
            for fr in db.read_all_frames():
                im = by_frame.get(fr.frame_id)
                if im is None:
                    continue
                k = wanted[im.name]
                Rw = R[k]
                fr.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(Rw.T), -Rw.T @ (P[k] - self.origin))
                rec.add_frame(fr)
            for im in images:
                rec.add_image(im)
        with atomic_dir(out_dir) as tmp:
            opts = pycolmap.IncrementalPipelineOptions()
            opts.num_threads = 1  # bundle adjustment and track merging in a fixed order: reproducible
            res = pycolmap.triangulate_points(rec, str(self.db), str(self.images), str(tmp), options=opts)
            pts = np.array([p.xyz for p in res.points3D.values()]).reshape(-1, 3) + self.origin
            np.save(tmp / "points.npy", pts)
        return pts

    # --------------------------------------------------------------- stage 5
    def error_map(self, pts):
        t = self.truth
        z = rasterize_points(pts, t.centers_x, t.centers_y, t.roi_mask, max(self.max_edge_m, 2.5 * t.resolution))
        return np.abs(z - t.elevation)

    def evaluate(self, P, R, n, e_max=(1.0,)):
        pts = self.triangulate(P, R, n)
        err = self.error_map(pts)
        return [metrics_from_errors(err, self.truth.roi_mask, e) for e in e_max], err, pts
