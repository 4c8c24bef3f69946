"""Object shapes as UV-mapped ``trimesh.Trimesh`` height fields.

Object frame (fixed, others code against it): the object is centred at the origin, its mean surface
is the plane z = 0 and its front faces −z, towards the reference camera at (0, 0, −distance) that
looks along +z with x right and y down (docs/design.md §2).  Each shape is a regular grid over
x, y ∈ [−size/2, size/2] with height z = f(x, y); texture coordinates are u = (x + size/2)/size and
v = 1 − (y + size/2)/size (trimesh's convention: v points up the texture image, so texture row 0 lies
at y = −size/2, the top of the reference image).  Triangles are wound so that face normals point −z.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from numpy.typing import NDArray
from trimesh.visual import TextureVisuals

F64 = NDArray[np.float64]
HeightFn = Callable[[F64, F64], F64]

__all__ = ["SHAPES", "make_cylinder", "make_plane", "make_saddle", "make_sphere_cap", "make_terrain"]


def _check(size: float, resolution: int) -> None:
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be a positive length in metres, got {size}")
    if int(resolution) != resolution or resolution < 1:
        raise ValueError(f"resolution must be a positive number of grid cells, got {resolution}")


def height_field(
    size: float, resolution: int, height: HeightFn, *, zero_mean: bool, uv_repeat: float = 1.0
) -> trimesh.Trimesh:
    """Grid mesh of z = height(x, y) over the square of side ``size`` with ``resolution``² cells.

    ``zero_mean`` shifts z so that the mean vertex height is 0 (the mean surface is z = 0);
    ``uv_repeat`` tiles the texture that many times across the square (textures wrap).
    """
    _check(size, resolution)
    n = int(resolution)
    s = np.linspace(-size / 2.0, size / 2.0, n + 1)
    x, y = np.meshgrid(s, s)  # rows follow y
    z = np.asarray(height(x, y), dtype=float)
    if not np.all(np.isfinite(z)):
        raise ValueError("shape parameters give a non-finite surface")
    if zero_mean:
        z = z - z.mean()
    vertices = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()  # (x0, y0), (x1, y0)
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()  # (x0, y1), (x1, y1)
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])  # normals −z
    uv = np.stack([(x.ravel() / size + 0.5), 0.5 - y.ravel() / size], axis=1) * uv_repeat
    return trimesh.Trimesh(vertices, faces, visual=TextureVisuals(uv=uv), process=False)


def make_plane(size: float = 0.5, resolution: int = 2, *, uv_repeat: float = 1.0) -> trimesh.Trimesh:
    """Flat square z = 0 (a planar object: the parallax ρ* vanishes everywhere)."""
    return height_field(size, resolution, lambda x, y: np.zeros_like(x), zero_mean=False, uv_repeat=uv_repeat)


def make_saddle(size: float = 0.5, curvature: float = 1.0, resolution: int = 100) -> trimesh.Trimesh:
    """Hyperbolic paraboloid z = c (x² − y²), the paper's "horse's saddle" of Fig. 2 (zero mean)."""
    if not np.isfinite(curvature):
        raise ValueError(f"curvature must be finite, got {curvature}")
    return height_field(size, resolution, lambda x, y: curvature * (x**2 - y**2), zero_mean=False)


def make_sphere_cap(size: float = 0.5, curvature: float = 1.0, resolution: int = 100) -> trimesh.Trimesh:
    """Spherical cap of radius 1/curvature bulging towards the camera (−z), shifted to zero mean."""
    if not (np.isfinite(curvature) and curvature > 0):
        raise ValueError(f"curvature must be positive, got {curvature}")
    r = 1.0 / curvature
    if r <= size / np.sqrt(2.0):
        raise ValueError(f"sphere radius 1/curvature = {r:.3g} m must exceed the half-diagonal of the square")
    return height_field(size, resolution, lambda x, y: -np.sqrt(r**2 - x**2 - y**2), zero_mean=True)


def make_cylinder(size: float = 0.5, curvature: float = 1.0, resolution: int = 100) -> trimesh.Trimesh:
    """Cylinder of radius 1/curvature with its axis along y, bulging towards the camera (zero mean)."""
    if not (np.isfinite(curvature) and curvature > 0):
        raise ValueError(f"curvature must be positive, got {curvature}")
    r = 1.0 / curvature
    if r <= size / 2.0:
        raise ValueError(f"cylinder radius 1/curvature = {r:.3g} m must exceed half the size")
    return height_field(size, resolution, lambda x, y: -np.sqrt(r**2 - x**2), zero_mean=True)


def make_terrain(
    size: float = 0.5, amplitude: float = 0.03, resolution: int = 100, seed: int = 0
) -> trimesh.Trimesh:
    """Smooth random relief: a sum of six random plane waves (wavelengths size/3 … size), zero mean.

    Deterministic by ``seed``; the peak-to-peak height is about 2–4 × ``amplitude``.
    """
    if not (np.isfinite(amplitude) and amplitude >= 0):
        raise ValueError(f"amplitude must be non-negative, got {amplitude}")
    rng = np.random.default_rng(seed)
    k = rng.uniform(2 * np.pi / size, 6 * np.pi / size, 6)
    ang = rng.uniform(0, 2 * np.pi, 6)
    phase = rng.uniform(0, 2 * np.pi, 6)
    w = rng.uniform(0.5, 1.0, 6)
    w = amplitude * w / np.sqrt(np.sum(w**2) / 2)

    def h(x: F64, y: F64) -> F64:
        arg = k[:, None, None] * (np.cos(ang)[:, None, None] * x + np.sin(ang)[:, None, None] * y)
        return np.sum(w[:, None, None] * np.sin(arg + phase[:, None, None]), axis=0)

    return height_field(size, resolution, h, zero_mean=True)


SHAPES: dict[str, Callable[..., trimesh.Trimesh]] = {
    "plane": make_plane,
    "saddle": make_saddle,
    "sphere_cap": make_sphere_cap,
    "cylinder": make_cylinder,
    "terrain": make_terrain,
}
"""Shape makers by name; each takes ``size`` and ``resolution`` (curved ones also ``curvature``)."""
