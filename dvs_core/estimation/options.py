"""Options of the photogeometric direct registration (Section IV), validated on construction."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["EstimatorOptions"]

_CHOICES = {
    "parallax": ("auto", "on", "off"),
    "photometric": ("none", "gain_bias", "surface"),
    "robust_kernel": ("huber", "tukey"),
}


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
        Coarse-to-fine levels; iteration guard per level; a level stops when a step moves the template
        corners and centre by less than ``tolerance`` pixels (full resolution), when the contraction of
        the last two steps predicts that the next one would, or when a step below 5·``tolerance`` raises
        the cost (the noise floor of the minimum).
    track_levels
        Levels used by ``track`` after a frame whose prediction needed a large correction; after a good
        prediction (correction < 2 px) ``track`` uses the finest level alone.
    """

    parallax: Literal["auto", "on", "off"] = "auto"
    photometric: Literal["none", "gain_bias", "surface"] = "gain_bias"
    color: bool = False
    robust: bool = False
    robust_kernel: Literal["huber", "tukey"] = "huber"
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
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        ints = {
            "pyramid_levels": (1, 8),
            "max_iterations": (1, 10_000),
            "parallax_degree": (2, 6),
            "surface_degree": (1, 4),
            "track_levels": (1, 8),
        }
        for name, (lo, hi) in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"tolerance must be a positive number of pixels, got {self.tolerance!r}")
        if not 0.0 < self.min_visible <= 1.0:
            raise ValueError(f"min_visible must be in (0, 1], got {self.min_visible!r}")
        if self.max_pixels is not None and (isinstance(self.max_pixels, bool) or self.max_pixels < 100):
            raise ValueError(f"max_pixels must be None or at least 100, got {self.max_pixels!r}")
        for name in ("color", "robust", "refine_parallax"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
