"""The reference template T* ⊆ I* of (32) and its precomputed pyramid.

Pixel coordinates (u, v) have the centre of the top-left pixel at (0, 0) (docs/design.md §2).  Internally
the estimator works in *normalised template coordinates* p_n = (p − c)/s (c the centre of the region's
bounding box, s half its larger side), which keeps the SL(3), epipole and polynomial parameters well
conditioned.  Level l of the pyramid is ``cv2.pyrDown`` applied l times: level pixel p_l ↔ p = 2^l p_l.
Everything here depends on the reference image only and is computed once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.estimation.bases import PolyBasis, monomial_table, parallax_basis, surface_basis
from dvs_core.estimation.tiles import TileSums, tile_sums

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["Level", "Template", "as_channels", "gradient_stack", "normaliser"]

_GREY = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def as_channels(image: ArrayLike, color: bool, shape: tuple[int, int] | None = None) -> F32:
    """Validate an image (grey (H, W) or RGB (H, W, 3), values 0..255) → float32 (H, W[, 3]).

    With ``color`` False an RGB image is converted to grey; with ``color`` True a grey image is refused.
    """
    img = np.asarray(image)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"image must be (H, W) grey or (H, W, 3) RGB, got shape {img.shape}")
    if shape is not None and img.shape[:2] != shape:
        raise ValueError(f"image size {img.shape[:2]} differs from the reference image size {shape}")
    img = img.astype(np.float32, copy=False)
    if not np.all(np.isfinite(img)):
        raise ValueError("image contains NaN or infinite values")
    if color:
        if img.ndim != 3:
            raise ValueError("options.color is True but the image is grey")
        return np.ascontiguousarray(img)
    return np.ascontiguousarray(img @ _GREY if img.ndim == 3 else img)


def normaliser(centre: tuple[float, float], scale: float) -> F64:
    """N with p_n = N p (homogeneous): the similarity to normalised template coordinates."""
    cx, cy = centre
    return np.array([[1.0 / scale, 0.0, -cx / scale], [0.0, 1.0 / scale, -cy / scale], [0.0, 0.0, 1.0]])


def _region_mask(region: object, shape: tuple[int, int]) -> NDArray[np.bool_]:
    H, W = shape
    if isinstance(region, np.ndarray) and region.dtype == bool:
        if region.shape != shape:
            raise ValueError(f"region mask shape {region.shape} differs from the image size {shape}")
        return region.copy()
    try:
        x0, y0, w, h = (int(round(float(v))) for v in np.asarray(region, dtype=float))
    except (TypeError, ValueError):
        raise ValueError(
            "region must be a rectangle (x0, y0, w, h) or a bool mask of the image size"
        ) from None
    if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H:
        raise ValueError(f"region rectangle {(x0, y0, w, h)} is empty or outside the {W}×{H} image")
    mask = np.zeros(shape, dtype=bool)
    mask[y0 : y0 + h, x0 : x0 + w] = True
    return mask


@dataclass(frozen=True)
class Level:
    """Precomputed data of one pyramid level (all arrays over the N selected template pixels).

    ``box`` = (x0, y0, w, h) in level pixels: the patch of the current image warped each iteration.
    ``sel`` indexes the selected pixels in the flattened patch.  ``to_level`` = s / 2^l and ``origin``
    map normalised coordinates to level pixels, p_l = p_n·to_level + origin.  ``grad`` is ∇I* in
    normalised units (C, N, 2) float32; ``rho``/``rho_du``/``rho_dv`` the ρ* basis and its derivatives
    and ``phi`` the gain-surface basis at the pixels; ``rho_box`` the ρ* basis over the whole box.
    """

    index: int
    box: tuple[int, int, int, int]
    sel: NDArray[np.intp]
    pn: F64
    ref: F32
    grad: F32
    rho_box: F64
    rho: F64
    rho_du: F64
    rho_dv: F64
    phi: F64
    to_level: float
    origin: F64

    @cached_property
    def contrast(self) -> float:
        """Standard deviation of I* over the level's pixels and channels (the self-check's contrast)."""
        return float(np.std(self.ref))

    @cached_property
    def tiles(self) -> TileSums:
        """The template-only tile moments of the self-check (computed on first use)."""
        return tile_sums(self.pn, self.grad, self.ref, self.to_level)

    def subset(self, keep: NDArray[np.intp]) -> Level:
        """The level over its pixels ``keep`` (indices into its N pixels) alone: a problem (32) over them."""
        return replace(
            self,
            sel=self.sel[keep],
            pn=self.pn[keep],
            ref=np.ascontiguousarray(self.ref[:, keep]),
            grad=np.ascontiguousarray(self.grad[:, keep]),
            rho=self.rho[keep],
            rho_du=self.rho_du[keep],
            rho_dv=self.rho_dv[keep],
            phi=self.phi[keep],
        )


@dataclass(frozen=True)
class _Footprint:
    """The image-independent part of a level, shared by the sharp and the smoothed levels: its box,
    the usable pixels (flat indices into the box: inside the level of the region's mask pyramid and off
    the box border), their normalised coordinates, the ρ* basis and its derivatives and the gain-surface
    basis there, and the ρ* basis over the whole box."""

    box: tuple[int, int, int, int]
    usable: NDArray[np.intp]
    pn: F64
    rho: F64
    rho_du: F64
    rho_dv: F64
    phi: F64
    rho_box: F64


class Template:
    """Reference template: image, region mask, pixel selection and the per-level precomputation."""

    def __init__(
        self,
        reference_image: ArrayLike,
        region: object,
        *,
        color: bool,
        levels: int,
        parallax_degree: int,
        surface_degree: int,
        max_pixels: int | None,
    ) -> None:
        self.image = as_channels(reference_image, color)
        self.shape: tuple[int, int] = self.image.shape[:2]
        self.channels = 3 if color else 1
        self.mask = _region_mask(region, self.shape)
        ys, xs = np.nonzero(self.mask)
        if len(xs) < 400:
            raise ValueError(f"template region has {len(xs)} pixels; at least 400 are needed")
        x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
        self.bbox = (int(x0), int(y0), int(x1 - x0 + 1), int(y1 - y0 + 1))
        """(x0, y0, w, h) of the region; ``mask`` is the region itself, ``centre`` its centroid pixel."""
        self.centre = (float(xs.mean()), float(ys.mean()))
        self.scale = 0.5 * float(max(x1 - x0, y1 - y0))
        self.N = normaliser(((x0 + x1) / 2.0, (y0 + y1) / 2.0), self.scale)
        self.N_inv = np.asarray(np.linalg.inv(self.N), dtype=np.float64)
        pn_full = self.to_normalised(np.stack([xs, ys], axis=1).astype(float))
        self.rho_basis: PolyBasis = parallax_basis(pn_full, parallax_degree)
        self.surface: PolyBasis = surface_basis(pn_full, surface_degree)
        self.n_pixels = len(xs)
        self._max_pixels = max_pixels
        self._degree = max(parallax_degree, surface_degree)
        self._footprints = self._make_footprints(levels)
        self.levels: list[Level] = self._build(self.image)
        self._smoothed: dict[float, list[Level]] = {}

    def _make_footprints(self, n_levels: int) -> list[_Footprint]:
        """Footprints of the levels of the region's mask pyramid (cv2.pyrDown, a pixel is in the level's
        region when fully covered), down to the first level with fewer than 150 pixels (excluded)."""
        out: list[_Footprint] = []
        cover = self.mask.astype(np.float32)
        for lv in range(n_levels):
            if lv > 0:
                cover = np.asarray(cv2.pyrDown(cover), dtype=np.float32)
            mask = cover > 0.999
            H, W = mask.shape
            ys, xs = np.nonzero(mask)
            if len(xs) < 150:
                break
            bx0, by0 = max(xs.min() - 2, 0), max(ys.min() - 2, 0)
            bx1, by1 = min(xs.max() + 3, W), min(ys.max() + 3, H)
            inner = np.zeros_like(mask)
            inner[by0 + 1 : by1 - 1, bx0 + 1 : bx1 - 1] = True
            gu, gv = np.meshgrid(np.arange(bx0, bx1, dtype=float), np.arange(by0, by1, dtype=float))
            pn_box = self.to_normalised(np.stack([gu.ravel(), gv.ravel()], axis=1) * 2.0**lv)
            usable = np.flatnonzero((mask & inner)[by0:by1, bx0:bx1])
            table_box = monomial_table(pn_box, self._degree)  # both bases read it
            table = np.ascontiguousarray(table_box[:, usable])
            du, dv = self.rho_basis.gradients_on(table)
            out.append(
                _Footprint(
                    box=(int(bx0), int(by0), int(bx1 - bx0), int(by1 - by0)),
                    usable=usable,
                    pn=pn_box[usable],
                    rho=self.rho_basis.values_on(table),
                    rho_du=du,
                    rho_dv=dv,
                    phi=self.surface.values_on(table),
                    rho_box=self.rho_basis.values_on(table_box),
                )
            )
        return out

    def _build(self, image: F32) -> list[Level]:
        out: list[Level] = []
        img = image
        for lv, fp in enumerate(self._footprints):
            if lv > 0:
                img = np.asarray(cv2.pyrDown(img), dtype=np.float32)
            out.append(self._level(lv, img, fp))
        return out

    def levels_for_scale(self, scale: float) -> list[Level]:
        """Levels of I* blurred to the resolution of a current image that shows it ``scale`` times smaller.

        A minified current image integrates 1/scale reference pixels per pixel; comparing it with the
        sharp template biases (32).  The reference is smoothed by σ = ½·sqrt(1/scale² − 1) pixels
        (rounded to 0.25 px, cached); for scale ≥ 0.85 the sharp levels are returned.
        """
        if not np.isfinite(scale) or scale >= 0.85:
            return self.levels
        sigma = round(4.0 * 0.5 * np.sqrt(1.0 / max(scale, 0.1) ** 2 - 1.0)) / 4.0
        if sigma not in self._smoothed:
            blurred = cv2.GaussianBlur(self.image, (0, 0), sigma)
            self._smoothed[sigma] = self._build(np.ascontiguousarray(blurred))
        return self._smoothed[sigma]

    def to_normalised(self, pixels: F64) -> F64:
        return (pixels - self.N_inv[:2, 2]) / self.scale

    def to_pixels(self, pn: F64) -> F64:
        return pn * self.scale + self.N_inv[:2, 2]

    def _level(self, lv: int, img: F32, fp: _Footprint) -> Level:
        """Level ``lv`` of image ``img`` (that level of its pyramid): the selected pixels (the strongest
        ``max_pixels`` by |∇I*|₁ when set, else all usable ones), I*, ∇I* and the bases there."""
        bx0, by0, bw, bh = fp.box
        patch = np.ascontiguousarray(img[by0 : by0 + bh, bx0 : bx0 + bw])
        to_level = self.scale / 2.0**lv
        gx, gy = sobel(patch)
        # all usable pixels: the footprint's arrays are shared, not copied
        keep: slice | NDArray[np.intp] = slice(None)
        if self._max_pixels is not None and len(fp.usable) > self._max_pixels:
            mag = np.abs(gx) + np.abs(gy)
            if mag.ndim == 3:
                mag = mag.sum(axis=2)
            strongest = np.argpartition(-mag.ravel()[fp.usable], self._max_pixels - 1)[: self._max_pixels]
            keep = np.sort(strongest)
        sel = fp.usable[keep]
        grad = np.stack([_flat(gx, sel), _flat(gy, sel)], axis=2) * np.float32(to_level)
        return Level(
            index=lv,
            box=fp.box,
            sel=sel,
            pn=fp.pn[keep],
            ref=_flat(patch, sel),
            grad=grad,
            rho_box=fp.rho_box,
            rho=fp.rho[keep],
            rho_du=fp.rho_du[keep],
            rho_dv=fp.rho_dv[keep],
            phi=fp.phi[keep],
            to_level=to_level,
            origin=self.N_inv[:2, 2] / 2.0**lv,
        )


def sobel(patch: F32) -> tuple[F32, F32]:
    """Image derivatives ∂I/∂u, ∂I/∂v per pixel (3×3 Sobel / 8), channels kept."""
    gx = cv2.Sobel(patch, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(patch, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    return np.asarray(gx, dtype=np.float32), np.asarray(gy, dtype=np.float32)


def gradient_stack(image: F32) -> F32:
    """[I_c, ∂I_c/∂u, ∂I_c/∂v] of a level (H, W[, C]) as one (H, W, 3C) float32 array to sample."""
    gx, gy = sobel(image)
    stack = cv2.merge([image, gx, gy])  # interleaves the channels ~3x faster than np.stack
    return np.asarray(stack, dtype=np.float32)


def _flat(img: F32, sel: NDArray[np.intp]) -> F32:
    """(C, N) values of the selected pixels of a (h, w[, C]) patch."""
    if img.ndim == 2:
        return img.reshape(1, -1)[:, sel]
    return np.ascontiguousarray(img.reshape(-1, img.shape[2])[sel].T)
