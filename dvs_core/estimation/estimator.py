"""DirectEstimator: photogeometric direct image registration (Section IV) with ESM.

Boundary: the estimator sees ONLY images, the template and the assumed intrinsics K̂ (used by the
twist predictor).  Never depth, the true K or the true pose.

``initialise`` registers a possibly far image: SIFT + RANSAC (H and F) seed both a planar and a
parallax model, each refined coarse to fine; with ``parallax="auto"`` the parallax model is kept only if
it lowers the direct cost (32) by the fraction ``parallax_gain`` (a planar object is detected this way
and e is then held at 0).  ρ* belongs to the reference image: once estimated it is kept, and each
``track`` call refines it recursively under a Gaussian prior that accumulates the information of the
previous frames.  ``track`` starts from the last estimate moved by the twist predictor, on the finest
level alone when the previous frame's prediction was good (its correction below ``_SINGLE_LEVEL_PX``),
else on ``track_levels`` levels coarse to fine.  Coarse levels stop at steps of ``_COARSE_TOLERANCE`` of
their own pixels, the finest at ``tolerance``.

Threads: the fused pass runs on two threads (:mod:`dvs_core.estimation.solver`), and constructing an
estimator limits BLAS to one thread for the process (:mod:`dvs_core.estimation.blas`: OpenBLAS's
spinning workers otherwise take the second core).
"""

from __future__ import annotations

import time
from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera, SharedCamera
from dvs_core.estimation.blas import limit_blas_threads
from dvs_core.estimation.features import ReferenceFeatures, parallax_seed
from dvs_core.estimation.options import EstimatorOptions
from dvs_core.estimation.photometric import PhotometricModel
from dvs_core.estimation.predictor import TwistPredictor
from dvs_core.estimation.result import Registration
from dvs_core.estimation.solver import (
    _CONTROL,
    LevelResult,
    Prior,
    Problem,
    c_information,
    control_points,
    evaluate,
    solve_level,
)
from dvs_core.estimation.template import Template, as_channels, gradient_stack
from dvs_core.estimation.warp import GeoState, project
from dvs_core.geometry import sl3_normalise

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["DirectEstimator"]

_SINGLE_LEVEL_PX = 2.0
"""Correction (full-res px) of the last tracked frame below which tracking uses the finest level only."""
_COARSE_TOLERANCE = 0.05
"""Step (in its own pixels) that ends a coarse level: it only has to bring the estimate into the basin of
the next level, several of its pixels wide; below ~0.05 px its steps follow the noise of the blurred
cost (on the plane pair the coarsest level spent 12 of its 20 iterations there)."""


class DirectEstimator:
    """Estimate g = {G, e, ρ*} and h = {S, β} minimising (32) between I* (template T*) and I."""

    def __init__(
        self,
        reference_image: ArrayLike,
        region: object,
        K_hat: Camera | SharedCamera,
        *,
        options: EstimatorOptions | None = None,
    ) -> None:
        intrinsics = SharedCamera.of(K_hat)  # a run's shared K̂, read by the predictor at call time
        self.options = EstimatorOptions() if options is None else options
        if not isinstance(self.options, EstimatorOptions):
            raise ValueError("options must be an EstimatorOptions")
        o = self.options
        limit_blas_threads()  # the fused pass takes both cores (dvs_core.estimation.blas)
        self.template = Template(
            reference_image,
            region,
            color=o.color,
            levels=o.pyramid_levels,
            parallax_degree=o.parallax_degree,
            surface_degree=o.surface_degree,
            max_pixels=o.max_pixels,
        )
        t = self.template
        self.model = PhotometricModel(o.photometric, t.channels, t.surface.size)
        self.predictor = TwistPredictor(intrinsics)
        self._control_rho = t.rho_basis.values(_CONTROL)
        self._features: ReferenceFeatures | None = None
        self._state: tuple[GeoState, F64] | None = None
        self._prior: Prior | None = None
        self._correction = float("inf")
        self.planar: bool | None = None if o.parallax == "auto" else o.parallax == "off"

    # ----------------------------------------------------------------------------------- public
    def initialise(self, image: ArrayLike) -> Registration:
        """Global initialisation (features + RANSAC) followed by coarse-to-fine direct refinement."""
        t0 = time.perf_counter()
        t = self.template
        img = as_channels(image, self.options.color, t.shape)
        pyr = self._pyramid(img, len(t.levels))
        if self._features is None:
            self._features = ReferenceFeatures(t.image, t.mask)
        fm = self._features.match(img)
        nb = t.rho_basis.size
        c0 = np.eye(nb)[0]
        G_h = sl3_normalise(t.N @ fm.H @ t.N_inv) if fm is not None and fm.H is not None else np.eye(3)
        planar = GeoState(G_h, np.zeros(3), c0, e_free=False, c_free=False)
        best = self._register(pyr, planar, None, range(len(t.levels) - 1, -1, -1), None)
        best_planar = True
        if self.options.parallax != "off":
            seed = self._parallax_seed(fm, planar)
            if seed is not None:
                res = self._register(pyr, seed, None, range(len(t.levels) - 1, -1, -1), None)
                if self.options.parallax == "on" or self._parallax_wins(res, best):
                    best, best_planar = res, False
        final = best[0]
        if self.options.parallax == "on":
            best_planar = False
        self.planar = best_planar
        self._prior = None
        self._correction = float("inf")
        if final.failure is None:
            self._state = (replace(final.geo, e_free=not best_planar, c_free=False), final.theta)
            if not best_planar:
                self._prior = Prior(final.geo.c.copy(), best[2])
        return self._result(best, t0)

    def track(
        self, image: ArrayLike, twist: ArrayLike | None = None, dt: float | None = None
    ) -> Registration:
        """Register from the last estimate moved by the predictor (twist ξ = (v, ω) over dt, current frame).

        Falls back to :meth:`initialise` when not initialised yet or when tracking fails.
        """
        if self._state is None:
            return self.initialise(image)
        t0 = time.perf_counter()
        img = as_channels(image, self.options.color, self.template.shape)
        geo, theta = self._state
        if twist is not None:
            if dt is None:
                raise ValueError("dt is required with a twist")
            t = self.template
            G_px, e_px = t.N_inv @ geo.G @ t.N, t.N_inv @ geo.e
            G_px, e_px = self.predictor.predict(G_px, e_px, np.asarray(twist, dtype=float), float(dt))
            geo = replace(geo, G=sl3_normalise(t.N @ G_px @ t.N_inv), e=geo.e if self.planar else t.N @ e_px)
        refine = self.options.refine_parallax and not self.planar
        geo = replace(geo, c_free=refine)
        prior = self._prior if refine else None
        n_track = min(self.options.track_levels, len(self.template.levels))
        n = 1 if self._correction < _SINGLE_LEVEL_PX else n_track
        pyr = self._pyramid(img, n)
        res = self._register(pyr, geo, theta, range(n - 1, -1, -1), prior)
        if res[0].failure is not None and n < n_track:  # the prediction was worse than the last one
            pyr = self._pyramid(img, n_track)
            again = self._register(pyr, geo, theta, range(n_track - 1, -1, -1), prior)
            res = (again[0], res[1] + again[1], again[2], res[3] + again[3])
        final = res[0]
        if final.failure is not None:
            return self.initialise(image)
        before, after = (control_points(g, self._control_rho, self.template.scale) for g in (geo, final.geo))
        self._correction = float(np.abs(after - before).max())
        self._state = (replace(final.geo, c_free=False), final.theta)
        if refine and self._prior is not None:
            self._prior = Prior(final.geo.c.copy(), self._prior.info + res[2])
        if twist is not None and not self.planar:
            self.predictor.observe(self.template.N_inv @ final.geo.e)
        return self._result(res, t0)

    def error_image(self, image: ArrayLike, r: Registration) -> F32:
        """Photometric error S•I(w(p*)) + β − I*(p*) over the template's bounding box (NaN outside)."""
        t = self.template
        img = as_channels(image, self.options.color, t.shape)
        x0, y0, w, h = t.bbox
        gu, gv = np.meshgrid(np.arange(x0, x0 + w, dtype=float), np.arange(y0, y0 + h, dtype=float))
        pix = np.stack([gu.ravel(), gv.ravel()], axis=1)
        p = r.warp(pix)
        bad = ~np.isfinite(p).all(axis=1)
        p[bad] = -1e4
        mx, my = (p[:, k].astype(np.float32).reshape(h, w) for k in (0, 1))
        warped = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        flat = warped.reshape(h * w, -1).T
        theta = np.asarray(r.photometric["theta"], dtype=float)
        pred = self.model.apply(theta, t.surface.values(t.to_normalised(pix)), flat)
        ref = t.image[y0 : y0 + h, x0 : x0 + w].reshape(h * w, -1).T
        err = (pred - ref).T.reshape((h, w) if t.channels == 1 else (h, w, 3)).astype(np.float32)
        err[~t.mask[y0 : y0 + h, x0 : x0 + w]] = np.nan
        return err

    # ---------------------------------------------------------------------------------- internal
    def _pyramid(self, img: F32, n: int) -> list[F32]:
        """Gradient stacks (:func:`gradient_stack`) of the n finest levels of a validated current image."""
        pyr = [img]
        for _ in range(1, n):
            pyr.append(cv2.pyrDown(pyr[-1]))
        return [gradient_stack(p) for p in pyr]

    def _problem(self, pyr: list[F32], lv: int, prior: Prior | None, scale: float = 1.0) -> Problem:
        o = self.options
        return Problem(
            level=self.template.levels_for_scale(scale)[lv],
            stack=pyr[lv],
            model=self.model,
            control_rho=self._control_rho,
            robust=o.robust_kernel if o.robust else None,
            min_visible=o.min_visible,
            max_iterations=o.max_iterations,
            tol_px=(o.tolerance if lv == 0 else max(o.tolerance, _COARSE_TOLERANCE)) * 2.0**lv,
            px_per_unit=self.template.scale,
            prior=prior,
        )

    def _register(
        self, pyr: list[F32], geo: GeoState, theta: F64 | None, levels: range, prior: Prior | None
    ) -> tuple[LevelResult, int, F64, list[float]]:
        """Coarse-to-fine ESM; returns (finest result, total iterations, c-information, cost history)."""
        if theta is None:
            pb = self._problem(pyr, levels[0], None)
            ev = evaluate(pb, geo, self.model.identity())
            vis = ev.visible if ev.visible.any() else np.ones_like(ev.visible)
            warped = np.nan_to_num(ev.r + pb.level.ref)  # identity h: the residual is I(w(p*)) − I*(p*)
            theta = self.model.initial(warped[:, vis], pb.level.ref[:, vis])
        total, history = 0, []
        res: LevelResult | None = None
        scale = 1.0
        for lv in levels:
            pb = self._problem(pyr, lv, prior, scale)
            res = solve_level(pb, geo, theta)
            total += res.iterations
            history.extend(res.costs)
            if res.failure is not None:
                break
            geo, theta = res.geo, res.theta
            scale = self._scale(geo)
        assert res is not None
        info = None
        if res.failure is None and not np.all(res.geo.e == 0):
            info = res.c_information if res.c_information is not None else self._information(pyr, res)
        return res, total, info, history

    def _scale(self, geo: GeoState) -> float:
        """Linear magnification of the template in the current image (area ratio of a small triangle)."""
        h = 0.05
        pts = np.array([[0.0, 0.0], [h, 0.0], [0.0, h]])
        p, _ = project(geo.G, geo.e, pts, self.template.rho_basis.values(pts) @ geo.c)
        a, b = p[1] - p[0], p[2] - p[0]
        return float(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])) / h)

    def _information(self, pyr: list[F32], res: LevelResult) -> F64:
        """Information Λ (sum over pixels) the finest level carries about the parallax coefficients c."""
        geo = replace(res.geo, c_free=True)
        return c_information(evaluate(self._problem(pyr, 0, None), geo, res.theta), geo)

    def _parallax_seed(self, fm: object, planar: GeoState) -> GeoState | None:
        from dvs_core.estimation.features import FeatureMatch

        t = self.template
        if not isinstance(fm, FeatureMatch) or fm.F is None or fm.F_inliers.sum() < 15:
            return None
        inl = fm.F_inliers
        F_n = t.N_inv.T @ fm.F @ t.N_inv
        G, e, c, disp = parallax_seed(
            F_n, t.to_normalised(fm.ref[inl]), t.to_normalised(fm.cur[inl]), t.rho_basis
        )
        if self.options.parallax == "auto" and fm.prefers_plane and disp * t.scale < 0.5:
            return None  # F-vs-H: the homography explains the matches and the parallax is sub-pixel
        return GeoState(G, e, c, e_free=True, c_free=True)

    def _parallax_wins(self, par: tuple[LevelResult, ...], pl: tuple[LevelResult, ...]) -> bool:
        a, b = par[0], pl[0]
        if a.failure is not None:
            return False
        if b.failure is not None:
            return True
        return a.rms**2 < (1.0 - self.options.parallax_gain) * b.rms**2

    def _result(self, res: tuple[LevelResult, int, F64 | None, list[float]], t0: float) -> Registration:
        final, total, _, history = res
        t = self.template
        geo = final.geo
        G = t.N_inv @ geo.G @ t.N
        e = t.N_inv @ geo.e
        planar = bool(np.all(geo.e == 0))
        x0, y0, w, h = t.bbox
        rho_map = np.full((h, w), np.nan, dtype=np.float32)
        if not planar:
            lv0 = t.levels[0]
            bx0, by0, bw, bh = lv0.box
            vals = (lv0.rho_box @ geo.c).reshape(bh, bw)
            sub = vals[y0 - by0 : y0 - by0 + h, x0 - bx0 : x0 - bx0 + w]
            rho_map[:] = sub
        else:
            rho_map[:] = 0.0
        rho_map[~t.mask[y0 : y0 + h, x0 : x0 + w]] = np.nan
        M, a, beta = self.model.split(final.theta)
        photometric: dict[str, object] = {
            "kind": self.model.kind,
            "gain": M.copy(),
            "bias": beta.copy(),
            "surface": a.copy(),
            "theta": final.theta.copy(),
        }
        failure = final.failure
        if failure is None and final.median_abs > max(0.35 * float(np.std(t.levels[0].ref)), 4.0):
            failure = f"diverged: median absolute error {final.median_abs:.1f} grey levels after registration"
        return Registration(
            G=G,
            e=e,
            coefficients=geo.c.copy(),
            photometric=photometric,
            iterations=total,
            cost_history=history,
            rms=final.rms,
            converged=final.converged,
            visible_fraction=final.visible_fraction,
            ms=1e3 * (time.perf_counter() - t0),
            failure=failure,
            planar=planar,
            rho_map=rho_map,
            _basis=t.rho_basis,
            _N=t.N,
        )
