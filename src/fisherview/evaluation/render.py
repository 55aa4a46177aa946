"""Headless rendering of textured terrain at camera poses (moderngl on Mesa EGL, CPU).

The terrain mesh (two triangles per patch between cell centres) is drawn with the
camera's pinhole intrinsics (OpenCV conventions: x right, y down, z forward). What a
camera would take:

* texture: on the built-in terrains, value-noise octaves with a 1/f-like spectrum (an
  octave's amplitude ~ wavelength^0.25, :data:`DETAIL_BETA`) from 64 m down to 3 cm on
  the ground (grass, gravel: :data:`DETAIL_MIN_M`); on real DEMs their orthophoto
  (mipmapped) plus, as the fine-detail layer, the octaves up to its pixel size on the
  ground, :attr:`Orthophoto.pixel_m` (the source file's, not the grid it was resampled
  to; fading out at twice it), normalised among themselves so they keep their contrast;
* band-limited by the pixel footprint: octaves shorter than 2 pixels of the fragment's
  ground footprint (its longer axis, so foreshortening counts) fade out, so a view from
  300 m sees less detail than one from 100 m instead of aliasing;
* sun shading (a fixed sun in the south-west, 40° high), sensor noise (seeded, signal
  dependent) and the motion blur of the ground speed over the exposure time.

Coordinates are taken relative to the map centre so float32 keeps millimetres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain

__all__ = ["Orthophoto", "TerrainRenderer", "rendering_available"]


class Orthophoto(NamedTuple):
    """An orthophoto draped on the terrain.

    ``rgb``: (ny, nx, 3) uint8, row 0 = south (the terrain grid's order); ``bounds``:
    (xmin, ymin, xmax, ymax) of ``rgb`` in the terrain's CRS, metres; ``pixel_m``: the
    ground size of one pixel of the *source* image, metres. ``rgb`` is usually the source
    resampled to a finer grid, which adds no detail: the fine-detail layer must start at
    ``pixel_m``, else the octaves between the grid's and the source's pixel size are
    missing (a 5 m orthophoto resampled to 1 m would look blurred from 1 m to 10 m)."""

    rgb: np.ndarray
    bounds: tuple
    pixel_m: float


_VS = """
#version 330
uniform mat4 M;
in vec3 in_pos;
out vec3 v_pos;
void main() {
    v_pos = in_pos;
    gl_Position = M * vec4(in_pos, 1.0);
}
"""

_FS = """
#version 330
uniform float detail_min_m;   // finest texture wavelength on the ground (grass, gravel)
uniform float detail_max_m;   // coarsest texture wavelength
uniform float beta;           // an octave's amplitude ~ wavelength^beta (1/f-like spectrum)
uniform vec4 ortho_box;       // x0, y0, 1/width, 1/height (relative coordinates)
uniform int has_ortho;
uniform float ortho_res_m;    // ground size of an orthophoto pixel
uniform vec3 sun;             // unit vector towards the sun
uniform float ambient;        // the share of light a surface facing away from the sun gets
uniform sampler2D ortho;
in vec3 v_pos;
out vec4 f_color;
float hash(vec2 p) {
    // integer hash of the lattice point (exact for any coordinate size)
    uvec2 q = uvec2(ivec2(p) + ivec2(1 << 20));
    uint h = q.x * 1597334677u ^ q.y * 3812015801u;
    h ^= h >> 16; h *= 2246822519u; h ^= h >> 13; h *= 3266489917u; h ^= h >> 16;
    return float(h) * (1.0 / 4294967296.0);
}
float vnoise(vec2 p) {
    vec2 i = floor(p);
    vec2 f = fract(p);
    vec2 u = f * f * (3.0 - 2.0 * f);
    float a = hash(i), b = hash(i + vec2(1, 0)), c = hash(i + vec2(0, 1)), d = hash(i + vec2(1, 1));
    return mix(mix(a, b, u.x), mix(c, d, u.x), u.y);
}
void main() {
    vec2 q = v_pos.xy;
    // ground size of this pixel along its longer axis (foreshortening included): octaves
    // shorter than 2 pixels fade out (band limit), so a coarse view sees less detail
    // instead of aliasing
    float fp = max(length(dFdx(q)), length(dFdy(q)));
    float n = 0.0;
    float norm = 0.0;
    float wl = detail_max_m;
    for (int o = 0; o < 16; o++) {
        if (wl < detail_min_m) break;
        float amp = pow(wl / detail_max_m, beta);
        // with an orthophoto its own pixels carry the coarse texture: only finer octaves,
        // normalised among themselves (the detail layer keeps its contrast)
        if (has_ortho == 1) amp *= 1.0 - smoothstep(1.0, 2.0, wl / ortho_res_m);
        float w = smoothstep(2.0, 4.0, wl / fp);
        n += w * amp * (vnoise(q / wl + vec2(float(o) * 17.1, float(o) * 3.7)) - 0.5);
        norm += amp;
        wl *= 0.5;
    }
    n = clamp(0.5 + 2.5 * n / max(norm, 1e-6), 0.0, 1.0);
    vec3 dx = dFdx(v_pos);
    vec3 dy = dFdy(v_pos);
    vec3 nrm = normalize(cross(dx, dy));
    if (nrm.z < 0.0) nrm = -nrm;
    float shade = ambient + (1.0 - ambient) * max(dot(nrm, sun), 0.0);
    vec3 base = vec3(0.45, 0.5, 0.4) * (0.25 + 1.5 * n);
    if (has_ortho == 1) {
        vec2 uv = vec2((q.x - ortho_box.x) * ortho_box.z, (q.y - ortho_box.y) * ortho_box.w);
        base = texture(ortho, uv).rgb * (0.55 + 0.9 * n);
    }
    f_color = vec4(clamp(base * shade, 0.0, 1.0), 1.0);
}
"""

#: the texture of the built-in terrains (and the fine-detail layer under an orthophoto):
#: value-noise octaves from DETAIL_MAX_M down to DETAIL_MIN_M on the ground, an octave's
#: amplitude proportional to wavelength^DETAIL_BETA. A 1/f amplitude spectrum (natural
#: images) is 0.5; 0.25 is a little flatter, since ground cover (grass, gravel, stones)
#: keeps its contrast down to centimetres. Each octave fades out below 2 pixels of the
#: view's footprint.
DETAIL_MIN_M = 0.03
DETAIL_MAX_M = 64.0
DETAIL_BETA = 0.25
#: unit vector towards the sun (south-west, 40° above the horizon)
SUN = (-0.54, -0.54, 0.64)
#: the same, normalised
SUN_UNIT = tuple(float(v) for v in np.asarray(SUN) / np.linalg.norm(SUN))
#: the share of the light a surface turned away from the sun still gets (sky light): a
#: fragment's brightness is its colour x (AMBIENT + (1 - AMBIENT) max(n . sun, 0))
AMBIENT = 0.35


def shade_factor(normals) -> np.ndarray:
    """The renderer's sun shading of surfaces with these unit normals (..., 3): AMBIENT on
    the side turned away from the sun, 1 facing it."""
    return AMBIENT + (1.0 - AMBIENT) * np.clip(np.asarray(normals, dtype=float) @ np.asarray(SUN_UNIT), 0.0, None)
#: exposure time, s: motion blur is the ground speed times this, over the pixel footprint
EXPOSURE_S = 1.0 / 500.0
#: sensor noise: standard deviation sqrt(READ² + GAIN * I) in 8-bit levels (I the level)
NOISE_READ_DN = 1.0
NOISE_GAIN_DN = 0.03


def rendering_available() -> tuple[bool, str]:
    """(True, "") when a headless EGL context can be created, else (False, why)."""
    try:
        import moderngl
    except ImportError:
        return False, "the Python package moderngl is missing (make install provides it)"
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
        ctx.release()
    except Exception as exc:  # noqa: BLE001 - any EGL failure means "not available"
        return False, (f"no headless EGL context ({str(exc).splitlines()[0]}); make install adds Debian's "
                       f"libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1")
    return True, ""


class TerrainRenderer:
    """Renders RGB images (uint8, (H, W, 3), row 0 = image top) of a terrain."""

    def __init__(self, terrain: Terrain, camera: Camera, ortho: Orthophoto | None = None,
                 crop_m: float | None = 400.0, detail_min_m: float = DETAIL_MIN_M,
                 exposure_s: float = EXPOSURE_S, noise: bool = True):
        ok, why = rendering_available()
        if not ok:
            raise InputError(f"rendering unavailable: {why}")
        import moderngl
        self.camera = camera
        self.terrain = terrain
        ctx = moderngl.create_standalone_context(backend="egl")
        self.ctx = ctx
        t = terrain
        j0, j1, i0, i1 = 0, t.shape[0], 0, t.shape[1]
        if crop_m is not None:
            jj, ii = np.nonzero(t.roi_mask)
            pad = int(np.ceil(crop_m / t.resolution))
            j0, j1 = max(jj.min() - pad, 0), min(jj.max() + pad + 1, t.shape[0])
            i0, i1 = max(ii.min() - pad, 0), min(ii.max() + pad + 1, t.shape[1])
        xs, ys = t.centers_x[i0:i1], t.centers_y[j0:j1]
        X, Y = np.meshgrid(xs, ys)
        Z = t.elevation[j0:j1, i0:i1]
        xmin, ymin, xmax, ymax = t.bounds
        self.origin = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, float(np.nanmean(Z))])
        V = np.stack([X - self.origin[0], Y - self.origin[1], np.nan_to_num(Z, nan=np.nanmin(Z)) - self.origin[2]],
                     axis=-1).astype("f4").reshape(-1, 3)
        ny, nx = Z.shape
        idx = np.arange(ny * nx).reshape(ny, nx)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        valid = np.isfinite(Z[:-1, :-1]) & np.isfinite(Z[:-1, 1:]) & np.isfinite(Z[1:, :-1]) & np.isfinite(Z[1:, 1:])
        tris = np.concatenate([np.stack([a, b, d], -1)[valid], np.stack([a, d, c], -1)[valid]]).astype("i4")
        self.prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
        vbo = ctx.buffer(V.tobytes())
        ibo = ctx.buffer(tris.tobytes())
        self.vao = ctx.vertex_array(self.prog, [(vbo, "3f", "in_pos")], index_buffer=ibo)
        W, H = camera.width, camera.height
        self.fbo = ctx.simple_framebuffer((W, H), components=3)
        self.depth_fbo = None
        self.prog["detail_min_m"].value = float(detail_min_m)
        self.prog["detail_max_m"].value = float(DETAIL_MAX_M)
        self.prog["beta"].value = float(DETAIL_BETA)
        self.prog["sun"].value = SUN_UNIT
        self.prog["ambient"].value = float(AMBIENT)
        self.exposure_s = float(exposure_s)
        self.noise = bool(noise)
        if ortho is not None:
            o = np.ascontiguousarray(ortho.rgb[..., :3]).astype("u1")
            tex = ctx.texture((o.shape[1], o.shape[0]), 3, o.tobytes())
            tex.build_mipmaps()
            tex.use(0)
            ox0, oy0, ox1, oy1 = ortho.bounds
            if not (np.isfinite(ortho.pixel_m) and ortho.pixel_m > 0):
                raise InputError(f"orthophoto pixel size must be a positive number of metres, got {ortho.pixel_m}")
            self.prog["ortho_box"].value = (ox0 - self.origin[0], oy0 - self.origin[1], 1.0 / (ox1 - ox0),
                                            1.0 / (oy1 - oy0))
            self.prog["has_ortho"].value = 1
            self.prog["ortho"].value = 0
            # the source's pixel, never finer than the texture's grid
            self.prog["ortho_res_m"].value = float(max(ortho.pixel_m, (ox1 - ox0) / o.shape[1]))
        else:
            self.prog["has_ortho"].value = 0
            self.prog["ortho_box"].value = (0.0, 0.0, 1.0, 1.0)
            self.prog["ortho_res_m"].value = 1.0

    def _mvp(self, position, world_from_camera, near=1.0, far=5000.0):
        cam = self.camera
        W, H = cam.width, cam.height
        f = cam.focal_px
        cx, cy = W / 2.0, H / 2.0
        proj = np.array([[2 * f / W, 0, 2 * cx / W - 1, 0],
                         [0, -2 * f / H, 1 - 2 * cy / H, 0],
                         [0, 0, (far + near) / (far - near), -2 * far * near / (far - near)],
                         [0, 0, 1, 0]])
        R = np.asarray(world_from_camera)
        view = np.eye(4)
        view[:3, :3] = R.T
        view[:3, 3] = -R.T @ (np.asarray(position) - self.origin)
        return proj @ view

    def render(self, position, world_from_camera, velocity=None, noise_seed=None) -> np.ndarray:
        """The image (H, W, 3) uint8 seen from ``position`` with rotation
        ``world_from_camera``; ``velocity`` (world, m/s) blurs it along the motion over the
        exposure time; ``noise_seed`` adds seeded sensor noise (None: no noise)."""
        img = self._draw(position, world_from_camera)
        if velocity is not None:
            img = self._motion_blur(img, position, world_from_camera, np.asarray(velocity, dtype=float))
        if self.noise and noise_seed is not None:
            rng = np.random.default_rng(noise_seed)
            f = img.astype(np.float32)
            f += rng.standard_normal(f.shape, dtype=np.float32) * np.sqrt(NOISE_READ_DN ** 2 + NOISE_GAIN_DN * f)
            img = np.clip(np.rint(f), 0, 255).astype(np.uint8)
        return img

    def blur_length_px(self, position, world_from_camera, velocity) -> tuple[float, float]:
        """Image motion over the exposure, pixels (dx right, dy down): the ground speed's
        component across the optical axis over the distance to the ground along it."""
        R = np.asarray(world_from_camera)
        t = self.terrain
        g = float(t.height_at(position[0], position[1]))
        if not np.isfinite(g):
            g = float(np.nanmean(t.elevation))
        depth = max(position[2] - g, 1.0) / max(-R[2, 2], 0.3)
        vc = R.T @ velocity
        k = self.exposure_s * self.camera.focal_px / depth
        return float(vc[0] * k), float(vc[1] * k)

    def _motion_blur(self, img, position, R, velocity):
        from scipy.ndimage import shift
        dx, dy = self.blur_length_px(position, R, velocity)
        L = float(np.hypot(dx, dy))
        if L < 0.25:
            return img
        K = max(2, int(np.ceil(2.0 * L)) + 1)
        f = img.astype(np.float32)
        acc = np.zeros_like(f)
        for a in np.linspace(-0.5, 0.5, K):
            acc += shift(f, (a * dy, a * dx, 0.0), order=1, mode="nearest")
        return np.clip(np.rint(acc / K), 0, 255).astype(np.uint8)

    def _draw(self, position, world_from_camera) -> np.ndarray:
        import moderngl
        ctx = self.ctx
        self.fbo.use()
        self.fbo.clear(0.55, 0.7, 0.9, 1.0)  # sky
        ctx.enable(moderngl.DEPTH_TEST)
        mvp = self._mvp(position, world_from_camera)
        self.prog["M"].write(mvp.T.astype("f4").tobytes())
        self.vao.render(moderngl.TRIANGLES)
        W, H = self.camera.width, self.camera.height
        img = np.frombuffer(self.fbo.read(components=3, alignment=1), dtype=np.uint8).reshape(H, W, 3)
        return np.flipud(img).copy()

    def release(self):
        self.ctx.release()
