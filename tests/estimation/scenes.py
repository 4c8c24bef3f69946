"""Ray-cast test pairs with exact correspondences (plane / saddle), independent of dvs_core.world.

World frame as dvs_core.world: the object is centred at the origin, surface z = f(x, y) over a square of
side ``size``, reference camera at (0, 0, −1) looking along +z.  Images are 2×2 supersampled; the
texture is smooth (blurred noise) so that the rendered images are consistent to a small fraction of a
grey level.  Ground truth (true K, pose, surface) is used only to build images and to score results.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.geometry import inv_pose, make_pose, so3_exp

F64 = NDArray[np.float64]

TRUE_CAMERA = Camera.centred(640, 480, 500.0)
K_HAT = TRUE_CAMERA.with_intrinsics(au=900.0, av=800.0)
T_WC_REF = make_pose(t=[0.0, 0.0, -1.0])


def texture(seed: int = 3, n: int = 768, color: bool = False) -> NDArray[np.float32]:
    rng = np.random.default_rng(seed)
    chans = []
    for _ in range(3 if color else 1):
        t = np.zeros((n, n), np.float32)
        for sigma, amp in ((3.0, 1.0), (9.0, 1.5), (27.0, 2.0)):
            t += amp * cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), sigma) * sigma
        chans.append(t)
    t = np.stack(chans, axis=2) if color else chans[0]
    t = (t - t.mean()) / t.std()
    return np.clip(128.0 + 38.0 * t, 5.0, 250.0).astype(np.float32)


@dataclass(frozen=True)
class Scene:
    """Surface z = k (x² − y²) (k = 0 is the plane) textured over a square of side ``size`` metres."""

    k: float = 0.0
    size: float = 0.6
    color: bool = False
    tex: NDArray[np.float32] = field(default=None, repr=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.tex is None:
            object.__setattr__(self, "tex", texture(color=self.color))

    def intersect(self, origin: F64, dirs: F64) -> tuple[F64, NDArray[np.bool_]]:
        """World points (N, 3) where rays hit the surface, and a validity flag (inside the square)."""
        ox, oy, oz = origin
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        a = self.k * (dx**2 - dy**2)
        b = 2 * self.k * (ox * dx - oy * dy) - dz
        c = np.full_like(a, self.k * (ox**2 - oy**2) - oz)
        lin = np.abs(a) < 1e-12
        disc = np.maximum(b**2 - 4 * a * c, 0.0)
        sq = np.sqrt(disc)
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = (-b - sq) / (2 * a)
            r2 = (-b + sq) / (2 * a)
            lam_q = np.where((r1 > 0) & ((r1 < r2) | (r2 <= 0)), r1, r2)
            lam = np.where(lin, -c / b, lam_q)
        X = origin + lam[:, None] * dirs
        h = self.size / 2
        ok = (lam > 0) & (np.abs(X[:, 0]) <= h) & (np.abs(X[:, 1]) <= h) & (b**2 - 4 * a * c >= 0)
        return X, ok


@dataclass(frozen=True)
class Lighting:
    gain: float = 1.0
    bias: float = 0.0
    spot: tuple[float, float, float, float] | None = None  # (x, y, sigma, amplitude) on the surface
    mix: F64 | None = None  # colour mixing matrix (3, 3)


def _shade(scene: Scene, X: F64, ok: NDArray[np.bool_], light: Lighting) -> F64:
    n = scene.tex.shape[0]
    tu = ((X[:, 0] + scene.size / 2) / scene.size * (n - 1)).astype(np.float32)
    tv = ((X[:, 1] + scene.size / 2) / scene.size * (n - 1)).astype(np.float32)
    shape = (-1, 1024)  # cv2.remap wants sides < 32767
    pad = (-len(X)) % 1024
    tu, tv = np.pad(tu, (0, pad)).reshape(shape), np.pad(tv, (0, pad)).reshape(shape)
    vals = cv2.remap(scene.tex, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    vals = vals.reshape(-1, scene.tex.shape[2] if scene.tex.ndim == 3 else 1)[: len(X)].astype(float)
    g = np.full(len(X), light.gain)
    if light.spot is not None:
        sx, sy, s, amp = light.spot
        g = g * (1.0 + amp * np.exp(-((X[:, 0] - sx) ** 2 + (X[:, 1] - sy) ** 2) / (2 * s**2)))
    if light.mix is not None:
        vals = vals @ np.asarray(light.mix).T
    out = g[:, None] * vals + light.bias
    out[~ok] = 30.0
    return out


def render(
    scene: Scene,
    T_wc: F64,
    light: Lighting = Lighting(),
    camera: Camera = TRUE_CAMERA,
    noise: float = 0.0,
    seed: int = 0,
) -> NDArray[np.float32]:
    """Image (H, W) or (H, W, 3), 0..255, supersampled 2×2."""
    acc = 0.0
    for du in (-0.25, 0.25):
        for dv in (-0.25, 0.25):
            pix = camera.pixel_grid() + np.array([du, dv])
            dirs = camera.rays(pix) @ T_wc[:3, :3].T
            X, ok = scene.intersect(T_wc[:3, 3], dirs)
            acc = acc + _shade(scene, X, ok, light)
    img = (acc / 4.0).reshape(camera.height, camera.width, -1)
    if noise:
        img = img + np.random.default_rng(seed).normal(0, noise, img.shape)
    img = np.clip(img, 0, 255).astype(np.float32)
    return img[..., 0] if img.shape[2] == 1 else img


_REFERENCES: dict[tuple[float, float, bool], NDArray[np.float32]] = {}


def reference(scene: Scene) -> NDArray[np.float32]:
    """The reference image of ``scene`` (rendered once per scene kind)."""
    key = (scene.k, scene.size, scene.color)
    if key not in _REFERENCES:
        _REFERENCES[key] = render(scene, T_WC_REF)
    return _REFERENCES[key].copy()


def true_warp(
    scene: Scene, T_wc: F64, pixels: F64, camera: Camera = TRUE_CAMERA
) -> tuple[F64, NDArray[np.bool_]]:
    """Exact current-image positions of reference pixels (N, 2) and a validity flag."""
    dirs = camera.rays(pixels) @ T_WC_REF[:3, :3].T
    X, ok = scene.intersect(T_WC_REF[:3, 3], dirs)
    Xc = (X - T_wc[:3, 3]) @ T_wc[:3, :3]
    ok &= Xc[:, 2] > 0
    return camera.project(np.where(ok[:, None], Xc, 1.0)), ok


def displaced(t_cm: F64, theta_u_deg: F64) -> F64:
    """T_wc = T_wc_ref · T_c*c for a displacement given in the reference camera frame."""
    return T_WC_REF @ make_pose(so3_exp(np.radians(theta_u_deg)), np.asarray(t_cm, float) / 100.0)


def template_pixels(region: tuple[int, int, int, int]) -> F64:
    x0, y0, w, h = region
    u, v = np.meshgrid(np.arange(x0, x0 + w, dtype=float), np.arange(y0, y0 + h, dtype=float))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def warp_error(r: object, scene: Scene, T_wc: F64, region: tuple[int, int, int, int]) -> float:
    """RMS over the template of |r.warp(p*) − true p| in pixels."""
    p = template_pixels(region)
    truth, ok = true_warp(scene, T_wc, p)
    d = r.warp(p[ok]) - truth[ok]  # type: ignore[attr-defined]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


__all__ = [
    "K_HAT",
    "TRUE_CAMERA",
    "T_WC_REF",
    "Lighting",
    "Scene",
    "displaced",
    "inv_pose",
    "reference",
    "render",
    "template_pixels",
    "true_warp",
    "warp_error",
]
