"""Global initialisation for large displacements (Section IV-C): SIFT + RANSAC.

Matches (ratio test) give a homography H and a fundamental matrix F.  From F: the epipole e (Fᵀe = 0)
and a compatible homography H₀ = [e]×F, hence the parallaxes ρ_i of the matches; a smooth field
ρ*(p*) = a₀ + a₁u + a₂v + Σ c_k b_k is fitted to them, the plane part absorbed into G = H₀ + e aᵀ
(plane gauge), and ‖c‖ = 1 (scale gauge).  This breaks the saddle of the bilinear term ρ* e at
(G, e, ρ*) = (I, 0, 0).  All in normalised template coordinates.

Cost: SIFT's scale space covers the whole image it is given (a mask only filters the keypoints), so
the reference is described on the template's bounding box plus a margin, not on the whole frame.  The
strongest 1000 reference and 2000 current keypoints are kept (matching is quadratic in them): on
Fig. 2-sized changes of the shipped photographs this kept every match, on the rendered Fig. 2 pairs
~88 % of them (still > 240) and halved the matching time.  The current image is described at full
resolution: at ×0.75 those photographs lost up to half their matches (18 left on ``chelsea``), at ×0.5
two thirds, with twice the corner error.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.bases import PolyBasis
from dvs_core.geometry import skew

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["FeatureMatch", "ReferenceFeatures", "parallax_seed"]


_REFERENCE_FEATURES = 1000
_CURRENT_FEATURES = 2000
_MARGIN = 48
"""Pixels of image kept around the template's bounding box for the reference's SIFT: the whole
descriptor window (radius 3σ·(4 + 1)/2·√2 ≈ 10.6σ) of a keypoint on the template border up to σ = 4.5 px."""


def _u8(img: F32) -> NDArray[np.uint8]:
    g = img if img.ndim == 2 else img.mean(axis=2)
    return np.clip(g, 0, 255).astype(np.uint8)


def _detect(
    sift: cv2.SIFT, img: NDArray[np.uint8], mask: NDArray[np.uint8] | None
) -> tuple[F64, NDArray[np.float32] | None]:
    """SIFT keypoint positions (pixels, (N, 2)) and descriptors of ``img``."""
    kp, des = sift.detectAndCompute(img, mask)
    return np.array([k.pt for k in kp], dtype=float).reshape(-1, 2), des


@dataclass(frozen=True)
class FeatureMatch:
    """Matched points (pixels) with the RANSAC models; ``H``/``F`` None when not estimable."""

    ref: F64
    cur: F64
    H: F64 | None
    H_inliers: NDArray[np.bool_]
    F: F64 | None
    F_inliers: NDArray[np.bool_]

    @property
    def prefers_plane(self) -> bool:
        """F-vs-H model selection: the homography explains (almost) all the epipolar inliers."""
        if self.F is None:
            return True
        return bool(self.H_inliers.sum() >= 0.9 * self.F_inliers.sum())


class ReferenceFeatures:
    """SIFT keypoints of the template, computed once from the reference image."""

    def __init__(self, image: F32, mask: NDArray[np.bool_]) -> None:
        self.sift = cv2.SIFT_create(nfeatures=_CURRENT_FEATURES)
        ys, xs = np.nonzero(mask)
        H, W = mask.shape
        x0, y0 = max(int(xs.min()) - _MARGIN, 0), max(int(ys.min()) - _MARGIN, 0)
        x1, y1 = min(int(xs.max()) + 1 + _MARGIN, W), min(int(ys.max()) + 1 + _MARGIN, H)
        crop = _u8(image[y0:y1, x0:x1])
        sift = cv2.SIFT_create(nfeatures=_REFERENCE_FEATURES)
        pts, self.descriptors = _detect(sift, crop, mask[y0:y1, x0:x1].astype(np.uint8))
        self.points = pts + np.array([x0, y0], dtype=float)

    def match(self, image: F32, ratio: float = 0.75) -> FeatureMatch | None:
        """Ratio-test matches and RANSAC H / F; None if fewer than 12 matches."""
        if self.descriptors is None or len(self.points) < 12:
            return None
        pts, des = _detect(self.sift, _u8(image), None)
        if des is None or len(pts) < 12:
            return None
        pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(self.descriptors, des, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        if len(good) < 12:
            return None
        ref = self.points[[m.queryIdx for m in good]]
        cur = pts[[m.trainIdx for m in good]]
        H, hin = cv2.findHomography(ref, cur, cv2.RANSAC, 2.0, maxIters=4000, confidence=0.999)
        F, fin = cv2.findFundamentalMat(ref, cur, cv2.FM_RANSAC, 0.7, 0.999, 4000)
        if F is not None and F.shape != (3, 3):
            F = F[:3]
        ok = np.zeros(len(ref), dtype=bool)
        return FeatureMatch(
            ref=ref,
            cur=cur,
            H=H,
            H_inliers=ok if hin is None else hin.ravel() > 0,
            F=F,
            F_inliers=ok if fin is None else fin.ravel() > 0,
        )


def parallax_seed(
    F_n: F64, ref_n: F64, cur_n: F64, basis: PolyBasis, ridge: float = 1e-3
) -> tuple[F64, F64, F64, float]:
    """(G, e, c, parallax_px) in normalised coordinates from F_n and its inlier matches.

    ``parallax_px`` is the RMS displacement (normalised units) the parallax term ρ* e causes at the
    matches relative to the homography alone — the evidence for a non-planar scene.
    """
    U, _, _ = np.linalg.svd(F_n)
    e = U[:, 2]  # left null vector: Fᵀ e = 0
    H0 = skew(e) @ F_n
    ph = np.concatenate([ref_n, np.ones((len(ref_n), 1))], axis=1)
    pc = np.concatenate([cur_n, np.ones((len(cur_n), 1))], axis=1)
    a = np.cross(pc, ph @ H0.T)
    b = np.cross(pc, np.broadcast_to(e, pc.shape))
    rho = -np.einsum("ij,ij->i", b, a) / np.maximum(np.einsum("ij,ij->i", b, b), 1e-12)
    B = basis.values(ref_n)
    X = np.concatenate([ph, B], axis=1)
    reg = np.diag(np.r_[0.0, 0.0, 0.0, np.full(B.shape[1], ridge * len(ph))])
    coef = np.linalg.solve(X.T @ X + reg, X.T @ rho)
    plane, c = coef[:3], coef[3:]
    G = H0 + np.outer(e, plane)
    scale = np.cbrt(np.linalg.det(G))  # det G = 1; the sign of q₃ may flip, the warp does not
    G, e = G / scale, e / scale
    nc = float(np.linalg.norm(c))
    if nc < 1e-12:
        return G, np.zeros(3), np.eye(len(c))[0], 0.0
    e, c = e * nc, c / nc
    q = ph @ G.T
    qp = q + (B @ c)[:, None] * e
    disp = qp[:, :2] / qp[:, 2:3] - q[:, :2] / q[:, 2:3]
    return G, e, c, float(np.sqrt(np.mean(np.sum(disp**2, axis=1))))
