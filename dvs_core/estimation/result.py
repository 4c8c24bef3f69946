"""The result of one registration: g = {G, e, ρ*}, h = {S, β} and diagnostics."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.estimation.bases import PolyBasis

F64 = NDArray[np.float64]

__all__ = ["Registration"]


@dataclass(frozen=True)
class Registration:
    """Estimated warp (29) in pixel coordinates: p ∝ G p* + ρ*(p*) e, det G = 1.

    ``rho_at`` evaluates the parallax field (gauge: orthogonal to {1, u, v} over the template, unit RMS;
    zero in planar mode); ``rho_map`` is that field over the template's bounding box (NaN outside the
    template), made on first read.  ``photometric`` holds the gains S (``gain``: the global S_ij, (C, C)),
    biases β and the raw coefficients.  ``cost_history`` lists the cost (32) per template pixel after
    each accepted iteration, all levels coarse to fine; ``rms`` is the final RMS grey-level error.
    ``ok`` is False with a ``failure`` reason when the registration diverged, produced NaNs, too
    little of the template was visible, or the self-check without ground truth rejected it (a folded
    warp, fewer than half of the pixels fitting, a local misregistration in the residuals: see
    :mod:`dvs_core.estimation.check`); the estimate is then not to be used.
    """

    G: F64
    e: F64
    coefficients: F64
    photometric: dict[str, object]
    iterations: int
    cost_history: list[float]
    rms: float
    converged: bool
    visible_fraction: float
    ms: float
    failure: str | None
    planar: bool
    _rho_map: Callable[[], NDArray[np.float32]] = field(repr=False)
    _basis: PolyBasis = field(repr=False)
    _N: F64 = field(repr=False)
    inlier_fraction: float = float("nan")
    """Self-check: share of the visible template's gradient energy whose residual is within 4.685 σ."""
    misregistration_px: float = float("nan")
    """Self-check: RMS local shift left in the residuals (px), see :mod:`dvs_core.estimation.check`."""

    @property
    def ok(self) -> bool:
        return self.failure is None

    @cached_property
    def rho_map(self) -> NDArray[np.float32]:
        """ρ*(p*) over the template's bounding box (H, W), NaN outside the template."""
        return self._rho_map()

    def rho_at(self, pixels: ArrayLike) -> F64:
        """ρ*(p*) at reference pixels (N, 2)."""
        p = _pixels(pixels)
        if self.planar:
            return np.zeros(len(p))
        pn = p @ self._N[:2, :2].T + self._N[:2, 2]
        return self._basis.values(pn) @ self.coefficients

    def warp(self, pixels: ArrayLike) -> F64:
        """Current-image positions (N, 2) of reference pixels p* (N, 2) under (29)."""
        p = _pixels(pixels)
        q = p @ self.G[:, :2].T + self.G[:, 2] + self.rho_at(p)[:, None] * self.e
        with np.errstate(divide="ignore", invalid="ignore"):
            return q[:, :2] / q[:, 2:3]


def _pixels(pixels: ArrayLike) -> F64:
    p = np.asarray(pixels, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"pixels must be an (N, 2) array, got shape {p.shape}")
    return p
