"""The simulated world: shapes, textures, scenes, lighting, the renderer and ground truth.

Frame convention: the object is centred at the origin, mean surface z = 0 facing −z; the reference
camera is at (0, 0, −distance) looking along +z (x right, y down).  See :mod:`dvs_core.world.scene`.
"""

from dvs_core.world.lighting import Lighting, Spot
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import Scene, SceneObject, look_at, make_scene, reference_pose
from dvs_core.world.shapes import SHAPES
from dvs_core.world.textures import TEXTURES, load_texture

__all__ = [
    "SHAPES",
    "TEXTURES",
    "Frame",
    "Lighting",
    "Renderer",
    "Scene",
    "SceneObject",
    "Spot",
    "load_texture",
    "look_at",
    "make_scene",
    "reference_pose",
]
