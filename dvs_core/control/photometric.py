"""Photometric visual servoing: C. Collewet & E. Marchand, *Photometric Visual Servoing*, IEEE T-RO
27(4), 2011 — the baseline every direct visual servoing method is compared with.

The visual feature is the image itself, s = I, over the pixels at least ``border`` pixels from the
image's edge (the gradient filter needs a margin). Brightness constancy, I(x + dx, t + dt) = I(x, t),
gives the luminance's interaction matrix per pixel (Collewet & Marchand, Section III)

    L_I = −(∇I_x L_x + ∇I_y L_y),

L_x, L_y the two rows of the classical interaction matrix of an image point at normalised coordinates
(x, y) and depth Z. The depth is NOT measured: like ViSP's ``vpFeatureLuminance`` (and the paper's
experiments) every pixel is given the same ASSUMED depth ``options.depth``, so L_I is only an
approximation of the true matrix away from a fronto-parallel plane at that depth. (x, y) and the
image gradient in normalised units come from the assumed intrinsics K̂ only.

Sign convention (docs/design.md §2): the twist ξ = (v, ω) is in the current camera frame and the pose is
integrated as T_wc ← T_wc · exp(ξ^ dt). A static point at camera coordinates m then moves as
ṁ = −v − ω × m, which is the motion of the classical point matrix L_x, L_y (x right, y down, z
forward). Brightness constancy gives İ = −∇I · ẋ = L_I ξ at a fixed pixel, so the error e = I − I*
obeys ė = L_I ξ and the laws below are ξ = −λ (…)⁻¹ L_Iᵀ e, Collewet & Marchand's own, without a change
of sign for this project (ViSP's simulated camera integrates its twist the same way).

The three laws (``PhotometricOptions.law``):

- ``"gauss_newton"``: ξ = −λ L⁺ (I − I*), L at the current image by default (ViSP's
  ``vpServo::CURRENT``);
- ``"levenberg_marquardt"``: ξ = −λ (H + μ diag(H))⁻¹ Lᵀ (I − I*), H = LᵀL, L at the desired
  image by default (ViSP's example computes it once there), μ switching from ``mu`` to ``mu_final``
  after ``mu_steps`` steps — ViSP's schedule (0.01, then 0.0001 from its 90th iteration, λ kept);
- ``"esm"``: ξ = −λ L⁺ (I − I*) with L = ½ (L(I) + L(I*)), the mean of the current and desired
  matrices (the efficient second-order choice of Malis's ESM, which the paper compares with the
  current and the desired matrices).

The stop rule is ViSP's: Σ e² ≤ ``sse_threshold`` (10⁴ grey² in its example), or the step budget.
Everything here sees only images and K̂.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera, SharedCamera

from .options import _positive  # the controller options' check: one message for every gain

F64 = NDArray[np.float64]

__all__ = [
    "InteractionName",
    "LuminanceFeature",
    "PhotometricLawName",
    "PhotometricOptions",
    "PhotometricServo",
    "interaction_matrix",
    "luminance_feature",
    "photometric_stop",
]

PhotometricLawName = Literal["gauss_newton", "levenberg_marquardt", "esm"]
InteractionName = Literal["current", "desired", "mean"]

_DEFAULT_INTERACTION: dict[str, InteractionName] = {
    "gauss_newton": "current",
    "levenberg_marquardt": "desired",
    "esm": "mean",
}

_DERIVATIVE_TAPS = np.array([2047.0, 913.0, 112.0]) / 8418.0
"""ViSP's 7-tap derivative filter (``vpImageFilter::derivativeFilterX/Y``): weights of I(k) − I(−k),
k = 1, 2, 3, a smoothed central difference with unit gain on a linear ramp (2·Σ k w_k = 1)."""
_TAP_REACH = len(_DERIVATIVE_TAPS)


def _count(name: str, value: int, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class PhotometricOptions:
    """Settings of :class:`PhotometricServo` (defaults: ViSP's photometric servoing example).

    law:            "gauss_newton", "levenberg_marquardt" or "esm" (module docstring).
    interaction:    where L is evaluated: "current" image, "desired" image (once) or the "mean" of the
                    two; None = the law's own (current, desired, mean respectively).
    gain:           λ [1/s].
    mu, mu_final, mu_steps: the Levenberg–Marquardt damping μ for the first ``mu_steps`` steps, then
                    ``mu_final`` (ViSP: 0.01, 0.0001 from its 90th iteration, i.e. after 89 steps).
    depth:          the ASSUMED depth Z [m] of every pixel (no depth is measured).
    border:         pixels excluded along each edge; at least 3, the reach of the gradient filter.
    sse_threshold:  stop when Σ (I − I*)² ≤ this [grey²] (ViSP's example: 10⁴); None: no such rule.
    max_steps:      the step budget (ViSP's example: 400).
    """

    law: PhotometricLawName = "levenberg_marquardt"
    interaction: InteractionName | None = None
    gain: float = 30.0
    mu: float = 0.01
    mu_final: float = 1e-4
    mu_steps: int = 89
    depth: float = 1.0
    border: int = 10
    sse_threshold: float | None = 1e4
    max_steps: int = 400

    def __post_init__(self) -> None:
        if self.law not in get_args(PhotometricLawName):
            raise ValueError(f"law must be one of {list(get_args(PhotometricLawName))}, got {self.law!r}")
        if self.interaction is not None and self.interaction not in get_args(InteractionName):
            names = list(get_args(InteractionName))
            raise ValueError(f"interaction must be None or one of {names}, got {self.interaction!r}")
        for name in ("gain", "depth"):
            _positive(name, getattr(self, name))
        if self.sse_threshold is not None:
            _positive("sse_threshold", self.sse_threshold)
        for name in ("mu", "mu_final"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        _count("mu_steps", self.mu_steps, 0)
        _count("border", self.border, _TAP_REACH)
        _count("max_steps", self.max_steps, 1)

    @property
    def matrix(self) -> InteractionName:
        """Where L is evaluated (``interaction``, or the law's own)."""
        return self.interaction if self.interaction is not None else _DEFAULT_INTERACTION[self.law]

    def damping(self, step: int) -> float:
        """μ at ``step`` (0-based) of the Levenberg–Marquardt law."""
        return self.mu if step < self.mu_steps else self.mu_final


@dataclass(frozen=True)
class LuminanceFeature:
    """s = I over the feature pixels, and what L_I needs there (all flattened in row-major order).

    intensity: I (N,) grey levels; gx, gy: ∂I/∂x, ∂I/∂y in grey levels per normalised unit (N,);
    x, y: normalised coordinates of the pixel centres under K̂ (N,).
    """

    intensity: F64
    gx: F64
    gy: F64
    x: F64
    y: F64


def _grey(image: ArrayLike) -> F64:
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"image must be grey (H, W), got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise ValueError("image contains NaN or infinite values")
    return img


def _derivative(img: F64, axis: int, border: int) -> F64:
    """ViSP's filter along ``axis`` (1: u, 0: v) at the pixels inside ``border``, grey per pixel."""
    h, w = img.shape
    rows, cols = slice(border, h - border), slice(border, w - border)
    out = np.zeros((h - 2 * border, w - 2 * border))
    for k, wk in enumerate(_DERIVATIVE_TAPS, start=1):
        if axis == 1:
            out += wk * (img[rows, border + k : w - border + k] - img[rows, border - k : w - border - k])
        else:
            out += wk * (img[border + k : h - border + k, cols] - img[border - k : h - border - k, cols])
    return out


def luminance_feature(image: ArrayLike, K_hat: Camera, border: int) -> LuminanceFeature:
    """The feature of a grey image (values 0..255) under the assumed intrinsics ``K_hat``.

    Pixel gradients (ViSP's 7-tap filter) become normalised ones through K̂: u = α̂u x + ŝ y + û0 and
    v = α̂v y + v̂0 give ∂I/∂x = α̂u ∂I/∂u and ∂I/∂y = ŝ ∂I/∂u + α̂v ∂I/∂v.
    """
    img = _grey(image)
    h, w = img.shape
    if (w, h) != K_hat.size:
        raise ValueError(f"image size {w}×{h} differs from K̂'s {K_hat.width}×{K_hat.height}")
    _count("border", border, _TAP_REACH)
    if 2 * border >= min(h, w):
        raise ValueError(f"border {border} leaves no pixel of a {w}×{h} image")
    gu = _derivative(img, 1, border)
    gv = _derivative(img, 0, border)
    v, u = np.mgrid[border : h - border, border : w - border].astype(np.float64)
    y = (v - K_hat.v0) / K_hat.av
    x = (u - K_hat.u0 - K_hat.skew * y) / K_hat.au
    return LuminanceFeature(
        intensity=img[border : h - border, border : w - border].ravel().copy(),
        gx=(K_hat.au * gu).ravel(),
        gy=(K_hat.skew * gu + K_hat.av * gv).ravel(),
        x=x.ravel(),
        y=y.ravel(),
    )


def interaction_matrix(feature: LuminanceFeature, depth: float) -> F64:
    """L_I (N, 6) = −(∇I_x L_x + ∇I_y L_y) (Collewet & Marchand) at the ASSUMED depth Z.

    L_x = [−1/Z, 0, x/Z, xy, −(1 + x²), y] and L_y = [0, −1/Z, y/Z, 1 + y², −xy, −x] are the point's
    rows for the twist (v, ω) in the camera frame; the result equals ViSP's
    ``vpFeatureLuminance::interaction``.
    """
    z_inv = 1.0 / _positive("depth", depth)
    gx, gy, x, y = feature.gx, feature.gy, feature.x, feature.y
    L = np.empty((x.size, 6))
    L[:, 0] = gx * z_inv
    L[:, 1] = gy * z_inv
    L[:, 2] = -(x * gx + y * gy) * z_inv
    L[:, 3] = -gx * x * y - (1.0 + y * y) * gy
    L[:, 4] = (1.0 + x * x) * gx + gy * x * y
    L[:, 5] = gy * x - gx * y
    return L


def photometric_stop(sse: float, step: int, options: PhotometricOptions) -> str | None:
    """Why to stop before commanding ``step`` (0-based) with Σ e² = ``sse``, or None to go on."""
    if options.sse_threshold is not None and sse <= options.sse_threshold:
        return f"converged: Σe² = {sse:.4g} ≤ {options.sse_threshold:.4g}"
    if step >= options.max_steps:
        return f"budget: {options.max_steps} steps spent, Σe² = {sse:.4g}"
    return None


class PhotometricServo:
    """The photometric control law towards the desired image I*, under the assumed intrinsics K̂.

    ``K_hat`` is read at call time (a :class:`~dvs_core.camera.SharedCamera` is the run's one owner of
    K̂, docs/design.md §1); the desired feature and its matrix are rebuilt when K̂ changes.
    """

    def __init__(
        self, K_hat: Camera | SharedCamera, desired: ArrayLike, options: PhotometricOptions | None = None
    ) -> None:
        self.intrinsics = SharedCamera.of(K_hat)
        self.options = options if options is not None else PhotometricOptions()
        self.desired_image = _grey(desired).copy()
        self._version = -1
        self._desired = self.desired()

    def desired(self) -> tuple[LuminanceFeature, F64]:
        """The desired feature s* and its interaction matrix L(I*) under the current K̂."""
        if self._version != self.intrinsics.version:
            f = luminance_feature(self.desired_image, self.intrinsics.camera, self.options.border)
            self._desired = (f, interaction_matrix(f, self.options.depth))
            self._version = self.intrinsics.version
        return self._desired

    def error(self, image: ArrayLike) -> tuple[LuminanceFeature, F64]:
        """The current feature and e = I − I* over the feature pixels."""
        desired, _ = self.desired()
        current = luminance_feature(image, self.intrinsics.camera, self.options.border)
        return current, current.intensity - desired.intensity

    def twist(self, image: ArrayLike, step: int) -> tuple[F64, float]:
        """ξ = (v, ω) [m/s, rad/s] in the current camera frame for ``image`` at ``step`` (0-based; the
        Levenberg–Marquardt schedule reads it), and Σ e² of that image."""
        o = self.options
        current, e = self.error(image)
        _, L_star = self.desired()
        if o.matrix == "desired":
            L = L_star
        else:
            L_cur = interaction_matrix(current, o.depth)
            L = L_cur if o.matrix == "current" else 0.5 * (L_cur + L_star)
        if o.law == "levenberg_marquardt":
            H = L.T @ L
            delta = np.linalg.solve(H + o.damping(step) * np.diag(np.diag(H)), L.T @ e)
        else:
            delta = np.linalg.lstsq(L, e, rcond=None)[0]
        return np.asarray(-o.gain * delta, dtype=np.float64), float(e @ e)
