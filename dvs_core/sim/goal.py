"""The goal verified in the image: at the equilibrium the image must agree with the reference image I*
around the template too.

The task of Section III is I = I* (the camera back at the reference pose).  The control error (12)
reads only the template's registration, and a warp can be the identity on a look-alike of the
template: a stretch of background that carries the object's texture, where the loop regulates to
ε = 0 with the object in a corner of the image and the template's RMS at its floor.  The reference
image is the method's own data (not ground truth), so at convergence the loop also compares a ring
around the template box in I with the same ring in I*.

The comparison is the zero-mean normalised cross-correlation (ZNCC), which a global gain and bias
change of the lighting leaves unchanged, and which a slowly varying shading (a spot light) barely
moves: the texture dominates it.  At the goal it is σ_t² / (σ_t² + σ_n²) for a ring texture of
standard deviation σ_t under noise σ_n; on another part of the scene it is near 0.  A ring without
texture (σ_t comparable to the noise) cannot tell, and is not held against the run.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RING = 0.5  # the ring: the template box grown by this fraction of its larger side on each side
MIN_ZNCC = 0.5  # at the goal ≥ 0.8 for a ring texture twice the noise; a look-alike gives ≈ 0
TEXTURE_OVER_NOISE = 2.0  # below this ratio of σ(I* ring) to the noise the ring cannot tell
_IMMERKAER = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])


@dataclass(frozen=True)
class GoalCheck:
    """The ring's verdict: ``agrees`` (or None: the ring has too little texture to tell), its ZNCC,
    the ring's texture and noise (grey levels), and the number of ring pixels."""

    agrees: bool | None
    zncc: float
    texture: float
    noise: float
    pixels: int

    def describe(self) -> str:
        return (
            f"the image around the template does not match the reference image I*: ZNCC {self.zncc:.2f} "
            f"< {MIN_ZNCC:g} over {self.pixels} ring pixels (texture {self.texture:.1f} grey, noise "
            f"{self.noise:.1f}); the template's warp is the identity on a look-alike of it, the camera "
            "is not at the goal"
        )


def ring_mask(shape: tuple[int, int], box: tuple[int, int, int, int]) -> np.ndarray:
    """The pixels of the template box grown by RING of its larger side, clipped to the image, minus
    the box itself."""
    h_img, w_img = shape
    x0, y0, w, h = box
    pad = int(round(RING * max(w, h)))
    mask = np.zeros(shape, dtype=bool)
    mask[max(0, y0 - pad) : min(h_img, y0 + h + pad), max(0, x0 - pad) : min(w_img, x0 + w + pad)] = True
    mask[y0 : y0 + h, x0 : x0 + w] = False
    return mask


def _grey(image: np.ndarray) -> np.ndarray:
    return np.asarray(image, dtype=np.float64).mean(axis=2) if image.ndim == 3 else np.asarray(image, float)


def check_goal(
    current: np.ndarray, reference: np.ndarray, box: tuple[int, int, int, int], rms_floor: float
) -> GoalCheck:
    """Compare the ring around the template ``box`` (x0, y0, w, h) in ``current`` and ``reference``.

    ``rms_floor`` is the template's start-of-run RMS (grey levels): with both images noisy it is about
    √2 σ_n, so σ_n ≈ floor / √2 is the noise the ring's texture must stand out of."""
    noise = float(rms_floor) / np.sqrt(2.0) if np.isfinite(rms_floor) else 0.0
    return compare_region(current, reference, ring_mask(reference.shape[:2], box), noise)


def noise_sigma(image: np.ndarray) -> float:
    """The white noise σ of a grey image (grey levels), by Immerkær's estimator (J. Immerkær, *Fast
    noise variance estimation*, CVIU 64(2), 1996): the difference of two Laplacians
    N = [[1, −2, 1], [−2, 4, −2], [1, −2, 1]] cancels the image's smooth part, and
    σ = √(π/2) · Σ|I ∗ N| / (6 (W − 2)(H − 2)).  Texture leaks into it, so it errs high: a ring or an
    image it calls too flat to tell may have some texture, never the other way round."""
    n = cv2.filter2D(_grey(image), cv2.CV_64F, _IMMERKAER)[1:-1, 1:-1]
    return float(np.sqrt(np.pi / 2.0) * np.abs(n).mean() / 6.0)


def compare_region(current: np.ndarray, reference: np.ndarray, mask: np.ndarray, noise: float) -> GoalCheck:
    """The ZNCC of ``current`` and ``reference`` over ``mask`` (module docstring), or no verdict when
    the reference has too little texture there to stand out of the noise σ ``noise``."""
    a, b = _grey(current)[mask], _grey(reference)[mask]
    texture = float(b.std()) if b.size else 0.0
    if b.size < 16 or texture < TEXTURE_OVER_NOISE * noise or texture == 0.0:
        return GoalCheck(None, float("nan"), texture, noise, int(b.size))
    da, db = a - a.mean(), b - b.mean()
    denom = float(np.sqrt((da * da).sum() * (db * db).sum()))
    zncc = float((da * db).sum() / denom) if denom > 0 else 0.0
    return GoalCheck(zncc >= MIN_ZNCC, zncc, texture, noise, int(b.size))
