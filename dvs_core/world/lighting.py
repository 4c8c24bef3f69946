"""Lighting: everything can change between frames (the illumination changes of the paper's (30)).

Per surface point X with unit normal n (turned towards the camera), texture colour c (RGB, 0–255):

    shade  = ambient + diffuse · max(0, nᵀl)                       (Lambert; l towards the light)
    spot   = 1 + strength · exp(−‖X − spot.position‖² / (2 radius²))  (a local bright patch)
    colour = gain · color_gain ⊙ (color_mix · (shade · spot · c)) + bias
             + 255 · specular · max(0, nᵀh)^shininess                (Blinn–Phong, white)

with h the Blinn half-vector of l and the direction to the camera.  ``Lighting.uniform()`` (the
default) shows the texture as-is.  Grey images use grey = 0.299 R + 0.587 G + 0.114 B.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

__all__ = ["GREY_WEIGHTS", "Lighting", "Spot"]

GREY_WEIGHTS = np.array([0.299, 0.587, 0.114])


@dataclass(frozen=True)
class Spot:
    """A Gaussian bright patch centred on ``position`` (world, m) of ``radius`` m, peak gain 1 + strength."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.1
    strength: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"spot radius must be positive, got {self.radius}")
        if not np.all(np.isfinite(self.position)) or not np.isfinite(self.strength):
            raise ValueError("spot position and strength must be finite")


def _vec3(v: object) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Lighting:
    """Illumination of one frame; see the module docstring for the model."""

    ambient: float = 1.0
    diffuse: float = 0.0
    kind: Literal["point", "directional"] = "point"
    position: tuple[float, float, float] = (0.0, 0.0, -1.0)
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    gain: float = 1.0
    bias: float = 0.0
    spot: Spot | None = None
    color_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color_mix: F64 | None = field(default=None, compare=False)
    specular: float = 0.0
    shininess: float = 32.0

    def __post_init__(self) -> None:
        if self.kind not in ("point", "directional"):
            raise ValueError(f"kind must be 'point' or 'directional', got {self.kind!r}")
        for name in ("position", "direction", "color_gain"):
            object.__setattr__(self, name, _vec3(getattr(self, name)))
        scalars = (self.ambient, self.diffuse, self.gain, self.bias, self.specular, self.shininess)
        if not all(np.isfinite(s) for s in scalars) or not np.all(np.isfinite(self.color_gain)):
            raise ValueError("lighting parameters must be finite")
        if self.kind == "directional" and np.linalg.norm(self.direction) == 0:
            raise ValueError("a directional light needs a non-zero direction")
        if self.color_mix is not None:
            M = np.asarray(self.color_mix, dtype=float)
            if M.shape != (3, 3) or not np.all(np.isfinite(M)):
                raise ValueError("color_mix must be a finite 3×3 matrix")
            object.__setattr__(self, "color_mix", M)

    @classmethod
    def uniform(cls) -> Lighting:
        """The texture shown as-is (ambient 1, diffuse 0, gain 1, bias 0)."""
        return cls()

    @property
    def is_uniform(self) -> bool:
        """Whether it shows the texture as-is: ambient 1 and no other term (where the light is, and what
        kind, then does not matter: the Fig. 2 scenario places one that has no diffuse part)."""
        plain = self.ambient == 1.0 and self.gain == 1.0 and self.bias == 0.0 and self.color_mix is None
        return plain and not self.needs_geometry and self.color_gain == (1.0, 1.0, 1.0)

    @property
    def needs_geometry(self) -> bool:
        """Whether shading depends on surface points/normals (diffuse, spot or specular terms)."""
        return self.diffuse != 0.0 or self.spot is not None or self.specular != 0.0

    def channel_matrix(self) -> F64:
        """diag(color_gain) · color_mix: the per-channel map applied to shaded RGB (before ``gain``)."""
        M = np.eye(3) if self.color_mix is None else np.asarray(self.color_mix)
        return np.asarray(self.color_gain)[:, None] * M

    def shade(self, points: F64, normals: F64, eye: F64) -> tuple[F64, F64]:
        """(multiplicative shade·spot, additive specular in grey levels) at world ``points`` (N, 3).

        ``normals`` are unit (N, 3); they are turned towards ``eye`` (two-sided surfaces).
        """
        view = eye - points
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        n = normals * np.sign(np.sum(normals * view, axis=1, keepdims=True) + 1e-300)
        if self.kind == "point":
            l = np.asarray(self.position) - points
            l /= np.maximum(np.linalg.norm(l, axis=1, keepdims=True), 1e-12)
        else:
            l = np.broadcast_to(-np.asarray(self.direction) / np.linalg.norm(self.direction), points.shape)
        ndotl = np.sum(n * l, axis=1)
        mult = self.ambient + self.diffuse * np.maximum(ndotl, 0.0)
        if self.spot is not None:
            r2 = np.sum((points - np.asarray(self.spot.position)) ** 2, axis=1)
            mult = mult * (1.0 + self.spot.strength * np.exp(-r2 / (2.0 * self.spot.radius**2)))
        add = np.zeros(len(points))
        if self.specular != 0.0:
            h = l + view
            h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
            ndoth = np.maximum(np.sum(n * h, axis=1), 0.0) * (ndotl > 0)
            add = 255.0 * self.specular * ndoth**self.shininess
        return mult, add
