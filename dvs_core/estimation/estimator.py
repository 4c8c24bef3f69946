"""DirectEstimator: photogeometric direct image registration (Section IV) with ESM.

Boundary: the estimator sees ONLY images, the template and the assumed intrinsics K̂ (used by the
twist predictor).  Never depth, the true K or the true pose.

``initialise`` registers a possibly far image: features (ORB, SIFT as fallback) + RANSAC (H and F)
seed a planar and a parallax model, and the planar fit seeds a second parallax fit; each is refined
coarse to fine.  Every fit is self-checked without ground truth (:mod:`dvs_core.estimation.check`),
and with ``parallax="auto"`` the parallax model is kept when Schwarz's penalised cost prefers it
(:mod:`dvs_core.estimation.selection`); a planar estimate has e held at 0, and tracking re-tests the
parallax model every ``_RETEST_FRAMES`` frames.  ρ* belongs to the reference image: once estimated it
is kept, and each ``track`` call refines it recursively under a Gaussian prior that accumulates the
information of the previous frames.  ``track`` starts from the last estimate moved by the twist
predictor (and by the correction the last frame made to its G, :meth:`TwistPredictor.carry`), on the
finest level alone when the previous frame's prediction was good (its correction below
``_SINGLE_LEVEL_PX``), else on ``track_levels`` levels coarse to fine, with the current image's
gradients on a window around the predicted warp (:func:`_level_image`).  Coarse levels stop at steps of
``_COARSE_TOLERANCE`` of their own pixels, the finest at ``tolerance``.

Threads: the fused pass runs on two threads (:mod:`dvs_core.estimation.solver`), and constructing an
estimator limits BLAS to one thread for the process (:mod:`dvs_core.estimation.blas`: OpenBLAS's
spinning workers otherwise take the second core).
"""

from __future__ import annotations

import functools
import time
from dataclasses import replace
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera, SharedCamera
from dvs_core.estimation.blas import limit_blas_threads
from dvs_core.estimation.check import (
    Check,
    ambiguity_failure,
    feature_failure,
    local_scale_failure,
    search_failure,
    self_check,
)
from dvs_core.estimation.features import FeatureMatch, ReferenceFeatures, parallax_seed
from dvs_core.estimation.options import EstimatorOptions
from dvs_core.estimation.photometric import PhotometricModel
from dvs_core.estimation.plane_motion import PlaneTranslation
from dvs_core.estimation.predictor import TwistPredictor
from dvs_core.estimation.result import Registration
from dvs_core.estimation.selection import choose_parallax, common_inliers
from dvs_core.estimation.solver import (
    _CONTROL,
    LevelResult,
    Prior,
    Problem,
    Window,
    c_information,
    control_points,
    evaluate,
    solve_level,
)
from dvs_core.estimation.template import Level, Template, as_channels, gradient_stack
from dvs_core.estimation.warp import GeoState, project
from dvs_core.geometry import sl3_normalise

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["DirectEstimator"]

_SINGLE_LEVEL_PX = 2.0
"""Correction (full-res px) of the last tracked frame below which tracking uses the finest level only."""
_PLANE_SEEDS = 3
"""Parallax seeds from the planar fit (e = 0, ρ* along each of the first basis functions)."""
_FINISH = 2
"""Parallax seeds refined on the finest level after the coarse levels (lowest cost first)."""
_RETEST_FRAMES = 10
"""Tracked planar frames between two tests of the parallax model (``parallax="auto"``)..."""
_RETEST_MIN_FRAMES = 2
"""... or fewer while the planar fit leaves a local misregistration above ``_RETEST_PX`` (px)."""
_RETEST_PX = 0.1
_REFIT_FRAMES = 10
"""Tracked parallax frames between two refits of the parallax model while the self-check reads a local
misregistration above ``_RETEST_PX``.  On paper-fig2-saddle (640×480) that reading stays at 0.10–0.25 px
for most of the run: refitting every 2 frames spent 70 refits (a quarter of the run's ESM passes) for
0.107 mm at step 307, every 10 frames 15 refits for 0.107 mm at step 309 (never: 0.127 mm)."""
_COARSE_TOLERANCE = 0.05
"""Step (in its own pixels) that ends a coarse level: it only has to bring the estimate into the basin of
the next level, several of its pixels wide; below ~0.05 px its steps follow the noise of the blurred
cost (on the plane pair the coarsest level spent 12 of its 20 iterations there)."""


class DirectEstimator:
    """Estimate g = {G, e, ρ*} and h = {S, β} minimising (32) between I* (template T*) and I.

    An :class:`~dvs_core.estimation.Estimator`; ``refine`` and ``level_problem`` are the entry points
    of registrations from an outside seed and of timings (``dvs bench registration``)."""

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
        self._plane = PlaneTranslation()
        self._plane_version = intrinsics.version  # b is learnt under one K̂: a change restarts it
        self._control_rho = t.rho_basis.values(_CONTROL)
        self._features: ReferenceFeatures | None = None
        self._state: tuple[GeoState, F64 | None] | None = None  # (geometry, θ; None: θ restarts)
        self._prior: Prior | None = None
        self._correction = float("inf")
        self.planar: bool | None = None if o.parallax == "auto" else o.parallax == "off"
        self._since_test = 0

    # ----------------------------------------------------------------------------------- public
    @property
    def intrinsics(self) -> SharedCamera:
        """The owner of K̂ this estimator reads (a live change of K̂ is made on it: the predictor and the
        planar tracker then restart as fresh ones for the new K̂)."""
        return self.predictor.intrinsics

    def initialise(self, image: ArrayLike) -> Registration:
        """Global initialisation: features + RANSAC seeds, each refined coarse to fine by (32), then the
        model choice among the fits that pass the self-check (:mod:`dvs_core.estimation.check`).

        Seeds: the planar model from the RANSAC homography H; the parallax model from the fundamental
        matrix F (:func:`parallax_seed`) and from the planar fit (e = 0, ρ* along the first basis
        function).  The parallax model is always fitted unless ``parallax="off"``; of its fits the one
        of lowest cost is kept, and with ``"auto"`` it is compared with the planar fit by the penalised
        cost of :mod:`dvs_core.estimation.selection`.  A planar choice must then pass test 7 (no parallax
        fit the residuals accept lies more than 1 px from it); a planar choice the self-check refuses
        (tests 0–8) gives way to the parallax fit when that one passes tests 0–6 and 8.
        """
        t0 = time.perf_counter()
        t = self.template
        o = self.options
        img = as_channels(image, o.color, t.shape)
        pyr = self._pyramid(img, len(t.levels))
        if self._features is None:
            self._features = ReferenceFeatures(t.image, t.mask)
        fm = self._features.match(img)
        all_levels = range(len(t.levels) - 1, -1, -1)
        G_h = sl3_normalise(t.N @ fm.H @ t.N_inv) if fm is not None and fm.H is not None else np.eye(3)
        c0 = np.eye(t.rho_basis.size)[0]
        plane_seed = GeoState(G_h, np.zeros(3), c0, False, False)
        planar = self._register(pyr, plane_seed, None, all_levels, None, check=False)  # checked if chosen
        best, parallax = planar, None
        fits: list[_Fit] = []  # the parallax fits made (test 7's other explanations)
        if o.parallax != "off":
            seeds: list[tuple[GeoState, F64 | None]] = []
            seed = self._parallax_seed(fm)
            if seed is not None:
                seeds.append((seed, None))
            if planar.res.failure is None:
                for k in range(min(_PLANE_SEEDS, t.rho_basis.size)):
                    c = np.eye(t.rho_basis.size)[k]
                    seeds.append((replace(planar.res.geo, c=c, e_free=True, c_free=True), planar.res.theta))
            parallax, fits = self._multistart(pyr, seeds) if seeds else (None, [])
            if parallax is not None and planar.res.failure is None and not parallax.res.rms <= planar.res.rms:
                fits.append(self._parallax_from(pyr, planar))  # it nests the planar fit
                parallax = _best([parallax, fits[-1]])
            if o.parallax == "on" and parallax is not None:
                best = parallax
            elif parallax is not None:
                best = self._choose(pyr, planar, parallax)
        if best is planar:  # the planar fit's self-check is needed only now, if it is chosen
            best = planar = self._checked(planar)
        failure = self._verdict(best, fm) or self._ambiguity_failure(best, fits)
        if o.parallax == "auto" and parallax is not None and best is planar and failure is not None:
            if (self._verdict(parallax, fm) or self._ambiguity_failure(parallax, fits)) is None:
                best, failure = parallax, None  # it nests the planar model
        self.planar = bool(np.all(best.res.geo.e == 0))
        self._prior = None
        self._correction = float("inf")
        self.predictor.carry(None)
        self._since_test = 0
        if failure is None:
            self._state = (replace(best.res.geo, e_free=not self.planar, c_free=False), best.res.theta)
            if not self.planar:
                self._prior = _prior(best.res.geo.c, best.info)
        reg = self._result(best, t0)
        return reg if reg.failure == failure else replace(reg, failure=failure)

    def _verdict(self, fit: _Fit, fm: FeatureMatch | None) -> str | None:
        """Why ``fit`` is not usable after ``initialise`` (tests 0–6 and 8 of the self-check), or None."""
        return (
            _failure(fit) or self._feature_failure(fit, fm) or self._search_failure(fit)
            or local_scale_failure(fit.check)
        )

    def _ambiguity_failure(self, kept: _Fit, fits: list[_Fit]) -> str | None:
        """Test 7 of the self-check: the fit ``kept`` against each other parallax fit of ``fits`` that lies
        too far from it and whose residuals pass tests 0–3 as well (the first such); the others'
        self-checks are made here, for the far ones only, if they were deferred (and kept in ``fits``:
        the fallback to the parallax fit reads them again)."""
        t = self.template
        pn = t.levels[0].pn[::4]
        for i, other in enumerate(fits):
            if other.res is kept.res or other.res.failure is not None:
                continue
            failure = ambiguity_failure(kept.res.geo, other.res.geo, t.rho_basis, pn, t.scale)
            if failure is None:
                continue
            fits[i] = other = self._checked(other)
            if other.check is not None and other.check.residuals_fit:  # else the images tell it apart
                return failure
        return None

    def _feature_failure(self, fit: _Fit, fm: FeatureMatch | None) -> str | None:
        """Test 5 of the self-check: the warp against the RANSAC-consistent matches (``feature_failure``)."""
        if fm is None:
            return None
        t = self.template
        inl = fm.H_inliers | fm.F_inliers
        ref, cur = t.to_normalised(fm.ref[inl]), t.to_normalised(fm.cur[inl])
        return feature_failure(fit.res.geo, t.rho_basis, ref, cur, t.scale)

    def _search_failure(self, fit: _Fit) -> str | None:
        """Test 6 of the self-check: the tiles searched for their texture around the warp."""
        assert fit.res.residuals is not None and fit.res.warped is not None
        basis = self.template.rho_basis
        return search_failure(fit.level, fit.res.geo, fit.res.residuals, basis, 1.0, fit.res.warped)

    def refine(
        self,
        image: ArrayLike,
        G: ArrayLike,
        e: ArrayLike | None = None,
        coefficients: ArrayLike | None = None,
    ) -> Registration:
        """ESM on all levels coarse to fine from a given warp (29) — G and e in pixel coordinates as in
        :class:`Registration`, ρ*'s coefficients c — without features, model choice or prior, then the
        self-check; the estimator's tracking state is left unchanged.

        With ``parallax="off"`` the planar model (e held at 0); otherwise e (default 0) and ρ* (default:
        the first basis function, off the saddle of ρ*e at e = 0) are free.  The photometric parameters
        start from the least-squares fit at the given warp.  For registrations from an outside seed
        (``dvs bench registration`` starts it from the homography ECC starts from).
        """
        t0 = time.perf_counter()
        t = self.template
        img = as_channels(image, self.options.color, t.shape)
        G = np.asarray(G, dtype=float)
        e = np.zeros(3) if e is None else np.asarray(e, dtype=float)
        c = np.eye(t.rho_basis.size)[0] if coefficients is None else np.asarray(coefficients, dtype=float)
        if G.shape != (3, 3) or e.shape != (3,) or c.shape != (t.rho_basis.size,):
            raise ValueError(f"G must be 3×3, e of 3 and coefficients of {t.rho_basis.size} values")
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(e)) and np.all(np.isfinite(c))):
            raise ValueError("G, e and coefficients must be finite")
        free = self.options.parallax != "off"
        geo = GeoState(sl3_normalise(t.N @ G @ t.N_inv), t.N @ e, c, e_free=free, c_free=free)
        n = len(t.levels)
        return self._result(self._register(self._pyramid(img, n), geo, None, range(n - 1, -1, -1), None), t0)

    def level_problem(self, image: ArrayLike, level: int = 0) -> Problem:
        """The problem (32) of pyramid level ``level`` (0 = finest) for ``image``, as ``track`` builds it
        (no prior): for driving :func:`dvs_core.estimation.solver.solve_level` directly, e.g. to time
        one ESM iteration (``dvs bench registration``)."""
        n = len(self.template.levels)
        if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level < n:
            raise ValueError(f"level must be an integer in [0, {n - 1}], got {level!r}")
        img = as_channels(image, self.options.color, self.template.shape)
        return self._problem(self._pyramid(img, level + 1), level, None)

    def continue_from(self, other: DirectEstimator) -> None:
        """Take over the tracking state of ``other``, an estimator of the same template (its geometry
        G, e, ρ* and ρ*'s prior, the model choice and the twist predictor; the photometric parameters
        restart from the next image): used to change the photometric model (30) mid-run."""
        self._state = (other._state[0], None) if other._state is not None else None
        self._prior, self.planar, self.predictor = other._prior, other.planar, other.predictor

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
        plane_step: tuple[F64, F64] | None = None
        predicted: GeoState | None = None
        if twist is not None:
            if dt is None:
                raise ValueError("dt is required with a twist")
            t = self.template
            G_px, e_px = t.N_inv @ geo.G @ t.N, t.N_inv @ geo.e
            G_px, e_px = self.predictor.predict(G_px, e_px, np.asarray(twist, dtype=float), float(dt))
            G_n, e_n = sl3_normalise(t.N @ G_px @ t.N_inv), t.N @ e_px
            if self.planar:  # the translation moves G through the plane (e stays 0)
                if self._plane_version != self.predictor.intrinsics.version:  # as a fresh estimator would
                    self._plane, self._plane_version = PlaneTranslation(), self.predictor.intrinsics.version
                pending = self.predictor.translation_step
                step = np.zeros(3) if pending is None else pending
                plane_step = (G_n, t.N @ step)
                unknown = self._plane.b is None and bool(np.any(step != 0))  # rotation alone: worse than none
                G_n, e_n = geo.G if unknown else self._plane.predict(*plane_step), np.zeros(3)
            predicted = replace(geo, G=G_n, e=e_n)
            G_lag = self.predictor.carried(t.N_inv @ G_n @ t.N)
            geo = predicted if G_lag is None else replace(predicted, G=sl3_normalise(t.N @ G_lag @ t.N_inv))
        refine = self.options.refine_parallax and not self.planar
        geo = replace(geo, c_free=refine)
        prior = self._prior if refine else None
        n_track = min(self.options.track_levels, len(self.template.levels))
        n = 1 if self._correction < _SINGLE_LEVEL_PX else n_track
        pyr = self._pyramid(img, n, geo)
        fit = self._register(pyr, geo, theta, range(n - 1, -1, -1), prior, tracked=True)
        if _failure(fit) is not None and n < n_track:  # the prediction was worse than the last one
            pyr = self._pyramid(img, n_track, geo)
            again = self._register(pyr, geo, theta, range(n_track - 1, -1, -1), prior, tracked=True)
            fit = again._replace(
                iterations=fit.iterations + again.iterations, history=fit.history + again.history
            )
        if _failure(fit) is not None:
            return self.initialise(image)
        final = fit.res
        before, after = (control_points(g, self._control_rho, self.template.scale) for g in (geo, final.geo))
        self._correction = float(np.abs(after - before).max())
        tracked = fit
        if self.planar and self.options.parallax == "auto":
            fit = self._retest_parallax(pyr, fit)
        elif refine:
            fit = self._refit_parallax(pyr, fit)
        final = fit.res
        if predicted is not None:  # none after a refit or a retest replaced the fit (e and ρ* jump)
            t = self.template
            pair = (t.N_inv @ predicted.G @ t.N, t.N_inv @ final.geo.G @ t.N)
            self.predictor.carry(pair if fit is tracked else None)
        self._state = (replace(final.geo, c_free=False), final.theta)
        if refine and self._prior is not None:
            self._prior = _prior(final.geo.c, self._prior.info + _info(fit))
        if twist is not None and not self.planar:
            self.predictor.observe(self.template.N_inv @ final.geo.e)
        elif plane_step is not None and self.planar:
            self._plane.observe(final.geo.G, *plane_step)
        return self._result(fit, t0)

    def _refit_parallax(self, pyr: list[_LevelImage], fit: _Fit) -> _Fit:
        """While the self-check reads a local misregistration above :data:`_RETEST_PX`, refit the parallax
        model by :meth:`_parallax_from` (at most every :data:`_REFIT_FRAMES` frames) and keep the
        refit when it lowers the posterior cost (:meth:`_posterior_cost`) or when the data reject the prior
        (:meth:`_prior_rejected`).  A prior accumulated while the parallax was barely observable (an
        initialisation near the reference) would otherwise pin a wrong ρ* and e near the saddle at 0; its
        information grows with ‖e‖², so it gives way at once.  A prior that a wrong initial split of ρ*
        and G gathered at a large baseline is confident but wrong: the refit's gain is then significant.
        Near the goal, where e → 0 leaves ρ* unobservable, a refit that lowers the RMS by noise (0.001
        grey) and moves ρ* away from what the run has seen is refused: kept, it moved the plane of G and
        so ε_ω of (15), and the loop settled 20 mm and 1.2° from the goal with ε ≈ 0."""
        self._since_test += 1
        misfit = fit.check is not None and fit.check.misregistration_px > _RETEST_PX
        if not misfit or self._since_test < _REFIT_FRAMES:
            return fit
        self._since_test = 0
        refit = self._parallax_from(pyr, fit)
        if _failure(refit) is not None:
            return fit
        if not (self._posterior_cost(refit) < self._posterior_cost(fit) or self._prior_rejected(fit, refit)):
            return fit
        self._prior = _prior(refit.res.geo.c, refit.info)
        return refit._replace(info=np.zeros_like(self._prior.info))  # its information is in the new prior

    def _posterior_cost(self, fit: _Fit) -> float:
        """Cost of (32) per template pixel under the tracker's Gaussian prior on ρ*'s coefficients (the
        cost tracking minimises): ½ Σ_channels r² at the fit's RMS, plus ½ (c − c₀)ᵀ Λ (c − c₀) / N."""
        assert fit.res.residuals is not None
        channels, n = fit.res.residuals.shape
        data = 0.5 * channels * fit.res.rms**2
        if self._prior is None:
            return data
        d = fit.res.geo.c - self._prior.c0
        return data + 0.5 * float(d @ self._prior.info @ d) / n

    def _prior_rejected(self, fit: _Fit, refit: _Fit) -> bool:
        """Schwarz's test of :mod:`dvs_core.estimation.selection` between the tracked fit and the refit
        free of the prior, the n_b − 1 coefficients of ρ* (on the sphere of the scale gauge) counted as
        the parameters the prior held: the refit explains the image significantly better."""
        assert fit.res.residuals is not None and refit.res.residuals is not None
        extra = self.template.rho_basis.size - 1
        return choose_parallax(refit.level, fit.res.residuals, refit.res.residuals, extra).parallax

    def _parallax_from(self, pyr: list[_LevelImage], fit: _Fit) -> _Fit:
        """The parallax model fitted on the finest level, without prior, from the homography of ``fit``
        with e = 0 and ρ* along the first basis function (off the saddle of the bilinear term ρ*e)."""
        c0 = np.eye(self.template.rho_basis.size)[0]
        seed = replace(fit.res.geo, e=np.zeros(3), c=c0, e_free=True, c_free=True)
        return self._register(pyr, seed, fit.res.theta, range(0, -1, -1), None)

    def _retest_parallax(self, pyr: list[_LevelImage], planar: _Fit) -> _Fit:
        """Every :data:`_RETEST_FRAMES` planar frames, or every :data:`_RETEST_MIN_FRAMES` while the
        self-check reads a local misregistration above :data:`_RETEST_PX` in the planar fit, fit the
        parallax model from the planar estimate on the finest level and switch to it when the penalised
        cost of :meth:`_choose` prefers it (parallax becomes observable as the baseline grows)."""
        self._since_test += 1
        misfit = planar.check is not None and planar.check.misregistration_px > _RETEST_PX
        if self._since_test < (_RETEST_MIN_FRAMES if misfit else _RETEST_FRAMES):
            return planar
        self._since_test = 0
        parallax = self._parallax_from(pyr, planar)
        best = self._choose(pyr, planar, parallax)
        if best is parallax:
            self.planar = False
            self._prior = _prior(parallax.res.geo.c, parallax.info)
        return best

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
        flat = np.asarray(warped, dtype=np.float32).reshape(h * w, -1).T
        theta = np.asarray(r.photometric["theta"], dtype=float)
        pred = self.model.apply(theta, t.surface.values(t.to_normalised(pix)), flat)
        ref = t.image[y0 : y0 + h, x0 : x0 + w].reshape(h * w, -1).T
        err = (pred - ref).T.reshape((h, w) if t.channels == 1 else (h, w, 3)).astype(np.float32)
        err[~t.mask[y0 : y0 + h, x0 : x0 + w]] = np.nan
        return err

    # ---------------------------------------------------------------------------------- internal
    def _pyramid(self, img: F32, n: int, geo: GeoState | None = None) -> list[_LevelImage]:
        """Gradient stacks (:func:`gradient_stack`) of the n finest levels of a validated current image;
        with ``geo`` (tracking) each over the window the template warps to under ``geo``
        (:func:`_level_image`)."""
        levels = [img]
        for _ in range(1, n):
            levels.append(np.asarray(cv2.pyrDown(levels[-1]), dtype=np.float32))
        bounds = None if geo is None else self._warped_bounds(geo)
        return [_level_image(p, None if bounds is None else bounds / 2.0**lv) for lv, p in enumerate(levels)]

    def _warped_bounds(self, geo: GeoState) -> F64 | None:
        """(x_min, y_min, x_max, y_max) of the template's pixels warped by (29) under ``geo`` (every
        :data:`_BOUNDS_STRIDE`-th, in full-resolution pixels of the current image); None when the warp
        is not finite there."""
        t = self.template
        lv = t.levels[0]
        k = slice(None, None, _BOUNDS_STRIDE)
        p, _ = project(geo.G, geo.e, lv.pn[k], lv.rho[k] @ geo.c)
        u, v = p[:, 0], p[:, 1]  # column by column: numpy's min(axis=0) of an (N, 2) array is 10x slower
        box = np.array([u.min(), v.min(), u.max(), v.max()])
        if not np.all(np.isfinite(box)):
            return None
        return box * t.scale + np.tile(t.N_inv[:2, 2], 2)

    def _problem(self, pyr: list[_LevelImage], lv: int, prior: Prior | None, scale: float = 1.0) -> Problem:
        o = self.options
        return Problem(
            level=self.template.levels_for_scale(scale)[lv],
            stack=pyr[lv].stack,
            model=self.model,
            control_rho=self._control_rho,
            robust=o.robust_kernel if o.robust else None,
            min_visible=o.min_visible,
            max_iterations=o.max_iterations,
            tol_px=(o.tolerance if lv == 0 else max(o.tolerance, _COARSE_TOLERANCE)) * 2.0**lv,
            px_per_unit=self.template.scale,
            prior=prior,
            window=pyr[lv].window,
        )

    def _register(
        self, pyr: list[_LevelImage], geo: GeoState, theta: F64 | None, levels: range, prior: Prior | None,
        *, check: bool = True, tracked: bool = False,
    ) -> _Fit:
        """Coarse-to-fine ESM, then the self-check on the last level (deferred with ``check`` False:
        :meth:`_checked` makes it when a verdict needs it; the coarse passes of :meth:`_multistart` are
        ranked by their cost alone).  A ``tracked`` frame starts from the last frame's h and the predicted
        warp, so robust weights skip :meth:`_repolish`'s trimmed restart of h: on the saddle and the plane
        tracked under a square over a quarter of the template that appears and changes its grey, Tukey
        weights give the same errors without it in less time; Huber weights, which never reach 0, errors
        a little larger (docs/benchmarks.md)."""
        if theta is None:
            pb = self._problem(pyr, levels[0], None)
            ev = evaluate(pb, geo, self.model.identity(), system=False)
            vis = ev.visible if ev.visible.any() else np.ones_like(ev.visible)
            theta = self.model.initial(np.nan_to_num(ev.warped)[:, vis], pb.level.ref[:, vis])
        total, history = 0, []
        res: LevelResult | None = None
        scale = 1.0
        for lv in levels:
            pb = self._problem(pyr, lv, prior, scale)
            res = solve_level(pb, geo, theta)
            if pb.robust and res.failure is None and not tracked:
                res = self._repolish(pb, res)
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
        fit = _Fit(res, total, info, history, pb.level, None)
        return self._checked(fit) if check else fit

    def _checked(self, fit: _Fit) -> _Fit:
        """``fit`` with the self-check of its last level (tests 0–4), made now if :meth:`_register` did
        not (a fit the solver failed has none)."""
        res = fit.res
        if fit.check is not None or res.failure is not None:
            return fit
        assert res.residuals is not None and res.warped is not None
        basis, px = self.template.rho_basis, 2.0**fit.level.index
        return fit._replace(check=self_check(fit.level, res.geo, res.residuals, basis, px, res.warped))

    def _repolish(self, pb: Problem, res: LevelResult) -> LevelResult:
        """Robust weights: restart h on the finest level from the least-trimmed-squares gain and bias at
        the converged warp, and keep the result if it fits better (lower median absolute residual).

        IRLS takes its scale from the residuals: started with large ones (a coarse estimate, an occluder
        over a quarter of the template), the scale is large, the occluder keeps its weight and the gain
        collapses towards a flat image that splits the difference (on the Fig. 2 start with an occluder
        over a quarter of the template); from the aligned warp the trimmed fit ignores the occluder."""
        assert res.warped is not None
        vis = np.all(np.isfinite(res.warped), axis=0)
        theta = self.model.initial(res.warped[:, vis], pb.level.ref[:, vis], trimmed=True)
        again = solve_level(pb, res.geo, theta)
        if again.failure is None and again.median_abs < res.median_abs:
            again.iterations += res.iterations
            again.costs[:0] = res.costs
            return again
        return res

    def _multistart(
        self, pyr: list[_LevelImage], seeds: list[tuple[GeoState, F64 | None]]
    ) -> tuple[_Fit, list[_Fit]]:
        """The parallax model from several seeds, scored by the direct cost: each seed is refined on the
        coarse levels, the :data:`_FINISH` of lowest cost (:func:`_fit_cost`) on the finest, and the
        usable fit of lowest cost is kept (:meth:`_best_checked`).  The bilinear term ρ*e has several
        minima (e and ρ* of another shape that fit the template almost as well but split G wrongly):
        one seed alone lands in a wrong one on about one Fig. 2-sized start in ten, and then the planar
        fit's seeds, ρ* along one basis function each, usually find the right one.  Returns the kept fit
        and the finished ones (test 7 compares them)."""
        n = len(self.template.levels)
        if n == 1:
            done = [self._register(pyr, g, th, range(0, -1, -1), None) for g, th in seeds]
            return _best(done), done
        coarse = [self._register(pyr, g, th, range(n - 1, 0, -1), None, check=False) for g, th in seeds]
        alive = sorted((f for f in coarse if f.res.failure is None), key=_fit_cost)
        if not alive:
            return _best(coarse), []
        fine = []
        for f in alive[:_FINISH]:
            end = self._register(pyr, f.res.geo, f.res.theta, range(0, -1, -1), None, check=False)
            total, history = f.iterations + end.iterations, f.history + end.history
            fine.append(end._replace(iterations=total, history=history))
        return self._best_checked(fine)

    def _best_checked(self, fits: list[_Fit]) -> tuple[_Fit, list[_Fit]]:
        """:func:`_best` of fits whose self-check may be deferred, checking them in order of cost until one
        is usable: the same fit (the first usable one of that order), without checking those after it;
        and the fits in that order, with the checks made."""
        ranked = sorted(fits, key=_fit_cost)  # stable: ties in the order of ``fits``, as min() takes them
        for i, fit in enumerate(ranked):
            ranked[i] = self._checked(fit)
            if _failure(ranked[i]) is None:
                return ranked[i], ranked
        return ranked[0], ranked

    def _choose(self, pyr: list[_LevelImage], planar: _Fit, parallax: _Fit) -> _Fit:
        """``parallax="auto"``: the penalised cost decides between the fits the solver finished, and the
        self-check judges the one it chooses: falling back to the other model because the chosen one
        fails the check would report as usable a planar fit of a scene whose parallax the data show
        (off by 1.4–3 px where the check reads a lower bound).  With robust weights the test reads the
        fits refitted by least squares over the pixels both explain (:mod:`~dvs_core.estimation.selection`);
        the fits themselves are kept."""
        if parallax.res.failure is not None:
            return planar
        if planar.res.failure is not None:
            return parallax
        r_pl, r_par = planar.res.residuals, parallax.res.residuals
        assert r_pl is not None and r_par is not None
        extra = 3 + self.template.rho_basis.size - 1
        level = parallax.level
        both = common_inliers(level, r_pl, r_par)
        if self.options.robust and both.any():
            idx = np.flatnonzero(both)
            tol = 0.1 * self.options.tolerance
            pb = replace(self._problem(pyr, 0, None), level=level.subset(idx), robust=None, tol_px=tol)
            r_pl, r_par = (_least_squares(pb, idx, fit) for fit in (planar, parallax))
        choice = choose_parallax(level, r_pl, r_par, extra, both)
        return parallax if choice.parallax else planar


    def _scale(self, geo: GeoState) -> float:
        """Linear magnification of the template in the current image (area ratio of a small triangle)."""
        h = 0.05
        pts = np.array([[0.0, 0.0], [h, 0.0], [0.0, h]])
        p, _ = project(geo.G, geo.e, pts, self.template.rho_basis.values(pts) @ geo.c)
        a, b = p[1] - p[0], p[2] - p[0]
        return float(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])) / h)

    def _information(self, pyr: list[_LevelImage], res: LevelResult) -> F64:
        """Information Λ (sum over pixels) the finest level carries about the parallax coefficients c."""
        geo = replace(res.geo, c_free=True)
        return c_information(evaluate(self._problem(pyr, 0, None), geo, res.theta), geo)

    def _parallax_seed(self, fm: FeatureMatch | None) -> GeoState | None:
        """Parallax seed from F and its inliers (:func:`parallax_seed`), or None without F."""
        t = self.template
        if fm is None or fm.F is None or fm.F_inliers.sum() < 15:
            return None
        inl = fm.F_inliers
        F_n = t.N_inv.T @ fm.F @ t.N_inv
        ref, cur = t.to_normalised(fm.ref[inl]), t.to_normalised(fm.cur[inl])
        G, e, c, _ = parallax_seed(F_n, ref, cur, t.rho_basis)
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(e))):
            return None
        return GeoState(G, e, c, e_free=True, c_free=True)

    def _result(self, fit: _Fit, t0: float) -> Registration:
        final, total, history = fit.res, fit.iterations, fit.history
        t = self.template
        geo = final.geo
        G = t.N_inv @ geo.G @ t.N
        e = t.N_inv @ geo.e
        planar = bool(np.all(geo.e == 0))
        M, a, beta = self.model.split(final.theta)
        photometric: dict[str, object] = {
            "kind": self.model.kind,
            "gain": M.copy(),
            "bias": beta.copy(),
            "surface": a.copy(),
            "theta": final.theta.copy(),
        }
        failure = _failure(fit)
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
            _rho_map=functools.partial(_rho_map, t, None if planar else geo.c.copy()),
            _basis=t.rho_basis,
            _N=t.N,
            inlier_fraction=fit.check.inlier_fraction if fit.check else float("nan"),
            misregistration_px=fit.check.misregistration_px if fit.check else float("nan"),
        )


def _rho_map(t: Template, c: F64 | None) -> F32:
    """ρ* (coefficients ``c``; None: planar, zero) over the template's bounding box, NaN outside the
    template (:attr:`Registration.rho_map`)."""
    x0, y0, w, h = t.bbox
    out = np.zeros((h, w), dtype=np.float32)
    if c is not None:
        lv0 = t.levels[0]
        bx0, by0, bw, bh = lv0.box
        vals = (lv0.rho_box @ c).reshape(bh, bw)
        out[:] = vals[y0 - by0 : y0 - by0 + h, x0 - bx0 : x0 - bx0 + w]
    out[~t.mask[y0 : y0 + h, x0 : x0 + w]] = np.nan
    return out


class _LevelImage(NamedTuple):
    """One level of the current image's pyramid: its gradient stack, and where it lies in the level
    (None: the whole level)."""

    stack: F32
    window: Window | None


_WINDOW_MARGIN = 24
"""Level pixels the tracking window extends beyond the predicted warp of the template on each side (the
sampled pixels' bounds, :data:`_BOUNDS_STRIDE`): a pass whose warp leaves the window runs on the whole
level instead (:class:`~dvs_core.estimation.solver.Window`)."""
_BOUNDS_STRIDE = 7
"""The window's bounds are those of every 7th template pixel (row-major: ≤ 6 px from a row's end)."""


def _level_image(level: F32, bounds: F64 | None) -> _LevelImage:
    """The gradient stack of a level, over the whole level (``bounds`` None) or over the window
    ``bounds`` (x_min, y_min, x_max, y_max, level pixels) widened by :data:`_WINDOW_MARGIN`.  The
    window's Sobel derivatives are those of the whole level: they are taken on the window grown by one
    pixel, then cut.  Tracking at 640×480: the Fig. 2 template warps to about a fifth of the image."""
    H, W = level.shape[:2]
    if bounds is None:
        return _LevelImage(gradient_stack(level), None)
    x0 = max(int(np.floor(bounds[0])) - _WINDOW_MARGIN, 0)
    y0 = max(int(np.floor(bounds[1])) - _WINDOW_MARGIN, 0)
    x1 = min(int(np.ceil(bounds[2])) + _WINDOW_MARGIN + 1, W)
    y1 = min(int(np.ceil(bounds[3])) + _WINDOW_MARGIN + 1, H)
    if x1 - x0 < 4 or y1 - y0 < 4:  # the template is warped out of the image: nothing to save
        return _LevelImage(gradient_stack(level), None)
    gx0, gy0, gx1, gy1 = max(x0 - 1, 0), max(y0 - 1, 0), min(x1 + 1, W), min(y1 + 1, H)
    grown = gradient_stack(np.ascontiguousarray(level[gy0:gy1, gx0:gx1]))
    stack = np.ascontiguousarray(grown[y0 - gy0 : y1 - gy0, x0 - gx0 : x1 - gx0])
    return _LevelImage(stack, Window(x0, y0, W, H, functools.cache(lambda: gradient_stack(level))))


def _info(fit: _Fit) -> F64:
    """The c-information of a fit; zero when it carries none (a fit that ended with e = 0 exactly)."""
    n = fit.res.geo.c.size
    return np.zeros((n, n)) if fit.info is None else fit.info


def _prior(c: F64, info: F64 | None) -> Prior:
    """The Gaussian prior on ρ*'s coefficients at c with information ``info`` (none: zero)."""
    return Prior(c.copy(), np.zeros((c.size, c.size)) if info is None else info)


class _Fit(NamedTuple):
    """One registration: the finest level's result, the totals, the c-information, the self-check."""

    res: LevelResult
    iterations: int
    info: F64 | None
    history: list[float]
    level: Level
    check: Check | None


def _failure(fit: _Fit) -> str | None:
    """Why the fit is not usable (solver failure, divergence, self-check), or None."""
    if fit.res.failure is not None:
        return fit.res.failure
    return fit.check.failure if fit.check is not None else None


def _least_squares(pb: Problem, idx: NDArray[np.intp], fit: _Fit) -> F32:
    """The residuals (C, N) of ``fit`` refitted by ``pb``, the least-squares problem over the finest
    level's pixels ``idx`` (the model choice's RSS under robust weights), from its estimate; NaN at the
    other pixels.  The fit's own residuals if the refit fails."""
    assert fit.res.residuals is not None
    res = solve_level(pb, fit.res.geo, fit.res.theta)
    if res.failure is not None or res.residuals is None:
        return fit.res.residuals
    out = np.full_like(fit.res.residuals, np.nan)
    out[:, idx] = res.residuals
    return out


def _fit_cost(fit: _Fit) -> float:
    """The score of a fit among the seeds of one model: its median absolute residual, which an occluder
    or a saturated patch does not dominate as it does the RMS."""
    return fit.res.median_abs if np.isfinite(fit.res.median_abs) else float("inf")


def _best(fits: list[_Fit]) -> _Fit:
    """The usable fit of lowest :func:`_fit_cost` (the lowest when none is usable)."""
    usable = [f for f in fits if _failure(f) is None]
    return min(usable or fits, key=_fit_cost)
