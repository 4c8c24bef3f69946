"""Renderer: the images a real camera would see of a :class:`~dvs_core.world.scene.Scene`.

Pipeline per frame: camera-frame vertices → numba z-buffer rasteriser (exact ray/triangle depth and
face per pixel, :mod:`dvs_core.world.raster`) → texel coordinates from the face's perspective-correct
affine coefficients → trilinear mip-mapped texture sampling (level from the texel footprint of the
pixel, so minified textures do not alias) → lighting (:mod:`dvs_core.world.lighting`) → optional k×k
supersampling (area average) → grey conversion, Gaussian noise and 8-bit quantisation.  The scene is
frozen when the renderer is built.  Under uniform lighting a frame is two passes on both cores
(:mod:`dvs_core.world.parallel`): the faces' set-up (:func:`_faces`), then each band of rows
z-buffered, textured and finished in turn (:func:`_frame`).  The images equal those of the
single-threaded renderer (:mod:`dvs_core.bench.previous`) to ≤ 1 grey and ≤ 0.01 grey RMS (the same quantities
rounded in another order; tests/world), depth and mask bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.world.lighting import GREY_WEIGHTS, Lighting
from dvs_core.world.noise import finish, finish_rows
from dvs_core.world.parallel import BAND, run_parts
from dvs_core.world.raster import _setup, barycentrics, bins, scan, scan_band, warm_up
from dvs_core.world.scene import Scene

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

__all__ = ["Frame", "Renderer"]


@dataclass
class Frame:
    """One rendered image with its ground truth (depth and mask are for tests and telemetry only).

    Depth and mask are worked out when first read (``truth`` returns the depth and the object index
    per pixel): a closed loop that only needs the image does not pay for them.
    """

    image: F32  # (H, W) grey or (H, W, 3) RGB, values in [0, 255]
    T_wc: F64
    camera: Camera
    truth: Callable[[], tuple[F64, NDArray[np.int32]]] = field(repr=False)

    @cached_property
    def _truth(self) -> tuple[F64, NDArray[np.int32]]:
        return self.truth()

    @property
    def depth(self) -> F64:
        """(H, W) camera-frame z, np.inf where no surface."""
        return self._truth[0]

    @property
    def mask(self) -> NDArray[np.bool_]:
        """(H, W): the object of interest (scene.objects[0]) is visible."""
        return self._truth[1] == 0


def _mip_pyramid(texture: NDArray[np.uint8]) -> list[F32]:
    """Mip levels by Gaussian pyrDown (5-tap binomial, wrapping).  pyrDown keeps every even sample, so
    texel i of level k is centred on level-0 texel 2^k·i (not on 2^k(i + ½) − ½ as for 2×2 averaging):
    :func:`_texture` maps UV to level-k texels accordingly, else minified views shift by up to ½ pixel."""
    levels = [texture.astype(np.float32)]
    while min(levels[-1].shape[:2]) > 8:
        levels.append(np.asarray(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_WRAP), dtype=np.float32))
    return levels


def _pack(pyramids: list[list[F32]], pad: bool = True) -> tuple[F32, NDArray[np.int64]]:
    """All mip levels of all RGB textures in one flat float32 buffer, and the table
    meta[object, level] = (first texel, width, height, number of levels, 1 if both sides are powers of 2).

    With ``pad`` a level of w × h texels is stored as (h + 1) × (w + 1): its first column repeated after
    its last and its first row after its last, so that a bilinear lookup's right and lower neighbours
    are always the next texel and the next row (:func:`_bilinear`, no wrap test)."""
    depth = max(len(p) for p in pyramids)
    meta = np.zeros((len(pyramids), depth, 5), np.int64)
    chunks, offset = [], 0
    for k, pyramid in enumerate(pyramids):
        for level, img in enumerate(pyramid):
            h, w = img.shape[:2]
            meta[k, level] = (offset, w, h, len(pyramid), (w & (w - 1)) == 0 and (h & (h - 1)) == 0)
            if pad:
                img = np.concatenate([img, img[:, :1]], axis=1)
                img = np.concatenate([img, img[:1]], axis=0)
            chunks.append(img.ravel())
            offset += img.shape[0] * img.shape[1]
    return np.concatenate(chunks), meta


@numba.njit(cache=True, inline="always")
def _bilinear(tex, nch, first, w, h, inv_w, inv_h, pow2, x, y):  # type: ignore[no-untyped-def]
    """Bilinear texel value at (x, y) (texel centres at integers), wrapping around, of a level packed
    with padding (:func:`_pack`); (c0, c1, c2) with c1 = c2 = 0 for a one-channel texture.

    x mod w is x − ⌊x/w⌋ w; when w is a power of two, 1/w and that difference are exact, so the
    integer part is ⌊x⌋ & (w − 1) and the fraction x − ⌊x⌋: the same bits with fewer operations.
    The indices are unsigned: numba then skips its negative-index test on every load."""
    if pow2:
        xf, yf = np.floor(x), np.floor(y)
        fx, fy = x - xf, y - yf
        x0, y0 = int(xf) & (w - 1), int(yf) & (h - 1)
    else:
        x -= np.floor(x * inv_w) * w
        y -= np.floor(y * inv_h) * h
        x0, y0 = min(int(x), w - 1), min(int(y), h - 1)
        fx, fy = x - x0, y - y0
    a = np.uint64((first + y0 * (w + 1) + x0) * nch)
    b = a + np.uint64(nch)
    c = a + np.uint64((w + 1) * nch)
    d = c + np.uint64(nch)
    w00, w01, w10, w11 = (1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy
    c0 = w00 * tex[a] + w01 * tex[b] + w10 * tex[c] + w11 * tex[d]
    if nch == 1:
        return c0, 0.0, 0.0
    a, b, c, d = a + np.uint64(1), b + np.uint64(1), c + np.uint64(1), d + np.uint64(1)
    c1 = w00 * tex[a] + w01 * tex[b] + w10 * tex[c] + w11 * tex[d]
    a, b, c, d = a + np.uint64(1), b + np.uint64(1), c + np.uint64(1), d + np.uint64(1)
    c2 = w00 * tex[a] + w01 * tex[b] + w10 * tex[c] + w11 * tex[d]
    return c0, c1, c2


def _level_table(meta: NDArray[np.int64]) -> F64:
    """Per (object, level) the floats of :func:`_texture`: (1/w, 1/h, 2^−level, W, H), W × H level 0."""
    table = np.zeros((*meta.shape[:2], 5))
    used = meta[..., 1] > 0
    table[..., 0][used] = 1.0 / meta[..., 1][used]
    table[..., 1][used] = 1.0 / meta[..., 2][used]
    table[..., 2] = 2.0 ** -np.arange(meta.shape[1])
    table[..., 3:] = meta[:, :1, 1:3]
    return table


@numba.njit(cache=True, inline="always")
def _params(meta, table, k, lv):  # type: ignore[no-untyped-def]
    """(first texel, w, h, 1/w, 1/h, power of two) of level ``lv`` of texture ``k`` (:func:`_bilinear`)."""
    return meta[k, lv, 0], meta[k, lv, 1], meta[k, lv, 2], table[k, lv, 0], table[k, lv, 1], meta[k, lv, 4]


_LOG2_TERMS = tuple(2.0 / (k * np.log(2.0)) for k in (1, 3, 5, 7, 9, 11))
"""log2 m = (2/ln 2)(s + s³/3 + … + s¹¹/11) + O(s¹³), s = (m − 1)/(m + 1): for m in [√½, √2], |s| ≤ 0.172,
the error is below 3e-11, 7e-12 in the mip level (:func:`_log2_row`)."""


@numba.njit(cache=True, inline="always")
def _log2_row(bits, mant, mant_bits, out, n):  # type: ignore[no-untyped-def]
    """out[:n] = log2 x[:n] for finite x ≥ 1 given as their bits (``bits``); ``mant`` is scratch (its
    bits ``mant_bits``).

    The exponent and the mantissa m ∈ [1, 2) come from the bits, then the series of ``_LOG2_TERMS`` on
    m or m/2, in straight-line loops over separate arrays: the compiler vectorises the series (packed
    divisions and FMAs, given :func:`_texture_band`'s ``error_model="numpy"``, no zero-division test);
    libm's log2, one call a pixel, was a quarter of the texture pass."""
    t1, t3, t5, t7, t9, t11 = _LOG2_TERMS
    for c in range(n):
        b = bits[c]
        out[c] = np.float64(np.int64(b >> np.uint64(52)) - 1023)
        mant_bits[c] = (b & np.uint64(0x000FFFFFFFFFFFFF)) | np.uint64(0x3FF0000000000000)
    for c in range(n):
        m = mant[c]
        big = m > 1.4142135623730951
        m = 0.5 * m if big else m
        s = (m - 1.0) / (m + 1.0)
        s2 = s * s
        poly = s * (t1 + s2 * (t3 + s2 * (t5 + s2 * (t7 + s2 * (t9 + s2 * t11)))))
        out[c] += poly + (1.0 if big else 0.0)


@numba.njit(cache=True, nogil=True)
def _faces(  # type: ignore[no-untyped-def]
    verts, faces, K, kinv, width, height, near, coef, box, face_uv, texdens, face_obj, table, focal,
    part, parts,
):  # fmt: skip
    """The rasteriser's set-up of this part's faces (:func:`~dvs_core.world.raster._setup`, coef[:, :13]),
    then each visible face's texture coefficients (:func:`_texture_band`), all affine in the pixel (c, r)
    over the denominator dᵀn = coef[9:12]·(c, r, 1):

    coef[13:16], coef[16:19]: the level-0 texel coordinates X = u·W − ½ and Y = (1 − v)·H − ½ times dᵀn.
    With the barycentrics b_i = n_i / dᵀn, u = t0 + b1 (t1 − t0) + b2 (t2 − t0) (t_i the vertex UVs), so
    X·dᵀn = (t0·W − ½) dᵀn + W (t1 − t0) n_1 + W (t2 − t0) n_2 (n_i = coef[3i:3i+3]·(c, r, 1)), and Y alike.
    coef[19] = (texel density × v0ᵀn / focal)⁴ and coef[20] = 1/‖n‖² for the mip level: the depth is
    z = v0ᵀn / dᵀn and the cosine n̂ᵀd = dᵀn / ‖n‖, n = coef[9:12] K the face's unnormalised normal."""
    _setup(verts, faces, K, kinv, width, height, near, coef, box, part, parts)
    n_faces = faces.shape[0]
    for f in range(n_faces * part // parts, n_faces * (part + 1) // parts):
        if box[f, 0] > box[f, 1]:
            continue
        e, t = coef[f], face_uv[f]
        k = face_obj[f]
        W, H = table[k, 0, 3], table[k, 0, 4]
        x0, x1, x2 = t[0, 0] * W - 0.5, W * (t[1, 0] - t[0, 0]), W * (t[2, 0] - t[0, 0])
        y0, y1, y2 = (1.0 - t[0, 1]) * H - 0.5, -H * (t[1, 1] - t[0, 1]), -H * (t[2, 1] - t[0, 1])
        for j in range(3):
            e[13 + j] = x0 * e[9 + j] + x1 * e[3 + j] + x2 * e[6 + j]
            e[16 + j] = y0 * e[9 + j] + y1 * e[3 + j] + y2 * e[6 + j]
        g = texdens[f] * e[12] / focal
        e[19] = (g * g) * (g * g)
        n2 = 0.0
        for j in range(3):
            n = e[9] * K[0, j] + e[10] * K[1, j] + e[11] * K[2, j]
            n2 += n * n
        e[20] = 1.0 / n2


@numba.njit(cache=True)
def _rows(width):  # type: ignore[no-untyped-def]
    """Scratch rows of :func:`_texture_band`: X, Y, footprint⁴, the log2 scratch (:func:`_log2_row`),
    level, object."""
    fp, mant = np.empty(width), np.empty(width)
    xs, ys, lods = np.empty(width), np.empty(width), np.empty(width)
    return xs, ys, fp, fp.view(np.uint64), mant, mant.view(np.uint64), lods, np.empty(width, np.int64)


@numba.njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")  # FMAs, no zero-division test
def _texture_band(tri, coef, face_obj, kinv, tex, meta, table, out, b, rows):  # type: ignore[no-untyped-def]
    """Trilinear mip-mapped texture value of each pixel's hit into ``out`` (H·W, channels; 0 where no
    hit) over band b's rows, with the per-face coefficients of :func:`_faces`.

    UV is the barycentric blend of the vertex UVs (trimesh convention, v up): the level-0 texel
    coordinates X = u·W − ½, Y = (1 − v)·H − ½ (texel centres at UV (i + ½)/W) are coef[13:16] and
    coef[16:19] over dᵀn, one reciprocal a pixel.  The mip level is log2 of the pixel's footprint in
    texels: texel density × z‖d‖ / (focal √cos θ), θ between the ray d and the face normal (the
    geometric mean of the footprint's two axes), cos θ at least 0.05; as ¼ log2 of footprint⁴ =
    coef[19] ‖d‖⁶ / ((dᵀn)⁴ max((dᵀn)² coef[20], 0.0025 ‖d‖²)) it needs no square root.  Level-l texel i
    sits on level-0 texel 2^l·i (pyrDown, :func:`_mip_pyramid`), so the level-l coordinate is X/2^l,
    and half that on level l + 1.  Each row goes in three loops: where to sample, the levels
    (:func:`_log2_row`), the lookups: short independent iterations that the core overlaps.
    """
    height, width = tri.shape
    nch = out.shape[1]
    xs, ys, fp, bits, mant, mant_bits, lods, obj = rows
    for r in range(b * BAND, min((b + 1) * BAND, height)):
        dy = kinv[1, 1] * r + kinv[1, 2]
        for c in range(width):
            f = tri[r, c]
            if f < 0:
                obj[c], fp[c] = -1, 1.0
                continue
            e = coef[f]
            den = e[9] * c + e[10] * r + e[11]
            inv = 1.0 / den
            xs[c] = (e[13] * c + e[14] * r + e[15]) * inv
            ys[c] = (e[16] * c + e[17] * r + e[18]) * inv
            dx = kinv[0, 0] * c + kinv[0, 1] * r + kinv[0, 2]
            dn2 = dx * dx + dy * dy + 1.0
            inv2 = inv * inv
            fp[c] = max(e[19] * inv2 * inv2 * dn2 * dn2 * dn2 / max(den * den * e[20], 0.0025 * dn2), 1.0)
            obj[c] = face_obj[f]
        _log2_row(bits, mant, mant_bits, lods, width)
        for c in range(width):
            p = r * width + c
            k = obj[c]
            if k < 0:
                for j in range(nch):
                    out[p, j] = 0.0
                continue
            top = meta[k, 0, 3] - 1
            lod = min(0.25 * lods[c], float(top))
            lv = min(int(lod), max(top - 1, 0))
            s = table[k, lv, 2]
            x, y = xs[c] * s, ys[c] * s
            first, w, h, inv_w, inv_h, pow2 = _params(meta, table, k, lv)
            c0, c1, c2 = _bilinear(tex, nch, first, w, h, inv_w, inv_h, pow2, x, y)
            if top > 0:
                a = lod - lv
                first, w, h, inv_w, inv_h, pow2 = _params(meta, table, k, lv + 1)
                d0, d1, d2 = _bilinear(tex, nch, first, w, h, inv_w, inv_h, pow2, 0.5 * x, 0.5 * y)
                c0, c1, c2 = c0 + a * (d0 - c0), c1 + a * (d1 - c1), c2 + a * (d2 - c2)
            out[p, 0] = c0
            if nch == 3:
                out[p, 1] = c1
                out[p, 2] = c2


@numba.njit(cache=True, nogil=True)
def _texture(tri, coef, face_obj, kinv, tex, meta, table, out, part, parts):  # type: ignore[no-untyped-def]
    """:func:`_texture_band` over this part's bands (b ≡ part mod parts, :mod:`dvs_core.world.parallel`)."""
    rows = _rows(tri.shape[1])
    for b in range(part, (tri.shape[0] + BAND - 1) // BAND, parts):
        _texture_band(tri, coef, face_obj, kinv, tex, meta, table, out, b, rows)


@numba.njit(cache=True, nogil=True)
def _frame(  # type: ignore[no-untyped-def]
    coef, box, start, order, near, zbuf, tri, face_obj, kinv, tex, meta, table, out, image, sigma, seed,
    quantise, part, parts,
):  # fmt: skip
    """A whole frame of uniform lighting in one pass over this part's bands: each band z-buffered
    (:func:`~dvs_core.world.raster.scan_band`), textured (:func:`_texture_band`) and finished — noise,
    clipping, rounding on ``image``, ``out`` seen as (H, W·channels)
    (:func:`~dvs_core.world.noise.finish_rows`) — while its rows are in the cache; one hand-off to the
    helper thread instead of three.  (numba's cache of this function and of :func:`_faces` does not see
    edits to raster.py or noise.py: touch this file, or clear its __pycache__, after changing them.)"""
    height = zbuf.shape[0]
    rows = _rows(zbuf.shape[1])
    for b in range(part, (height + BAND - 1) // BAND, parts):
        scan_band(coef, box, start, order, near, zbuf, tri, b)
        _texture_band(tri, coef, face_obj, kinv, tex, meta, table, out, b, rows)
        finish_rows(image, sigma, seed, quantise, b * BAND, min((b + 1) * BAND, height))


class Renderer:
    """Renders a scene seen by ``camera`` (the TRUE intrinsics) from any pose ``T_wc``.

    ``supersample`` = k renders at k× the resolution and area-averages (anti-aliasing); depth and
    mask are always exact at the pixel centres.  ``compile_seconds`` is the JIT warm-up time (first
    run: compilation; later runs: numba's on-disk cache).
    """

    _PAD = True
    """Mip levels packed with their wrap-around row and column (:func:`_pack`)."""

    def __init__(self, scene: Scene, camera: Camera, *, supersample: int = 1, near: float = 1e-3) -> None:
        if int(supersample) != supersample or supersample < 1:
            raise ValueError(f"supersample must be a positive integer, got {supersample}")
        if not near > 0:
            raise ValueError(f"near must be positive, got {near}")
        self.scene, self.camera, self.supersample, self.near = scene, camera, int(supersample), float(near)
        verts, faces, uv, vnorm, dens, obj = [], [], [], [], [], []
        offset = 0
        for k, o in enumerate(scene.objects):
            R = o.T_wo[:3, :3]
            v = o.world_vertices()
            f = np.asarray(o.mesh.faces, dtype=np.int64)
            t = o.uv
            verts.append(v)
            faces.append(f + offset)
            uv.append(t)
            vnorm.append(np.asarray(o.mesh.vertex_normals) @ R.T)
            h, w = o.texture.shape[:2]
            duv = t[f[:, 1:]] - t[f[:, :1]]
            uv_area = 0.5 * np.abs(duv[:, 0, 0] * duv[:, 1, 1] - duv[:, 0, 1] * duv[:, 1, 0]) * w * h
            dens.append(np.sqrt(uv_area / np.maximum(o.mesh.area_faces, 1e-300)))
            obj.append(np.full(len(f), k, dtype=np.int32))
            offset += len(v)
        self._verts = np.concatenate(verts)
        self._faces = np.concatenate(faces).astype(np.int32)
        self._uv = np.concatenate(uv)
        self._face_uv = np.ascontiguousarray(self._uv[self._faces])  # (F, 3, 2)
        self._vnorm = np.concatenate(vnorm)
        self._texdens = np.concatenate(dens)
        self._face_obj = np.concatenate(obj)
        self._tex, self._tex_meta = _pack([_mip_pyramid(o.texture) for o in scene.objects], self._PAD)
        self._tex_table = _level_table(self._tex_meta)
        self._grey = self._tex.reshape(-1, 3) @ GREY_WEIGHTS.astype(np.float32)  # same mip layout
        t0 = time.perf_counter()
        warm_up()
        for color in (False, True):
            self._shade(np.eye(4), Camera.centred(4, 4, 4.0), Lighting.uniform(), color)
            self._draw(np.eye(4), Camera.centred(4, 4, 4.0), color, 0.5, 1, True)
        self.compile_seconds = time.perf_counter() - t0

    def _raster(self, T_wc: F64, camera: Camera) -> tuple[F64, NDArray[np.int32], F64]:
        R, t = T_wc[:3, :3], T_wc[:3, 3]
        return self._rasterise((self._verts - t) @ R, camera)  # Rᵀ (X − t)

    def _rasterise(self, verts_cam: F64, camera: Camera) -> tuple[F64, NDArray[np.int32], F64]:
        coef, box = self._set_up(verts_cam, camera)
        return (*scan(coef, box, camera.width, camera.height, self.near), coef)

    def _set_up(self, verts_cam: F64, camera: Camera) -> tuple[F64, NDArray[np.int64]]:
        """Per face: the rasteriser's and the texture pass's coefficients, the screen box (:func:`_faces`)."""
        coef, box = np.empty((len(self._faces), 21)), np.empty((len(self._faces), 4), np.int64)
        K = np.ascontiguousarray(camera.K, dtype=np.float64)
        run_parts(
            _faces, np.ascontiguousarray(verts_cam), self._faces, K, camera.K_inv, camera.width,
            camera.height, self.near, coef, box, self._face_uv, self._texdens, self._face_obj,
            self._tex_table, float(np.sqrt(camera.au * camera.av)),
        )  # fmt: skip
        return coef, box

    def _draw(
        self, T_wc: F64, camera: Camera, color: bool, sigma: float, seed: int, quantise: bool
    ) -> tuple[F32, F64, NDArray[np.int32]]:
        """The finished image (H·W, channels) of uniform lighting, its depth and triangle per pixel, in two
        passes on both cores: the faces' set-up, then every band of rows start to end (:func:`_frame`)."""
        R, t = T_wc[:3, :3], T_wc[:3, 3]
        coef, box = self._set_up((self._verts - t) @ R, camera)
        h, w = camera.height, camera.width
        zbuf, tri = np.empty((h, w)), np.empty((h, w), np.int32)
        out = np.empty((h * w, 3 if color else 1), np.float32)
        run_parts(
            _frame, coef, box, *bins(box, h), self.near, zbuf, tri, self._face_obj, camera.K_inv,
            self._tex if color else self._grey, self._tex_meta, self._tex_table, out, out.reshape(h, -1),
            float(sigma), np.uint64(seed), bool(quantise),
        )  # fmt: skip
        return out, zbuf, tri

    def _barycentrics(self, tri: NDArray[np.int32], coef: F64) -> F64:
        """(H, W, 2) barycentrics (b1, b2) of the pixels' hits, from the rasteriser's face coefficients."""
        return barycentrics(coef, tri)

    def _sample(self, raster, R, camera, tex, image) -> None:  # type: ignore[no-untyped-def]
        """Texture of every pixel's hit into ``image`` (H·W, channels) (:func:`_texture`); ``raster`` is
        :meth:`_raster`'s (depth, triangle, coefficients) of the pose of rotation R."""
        _, tri, coef = raster
        meta, table = self._tex_meta, self._tex_table
        run_parts(_texture, tri, coef, self._face_obj, camera.K_inv, tex, meta, table, image)

    def depth(self, T_wc: F64) -> tuple[F64, NDArray[np.int32]]:
        """Exact depth (np.inf where empty) and object index (−1) at the pixel centres of ``camera``."""
        zbuf, tri, _ = self._raster(_check_pose(T_wc), self.camera)
        return _with_object_index(zbuf, tri, self._face_obj)

    def _shade(
        self, T_wc: F64, camera: Camera, lighting: Lighting, color: bool
    ) -> tuple[F32, F64, NDArray[np.int32]]:
        """Image (H, W, 3) RGB or (H, W, 1) grey of ``camera``'s view, its depth and triangle per pixel.

        Without colour gains or mixing, grey images sample the grey mip pyramid (one channel instead of
        three), which equals the grey of the RGB image because shading and sampling are linear.
        """
        raster = self._raster(T_wc, camera)
        zbuf, tri, coef = raster
        R = T_wc[:3, :3]
        M = lighting.channel_matrix()
        mixed = not np.array_equal(M, np.eye(3))
        rgb = color or mixed
        image = np.zeros((camera.height * camera.width, 3 if rgb else 1), np.float32)
        self._sample(raster, R, camera, self._tex if rgb else self._grey, image)
        nch = 3 if color else 1
        if lighting.is_uniform:
            return image.reshape(camera.height, camera.width, nch), zbuf, tri
        idx = np.flatnonzero(tri.ravel() >= 0)
        colours = image[idx]
        add = None
        if lighting.needs_geometry:
            faces_hit = self._faces[tri.ravel()[idx]]
            b = self._barycentrics(tri, coef).reshape(-1, 2)[idx]
            normals = (
                (1.0 - b[:, :1] - b[:, 1:]) * self._vnorm[faces_hit[:, 0]]
                + b[:, :1] * self._vnorm[faces_hit[:, 1]]
                + b[:, 1:] * self._vnorm[faces_hit[:, 2]]
            )
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            pix = np.stack([idx % camera.width, idx // camera.width], axis=1)
            points = camera.backproject(pix, zbuf.ravel()[idx]) @ R.T + T_wc[:3, 3]
            mult, add = lighting.shade(points, normals, T_wc[:3, 3])
            colours = colours * mult[:, None].astype(np.float32)
        if mixed:
            colours = colours @ M.T.astype(np.float32)
        if rgb and not color:
            colours = colours @ GREY_WEIGHTS[:, None].astype(np.float32)
        colours = colours * np.float32(lighting.gain) + np.float32(lighting.bias)
        if add is not None:
            colours += add[:, None].astype(np.float32)
        out = np.zeros((camera.height * camera.width, nch), np.float32)
        out[idx] = colours
        return out.reshape(camera.height, camera.width, nch), zbuf, tri

    def render(
        self,
        T_wc: F64,
        *,
        lighting: Lighting | None = None,
        color: bool = False,
        noise_sigma: float = 0.0,
        quantise: bool = True,
        rng: np.random.Generator | None = None,
    ) -> Frame:
        """The image seen from ``T_wc`` (camera → world) with its depth and object mask.

        grey = 0.299 R + 0.587 G + 0.114 B; then Gaussian noise of σ = ``noise_sigma`` grey levels
        (seeded by one draw from ``rng``, :mod:`dvs_core.world.noise`), clipping to [0, 255] and, when
        ``quantise``, rounding to integers (8-bit camera), in one pass on both cores.
        """
        T_wc = _check_pose(T_wc)
        if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
            raise ValueError(f"noise_sigma must be non-negative, got {noise_sigma}")
        lighting = Lighting.uniform() if lighting is None else lighting
        seed = 0
        if noise_sigma > 0:  # one draw from rng per frame: the seed of this frame's noise (noise.py)
            rng = np.random.default_rng() if rng is None else rng
            seed = int(rng.integers(0, 2**63))
        fused = self.supersample == 1 and lighting.is_uniform  # finished in the one pass over the rows
        if fused:
            image, depth, tri = self._draw(T_wc, self.camera, color, noise_sigma, seed, quantise)
            truth = partial(_with_object_index, depth, tri, self._face_obj)
        elif self.supersample == 1:
            image, depth, tri = self._shade(T_wc, self.camera, lighting, color)
            truth = partial(_with_object_index, depth, tri, self._face_obj)
        else:
            big, _, _ = self._shade(T_wc, self.camera.scaled(self.supersample), lighting, color)
            small = cv2.resize(big, self.camera.size, interpolation=cv2.INTER_AREA)
            image = np.asarray(small, dtype=np.float32)
            truth = partial(self.depth, T_wc)
        image = np.ascontiguousarray(image.reshape(self.camera.height, self.camera.width, -1))
        image = image if color else image[..., 0]
        if not fused:
            finish(image, noise_sigma, seed, quantise)
        return Frame(image, T_wc, self.camera, truth)


def _with_object_index(
    depth: F64, tri: NDArray[np.int32], face_obj: NDArray[np.int32]
) -> tuple[F64, NDArray[np.int32]]:
    """The depth and, per pixel, the index of the object hit (−1: none)."""
    return depth, np.where(tri >= 0, face_obj[np.maximum(tri, 0)], -1)


def _check_pose(T_wc: F64) -> F64:
    T = np.asarray(T_wc, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("T_wc must be a finite 4×4 pose")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise ValueError("T_wc's rotation block is not a rotation matrix")
    return T
