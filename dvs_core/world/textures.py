"""Textures by name: procedural ones the project draws, and real photographs it ships (RGB uint8).

Direct registration lives on image gradients at every scale of the coarse-to-fine pyramid, so each
procedural texture mixes structure at several scales: large regions (stones, colour clouds, veins),
medium shading and fine grain.  They are periodic (they tile seamlessly), which lets the large
background plane repeat them.  Generated with FFT-filtered noise and a jittered-grid Voronoi diagram.

The photographs (:data:`PHOTOS`) are scikit-image's sample images (CC0 or public domain, from the
BSD-licensed scikit-image wheel; sources in ``assets/README.md``), stored as square crops in
``assets/textures/``.  They were not drawn for this project: a test on them is a test on data the
estimator was never tuned on.  Photos do not tile, so a background plane that repeats one shows seams.

Every shipped texture is in :data:`TEXTURES`; :func:`load_texture` also reads an image file path
(a Python-API convenience: names coming over REST must be checked against :data:`TEXTURES`).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache, partial
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ..shipped import asset_dir

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]

__all__ = ["PHOTOS", "TEXTURES", "TEXTURE_DIR", "load_texture"]

_N = 1024  # texture side (texels); a power of two so that the mip pyramid halves exactly
TEXTURE_DIR = asset_dir("textures")
"""Where the shipped photographs live (``assets/textures`` next to the package)."""


def _fractal_noise(
    rng: np.random.Generator, n: int, beta: float, f_lo: float, f_hi: float, stretch: float = 1.0
) -> F32:
    """Periodic noise with power spectrum ∝ 1/f^beta between f_lo and f_hi cycles per tile; std 1.

    ``stretch`` > 1 elongates the structures along y (f measured as hypot(fx, stretch·fy)).
    """
    white = rng.standard_normal((n, n))
    fy = np.fft.fftfreq(n)[:, None] * n * stretch
    fx = np.fft.rfftfreq(n)[None, :] * n
    f = np.hypot(fx, fy)
    band = (f >= f_lo) & (f <= f_hi)
    filt = np.where(band, 1.0 / np.maximum(f, 1.0) ** (beta / 2.0), 0.0)
    out = np.fft.irfft2(np.fft.rfft2(white) * filt, s=(n, n))
    return ((out - out.mean()) / out.std()).astype(np.float32)


def _voronoi(rng: np.random.Generator, n: int, cells: int) -> tuple[NDArray[np.int64], F32, F32]:
    """Periodic jittered-grid Voronoi: (cell id, distance to nearest site F1, F2 − F1), in cell units."""
    jitter = rng.uniform(0.1, 0.9, (cells, cells, 2))
    coords = (np.arange(n) + 0.5) * cells / n
    gx, gy = np.meshgrid(coords, coords)
    cx, cy = np.floor(gx).astype(int), np.floor(gy).astype(int)
    best = np.full((2, n, n), np.inf)
    ident = np.zeros((n, n), dtype=np.int64)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            jx, jy = (cx + dx) % cells, (cy + dy) % cells
            sx = cx + dx + jitter[jy, jx, 0]
            sy = cy + dy + jitter[jy, jx, 1]
            d = np.hypot(gx - sx, gy - sy)
            closer = d < best[0]
            best[1] = np.where(closer, best[0], np.minimum(best[1], d))
            best[0] = np.where(closer, d, best[0])
            ident = np.where(closer, jy * cells + jx, ident)
    return ident, best[0].astype(np.float32), (best[1] - best[0]).astype(np.float32)


def _to_u8(rgb: NDArray[np.floating]) -> U8:
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def pebbles(seed: int = 0) -> U8:
    """River pebbles: Voronoi stones of varied earthy colours, rounded shading, dark joints, grain."""
    rng = np.random.default_rng(seed)
    ident, f1, edge = _voronoi(rng, _N, 14)
    grey = rng.uniform(80, 210, (14 * 14, 1))
    palette = grey * [1.0, 0.9, 0.78] + rng.uniform(-22, 22, (14 * 14, 3))
    base = palette[ident]
    shade = 1.0 - 0.35 * np.clip(f1 / 0.7, 0, 1) ** 2
    joint = np.clip(edge / 0.08, 0, 1) ** 0.7
    mottling = 1.0 + 0.12 * _fractal_noise(rng, _N, 1.5, 4, 64)
    grain = 14.0 * _fractal_noise(rng, _N, 0.5, 64, 512)
    rgb = base * (shade * joint * mottling)[..., None] + grain[..., None] * 0.8
    return _to_u8(rgb + 18.0 * (1 - joint)[..., None] * rng.uniform(0.2, 0.4))


def granite(seed: int = 1) -> U8:
    """Granite: pink-grey colour clouds, dark mica and white quartz speckles, fine grain."""
    rng = np.random.default_rng(seed)
    cloud = _fractal_noise(rng, _N, 2.0, 1, 32)
    tint = _fractal_noise(rng, _N, 2.0, 1, 16)
    rgb = np.stack([150 + 35 * cloud + 25 * tint, 125 + 30 * cloud, 120 + 28 * cloud - 15 * tint], -1)
    crystals = _fractal_noise(rng, _N, 1.0, 32, 256)
    rgb = np.where((crystals > 1.4)[..., None], rgb * 0.25, rgb)
    rgb = np.where((crystals < -1.6)[..., None], 0.5 * rgb + 120, rgb)
    return _to_u8(rgb + 10.0 * _fractal_noise(rng, _N, 0.0, 128, 512)[..., None])


def marble(seed: int = 2) -> U8:
    """Green marble: turbulent veins at several scales over clouded stone, fine grain."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:_N, 0:_N].astype(np.float32) * (2 * np.pi / _N)
    turb = 2.2 * _fractal_noise(rng, _N, 2.2, 1, 64)
    veins = np.abs(np.sin(3 * xx + 2 * yy + turb)) ** 0.35
    thin = np.abs(np.sin(9 * xx - 5 * yy + 1.5 * _fractal_noise(rng, _N, 2.0, 2, 96))) ** 0.2
    cloud = _fractal_noise(rng, _N, 2.0, 1, 24)
    light = veins * thin
    rgb = np.stack([40 + 150 * light, 80 + 140 * light + 15 * cloud, 60 + 120 * light], -1)
    return _to_u8(rgb + 8.0 * _fractal_noise(rng, _N, 0.0, 128, 512)[..., None])


def bark(seed: int = 3) -> U8:
    """Tree bark: vertical furrows stretched along rows, lichen patches, fine grain."""
    rng = np.random.default_rng(seed)
    ridges = _fractal_noise(rng, _N, 1.8, 2, 128, stretch=8.0)
    furrow = np.clip(0.5 + 0.35 * ridges, 0, 1)
    lichen = _fractal_noise(rng, _N, 2.5, 2, 64) > 0.9
    rgb = np.stack([60 + 110 * furrow, 45 + 85 * furrow, 30 + 60 * furrow], -1)
    rgb = np.where(lichen[..., None], 0.5 * rgb + [70, 90, 60], rgb)
    return _to_u8(rgb + 9.0 * _fractal_noise(rng, _N, 0.0, 128, 512)[..., None])


def _read_rgb(path: Path) -> U8:
    """An image file as RGB uint8 (grey files are repeated over the three channels)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read texture image {str(path)!r}")
    return np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def _photo(filename: str) -> U8:
    """A shipped photograph of ``assets/textures`` (square, 300–512 texels a side)."""
    return _read_rgb(TEXTURE_DIR / filename)


_PHOTO_FILES = {
    "astronaut": "astronaut.jpg",
    "brick": "brick.png",
    "chelsea": "chelsea.jpg",
    "coffee": "coffee.jpg",
    "grass": "grass.jpg",
    "gravel": "gravel.png",
    "rocket": "rocket.jpg",
}

PHOTOS: tuple[str, ...] = tuple(_PHOTO_FILES)
"""Names of the shipped photographs (scikit-image sample images; see ``assets/README.md``)."""

TEXTURES: dict[str, Callable[[], U8]] = {
    "pebbles": pebbles,
    "granite": granite,
    "marble": marble,
    "bark": bark,
    **{name: partial(_photo, filename) for name, filename in _PHOTO_FILES.items()},
}
"""Every shipped texture by name: each call returns a fresh (H, W, 3) uint8 RGB image (procedural
ones 1024 × 1024, photographs square, 300–512 texels)."""


@lru_cache(maxsize=16)
def _cached(name: str) -> U8:
    if name in TEXTURES:
        img = TEXTURES[name]()
    else:
        path = Path(name)
        if not path.is_file():
            choices = sorted(TEXTURES)
            raise ValueError(f"unknown texture {name!r}; choose from {choices} or give an image path")
        img = _read_rgb(path)
    img.setflags(write=False)
    return img


def load_texture(name: str) -> U8:
    """RGB uint8 texture (H, W, 3) by name in :data:`TEXTURES` or by image file path (cached)."""
    return _cached(str(name)).copy()
