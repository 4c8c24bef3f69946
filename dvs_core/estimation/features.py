"""Global initialisation for large displacements (Section IV-C): SIFT + RANSAC.

Matches (ratio test) give a homography H and a fundamental matrix F.  From F: the epipole e (Fᵀe = 0)
and a compatible homography H₀ = [e]×F, hence the parallaxes ρ_i of the matches; a smooth field
ρ*(p*) = a₀ + a₁u + a₂v + Σ c_k b_k is fitted to them, the plane part absorbed into G = H₀ + e aᵀ
(plane gauge), and ‖c‖ = 1 (scale gauge).  This breaks the saddle of the bilinear term ρ* e at
(G, e, ρ*) = (I, 0, 0).  All in normalised template coordinates.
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


def _u8(img: F32) -> NDArray[np.uint8]:
    g = img if img.ndim == 2 else img.mean(axis=2)
    return np.clip(g, 0, 255).astype(np.uint8)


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
        self.sift = cv2.SIFT_create(nfeatures=3000)
        kp, des = self.sift.detectAndCompute(_u8(image), mask.astype(np.uint8))
        self.points = np.array([k.pt for k in kp], dtype=float).reshape(-1, 2)
        self.descriptors = des

    def match(self, image: F32, ratio: float = 0.75) -> FeatureMatch | None:
        """Ratio-test matches and RANSAC H / F; None if fewer than 12 matches."""
        if self.descriptors is None or len(self.points) < 12:
            return None
        kp, des = self.sift.detectAndCompute(_u8(image), None)
        if des is None or len(kp) < 12:
            return None
        pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(self.descriptors, des, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        if len(good) < 12:
            return None
        ref = self.points[[m.queryIdx for m in good]]
        cur = np.array([kp[m.trainIdx].pt for m in good], dtype=float)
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
