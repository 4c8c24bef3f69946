"""FeatureEstimator: the feature-based baseline the DVS paper argues against (Silveira & Malis, Sec. I).

Same interface as :class:`dvs_core.estimation.DirectEstimator` and the same result type
(:class:`dvs_core.estimation.Registration`): ``initialise(image)``, ``track(image, twist, dt)``,
``error_image(image, reg)``, ``template``, ``intrinsics`` (the :class:`dvs_core.estimation.Estimator`
protocol).  The estimate is the warp (29) p ∝ G p* + ρ*(p*) e, but computed from sparse keypoints
instead of all the template's pixels:

* SIFT (or ORB) keypoints are detected ONCE in the reference template: positions p*_i, descriptors;
  each gets a parallax ρ*_i at initialisation.
* ``initialise``: descriptor matches (ratio test) + RANSAC homography / fundamental matrix
  (:mod:`dvs_core.estimation.features`); planar model (ρ* = 0, e = 0) when the homography explains the
  epipolar inliers, otherwise the epipole, ρ*_i and a smooth field ρ*(p*) (same gauge as the direct
  estimator: orthogonal to {1, u, v} over the template, unit RMS), refined by Gauss–Newton.
* ``track``: the last estimate is moved by the twist predictor; each feature's predicted position
  h_i = w(p*_i) comes with the joint covariance J (P + Q) Jᵀ + blockdiag(σ²_ρi j_ρ j_ρᵀ + σ_f² I)
  (J = ∂w/∂(x_G, e) of the 8 + 3 parameters, P the covariance of the last fit, Q the motion
  uncertainty); keypoints detected near the predictions whose descriptors look like a reference feature
  are the observations z, and :func:`dvs_core.association.associate` (NN or JCBB, SMD or matching
  likelihood, Blanco et al. 2012) decides the pairings.  (G, e) are re-estimated by robust
  Gauss–Newton on the paired reprojection errors, ρ*_i held from initialisation (or refined
  recursively with ``refine_parallax``).
* ``rms`` is the photometric RMS over the template after warping the current image with the estimate
  (with a least-squares gain and bias), the same figure as the direct method's.

Boundary as the direct estimator: images, the template and K̂ only (K̂ feeds the twist predictor).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.association import Association, Method, Predictions, associate, chi2_threshold
from dvs_core.camera import Camera, SharedCamera
from dvs_core.estimation.feature_model import Fit, fit_pose, jacobians, refine_parallax, regauge
from dvs_core.estimation.features import FeatureMatch, model_matrix, parallax_seed
from dvs_core.estimation.options import FeatureEstimatorOptions
from dvs_core.estimation.predictor import TwistPredictor
from dvs_core.estimation.result import Registration
from dvs_core.estimation.template import Template, as_channels
from dvs_core.estimation.warp import project
from dvs_core.geometry import sl3_normalise

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["FeatureEstimator"]


@dataclass(frozen=True)
class _State:
    """The last estimate in normalised coordinates with its tangent covariance and image motion (px)."""

    G: F64
    e: F64
    cov: F64
    motion_px: float


class FeatureEstimator:
    """Feature-based estimate of the warp (29) with data association by :func:`associate`; an
    :class:`~dvs_core.estimation.Estimator`.

    Args:
        reference_image: I*, grey (H, W) or RGB (H, W, 3), values 0..255 (RGB is converted to grey).
        region: template rectangle (x0, y0, w, h) or a bool mask of the image size.
        K_hat: the assumed intrinsics (used by the twist predictor only): a Camera, or the run's
            :class:`~dvs_core.camera.SharedCamera` whose live changes the predictor then follows.
        options: :class:`~dvs_core.estimation.FeatureEstimatorOptions` (default: its defaults).
    """

    def __init__(
        self,
        reference_image: ArrayLike,
        region: object,
        K_hat: Camera | SharedCamera,
        *,
        options: FeatureEstimatorOptions | None = None,
    ) -> None:
        self.options = FeatureEstimatorOptions() if options is None else options
        if not isinstance(self.options, FeatureEstimatorOptions):
            raise ValueError("options must be a FeatureEstimatorOptions")
        o = self.options
        self.template = Template(
            reference_image, region, color=False, levels=1, parallax_degree=3, surface_degree=1,
            max_pixels=None,
        )  # fmt: skip
        t = self.template
        self._norm = cv2.NORM_L2 if o.detector == "sift" else cv2.NORM_HAMMING
        self.points, self.descriptors = self._detect(t.image, t.mask, o.n_features)
        if len(self.points) < o.min_pairings:
            raise ValueError(f"only {len(self.points)} keypoints in the template; {o.min_pairings} needed")
        self._pn = t.to_normalised(self.points)
        self.rho = np.zeros(len(self.points))
        self.rho_info = np.zeros(len(self.points))
        self._coef = np.eye(t.rho_basis.size)[0]
        self._rho_spread = 1.0  # variance of ρ*_i about the smooth field (features never observed)
        x0, y0, w, h = t.bbox
        gu, gv = np.meshgrid(np.arange(x0, x0 + w, dtype=float), np.arange(y0, y0 + h, dtype=float))
        self._box_pixels = np.stack([gu.ravel(), gv.ravel()], axis=1)
        self._box_mask = t.mask[y0 : y0 + h, x0 : x0 + w]
        self._ref_box = t.image[y0 : y0 + h, x0 : x0 + w]
        self.predictor = TwistPredictor(SharedCamera.of(K_hat))
        self.planar: bool | None = None
        self._state: _State | None = None
        self.last_association: Association | None = None  # the final pairing of the last track()
        self.core_association: Association | None = None  # its first pass (budget hit: then refined)
        self.last_pairs: tuple[NDArray[np.intp], F64] = (np.zeros(0, dtype=np.intp), np.zeros((0, 2)))

    # ----------------------------------------------------------------------------------- public
    @property
    def intrinsics(self) -> SharedCamera:
        """The owner of K̂ this estimator reads (a live change of K̂ is made on it: the predictor then
        restarts as a fresh one for the new K̂)."""
        return self.predictor.intrinsics

    def initialise(self, image: ArrayLike) -> Registration:
        """Global registration: descriptor matches + RANSAC (H and F) → G, e, ρ*_i, then Gauss–Newton."""
        t0 = time.perf_counter()
        img = as_channels(image, False, self.template.shape)
        self._state, self.planar = None, None
        fit, failure = self._initialise(img)
        if failure is not None:
            return self._failed(failure, t0)
        assert fit is not None
        return self._result(img, fit, t0)

    def track(
        self, image: ArrayLike, twist: ArrayLike | None = None, dt: float | None = None
    ) -> Registration:
        """Predict from the last estimate (twist ξ = (v, ω) over dt, current frame), associate, re-fit.

        Not initialised yet → :meth:`initialise`.  On failure (too few pairings, divergence) a global
        initialisation is tried when ``reinitialise``; otherwise the failure is reported (``ok`` False).
        """
        if self._state is None:
            return self.initialise(image)
        t0 = time.perf_counter()
        img = as_channels(image, False, self.template.shape)
        G, e = self._predict(twist, dt)
        fit, failure = self._track(img, G, e)
        if failure is not None:
            if self.options.reinitialise:
                return self.initialise(img)
            self._state = None
            return self._failed(failure, t0)
        assert fit is not None
        return self._result(img, fit, t0)

    def error_image(self, image: ArrayLike, r: Registration) -> F32:
        """Photometric error g·I(w(p*)) + b − I*(p*) over the template's bounding box (NaN outside)."""
        img = as_channels(image, False, self.template.shape)
        gain = float(np.asarray(r.photometric["gain"]).ravel()[0])
        bias = float(np.asarray(r.photometric["bias"]).ravel()[0])
        err = (gain * self._warped(img, r.warp(self._box_pixels)) + bias - self._ref_box).astype(np.float32)
        err[~self._box_mask] = np.nan
        return err

    # ------------------------------------------------------------------------- initialisation
    def _initialise(self, img: F32) -> tuple[Fit | None, str | None]:
        t = self.template
        kp_pts, des = self._detect(img, None, None)
        idx, cur = self._ratio_matches(self.descriptors, des, kp_pts)
        if len(idx) < self.options.min_pairings:
            return None, f"too few descriptor matches: {len(idx)} < {self.options.min_pairings}"
        fm = _ransac(self.points[idx], cur)
        if fm.H is None or fm.H_inliers.sum() < self.options.min_pairings:
            return None, "no homography explains the matches"
        z = t.to_normalised(cur)
        hin = fm.H_inliers
        G0 = sl3_normalise(t.N @ fm.H @ t.N_inv)
        fit = self._fit(G0, np.zeros(3), idx[hin], np.zeros(len(self._pn)), z[hin], e_free=False)
        planar = True
        parallax = self._parallax_init(fm, idx, z, G0)
        if parallax is not None:
            fit, planar = parallax, False
        elif fit.failure is not None:
            return None, f"initialisation: {fit.failure}"
        if planar:
            self.rho[:] = 0.0
            self.rho_info[:] = 0.0
            self._coef = np.eye(t.rho_basis.size)[0]
        self.planar = planar
        used = hin if planar else fm.F_inliers
        self.last_pairs = (idx[used], cur[used])
        self._state = _State(fit.G, fit.e, fit.cov, 0.0)
        return fit, None

    def _parallax_init(self, fm: FeatureMatch, idx: NDArray[np.intp], z: F64, G_h: F64) -> Fit | None:
        """Parallax model from F (epipole, ρ*_i, smooth field); None when the scene looks planar.

        Model selection on the epipolar inliers: the parallax model is kept when the smooth field alone
        (7 coefficients, not the per-feature ρ*_i that can absorb any epipolar residual) lowers the
        robust reprojection cost of the homography ``G_h`` by the fraction ``parallax_gain``.
        """
        t = self.template
        if fm.F is None or fm.F_inliers.sum() < max(15, self.options.min_pairings):
            return None
        fin = fm.F_inliers
        F_n = t.N_inv.T @ fm.F @ t.N_inv
        sel, zs = idx[fin], z[fin]
        G, e, c, disp = parallax_seed(F_n, self._pn[sel], zs, t.rho_basis)
        if disp * t.scale < self.options.min_parallax_px:
            return None
        rho = t.rho_basis.values(self._pn) @ c
        info = np.zeros(len(rho))
        for _ in range(5):  # alternate: (G, e) with ρ* held, then each ρ*_i with (G, e) held
            fit = self._fit(G, e, sel, rho, zs, e_free=True)
            if fit.failure is not None:
                return None
            G, e = fit.G, fit.e
            rho[sel], info[sel] = refine_parallax(
                G, e, self._pn[sel], rho[sel], np.zeros(len(sel)), zs, scale=t.scale,
                sigma_px=self.options.sigma_px, prior=rho[sel], prior_info=1.0,
            )  # fmt: skip
        try:
            G, e, rho, self._coef = regauge(G, e, self._pn, rho, t.rho_basis, info > 0)
        except ValueError:
            return None
        field = t.rho_basis.values(self._pn) @ self._coef
        smooth = self._fit(G, e, sel, field, zs, e_free=True)
        plane = self._fit(G_h, np.zeros(3), sel, np.zeros(len(field)), zs, e_free=False)
        if smooth.failure is not None or (
            plane.failure is None and smooth.costs[-1] > (1.0 - self.options.parallax_gain) * plane.costs[-1]
        ):
            return None
        unseen = info == 0
        rho[unseen] = field[unseen]
        self._rho_spread = max(float(np.mean((rho[~unseen] - field[~unseen]) ** 2)), 1e-4)
        fit = self._fit(G, e, sel, rho, zs, e_free=True)
        if fit.failure is not None:
            return None
        self.rho, self.rho_info = rho, info
        return fit

    # ------------------------------------------------------------------------------- tracking
    def _predict(self, twist: ArrayLike | None, dt: float | None) -> tuple[F64, F64]:
        assert self._state is not None
        t = self.template
        G, e = self._state.G, self._state.e
        if twist is None:
            return G, e
        xi = np.asarray(twist, dtype=float)
        if dt is None:
            raise ValueError("dt is required with a twist")
        G_px, e_px = self.predictor.predict(t.N_inv @ G @ t.N, t.N_inv @ e, xi, float(dt))
        return sl3_normalise(t.N @ G_px @ t.N_inv), (e if self.planar else t.N @ e_px)

    def predictions(self, G: F64 | None = None, e: F64 | None = None) -> tuple[NDArray[np.intp], F64, F64]:
        """Visible features, their predicted positions h (pixels) and the joint covariance (2M, 2M).

        (G, e) in pixel coordinates as in :class:`Registration`; default: the last estimate.

        Joint covariance = J (P + Q) Jᵀ + blockdiag(σ²_ρi j_ρi j_ρiᵀ + σ_f² I): J = ∂w/∂(x_G, e) of the warp
        (29) in pixels, P the tangent covariance of the last fit, Q the motion uncertainty (the correlated
        part of the prediction error: the same parameters move all the features), σ_ρi the parallax
        uncertainty of feature i (1/information, or the spread of the observed ρ*_i about the smooth
        field when feature i was never observed).
        """
        if self._state is None:
            raise ValueError("not initialised: call initialise(image) first")
        t = self.template
        G = self._state.G if G is None else sl3_normalise(t.N @ np.asarray(G, dtype=float) @ t.N_inv)
        e = self._state.e if e is None else t.N @ np.asarray(e, dtype=float)
        e_free = not self.planar
        p, q3, J, jr = jacobians(G, e, self._pn, self.rho, e_free)
        px = t.to_pixels(p)
        H, W = t.shape
        ok = np.isfinite(px).all(axis=1) & (q3 > 0)
        ok &= (px[:, 0] >= 8) & (px[:, 0] <= W - 9) & (px[:, 1] >= 8) & (px[:, 1] <= H - 9)
        vis = np.flatnonzero(ok)
        J, jr = J[vis] * t.scale, jr[vis] * t.scale
        n_par = J.shape[2]
        Jf = J.reshape(-1, n_par)
        last = project(self._state.G, self._state.e, self._pn[vis], self.rho[vis])[0]
        moved = float(np.sqrt(np.mean(np.sum((p[vis] - last) ** 2, axis=1)))) * t.scale if len(vis) else 0.0
        sigma_m = self.options.motion_gain * max(moved, self._state.motion_px)
        mean_info = np.einsum("nik,nil->kl", J, J) / max(len(vis), 1)
        Q = sigma_m**2 * (2.0 / n_par) * np.linalg.pinv(mean_info)  # RMS image effect σ_m per axis
        cov = Jf @ (self._state.cov + Q) @ Jf.T
        blocks = np.broadcast_to(self.options.floor_px**2 * np.eye(2), (len(vis), 2, 2)).copy()
        if e_free:
            info = self.rho_info[vis]
            var_rho = np.where(info > 0, 1.0 / np.maximum(info, 1e-12), self._rho_spread)
            blocks += var_rho[:, None, None] * np.einsum("ni,nj->nij", jr, jr)
        a = np.arange(len(vis))
        rows = np.stack([2 * a, 2 * a + 1], axis=1)
        cov[rows[:, :, None], rows[:, None, :]] += blocks
        return vis, px[vis], 0.5 * (cov + cov.T)

    def associate(
        self, z: ArrayLike, G: F64 | None = None, e: F64 | None = None, *, method: Method | None = None
    ) -> tuple[NDArray[np.intp], F64, Association]:
        """Pair detections z (N, 2, pixels) with the features predicted by (G, e) (pixels; default: last).

        ``method`` overrides the estimator's; JCBB runs with the node budget ``jcbb_nodes``.

        Returns (feature index per pairing, paired detections (n, 2), the :class:`Association`).
        Predictions and detections that cannot pass the individual gate (|ν|² > χ²·λ_max(S_j)) are
        dropped before :func:`associate` — an exact reduction that keeps JCBB's matrices small.  JCBB's
        search grows exponentially with the number of ambiguous detections (inside two or more gates):
        beyond ``max_ambiguous`` of them, the predictions inside the most ambiguous gates are left out
        of this image's association (greedily, most ambiguous first).
        """
        o = self.options
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        vis, h, cov = self.predictions(G, e)
        R = o.sigma_px**2 * np.eye(2)
        diag = np.arange(len(vis))
        lam = np.linalg.eigvalsh(cov.reshape(len(vis), 2, len(vis), 2)[diag, :, diag] + R)[:, 1]
        near = np.sum((z[:, None, :] - h[None]) ** 2, axis=2) <= chi2_threshold(o.gate, 2) * lam[None, :]
        while np.count_nonzero(near.sum(axis=1) > 1) > o.max_ambiguous:
            amb = near.sum(axis=1) > 1
            near[:, int(np.argmax(near[amb].sum(axis=0)))] = False
        keep_z = np.flatnonzero(near.any(axis=1))
        keep_p = np.flatnonzero(near[keep_z].any(axis=0))
        rows = (2 * keep_p[:, None] + np.arange(2)).ravel()
        preds = Predictions(h[keep_p], cov[np.ix_(rows, rows)], R=R)
        assoc = associate(
            z[keep_z], preds, method=method or o.method, metric=o.metric, gate=o.gate, max_nodes=o.jcbb_nodes,
        )  # fmt: skip
        obs = np.flatnonzero(assoc.pairing >= 0)
        return vis[keep_p[assoc.pairing[obs]]], z[keep_z[obs]], assoc

    def _track(self, img: F32, G: F64, e: F64) -> tuple[Fit | None, str | None]:
        t = self.template
        G_px, e_px = t.N_inv @ G @ t.N, t.N_inv @ e
        vis, h, cov = self.predictions(G_px, e_px)
        n_min = self.options.min_pairings
        if len(vis) < n_min:
            return None, f"too few features predicted inside the image: {len(vis)} < {n_min}"
        n = len(vis)
        blocks = cov.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n)]
        radius = 3.0 * float(np.sqrt(np.linalg.eigvalsh(blocks)[:, 1].max())) + 4.0
        lo = np.maximum(np.floor(h.min(axis=0) - radius), 0).astype(int)
        hi = np.ceil(h.max(axis=0) + radius).astype(int)
        roi = np.zeros(t.shape, dtype=bool)
        roi[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] = True
        kp_pts, des = self._detect(img, roi, None)
        detections = self._look_like_reference(des, kp_pts)
        feat, z, assoc = self.associate(detections, G_px, e_px)
        self.core_association = assoc
        n_par = 8 if self.planar else 11
        if len(feat) < max(n_min, n_par):
            self.last_association, self.last_pairs = assoc, (feat, z)
            return None, f"too few pairings: {len(feat)} of {len(vis)} predicted features"
        fit = self._fit(G, e, feat, self.rho, t.to_normalised(z), e_free=not self.planar)
        if fit.failure is not None:
            return None, fit.failure
        if assoc.budget_hit:  # not proven optimal: associate again with the gates of the refined fit
            state, self._state = self._state, _State(fit.G, fit.e, fit.cov, 0.0)
            feat, z, assoc = self.associate(detections, t.N_inv @ fit.G @ t.N, t.N_inv @ fit.e)
            self._state = state
            fit = self._fit(fit.G, fit.e, feat, self.rho, t.to_normalised(z), e_free=not self.planar)
            if fit.failure is not None:
                return None, fit.failure
        self.last_association, self.last_pairs = assoc, (feat, z)
        zn = t.to_normalised(z)
        med = float(np.median(np.linalg.norm(fit.residuals, axis=1)))
        if not np.isfinite(med) or med > 3.0 * self.options.huber_px:
            return None, f"diverged: median reprojection error {med:.2f} px over {len(feat)} pairings"
        G_new, e_new = fit.G, fit.e
        if not self.planar and self.options.refine_parallax:
            G_new, e_new = self._refine_parallax(G_new, e_new, feat, zn)
        assert self._state is not None  # tracking goes on from an initialised state
        old = project(self._state.G, self._state.e, self._pn[feat], self.rho[feat])[0]
        new = project(G_new, e_new, self._pn[feat], self.rho[feat])[0]
        motion = float(np.sqrt(np.mean(np.sum((new - old) ** 2, axis=1)))) * t.scale
        if not self.planar:
            self.predictor.observe(t.N_inv @ e_new)
        self._state = _State(G_new, e_new, fit.cov, motion)
        return replace(fit, G=G_new, e=e_new), None

    def _refine_parallax(self, G: F64, e: F64, feat: NDArray[np.intp], zn: F64) -> tuple[F64, F64]:
        """Recursive ρ*_i update of the paired features, then the gauge fixed again (warp unchanged)."""
        t = self.template
        prior = t.rho_basis.values(self._pn[feat]) @ self._coef
        self.rho[feat], self.rho_info[feat] = refine_parallax(
            G, e, self._pn[feat], self.rho[feat], self.rho_info[feat], zn, scale=t.scale,
            sigma_px=self.options.sigma_px, prior=prior, prior_info=1.0 / self._rho_spread,
        )  # fmt: skip
        G, e, self.rho, self._coef = regauge(G, e, self._pn, self.rho, t.rho_basis, self.rho_info > 0)
        return G, e

    # ------------------------------------------------------------------------------- helpers
    def _fit(self, G: F64, e: F64, feat: NDArray[np.intp], rho: F64, zn: F64, *, e_free: bool) -> Fit:
        """Robust Gauss–Newton of (G[, e]) on features ``feat`` (``rho[feat]`` held) paired with ``zn``."""
        return fit_pose(G, e, self._pn[feat], rho[feat], zn, scale=self.template.scale, e_free=e_free,
                        huber_px=self.options.huber_px)  # fmt: skip

    def _detect(self, img: F32, mask: NDArray[np.bool_] | None, n: int | None) -> tuple[F64, NDArray]:
        u8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        if self.options.detector == "sift":  # no nfeatures cap: OpenCV 5 then drops most keypoints
            det: cv2.Feature2D = cv2.SIFT.create(contrastThreshold=0.02)
        else:
            det = cv2.ORB.create(nfeatures=5000, edgeThreshold=15, patchSize=15, fastThreshold=10)
        kp, des = det.detectAndCompute(u8, None if mask is None else mask.astype(np.uint8))
        keep = _separated(kp, self.options.min_separation_px)
        if n is not None and len(keep) > n:
            keep = sorted(sorted(keep, key=lambda i: -kp[i].response)[:n])
        kp = [kp[i] for i in keep]
        des = None if des is None else des[keep]
        pts = np.array([k.pt for k in kp], dtype=float).reshape(-1, 2)
        if des is None:
            sift = self.options.detector == "sift"
            des = np.zeros((0, 128 if sift else 32), np.float32 if sift else np.uint8)
        return pts, des

    def _ratio_matches(self, query: NDArray, train: NDArray, train_pts: F64) -> tuple[NDArray[np.intp], F64]:
        """Indices of ``query`` descriptors with a ratio-test match in ``train``, and the matched points."""
        if len(query) == 0 or len(train) < 2:
            return np.zeros(0, dtype=np.intp), np.zeros((0, 2))
        pairs = cv2.BFMatcher(self._norm).knnMatch(query, train, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < self.options.ratio * m[1].distance]
        idx = np.array([m.queryIdx for m in good], dtype=np.intp)
        return idx, train_pts[[m.trainIdx for m in good]].reshape(-1, 2)

    def _look_like_reference(self, des: NDArray, pts: F64) -> F64:
        """Detections whose descriptor passes the ratio test against the reference features.

        Only this filter uses the descriptors; which feature a detection is paired with is decided by
        :func:`associate` on positions and covariances.
        """
        idx, _ = self._ratio_matches(des, self.descriptors, self.points)
        return pts[idx].reshape(-1, 2)

    def _warped(self, img: F32, p: F64) -> F32:
        """I(w(p*)) over the bounding box by bilinear interpolation (NaN outside the image)."""
        _, _, w, h = self.template.bbox
        p = np.where(np.isfinite(p), p, -1e4)
        mx, my = (p[:, k].astype(np.float32).reshape(h, w) for k in (0, 1))
        warped = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        return np.asarray(warped, dtype=np.float32)

    def _result(self, img: F32, fit: Fit, t0: float) -> Registration:
        t = self.template
        G, e = t.N_inv @ fit.G @ t.N, t.N_inv @ fit.e
        planar = bool(self.planar)
        rho_box = np.zeros(len(self._box_pixels)) if planar else t.rho_basis.values(
            t.to_normalised(self._box_pixels)) @ self._coef  # fmt: skip
        q = self._box_pixels @ G[:, :2].T + G[:, 2] + rho_box[:, None] * e
        with np.errstate(divide="ignore", invalid="ignore"):
            p = q[:, :2] / q[:, 2:3]
        warped = self._warped(img, p)
        vis = self._box_mask & np.isfinite(warped)
        n_mask = int(self._box_mask.sum())
        visible = float(vis.sum()) / n_mask
        failure = None
        if vis.sum() < 10:
            gain, bias, rms = 1.0, 0.0, float("nan")
            failure = "the template left the image"
        else:
            A = np.stack([warped[vis], np.ones(int(vis.sum()))], axis=1).astype(float)
            (gain, bias), *_ = np.linalg.lstsq(A, self._ref_box[vis].astype(float), rcond=None)
            rms = float(np.sqrt(np.mean((A @ [gain, bias] - self._ref_box[vis]) ** 2)))
        return Registration(
            G=G, e=e, coefficients=self._coef.copy(),
            photometric={"kind": "gain_bias", "gain": np.array([[gain]]), "bias": np.array([bias]),
                         "surface": np.zeros(0), "theta": np.array([gain, bias])},
            iterations=fit.iterations, cost_history=list(fit.costs), rms=rms, converged=fit.converged,
            visible_fraction=visible, ms=1e3 * (time.perf_counter() - t0), failure=failure, planar=planar,
            _rho_map=partial(_masked, rho_box, self._box_mask), _basis=t.rho_basis, _N=t.N,
        )  # fmt: skip

    def _failed(self, reason: str, t0: float) -> Registration:
        t = self.template
        return Registration(
            G=np.eye(3), e=np.zeros(3), coefficients=np.eye(t.rho_basis.size)[0],
            photometric={"kind": "gain_bias", "gain": np.eye(1), "bias": np.zeros(1), "surface": np.zeros(0),
                         "theta": np.array([1.0, 0.0])},
            iterations=0, cost_history=[], rms=float("nan"), converged=False, visible_fraction=0.0,
            ms=1e3 * (time.perf_counter() - t0), failure=reason, planar=True,
            _rho_map=partial(np.full, self._box_mask.shape, np.nan, dtype=np.float32),
            _basis=t.rho_basis, _N=t.N,
        )  # fmt: skip


def _masked(rho_box: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float32]:
    """The box's ρ* values as a float32 map, NaN outside the template mask (:attr:`Registration.rho_map`)."""
    out = rho_box.reshape(mask.shape).astype(np.float32)
    out[~mask] = np.nan
    return out


def _separated(kp: Sequence[cv2.KeyPoint], radius: float) -> list[int]:
    """Indices of keypoints, strongest first, with no stronger keypoint within ``radius`` pixels.

    SIFT reports several orientations (and nearby scales) at one location; such twins would be
    ambiguous predictions that no association can tell apart.
    """
    from scipy.spatial import cKDTree  # on first use: only this estimator needs scipy at all

    pts = np.array([k.pt for k in kp], dtype=float).reshape(-1, 2)
    neighbours: list[list[int]] = [[] for _ in kp]
    for i, j in cKDTree(pts).query_pairs(radius) if len(kp) else ():
        neighbours[i].append(j)
        neighbours[j].append(i)
    suppressed = np.zeros(len(kp), dtype=bool)
    for i in sorted(range(len(kp)), key=lambda i: -kp[i].response):
        if not suppressed[i]:
            suppressed[neighbours[i]] = True
    return list(np.flatnonzero(~suppressed))


def _ransac(ref: F64, cur: F64) -> FeatureMatch:
    """RANSAC homography (2 px) and fundamental matrix (0.7 px) of matched points, as the direct init."""
    H, hin = cv2.findHomography(ref, cur, cv2.RANSAC, 2.0, maxIters=4000, confidence=0.999)
    F, fin = (None, None)
    if len(ref) >= 8:
        F, fin = cv2.findFundamentalMat(ref, cur, cv2.FM_RANSAC, 0.7, 0.999, 4000)
    if F is not None and F.shape != (3, 3):
        F = F[:3]
    none = np.zeros(len(ref), dtype=bool)
    return FeatureMatch(
        ref=ref, cur=cur, H=model_matrix(H), H_inliers=none if hin is None else hin.ravel() > 0,
        F=model_matrix(F), F_inliers=none if fin is None else fin.ravel() > 0,
    )  # fmt: skip
