"""Scenes: textured objects placed in the world, and the reference camera pose.

World frame (fixed, others code against it): the object of interest is centred at the origin with
its mean surface on z = 0, facing −z; the reference camera sits at (0, 0, −distance) looking along +z,
x right, y down (OpenCV, docs/design.md §2): ``T_wc_ref = make_pose(I, [0, 0, −distance])``.  A large
textured background plane lies behind the object at z = +background_distance so that an image is
never empty around it.  Poses are 4×4 ``T_wc`` (camera → world).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from trimesh.visual import TextureVisuals

from dvs_core.geometry import make_pose
from dvs_core.world.shapes import SHAPES, make_plane
from dvs_core.world.textures import load_texture

F64 = NDArray[np.float64]

__all__ = ["Scene", "SceneObject", "look_at", "make_scene", "reference_pose"]


@dataclass
class SceneObject:
    """A UV-mapped mesh in its object frame, its RGB uint8 texture and its pose ``T_wo`` (object → world)."""

    mesh: trimesh.Trimesh
    texture: NDArray[np.uint8]
    T_wo: F64 = field(default_factory=lambda: np.eye(4))
    name: str = "object"

    def __post_init__(self) -> None:
        tex = np.asarray(self.texture)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
            raise ValueError(f"texture must be an (H, W, 3) uint8 RGB image, got {tex.dtype} {tex.shape}")
        uv = self.mesh.visual.uv if isinstance(self.mesh.visual, TextureVisuals) else None
        if uv is None or len(uv) != len(self.mesh.vertices):
            raise ValueError(f"mesh of {self.name!r} needs per-vertex UV coordinates (TextureVisuals)")
        T = np.asarray(self.T_wo, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError("T_wo must be a finite 4×4 pose")
        self.T_wo = T

    @property
    def uv(self) -> F64:
        """(V, 2) per-vertex texture coordinates (their presence is checked on construction)."""
        assert isinstance(self.mesh.visual, TextureVisuals)
        return np.asarray(self.mesh.visual.uv, dtype=float)

    def world_vertices(self) -> F64:
        """Mesh vertices in the world frame (V, 3)."""
        return np.asarray(self.mesh.vertices) @ self.T_wo[:3, :3].T + self.T_wo[:3, 3]


@dataclass
class Scene:
    """Textured objects; ``objects[0]`` is the object of interest (the renderer's mask)."""

    objects: list[SceneObject]

    def __post_init__(self) -> None:
        if not self.objects:
            raise ValueError("a scene needs at least one object")


def reference_pose(distance: float = 1.0) -> F64:
    """The reference camera ``T_wc*``: at (0, 0, −distance), looking along +z at the object."""
    if not (np.isfinite(distance) and distance > 0):
        raise ValueError(f"distance must be positive, got {distance}")
    return make_pose(np.eye(3), [0.0, 0.0, -distance])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, -1.0, 0.0)) -> F64:
    """``T_wc`` of a camera at ``eye`` whose optical axis (+z) points at ``target``.

    The camera's y axis (image down) is the component of −``up`` orthogonal to the optical axis.
    """
    eye, target, up = (np.asarray(a, dtype=float).reshape(3) for a in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) == 0:
        raise ValueError("eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(-up, z)  # x = y × z with y ∝ −up
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=1), eye)


def make_scene(
    shape: str = "saddle",
    *,
    size: float = 0.5,
    curvature: float = 1.0,
    texture: str = "pebbles",
    background: bool = True,
    background_texture: str = "granite",
    background_distance: float = 0.3,
    background_size: float = 6.0,
    background_tile: float = 1.0,
    seed: int = 0,
    **shape_kw: float,
) -> Scene:
    """The object ``shape`` (a key of :data:`SHAPES`) at the origin plus, optionally, the background.

    ``curvature`` and ``seed`` go to the shape maker when it takes them (saddle: z = c(x² − y²)).
    The background is a square of side ``background_size`` at z = ``background_distance`` whose
    texture repeats every ``background_tile`` metres.
    """
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose from {sorted(SHAPES)}")
    maker = SHAPES[shape]
    params = inspect.signature(maker).parameters
    kw: dict[str, float] = {"size": size, **shape_kw}
    if "curvature" in params:
        kw["curvature"] = curvature
    if "seed" in params:
        kw["seed"] = seed
    objects = [SceneObject(maker(**kw), load_texture(texture), np.eye(4), shape)]
    if background:
        if not (np.isfinite(background_distance) and background_distance > 0):
            raise ValueError(f"background_distance must be positive, got {background_distance}")
        mesh = make_plane(background_size, resolution=12, uv_repeat=background_size / background_tile)
        T_wo = make_pose(np.eye(3), [0.0, 0.0, background_distance])
        objects.append(SceneObject(mesh, load_texture(background_texture), T_wo, "background"))
    return Scene(objects)
