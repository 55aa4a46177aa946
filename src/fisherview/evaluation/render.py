"""Headless rendering of textured terrain at camera poses (moderngl on Mesa EGL, CPU).

The terrain mesh (two triangles per patch between cell centres) is drawn with the
camera's pinhole intrinsics (OpenCV conventions: x right, y down, z forward). Colour:
an orthophoto when given (sampled by world position), modulated by procedural value
noise over wavelengths from a few ground pixels up to tens of metres, so that features
exist at the camera's ground sampling distance, and by a fixed sun for relief shading.
Coordinates are taken relative to the map centre so float32 keeps millimetres.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain

__all__ = ["TerrainRenderer", "rendering_available"]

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
uniform float min_wl;
uniform vec4 ortho_box;   // x0, y0, 1/width, 1/height (relative coordinates)
uniform int has_ortho;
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
    float n = 0.0;
    float amp = 0.5;
    float wl = 40.0;
    float norm = 0.0;
    for (int o = 0; o < 12; o++) {
        if (wl < min_wl) break;
        n += amp * vnoise(q / wl + vec2(float(o) * 17.1, float(o) * 3.7));
        norm += amp;
        amp *= 0.85;
        wl *= 0.55;
    }
    n /= max(norm, 1e-6);
    n = clamp(0.5 + 3.5 * (n - 0.5), 0.0, 1.0);   // high contrast: blobs SIFT can find
    vec3 dx = dFdx(v_pos);
    vec3 dy = dFdy(v_pos);
    vec3 nrm = normalize(cross(dx, dy));
    if (nrm.z < 0.0) nrm = -nrm;
    float shade = 0.55 + 0.45 * max(dot(nrm, normalize(vec3(-0.4, 0.5, 0.75))), 0.0);
    vec3 base = vec3(0.45, 0.5, 0.4);
    if (has_ortho == 1) {
        vec2 uv = vec2((q.x - ortho_box.x) * ortho_box.z, (q.y - ortho_box.y) * ortho_box.w);
        base = texture(ortho, uv).rgb;
    }
    vec3 col = base * (0.15 + 1.7 * n) * shade;
    f_color = vec4(clamp(col, 0.0, 1.0), 1.0);
}
"""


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

    def __init__(self, terrain: Terrain, camera: Camera, ortho: np.ndarray | None = None,
                 ortho_bounds=None, crop_m: float | None = 400.0, min_wavelength_m: float | None = None):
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
        gsd100 = 100.0 / camera.focal_px
        self.prog["min_wl"].value = float(min_wavelength_m or 3.0 * gsd100)
        if ortho is not None:
            o = np.ascontiguousarray(ortho[..., :3]).astype("u1")
            tex = ctx.texture((o.shape[1], o.shape[0]), 3, o.tobytes())
            tex.build_mipmaps()
            tex.use(0)
            ox0, oy0, ox1, oy1 = ortho_bounds
            self.prog["ortho_box"].value = (ox0 - self.origin[0], oy0 - self.origin[1], 1.0 / (ox1 - ox0),
                                            1.0 / (oy1 - oy0))
            self.prog["has_ortho"].value = 1
            self.prog["ortho"].value = 0
        else:
            self.prog["has_ortho"].value = 0
            self.prog["ortho_box"].value = (0.0, 0.0, 1.0, 1.0)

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

    def render(self, position, world_from_camera) -> np.ndarray:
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
