"""Global initialisation for large displacements (Section IV-C): ORB or SIFT + RANSAC.

Matches (ratio test) give a homography H (RANSAC) and a fundamental matrix F (USAC: RANSAC with
local optimisation; on the Fig. 2 start pair a fifth of plain RANSAC's time, with more inliers).
From F: the epipole e (Fᵀe = 0) and a compatible homography H₀ = [e]×F, hence the parallaxes ρ_i of
the matches; a smooth field ρ*(p*) = a₀ + a₁u + a₂v + Σ c_k b_k is fitted to them, the plane part
absorbed into G = H₀ + e aᵀ (plane gauge), and ‖c‖ = 1 (scale gauge).  This breaks the saddle of the
bilinear term ρ* e at (G, e, ρ*) = (I, 0, 0).  All in normalised template coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.bases import PolyBasis
from dvs_core.estimation.hamming import ratio_matches
from dvs_core.geometry import skew
from dvs_core.parallel import share

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
I64 = NDArray[np.int64]
_Detected = tuple[Sequence[cv2.KeyPoint], NDArray | None]
"""What ``cv2.Feature2D.detectAndCompute`` returns: keypoints and their descriptors (None: no keypoint)."""

__all__ = ["FeatureMatch", "ReferenceFeatures", "model_matrix", "parallax_seed"]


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
    detector: str | None = None
    """The detector of :class:`ReferenceFeatures` that matched the points ("orb" or "sift")."""

    @property
    def prefers_plane(self) -> bool:
        """F-vs-H model selection: the homography explains (almost) all the epipolar inliers."""
        if self.F is None:
            return True
        return bool(self.H_inliers.sum() >= 0.9 * self.F_inliers.sum())


@dataclass(frozen=True)
class _Keypoints:
    """One detector's template keypoints (pixels of the reference image) and their descriptors."""

    name: str
    norm: int
    points: F64
    descriptors: NDArray | None


class ReferenceFeatures:
    """Keypoints of the template, computed once per detector from the reference image, and their
    matches in a current image: ORB first, SIFT when ORB's homography is weakly supported.

    ORB (oriented FAST + rotated BRIEF, Hamming matching) costs about a tenth of SIFT at 640×480 and
    its seed is within the direct refinement's basin on most pairs (0.7 px against SIFT's 0.5 px median
    homography error on the generalisation pairs); where it is not (blur, low-contrast or saturated
    textures, large scale changes) its RANSAC homography has few inliers, and SIFT, detected only
    then, takes over (:data:`MIN_INLIERS`).  The template's keypoints are detected in the region's box
    with a margin (:data:`MARGIN`), not over the whole reference image.
    """

    MIN_INLIERS = 40
    """ORB's homography needs this many RANSAC inliers to be used without SIFT: matches of random
    descriptors hardly ever agree with one homography to 2 px in such numbers, while the seeds ORB
    gets wrong on the generalisation pairs have 0–25 inliers (right ones, tens to hundreds)."""
    MARGIN = 40
    """Pixels around the region's box kept for detection: ORB ignores a 31-pixel border, and SIFT's
    descriptors read a neighbourhood of a few keypoint scales."""

    def __init__(self, image: F32, mask: NDArray[np.bool_]) -> None:
        ys, xs = np.nonzero(mask)
        H, W = mask.shape
        x0, y0 = max(int(xs.min()) - self.MARGIN, 0), max(int(ys.min()) - self.MARGIN, 0)
        x1, y1 = min(int(xs.max()) + 1 + self.MARGIN, W), min(int(ys.max()) + 1 + self.MARGIN, H)
        self._crop = np.ascontiguousarray(_u8(image)[y0:y1, x0:x1])
        self._crop_mask = np.ascontiguousarray(mask[y0:y1, x0:x1]).astype(np.uint8)
        self._offset = np.array([x0, y0], dtype=float)
        self._detectors = {
            "orb": (lambda: cv2.ORB.create(nfeatures=2000), cv2.NORM_HAMMING),
            "sift": (lambda: cv2.SIFT.create(nfeatures=3000), cv2.NORM_L2),
        }
        self._keypoints: dict[str, _Keypoints] = {}

    def keypoints(self, name: str) -> _Keypoints:
        """The template's keypoints of detector ``name`` ("orb" or "sift"), detected on first use."""
        if name not in self._keypoints:
            make, norm = self._detectors[name]
            kp, des = make().detectAndCompute(self._crop, self._crop_mask)
            pts = np.array([k.pt for k in kp], dtype=float).reshape(-1, 2) + self._offset
            self._keypoints[name] = _Keypoints(name, norm, pts, des)
        return self._keypoints[name]

    def _detect(self, name: str, img: NDArray[np.uint8]) -> tuple[_Keypoints, _Detected]:
        """The template's keypoints of detector ``name`` and the keypoints and descriptors of ``img``;
        on first use both detections at once on the two threads (:func:`dvs_core.parallel.share`:
        OpenCV releases the GIL), each with its own detector (the same keypoints as one detector)."""
        make, _ = self._detectors[name]
        if name in self._keypoints:
            return self._keypoints[name], make().detectAndCompute(img, None)
        cur: list[_Detected] = []
        jobs = (lambda: self.keypoints(name), lambda: cur.append(make().detectAndCompute(img, None)))
        share(lambda k, _: jobs[k](), 2)
        return self._keypoints[name], cur[0]

    def match(self, image: F32, ratio: float = 0.75) -> FeatureMatch | None:
        """Ratio-test matches and RANSAC H / F, from ORB or, when ORB's homography has fewer than
        :data:`MIN_INLIERS` inliers, from whichever of ORB and SIFT has more; None if both have fewer
        than 12 matches."""
        img = _u8(image)
        fm = _match(*self._detect("orb", img), ratio)
        if _support(fm) >= self.MIN_INLIERS:
            return fm
        slow = _match(*self._detect("sift", img), ratio)
        return slow if _support(slow) >= _support(fm) and slow is not None else fm


def _support(fm: FeatureMatch | None) -> int:
    return 0 if fm is None or fm.H is None else int(fm.H_inliers.sum())


def _match(ref: _Keypoints, current: _Detected, ratio: float) -> FeatureMatch | None:
    """Ratio-test matches of ``ref`` among the ``current`` image's keypoints and RANSAC H / F; None if
    fewer than 12 matches."""
    if ref.descriptors is None or len(ref.points) < 12:
        return None
    kp, des = current
    if des is None or len(kp) < 12:
        return None
    query, train = _ratio_matches(ref, des, ratio)
    if len(query) < 12:
        return None
    pts = ref.points[query]
    cur = np.array([kp[j].pt for j in train], dtype=float)
    H, hin = cv2.findHomography(pts, cur, cv2.RANSAC, 2.0, maxIters=4000, confidence=0.999)
    F, fin = _fundamental(pts, cur)
    if F is not None and F.shape != (3, 3):
        F = F[:3]
    ok = np.zeros(len(pts), dtype=bool)
    return FeatureMatch(
        ref=pts,
        cur=cur,
        H=model_matrix(H),
        H_inliers=ok if hin is None else hin.ravel() > 0,
        F=F,
        F_inliers=ok if fin is None else fin.ravel() > 0,
        detector=ref.name,
    )


def _ratio_matches(ref: _Keypoints, des: NDArray, ratio: float) -> tuple[I64, I64]:
    """(template, current) keypoint indices of the ratio-test matches, in template order: ORB's binary
    descriptors by :func:`~dvs_core.estimation.hamming.ratio_matches` (the matches of OpenCV's
    brute-force matcher at a quarter of its time), SIFT's by OpenCV's brute-force matcher."""
    assert ref.descriptors is not None
    if ref.norm == cv2.NORM_HAMMING:
        return ratio_matches(ref.descriptors, des, ratio)
    pairs = cv2.BFMatcher(ref.norm).knnMatch(ref.descriptors, des, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return (
        np.array([m.queryIdx for m in good], dtype=np.int64),
        np.array([m.trainIdx for m in good], dtype=np.int64),
    )


def _fundamental(ref: F64, cur: F64) -> tuple[F64 | None, NDArray | None]:
    """F and its inlier mask by USAC (0.7 px); by plain RANSAC where OpenCV's USAC fails an internal
    assertion (it does on some degenerate match sets instead of returning no model)."""
    try:
        F, inliers = cv2.findFundamentalMat(ref, cur, cv2.USAC_DEFAULT, 0.7, 0.999, 4000)
    except cv2.error:
        F, inliers = cv2.findFundamentalMat(ref, cur, cv2.FM_RANSAC, 0.7, 0.999, 4000)
    return model_matrix(F), inliers


def model_matrix(m: cv2.typing.MatLike | None) -> F64 | None:
    """A model OpenCV estimated (H, F: float64 already) as a float64 array; None when it found none."""
    return None if m is None else np.asarray(m, dtype=np.float64)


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
