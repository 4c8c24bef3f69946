"""Options of the two estimators, frozen and validated on construction (a bad field raises a ValueError
naming it).

:class:`EstimatorOptions` configures the photogeometric direct registration (Section IV),
:class:`FeatureEstimatorOptions` the feature-based baseline with data association (Blanco et al.
2012).  The bounds live here once: the scenario models (:mod:`dvs_core.scenarios`) and, through them,
the REST and GUI models take theirs from :data:`INT_BOUNDS` and the ``Literal`` aliases below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from dvs_core.association import Method, Metric

__all__ = [
    "INT_BOUNDS",
    "Detector",
    "EstimatorOptions",
    "FeatureEstimatorOptions",
    "Parallax",
    "Photometric",
    "RobustKernel",
]

Parallax = Literal["auto", "on", "off"]
Photometric = Literal["none", "gain_bias", "surface"]
RobustKernel = Literal["huber", "tukey"]
Detector = Literal["sift", "orb"]

INT_BOUNDS: dict[str, tuple[int, int]] = {
    "pyramid_levels": (1, 8),
    "max_iterations": (1, 10_000),
    "parallax_degree": (2, 6),
    "surface_degree": (1, 4),
    "track_levels": (1, 8),
}
"""Inclusive ranges of the integer fields of :class:`EstimatorOptions`."""
_DIRECT_CHOICES: dict[str, object] = {
    "parallax": Parallax,
    "photometric": Photometric,
    "robust_kernel": RobustKernel,
}
_FEATURE_CHOICES: dict[str, object] = {"method": Method, "metric": Metric, "detector": Detector}


def _check_choice(name: str, value: object, choices: object) -> None:
    """``value`` is one of the values of the ``Literal`` alias ``choices`` (the one list of them)."""
    allowed = get_args(choices)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def _check_int(name: str, value: object, lo: int, hi: float = np.inf) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        rng = f"an integer >= {lo}" if hi == np.inf else f"an integer in [{lo}, {hi}]"
        raise ValueError(f"{name} must be {rng}, got {value!r}")


def _check_bools(options: object, *names: str) -> None:
    for name in names:
        if not isinstance(getattr(options, name), bool):
            raise ValueError(f"{name} must be a bool, got {getattr(options, name)!r}")


def _is_number(value: object) -> bool:
    """A finite real number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return False
    return bool(np.isfinite(value))


@dataclass(frozen=True)
class EstimatorOptions:
    """Settings of :class:`~dvs_core.estimation.DirectEstimator`.

    parallax
        ``"on"``: estimate the parallax field ρ* of the warp (29); ``"off"``: planar mode (ρ* ≡ 0,
        e held at 0); ``"auto"``: fit both models by the direct cost (32) and choose by a penalised
        cost (:mod:`dvs_core.estimation.selection`) at ``initialise``, and again every few tracked
        frames while the estimate is planar (parallax becomes observable as the baseline grows).
    photometric
        Model (30): ``"none"`` (S = 1, β = 0), ``"gain_bias"`` (global gain and per-channel bias: with
        the 8 SL(3) parameters the paper's 10-parameter case) or ``"surface"`` (polynomial gain surface
        of degree ``surface_degree``).  With ``color`` the gains mix channels, I'_i = Σ_j S_ij I_j + β_i.
    robust
        IRLS with an M-estimator (``robust_kernel``, scale from the MAD of the residuals) in (32).
    pyramid_levels, max_iterations, tolerance
        Coarse-to-fine levels (at most as many as the template's size supports); iteration guard per
        level; a level stops where the next step (solved from the last pass's system, not taken)
        would move the template corners and centre by less than ``tolerance`` pixels (full
        resolution), or when a step below 5·``tolerance`` raises the cost (the noise floor of the
        minimum).
    track_levels
        Levels used by ``track`` after a frame whose prediction needed a large correction; after a good
        prediction (correction < 2 px) ``track`` uses the finest level alone.
    """

    parallax: Parallax = "auto"
    photometric: Photometric = "gain_bias"
    color: bool = False
    robust: bool = False
    robust_kernel: RobustKernel = "huber"
    pyramid_levels: int = 3
    max_iterations: int = 40
    tolerance: float = 0.01
    parallax_degree: int = 3
    surface_degree: int = 3
    max_pixels: int | None = None
    min_visible: float = 0.25
    track_levels: int = 2
    refine_parallax: bool = True

    def __post_init__(self) -> None:
        for name, choices in _DIRECT_CHOICES.items():
            _check_choice(name, getattr(self, name), choices)
        for name, (lo, hi) in INT_BOUNDS.items():
            _check_int(name, getattr(self, name), lo, hi)
        if not (_is_number(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"tolerance must be a positive number of pixels, got {self.tolerance!r}")
        if not (_is_number(self.min_visible) and 0.0 < self.min_visible <= 1.0):
            raise ValueError(f"min_visible must be in (0, 1], got {self.min_visible!r}")
        if self.max_pixels is not None and (isinstance(self.max_pixels, bool) or self.max_pixels < 100):
            raise ValueError(f"max_pixels must be None or at least 100, got {self.max_pixels!r}")
        _check_bools(self, "color", "robust", "refine_parallax")


@dataclass(frozen=True)
class FeatureEstimatorOptions:
    """Settings of :class:`~dvs_core.estimation.FeatureEstimator`.

    method, metric, gate
        Passed to :func:`~dvs_core.association.associate`: ``"jcbb"``/``"nn"``, the matching likelihood
        ``"ml"`` or the squared Mahalanobis distance ``"smd"``, the individual-compatibility gate (a
        probability).
    n_features
        Keypoints kept in the reference template (the strongest).
    detector
        ``"sift"`` (L2 descriptors) or ``"orb"`` (Hamming).
    ratio
        Lowe ratio test of the descriptor matches.
    sigma_px
        Keypoint localisation noise R = σ² I of the observations (pixels).
    floor_px
        Independent prediction uncertainty per feature (model error, pixels).
    motion_gain
        The correlated motion uncertainty Q has an RMS image effect of ``motion_gain`` × the larger of
        the predicted and the last observed image motion.
    huber_px
        Huber threshold of the robust Gauss–Newton (pixels).
    min_pairings
        Fewer pairings (or matches at initialisation) is a failure.
    min_parallax_px
        The parallax model is used only when ρ* e moves the matches by this RMS (pixels).
    min_separation_px
        Keypoints closer than this to a stronger one are dropped (SIFT twins).
    parallax_gain
        The parallax model must lower the homography's reprojection cost by this fraction.
    max_ambiguous
        Most detections inside several gates handed to the association (see
        :meth:`~dvs_core.estimation.FeatureEstimator.associate`); keeps JCBB's branch and bound
        tractable.
    jcbb_nodes
        JCBB's node budget per association.  When it is hit (``budget_hit`` of the association),
        (G, e) are fitted to the best hypothesis found so far and the detections are associated again
        with the refined, much tighter gates.
    refine_parallax
        Refine the ρ*_i of paired features recursively while tracking; off by default (held from
        initialisation): on paper-fig2-saddle the refinement + re-gauging drifts the final error from
        ~0.1 cm to ~0.4 cm.
    reinitialise
        When tracking fails, try a global initialisation before reporting the failure.
    """

    method: Method = "jcbb"
    metric: Metric = "ml"
    n_features: int = 300
    detector: Detector = "sift"
    ratio: float = 0.8
    sigma_px: float = 0.5
    floor_px: float = 1.0
    motion_gain: float = 0.5
    huber_px: float = 1.0
    gate: float = 0.99
    min_pairings: int = 12
    min_parallax_px: float = 0.5
    min_separation_px: float = 5.0
    parallax_gain: float = 0.2
    max_ambiguous: int = 8
    jcbb_nodes: int = 5_000
    refine_parallax: bool = False
    reinitialise: bool = True

    def __post_init__(self) -> None:
        for name, choices in _FEATURE_CHOICES.items():
            _check_choice(name, getattr(self, name), choices)
        for name, lo in (("n_features", 12), ("min_pairings", 6), ("max_ambiguous", 0), ("jcbb_nodes", 1)):
            _check_int(name, getattr(self, name), lo)
        for name in ("sigma_px", "floor_px", "huber_px"):
            v = getattr(self, name)
            if not (_is_number(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of pixels, got {v!r}")
        for name in ("motion_gain", "min_parallax_px", "min_separation_px"):
            v = getattr(self, name)
            if not (_is_number(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if not (_is_number(self.ratio) and 0.0 < self.ratio <= 1.0):
            raise ValueError(f"ratio must be in (0, 1], got {self.ratio!r}")
        if not (_is_number(self.gate) and 0.0 < self.gate < 1.0):
            raise ValueError(f"gate must be a probability in (0, 1), got {self.gate!r}")
        if not (_is_number(self.parallax_gain) and 0.0 <= self.parallax_gain < 1.0):
            raise ValueError(f"parallax_gain must be in [0, 1), got {self.parallax_gain!r}")
        _check_bools(self, "refine_parallax", "reinitialise")
