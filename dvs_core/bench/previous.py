"""The single-threaded renderer the parallel one replaced, kept callable as the baseline of
``dvs bench render`` and ``dvs bench loop`` ("previous" columns) and as the reference of the same-image tests.

:class:`PreviousRenderer` is :class:`~dvs_core.world.renderer.Renderer` with that renderer's two kernels,
the single-threaded z-buffer (every face clipped, then its whole screen box tested pixel by pixel) and
the single-threaded texture pass (mip-level constants recomputed per sample), and its per-frame steps
(object mask always computed, camera noise drawn after the kernels).  Do not optimise these: they are
the figures the new renderer is compared with.
"""

from __future__ import annotations

from functools import cached_property

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.world.lighting import Lighting
from dvs_core.world.raster import _affine, _cross
from dvs_core.world.renderer import Frame, Renderer, _check_pose, _with_object_index

__all__ = ["PreviousRenderer"]


@numba.njit(cache=True)
def _rasterise(verts, faces, K, kinv, width, height, near, zbuf, tri, bary):  # type: ignore[no-untyped-def]
    poly = np.empty((6, 3))
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        zmax = max(verts[i0, 2], verts[i1, 2], verts[i2, 2])
        if zmax < near:
            continue
        # clip the triangle against z = near (Sutherland–Hodgman) for its screen bounding box
        m = 0
        idx = (i0, i1, i2)
        for k in range(3):
            a = idx[k]
            b = idx[(k + 1) % 3]
            za, zb = verts[a, 2], verts[b, 2]
            if za >= near:
                poly[m, 0], poly[m, 1], poly[m, 2] = verts[a, 0], verts[a, 1], za
                m += 1
            if (za >= near) != (zb >= near):
                s = (near - za) / (zb - za)
                poly[m, 0] = verts[a, 0] + s * (verts[b, 0] - verts[a, 0])
                poly[m, 1] = verts[a, 1] + s * (verts[b, 1] - verts[a, 1])
                poly[m, 2] = near
                m += 1
        umin, umax, vmin, vmax = np.inf, -np.inf, np.inf, -np.inf
        for k in range(m):
            x, y, z = poly[k, 0] / poly[k, 2], poly[k, 1] / poly[k, 2], 1.0
            pu = K[0, 0] * x + K[0, 1] * y + K[0, 2] * z
            pv = K[1, 1] * y + K[1, 2] * z
            umin, umax = min(umin, pu), max(umax, pu)
            vmin, vmax = min(vmin, pv), max(vmax, pv)
        c0 = max(0, int(np.ceil(umin)))
        c1 = min(width - 1, int(np.floor(umax)))
        r0 = max(0, int(np.ceil(vmin)))
        r1 = min(height - 1, int(np.floor(vmax)))
        if c0 > c1 or r0 > r1:
            continue
        ax, ay, az = verts[i0, 0], verts[i0, 1], verts[i0, 2]
        bx, by, bz = verts[i1, 0], verts[i1, 1], verts[i1, 2]
        cx, cy, cz = verts[i2, 0], verts[i2, 1], verts[i2, 2]
        nx, ny, nz = _cross(bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az)
        num = ax * nx + ay * ny + az * nz
        if num == 0.0:  # the triangle's plane passes through the camera centre
            continue
        e0 = _affine(*_cross(bx, by, bz, cx, cy, cz), kinv)
        e1 = _affine(*_cross(cx, cy, cz, ax, ay, az), kinv)
        e2 = _affine(*_cross(ax, ay, az, bx, by, bz), kinv)
        dn = _affine(nx, ny, nz, kinv)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                den = dn[0] * c + dn[1] * r + dn[2]
                if den == 0.0:
                    continue
                w0 = (e0[0] * c + e0[1] * r + e0[2]) / den
                w1 = (e1[0] * c + e1[1] * r + e1[2]) / den
                w2 = (e2[0] * c + e2[1] * r + e2[2]) / den
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = num / den
                if z < near or z >= zbuf[r, c]:
                    continue
                zbuf[r, c] = z
                tri[r, c] = f
                bary[r, c, 0] = w1
                bary[r, c, 1] = w2


@numba.njit(cache=True, inline="always")
def _bilinear(tex, nch, first, w, h, inv_w, inv_h, x, y):  # type: ignore[no-untyped-def]
    x -= np.floor(x * inv_w) * w
    y -= np.floor(y * inv_h) * h
    x0, y0 = min(int(x), w - 1), min(int(y), h - 1)
    fx, fy = x - x0, y - y0
    x1 = x0 + 1 if x0 + 1 < w else 0
    y1 = y0 + 1 if y0 + 1 < h else 0
    a, b = (first + y0 * w + x0) * nch, (first + y0 * w + x1) * nch
    c, d = (first + y1 * w + x0) * nch, (first + y1 * w + x1) * nch
    w00, w01, w10, w11 = (1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy
    c0 = w00 * tex[a] + w01 * tex[b] + w10 * tex[c] + w11 * tex[d]
    if nch == 1:
        return c0, 0.0, 0.0
    c1 = w00 * tex[a + 1] + w01 * tex[b + 1] + w10 * tex[c + 1] + w11 * tex[d + 1]
    c2 = w00 * tex[a + 2] + w01 * tex[b + 2] + w10 * tex[c + 2] + w11 * tex[d + 2]
    return c0, c1, c2


@numba.njit(cache=True, inline="always")
def _level(tex, nch, meta, k, lv, u, v):  # type: ignore[no-untyped-def]
    w, h = meta[k, lv, 1], meta[k, lv, 2]
    s = 1.0 / (1 << lv)
    x, y = (u * meta[k, 0, 1] - 0.5) * s, ((1.0 - v) * meta[k, 0, 2] - 0.5) * s
    return _bilinear(tex, nch, meta[k, lv, 0], w, h, 1.0 / w, 1.0 / h, x, y)


@numba.njit(cache=True)
def _texture(tri, bary, zbuf, faces, uv, face_n, texdens, face_obj, kinv, focal, tex, meta, out):  # type: ignore[no-untyped-def]
    """Trilinear mip-mapped texture value of each pixel's hit into ``out`` (H·W, channels).

    UV is the barycentric blend of the vertex UVs (trimesh convention, v up).  The mip level is
    log2 of the pixel's footprint in texels: texel density × z‖d‖ / (focal √cos θ), θ between the
    ray d and the face normal (the geometric mean of the footprint's two axes).
    """
    height, width = tri.shape
    nch = out.shape[1]
    for r in range(height):
        dy = kinv[1, 1] * r + kinv[1, 2]
        for c in range(width):
            f = tri[r, c]
            if f < 0:
                continue
            b1, b2 = bary[r, c, 0], bary[r, c, 1]
            b0 = 1.0 - b1 - b2
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            u = b0 * uv[i0, 0] + b1 * uv[i1, 0] + b2 * uv[i2, 0]
            v = b0 * uv[i0, 1] + b1 * uv[i1, 1] + b2 * uv[i2, 1]
            dx = kinv[0, 0] * c + kinv[0, 1] * r + kinv[0, 2]
            dn2 = dx * dx + dy * dy + 1.0
            dn = np.sqrt(dn2)
            ndotd = max(abs(face_n[f, 0] * dx + face_n[f, 1] * dy + face_n[f, 2]), 0.05 * dn)
            scale = texdens[f] * zbuf[r, c] / focal
            lod = 0.5 * np.log2(max(scale * scale * dn2 * dn / ndotd, 1.0))  # footprint² = scale² ‖d‖³/|nᵀd|
            k = face_obj[f]
            top = meta[k, 0, 3] - 1
            lod = min(lod, float(top))
            lv = min(int(lod), max(top - 1, 0))
            c0, c1, c2 = _level(tex, nch, meta, k, lv, u, v)
            if top > 0:
                t = lod - lv
                d0, d1, d2 = _level(tex, nch, meta, k, lv + 1, u, v)
                c0, c1, c2 = c0 + t * (d0 - c0), c1 + t * (d1 - c1), c2 + t * (d2 - c2)
            p = r * width + c
            out[p, 0] = c0
            if nch == 3:
                out[p, 1] = c1
                out[p, 2] = c2


class PreviousRenderer(Renderer):
    """:class:`Renderer` with the kernels and the per-frame steps of the single-threaded renderer."""

    _PAD = False  # that commit's texture layout: levels packed without their wrap-around row and column

    @cached_property
    def _fnorm(self) -> NDArray[np.float64]:
        """Unit face normals in the world (F, 3): that commit's texture pass reads them (the current one
        takes the normals from the rasteriser's face coefficients)."""
        return np.concatenate(
            [np.asarray(o.mesh.face_normals) @ o.T_wo[:3, :3].T for o in self.scene.objects]
        )

    def render(
        self,
        T_wc: NDArray[np.float64],
        *,
        lighting: Lighting | None = None,
        color: bool = False,
        noise_sigma: float = 0.0,
        quantise: bool = True,
        rng: np.random.Generator | None = None,
    ) -> Frame:
        """That commit's steps: the object mask always, the noise after the kernels, copies."""
        T_wc = _check_pose(T_wc)
        if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
            raise ValueError(f"noise_sigma must be non-negative, got {noise_sigma}")
        lighting = Lighting.uniform() if lighting is None else lighting
        if self.supersample == 1:
            image, depth, tri = self._shade(T_wc, self.camera, lighting, color)
            depth, obj = _with_object_index(depth, tri, self._face_obj)
        else:
            big, _, _ = self._shade(T_wc, self.camera.scaled(self.supersample), lighting, color)
            small = cv2.resize(big, self.camera.size, interpolation=cv2.INTER_AREA)
            image = np.asarray(small, dtype=np.float32)
            depth, obj = self.depth(T_wc)
        image = image.reshape(self.camera.height, self.camera.width, -1)
        image = image if color else image[..., 0]
        if noise_sigma > 0:
            rng = np.random.default_rng() if rng is None else rng
            image = image + rng.normal(0.0, noise_sigma, image.shape).astype(np.float32)
        image = np.clip(image, 0.0, 255.0)
        if quantise:
            image = np.rint(image)
        return Frame(image.astype(np.float32), T_wc, self.camera, lambda: (depth, obj))

    def _rasterise(self, verts_cam: NDArray[np.float64], camera: Camera) -> tuple:
        h, w = camera.height, camera.width
        zbuf, tri, bary = np.full((h, w), np.inf), np.full((h, w), -1, np.int32), np.zeros((h, w, 2))
        K = np.ascontiguousarray(camera.K, dtype=np.float64)
        _rasterise(verts_cam, self._faces, K, np.linalg.inv(K), w, h, self.near, zbuf, tri, bary)
        return zbuf, tri, bary

    def _barycentrics(self, tri: NDArray[np.int32], bary: NDArray[np.float64]) -> NDArray[np.float64]:
        return bary  # that commit's rasteriser stored them per pixel

    def _sample(self, raster, R, camera, tex, image) -> None:  # type: ignore[no-untyped-def]
        zbuf, tri, bary = raster
        _texture(
            tri, bary, zbuf, self._faces, self._uv, self._fnorm @ R, self._texdens, self._face_obj,
            camera.K_inv, float(np.sqrt(camera.au * camera.av)), tex, self._tex_meta, image,
        )  # fmt: skip
