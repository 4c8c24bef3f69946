"""``dvs bench render``: ms per frame of the renderer vs trimesh + embree ray casting (the peer).

The peer renders the same frame the straightforward way: one embree ray per pixel
(``mesh.ray.intersects_id``), barycentric UV of the hit, bilinear texture lookup (cv2.remap, no
mip-mapping) and grey conversion; "rays only" is the ray casting alone.  Figures are medians
over ``--runs`` frames of the Fig. 2 saddle scene seen from the reference pose.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import cv2
import numpy as np
import trimesh
from numpy.typing import NDArray

from dvs_core.bench import machine_line
from dvs_core.camera import Camera
from dvs_core.world.lighting import GREY_WEIGHTS
from dvs_core.world.renderer import Renderer
from dvs_core.world.scene import Scene, make_scene, reference_pose

__all__ = ["main"]


class RayCastPeer:
    """Ray-cast renderer of a scene with trimesh (embree when available): the benchmark's peer."""

    def __init__(self, scene: Scene, camera: Camera) -> None:
        meshes, self._textures, self._tex_of_face = [], [], []
        for k, o in enumerate(scene.objects):
            m = o.mesh.copy()
            m.apply_transform(o.T_wo)
            meshes.append(m)
            self._textures.append(o.texture.astype(np.float32))
            self._tex_of_face.append(np.full(len(m.faces), k))
        self.mesh = trimesh.util.concatenate(meshes)
        self._uv = np.concatenate([o.mesh.visual.uv for o in scene.objects])
        self._tex_of_face = np.concatenate(self._tex_of_face)
        self.camera = camera
        self.uses_embree = "embree" in type(self.mesh.ray).__module__

    def cast(self, T_wc: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """First hit of every pixel's ray: (triangle, ray index, location)."""
        cam = self.camera
        dirs = cam.rays(cam.pixel_grid()) @ T_wc[:3, :3].T
        origins = np.broadcast_to(T_wc[:3, 3], dirs.shape)
        return self.mesh.ray.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)

    def render(self, T_wc: NDArray[np.float64], color: bool) -> NDArray[np.float32]:
        cam = self.camera
        tri, ray, loc = self.cast(T_wc)
        bary = trimesh.triangles.points_to_barycentric(self.mesh.triangles[tri], loc)
        uv = np.einsum("nk,nkj->nj", bary, self._uv[self.mesh.faces[tri]])
        rgb = np.zeros((cam.width * cam.height, 3), np.float32)
        for k, tex in enumerate(self._textures):
            sel = self._tex_of_face[tri] == k
            h, w = tex.shape[:2]
            x = np.mod(uv[sel, 0], 1.0) * w - 0.5
            y = np.mod(1.0 - uv[sel, 1], 1.0) * h - 0.5
            rgb[ray[sel]] = _remap_points(tex, x, y)
        image = rgb.reshape(cam.height, cam.width, 3)
        return image if color else image @ GREY_WEIGHTS.astype(np.float32)


def _remap_points(img: NDArray[np.float32], x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray:
    """Bilinear samples (N, 3) at (x, y) with wrap-around; maps laid out in rows of 1024 (cv2 limit)."""
    n, cols = x.size, 1024
    rows = -(-n // cols)
    maps = np.zeros((2, rows * cols), np.float32)
    maps[0, :n], maps[1, :n] = x, y
    out = cv2.remap(img, maps[0].reshape(rows, cols), maps[1].reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP)
    return out.reshape(rows * cols, 3)[:n]


def _median_ms(fn: Callable[[], object], runs: int) -> float:
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="dvs bench render", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15, help="frames per figure (median; ≥ 10)")
    parser.add_argument("--peer-runs", type=int, default=10, help="frames per peer figure")
    args = parser.parse_args(argv)
    if args.runs < 10 or args.peer_runs < 1:
        parser.error("--runs must be at least 10 and --peer-runs at least 1")
    print(machine_line())
    scene = make_scene("saddle")
    t0 = time.perf_counter()
    Renderer(scene, Camera.centred(32, 24, 25.0))
    print(f"renderer JIT warm-up {time.perf_counter() - t0:.2f} s (compiles once, then cached)")
    T = reference_pose(1.0)
    print(f"{'frame':<16}{'dvs ms':>10}{'peer ms':>10}{'speed-up':>10}{'peer rays only ms':>20}")
    for w, h, f in ((320, 240, 250.0), (640, 480, 500.0)):
        cam = Camera.centred(w, h, f)
        renderer, peer = Renderer(scene, cam), RayCastPeer(scene, cam)
        for color in (False, True):
            ours = _median_ms(partial(renderer.render, T, color=color), args.runs)
            theirs = _median_ms(partial(peer.render, T, color), args.peer_runs)
            rays = _median_ms(partial(peer.cast, T), args.peer_runs)
            label = f"{w}x{h} {'RGB' if color else 'grey'}"
            print(f"{label:<16}{ours:>10.2f}{theirs:>10.2f}{theirs / ours:>9.1f}x{rays:>20.2f}")
    print(f"peer: trimesh {trimesh.__version__} ray casting, embree: {peer.uses_embree}")
    return 0
