"""Pinhole camera and viewpoints.

Frames (all right-handed)
-------------------------
* **world**: local east-north-up, metres (the terrain's working CRS, z = elevation).
* **camera** (OpenCV/COLMAP convention): ``x`` to the image right, ``y`` to the image
  bottom, ``z`` along the optical axis (forward). A world point ``X`` has camera
  coordinates ``c = world_from_camera.T @ (X - position)`` and is in front when c_z > 0.
* **body** (vehicle): forward-left-up (FLU). Attitude from ``yaw`` (heading about world
  up, counter-clockwise from east, so yaw 0 flies east and yaw 90° north), ``pitch``
  (nose up positive) and ``roll`` (right wing down positive):
  ``world_from_body = Rz(yaw) @ Ry(-pitch) @ Rx(roll)``.
* The camera is mounted looking straight down, image top towards the nose, image
  right towards the right wing (:data:`BODY_FROM_CAMERA`). A nadir view with yaw 0
  therefore has image-right = south, image-bottom = west, optical axis = down.

Quaternions are ``(w, x, y, z)``, scalar first, unit norm, w >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["Camera", "Viewpoint", "BODY_FROM_CAMERA", "world_from_body", "quaternion_from_matrix",
           "matrix_from_quaternion", "PAPER_CAMERA", "world_from_camera_from_attitude",
           "attitude_from_world_from_camera"]

#: Columns: the camera axes (x right, y down, z forward) in the FLU body frame.
BODY_FROM_CAMERA = np.array([[0.0, -1.0, 0.0],
                             [-1.0, 0.0, 0.0],
                             [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with square pixels.

    Parameters
    ----------
    width, height : image size, pixels (> 0)
    hfov_deg : horizontal field of view, degrees, 0 < hfov < 180
    sigma_px : bearing noise in pixels (> 0). The bearing standard deviation is
        ``sigma_px * pixel_angle_rad`` with ``pixel_angle_rad = hfov / width`` (the
        paper's angular resolution; the authors used its sine, which differs by < 1e-6).
    """

    width: int
    height: int
    hfov_deg: float = 90.0
    sigma_px: float = 1.0

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (
                    isinstance(v, float) and float(v).is_integer()):
                raise InputError(f"camera {name} must be a whole number of pixels, got {v!r}")
            if int(v) <= 0:
                raise InputError(f"camera {name} must be at least 1 pixel, got {v}")
            object.__setattr__(self, name, int(v))
        h = float(self.hfov_deg)
        if not (0.0 < h < 180.0) or not math.isfinite(h):
            raise InputError(f"camera field of view must be between 0 and 180 degrees (exclusive), got {self.hfov_deg}")
        s = float(self.sigma_px)
        if not (s > 0.0) or not math.isfinite(s):
            raise InputError(f"camera sigma_px must be a positive number of pixels, got {self.sigma_px}")
        object.__setattr__(self, "hfov_deg", h)
        object.__setattr__(self, "sigma_px", s)

    @property
    def hfov_rad(self) -> float:
        return math.radians(self.hfov_deg)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels."""
        return self.width / 2.0 / math.tan(self.hfov_rad / 2.0)

    @property
    def tan_half_h(self) -> float:
        return math.tan(self.hfov_rad / 2.0)

    @property
    def tan_half_v(self) -> float:
        return self.height / 2.0 / self.focal_px

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.tan_half_v))

    @property
    def pixel_angle_rad(self) -> float:
        """Angular resolution, rad per pixel (hfov / width)."""
        return self.hfov_rad / self.width

    @property
    def sigma_bearing_rad(self) -> float:
        """Standard deviation of a bearing observation, radians."""
        return self.sigma_px * self.pixel_angle_rad

    def scaled(self, factor: float) -> "Camera":
        """The same field of view at ``factor`` times the resolution."""
        return Camera(max(1, int(round(self.width * factor))), max(1, int(round(self.height * factor))),
                      self.hfov_deg, self.sigma_px)

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """(across, along) image footprint on a plane ``distance_m`` away, nadir, metres."""
        return 2 * distance_m * self.tan_half_h, 2 * distance_m * self.tan_half_v

    def gsd_m(self, distance_m: float) -> float:
        """Ground sampling distance at the image centre, metres per pixel."""
        return distance_m / self.focal_px

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u, v) of camera-frame points, shape (..., 2); (0, 0) = top-left corner."""
        p = np.asarray(points_camera, dtype=np.float64)
        f = self.focal_px
        return np.stack([f * p[..., 0] / p[..., 2] + self.width / 2.0,
                         f * p[..., 1] / p[..., 2] + self.height / 2.0], axis=-1)


#: The paper's camera: 1440 x 1080 px, 90° horizontal field of view.
PAPER_CAMERA = Camera(1440, 1080, 90.0)


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def world_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation, shape (3, 3), of the FLU body frame into the ENU world frame."""
    return _rz(yaw_rad) @ _ry(-pitch_rad) @ _rx(roll_rad)


def rpy_from_world_from_body(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`world_from_body`: (roll, pitch, yaw) in radians."""
    R = np.asarray(R, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def world_from_camera_from_attitude(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``world_from_camera``, shape (3, 3), of the body-fixed down-looking camera of a
    vehicle with this attitude (radians; see the module docstring for the conventions).

    >>> R = world_from_camera_from_attitude(0.0, 0.0, 0.0)   # nadir, image top east
    >>> R[:, 2].round(12) + 0.0                               # optical axis: down
    array([ 0.,  0., -1.])
    """
    return world_from_body(roll_rad, pitch_rad, yaw_rad) @ BODY_FROM_CAMERA


def attitude_from_world_from_camera(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`world_from_camera_from_attitude`: (roll, pitch, yaw) in radians
    of the vehicle carrying a camera with rotation ``R`` (3, 3)."""
    return rpy_from_world_from_body(np.asarray(R, dtype=np.float64) @ BODY_FROM_CAMERA.T)


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix, shape (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def matrix_from_quaternion(q) -> np.ndarray:
    """Rotation matrix, shape (3, 3), of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True, eq=False)
class Viewpoint:
    """A camera pose: ``position`` (3,) in the world frame (metres) and the rotation
    ``world_from_camera`` (3, 3) whose columns are the camera axes in world coordinates."""

    position: np.ndarray
    world_from_camera: np.ndarray

    def __post_init__(self):
        p = np.array(self.position, dtype=np.float64).reshape(-1)
        R = np.array(self.world_from_camera, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"viewpoint position must be 3 finite numbers, got {self.position!r}")
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise InputError("world_from_camera must be a finite 3 x 3 matrix")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError("world_from_camera must be a rotation (orthonormal, det +1)")
        p.setflags(write=False)
        R.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "world_from_camera", R)

    @classmethod
    def nadir(cls, position, yaw_deg: float = 0.0) -> "Viewpoint":
        """Camera looking straight down; ``yaw_deg`` is the heading of the image top
        (counter-clockwise from east)."""
        return cls.from_rpy(position, 0.0, 0.0, yaw_deg)

    @classmethod
    def from_rpy(cls, position, roll_deg: float, pitch_deg: float, yaw_deg: float) -> "Viewpoint":
        """Body-fixed down-looking camera of a vehicle with this attitude (degrees)."""
        return cls(position, world_from_camera_from_attitude(math.radians(roll_deg), math.radians(pitch_deg),
                                                             math.radians(yaw_deg)))

    @classmethod
    def from_quaternion(cls, position, q_world_from_camera) -> "Viewpoint":
        """From a quaternion (w, x, y, z) of ``world_from_camera``."""
        return cls(position, matrix_from_quaternion(q_world_from_camera))

    @property
    def quaternion(self) -> np.ndarray:
        """(w, x, y, z) of ``world_from_camera``."""
        return quaternion_from_matrix(self.world_from_camera)

    @property
    def optical_axis(self) -> np.ndarray:
        """Unit viewing direction in the world frame."""
        return self.world_from_camera[:, 2].copy()

    def rpy_deg(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees of the body carrying this camera."""
        r, p, y = attitude_from_world_from_camera(self.world_from_camera)
        return math.degrees(r), math.degrees(p), math.degrees(y)

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """Camera-frame coordinates of world points, shape (..., 3)."""
        return (np.asarray(points_world, dtype=np.float64) - self.position) @ self.world_from_camera


def stack_views(views) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and world_from_camera rotations (n, 3, 3) of a sequence of views."""
    views = list(views)
    if not views:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    return (np.stack([v.position for v in views]), np.stack([v.world_from_camera for v in views]))
