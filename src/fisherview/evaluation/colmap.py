"""Real photogrammetry judge: rendered images -> COLMAP (pycolmap, CPU) -> surface -> metrics.

Stages, each resumable (hloc style: outputs named and kept under ``RUN_DIR/colmap/``,
work already done is skipped):

1. render the views of the textured terrain (:mod:`.render`) -> ``images/img00000.png``
2. SIFT extraction into ``database.db`` (one shared SIMPLE_PINHOLE camera with the
   calibrated intrinsics, which bundle adjustment keeps, as for a calibrated survey camera), and the image
   position priors a drone's GNSS gives: the true camera centres plus seeded Gaussian
   noise of ``gnss_sigma_m`` per axis (``priors.csv``)
3. matching chosen without the truth: exhaustive up to ``exhaustive_max`` images, else
   spatial matching from the position priors (COLMAP's spatial matcher)
4. ``poses="estimated"`` (the default, as photogrammetrists run it): incremental mapping
   of every evaluated prefix of the images (poses from the images alone; the largest
   model is kept), then georegistration: a robust similarity alignment of the model's
   camera centres to the position priors (RANSAC, as COLMAP's model_aligner) ->
   ``mapped_N/``; a model that registers few images scores what it reconstructs.
   ``poses="known"``: triangulation with the true poses (an upper bound) -> ``sparse_N/``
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

__all__ = ["ColmapPipeline", "colmap_available", "GNSS_SIGMA_M", "POSES"]

#: default noise of the image position priors, metres (1 σ per axis): the RTK/PPK GNSS
#: of survey fixed-wings, which sub-metre accuracy needs without ground control points;
#: a standard receiver (~1 m) limits the absolute accuracy to about a metre
GNSS_SIGMA_M = 0.05
#: how camera poses are obtained: estimated from the images (the default) or the truth
POSES = ("estimated", "known")


def _import_pycolmap():
    """``import pycolmap``, keeping Python's handlers of SIGTERM and SIGINT: its glog
    installs a failure handler that would kill the process on SIGTERM (with a stack
    dump) instead of letting the job stop cleanly and resumably."""
    import signal
    import threading
    keep = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    import pycolmap
    if threading.current_thread() is threading.main_thread():
        for s, h in keep.items():
            if h is not None:
                signal.signal(s, h)
    return pycolmap


def colmap_available() -> tuple[bool, str]:
    try:
        _import_pycolmap()
    except ImportError:
        return False, "the Python package pycolmap is missing (make install provides it)"
    return True, ""


class ColmapPipeline:
    """The stages above over one folder. ``P`` (n, 3) and ``R`` (n, 3, 3) are the true
    camera centres and ``world_from_camera`` rotations of the images (they render the
    images; with ``poses="estimated"`` the reconstruction sees only the images and the
    noisy position priors)."""

    def __init__(self, work_dir: Path, truth: Terrain, camera: Camera, ortho=None,
                 exhaustive_max: int = 40, max_edge_m: float = 8.0, quiet: bool = True, poses: str = "estimated",
                 gnss_sigma_m: float = GNSS_SIGMA_M, seed: int = 0, spatial_neighbors: int = 30):
        ok, why = colmap_available()
        if not ok:
            raise InputError(f"COLMAP evaluation unavailable: {why}")
        if poses not in POSES:
            raise InputError(f"unknown poses {poses!r}; choose estimated or known")
        if not (gnss_sigma_m >= 0) or not np.isfinite(gnss_sigma_m):
            raise InputError(f"--gnss-sigma must be a non-negative number of metres, got {gnss_sigma_m}")
        self.poses = poses
        self.gnss_sigma_m = float(gnss_sigma_m)
        self.seed = int(seed)
        self.spatial_neighbors = int(spatial_neighbors)
        self.dir = Path(work_dir)
        self.truth = truth
        self.camera = camera
        self.ortho = ortho  # render.Orthophoto or None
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
    def render(self, P, R, on_image=None, velocities=None) -> int:
        """Render missing images (with the motion blur of ``velocities`` (n, 3) m/s, world
        frame, when given, and sensor noise seeded by (seed, image)); returns how many
        were rendered now."""
        from PIL import Image

        from .render import TerrainRenderer
        self.images.mkdir(parents=True, exist_ok=True)
        todo = [k for k in range(len(P)) if not (self.images / self.name(k)).is_file()]
        if not todo:
            return 0
        r = TerrainRenderer(self.truth, self.camera, self.ortho)
        try:
            for k in todo:
                img = r.render(P[k], R[k], None if velocities is None else velocities[k], noise_seed=[self.seed, k])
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

    def priors(self, P) -> np.ndarray:
        """Position priors (n, 3) of the images, world frame: the true centres plus
        Gaussian noise of ``gnss_sigma_m`` per axis, seeded; image k's noise does not
        depend on how many images there are."""
        rng = np.random.default_rng([self.seed, 0x6A55])
        return np.asarray(P, dtype=float) + self.gnss_sigma_m * rng.standard_normal((len(P), 3))

    def _prior_tag(self):
        return f"g{self.gnss_sigma_m:g}_s{self.seed}"

    def features_and_matches(self, P, R):
        """SIFT features of every image and the matches of the pairs chosen without the
        truth (exhaustive, or spatial from the position priors)."""
        import pycolmap
        n = len(P)
        names = [self.name(k) for k in range(n)]
        mode = "exhaustive" if n <= self.exhaustive_max else "spatial"
        stamp = self.dir / f"matched_{n}_{mode}_{self._prior_tag()}.done"
        have = self._db_image_names()
        if stamp.is_file() and set(names) <= have:
            return
        if have and not have <= set(names):
            self.db.unlink()  # a database of other images: start it again
            have = set()
        self.extract_features(names)
        self._write_priors(P, names)
        mo = pycolmap.FeatureMatchingOptions()
        mo.use_gpu = False
        mo.num_threads = 1  # one thread: the same matches every time
        vo = pycolmap.TwoViewGeometryOptions()
        vo.ransac.random_seed = 0
        vo.ransac.num_threads = 1
        if mode == "exhaustive":
            pycolmap.match_exhaustive(str(self.db), matching_options=mo, verification_options=vo,
                                      device=pycolmap.Device.cpu)
        else:
            po = pycolmap.SpatialPairingOptions()
            po.max_num_neighbors = self.spatial_neighbors
            po.max_distance = self._spatial_reach(P)
            po.ignore_z = True
            po.num_threads = 1
            pycolmap.match_spatial(str(self.db), matching_options=mo, pairing_options=po, verification_options=vo,
                                   device=pycolmap.Device.cpu)
        atomic_write_text(stamp, "ok\n")

    def extract_features(self, names, have=None):
        """SIFT features of the images ``names`` not yet in the database."""
        import pycolmap
        have = self._db_image_names() if have is None else have
        cam = self.camera
        ro = pycolmap.ImageReaderOptions()
        ro.camera_model = "SIMPLE_PINHOLE"  # square pixels: one focal length, as a real camera's
        ro.camera_params = f"{cam.focal_px},{cam.width / 2},{cam.height / 2}"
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

    def _write_priors(self, P, names):
        """The GNSS priors into the database (replacing others) and ``priors.csv``."""
        import pycolmap
        pri = self.priors(P)
        cov = np.eye(3) * max(self.gnss_sigma_m, 1e-3) ** 2
        tag = self.dir / f"priors_{self._prior_tag()}_{len(P)}.done"
        if not tag.is_file():
            with pycolmap.Database.open(str(self.db)) as db:
                db.clear_pose_priors()
                if len(names) > self.exhaustive_max:  # spatial pairs depend on the priors
                    db.clear_matches()
                    db.clear_two_view_geometries()
                by_name = {im.name: im for im in db.read_all_images()}
                for k, name in enumerate(names):
                    db.write_pose_prior(pycolmap.PosePrior(
                        corr_data_id=by_name[name].data_id, position=pri[k] - self.origin, position_covariance=cov,
                        coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN))
            for old in self.dir.glob("matched_*_spatial_*.done"):
                old.unlink()
            atomic_write_text(self.dir / "priors.csv", "image,x,y,z\n" + "".join(
                f"{name},{x:.4f},{y:.4f},{z:.4f}\n" for name, (x, y, z) in zip(names, pri)))
            for old in self.dir.glob("priors_*.done"):
                old.unlink()
            atomic_write_text(tag, "ok\n")

    def _spatial_reach(self, P) -> float:
        """Largest prior distance (m, horizontal) of two images to match: the width of a
        nadir footprint at the flight's median height above the map's mean elevation
        (what a pilot knows from the plan), so that overlapping nadir images pair."""
        t = self.truth
        hgt = max(float(np.median(self.priors(P)[:, 2])) - float(np.nanmean(t.elevation[t.roi_mask])), 20.0)
        return float(max(self.camera.footprint_m(hgt)))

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

    def map_prefix(self, P, n: int):
        """Incremental mapping of the first ``n`` images and georegistration to their
        position priors: ``(points (m, 3) world frame, stats)``; stats hold
        ``n_registered``, ``registered_fraction``, ``n_models``, ``align_rms_m`` (aligned
        camera centres against the priors) and ``camera_rms_m`` (against the truth)."""
        import json

        import pycolmap
        out_dir = self.dir / f"mapped_{n}_{self._prior_tag()}"
        if (out_dir / "stats.json").is_file():
            return np.load(out_dir / "points.npy"), json.loads((out_dir / "stats.json").read_text())
        names = [self.name(k) for k in range(n)]
        pri = self.priors(P)[:n]
        stats = {"n_images": n, "n_registered": 0, "registered_fraction": 0.0, "n_models": 0, "align_rms_m": None,
                 "camera_rms_m": None, "n_points": 0}
        pts = np.zeros((0, 3))
        with atomic_dir(out_dir) as tmp:
            opts = pycolmap.IncrementalPipelineOptions()
            opts.image_names = names
            opts.num_threads = 1          # a fixed order of work: the same model every run
            opts.random_seed = self.seed
            opts.min_model_size = 3
            opts.extract_colors = False
            # a calibrated survey camera: bundle adjustment keeps its intrinsics (refining
            # the focal length of a nadir block with only a post-hoc alignment trades it
            # against the height: metres of error at 100 m above ground)
            opts.ba_refine_focal_length = False
            opts.ba_refine_extra_params = False
            opts.mapper.abs_pose_refine_focal_length = False
            opts.mapper.abs_pose_refine_extra_params = False
            models = pycolmap.incremental_mapping(str(self.db), str(self.images), str(tmp / "models"), options=opts)
            stats["n_models"] = len(models)
            if models:
                rec = max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))
                reg = [rec.image(i) for i in rec.reg_image_ids()]
                idx = np.array([int(im.name[3:8]) for im in reg])
                stats["n_registered"] = len(reg)
                stats["registered_fraction"] = len(reg) / n
                ro = pycolmap.RANSACOptions()
                ro.max_error = max(3.0 * self.gnss_sigma_m, 0.05)
                ro.random_seed = self.seed
                sim = None
                if len(reg) >= 3:
                    sim = pycolmap.align_reconstruction_to_locations(
                        rec, [im.name for im in reg], pri[idx] - self.origin, min_common_images=3,
                        ransac_options=ro)
                if sim is not None:
                    rec.transform(sim)
                    centres = np.array([im.projection_center() for im in reg]) + self.origin
                    stats["align_rms_m"] = float(np.sqrt(np.mean(np.sum((centres - pri[idx]) ** 2, axis=1))))
                    stats["camera_rms_m"] = float(np.sqrt(np.mean(np.sum((centres - P[idx]) ** 2, axis=1))))
                    pts = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3) + self.origin
            stats["n_points"] = int(len(pts))
            np.save(tmp / "points.npy", pts)
            (tmp / "stats.json").write_text(json.dumps(stats, indent=1))
        return pts, stats

    # --------------------------------------------------------------- stage 5
    def error_map(self, pts):
        t = self.truth
        z = rasterize_points(pts, t.centers_x, t.centers_y, t.roi_mask, max(self.max_edge_m, 2.5 * t.resolution))
        return np.abs(z - t.elevation)

    def evaluate(self, P, R, n, e_max=(1.0,)):
        """Metrics of the first ``n`` images at each threshold, the error map, the points
        and the stats of the poses (estimated: see :meth:`map_prefix`; known: all
        registered, no alignment)."""
        if self.poses == "known":
            pts = self.triangulate(P, R, n)
            stats = {"n_images": n, "n_registered": n, "registered_fraction": 1.0, "n_models": 1,
                     "align_rms_m": 0.0, "camera_rms_m": 0.0, "n_points": int(len(pts))}
        else:
            pts, stats = self.map_prefix(P, n)
        err = self.error_map(pts)
        return [metrics_from_errors(err, self.truth.roi_mask, e) for e in e_max], err, pts, stats
