"""``dvs bench render``: ms per frame of the renderer vs its previous version and vs trimesh + embree.

"previous" is the single-threaded renderer (:mod:`dvs_core.bench.previous`), timed in the
same run, frame for frame in turn with the current one so that both see the same machine load; "same"
is the largest and the RMS difference between their 8-bit images (0: bit for bit; the issue allows
≤ 1 and ≤ 0.01 grey).  The peer renders the same frame
the straightforward way: one embree ray per pixel (``mesh.ray.intersects_id``), barycentric UV of the
hit, bilinear texture lookup (cv2.remap, no mip-mapping) and grey conversion; "rays only" is the ray
casting alone.  Figures are medians over ``--runs`` frames of the Fig. 2 saddle scene seen from the
reference pose; the targets are the issue's (640×480: 12 ms grey, 15 ms RGB on two cores).  "CPU" is
the process CPU time per frame (all threads); "two idle cores" estimates the wall time on an unloaded
machine from thread CPU times (:func:`two_core_ms`), for a machine shared with other work.  A second
table gives the current renderer's CPU budget per two-core pass (:func:`kernel_budget`: the faces'
set-up, then the pass over the bands of rows), with and without the camera noise of the Fig. 2 scenario
(σ = 0.5); a third the same frames on one thread split into their stages (:func:`stage_budget`).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from functools import partial
from typing import TypeVar

import cv2
import numpy as np
import trimesh
from numpy.typing import NDArray

from dvs_core import parallel
from dvs_core.bench import machine_line
from dvs_core.bench.previous import PreviousRenderer
from dvs_core.camera import Camera
from dvs_core.cli import Parser
from dvs_core.world.lighting import GREY_WEIGHTS, Lighting
from dvs_core.world.noise import finish
from dvs_core.world.parallel import part_times
from dvs_core.world.renderer import Renderer
from dvs_core.world.scene import Scene, make_scene, reference_pose

__all__ = ["cpu_times", "main", "parse_size", "stage_budget", "two_core_ms"]

T = TypeVar("T")


class RayCastPeer:
    """Ray-cast renderer of a scene with trimesh (embree when available): the benchmark's peer."""

    def __init__(self, scene: Scene, camera: Camera) -> None:
        meshes, self._textures, tex_of_face = [], [], []
        for k, o in enumerate(scene.objects):
            m = o.mesh.copy()
            m.apply_transform(o.T_wo)
            meshes.append(m)
            self._textures.append(o.texture.astype(np.float32))
            tex_of_face.append(np.full(len(m.faces), k))
        mesh = trimesh.util.concatenate(meshes)
        assert isinstance(mesh, trimesh.Trimesh)  # triangle meshes concatenate to one
        self.mesh = mesh
        self._uv = np.concatenate([o.uv for o in scene.objects])
        self._tex_of_face = np.concatenate(tex_of_face)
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
    out = cv2.remap(
        img,
        maps[0].reshape(rows, cols),
        maps[1].reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return out.reshape(rows * cols, 3)[:n]


TARGET_MS = {(640, 480, False): 12.0, (640, 480, True): 15.0}


def _median_ms(fn: Callable[[], object], runs: int) -> float:
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _paired_ms(fns: list[Callable[[], object]], runs: int) -> tuple[list[float], list[float]]:
    """Median wall ms and process CPU ms (all threads) of each function, the functions called in turn
    in every run so that all see the same machine load."""
    for fn in fns:
        fn()
    wall, cpu = np.zeros((runs, len(fns))), np.zeros((runs, len(fns)))
    for i in range(runs):
        for j, fn in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[i, j], cpu[i, j] = time.perf_counter() - t0, time.process_time() - c0
    return [1e3 * float(v) for v in np.median(wall, axis=0)], [1e3 * float(v) for v in np.median(cpu, axis=0)]


def cpu_times(fn: Callable[[], T]) -> tuple[T, float, float]:
    """``fn()``, its process CPU ms (all threads) and an estimate of its wall ms on two idle cores (the
    machine is shared): the main thread's own CPU time with each two-part pass counted as its slower
    part, and at least half the CPU time of all the process's threads."""
    with part_times() as parts:
        t0, c0 = time.thread_time(), time.process_time()
        out = fn()
        main, total = time.thread_time() - t0, time.process_time() - c0
    path = main - sum(a for _, a, _ in parts) + sum(max(a, b) for _, a, b in parts)
    return out, 1e3 * total, 1e3 * max(path, total / 2)


def kernel_budget(fn: Callable[[], object], runs: int) -> dict[str, float]:
    """Median CPU ms per frame of each two-part kernel (both parts) and of the rest of ``fn`` on the main
    thread ("other": numpy, Python), over ``runs`` calls."""
    fn()
    rows = []
    for _ in range(runs):
        with part_times() as parts:
            t0 = time.thread_time()
            fn()
            main = time.thread_time() - t0
        row = {"other": main - sum(a for _, a, _ in parts)}
        for name, a, b in parts:
            row[name] = row.get(name, 0.0) + a + b
        rows.append(row)
    return {k: 1e3 * float(np.median([r.get(k, 0.0) for r in rows])) for k in rows[0]}


def stage_budget(renderer: Renderer, T_wc: NDArray[np.float64], color: bool, sigma: float, runs: int) -> dict:
    """:func:`kernel_budget` of a frame on one thread, drawn in separate stages (the general lighting
    path's set-up, z-buffer and texture passes, then the finish) instead of the one pass over the bands."""

    def frame() -> None:
        image = renderer._shade(T_wc, renderer.camera, Lighting.uniform(), color)[0]
        finish(np.ascontiguousarray(image), sigma, 1, True)

    pool, parallel._POOL = parallel._POOL, None  # what a one-core machine gets
    try:
        return kernel_budget(frame, runs)
    finally:
        parallel._POOL = pool


def two_core_ms(fn: Callable[[], object], runs: int) -> float:
    """Median over ``runs`` calls of :func:`cpu_times`'s two-idle-cores estimate."""
    fn()
    return float(np.median([cpu_times(fn)[2] for _ in range(runs)]))


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' → (640, 480)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must be between 16x16 and 4096x4096, got {text!r}")
    return w, h


def _print_budget(budgets: list[tuple[str, dict[str, float]]]) -> None:
    for i, (label, budget) in enumerate(budgets):
        if i == 0:
            print("| frame | " + " | ".join(k.lstrip("_") for k in budget) + " | total |")
            print("|---|" + "---|" * (len(budget) + 1))
        cells = " | ".join(f"{v:.2f}" for v in budget.values())
        print(f"| {label} | {cells} | {sum(budget.values()):.2f} |")


def main(argv: list[str]) -> int:
    parser = Parser(prog="dvs bench render", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15, help="frames per figure (median; ≥ 10)")
    parser.add_argument("--peer-runs", type=int, default=5, help="frames per peer figure (0: no peer)")
    parser.add_argument(
        "--size", type=parse_size, action="append", help="WxH (repeatable; default 320x240 and 640x480)"
    )
    args = parser.parse_args(argv)
    if args.runs < 10 or args.peer_runs < 0:
        parser.error("--runs must be at least 10 and --peer-runs at least 0")
    sizes = args.size or [(320, 240), (640, 480)]
    print(machine_line())
    print(f"load average (1 min) at the start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    scene = make_scene("saddle")
    t0 = time.perf_counter()
    Renderer(scene, Camera.centred(32, 24, 25.0))
    PreviousRenderer(scene, Camera.centred(32, 24, 25.0))
    print(f"renderer JIT warm-up {time.perf_counter() - t0:.2f} s (compiles once, then cached)")
    T = reference_pose(1.0)
    print(
        "| frame | previous ms | dvs ms | speed-up | target ms | CPU ms previous / dvs "
        "| two idle cores ms previous / dvs | same: max / RMS diff | peer ms | rays ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    budgets: list[tuple[str, dict[str, float]]] = []
    stages: list[tuple[str, dict[str, float]]] = []
    for w, h in sizes:
        cam = Camera.centred(w, h, 500.0 * w / 640)
        renderer, previous = Renderer(scene, cam), PreviousRenderer(scene, cam)
        peer = RayCastPeer(scene, cam) if args.peer_runs else None
        for color in (False, True):
            now, then = partial(renderer.render, T, color=color), partial(previous.render, T, color=color)
            kind = "RGB" if color else "grey"
            noisy = partial(renderer.render, T, color=color, noise_sigma=0.5, rng=np.random.default_rng(0))
            budgets += [(f"{w}x{h} {kind}", kernel_budget(now, args.runs))]
            budgets += [(f"{w}x{h} {kind} noisy", kernel_budget(noisy, args.runs))]
            stages += [(f"{w}x{h} {kind}", stage_budget(renderer, T, color, 0.0, args.runs))]
            stages += [(f"{w}x{h} {kind} noisy", stage_budget(renderer, T, color, 0.5, args.runs))]
            (ours, before), (cpu_ours, cpu_before) = _paired_ms([now, then], args.runs)
            diff = now().image - then().image
            same = f"{np.abs(diff).max():g} / {np.sqrt(np.mean(diff**2)):.4f}"
            idle_ours, idle_before = two_core_ms(now, args.runs), two_core_ms(then, args.runs)
            target = TARGET_MS.get((w, h, color))
            peer_ms = rays_ms = "–"
            if peer is not None:
                peer_ms = f"{_median_ms(partial(peer.render, T, color), args.peer_runs):.1f}"
                rays_ms = f"{_median_ms(partial(peer.cast, T), args.peer_runs):.1f}"
            print(
                f"| {w}x{h} {kind} | {before:.2f} | {ours:.2f} | "
                f"{before / ours:.2f}x | {'–' if target is None else f'{target:.0f}'} | "
                f"{cpu_before:.1f} / {cpu_ours:.1f} | {idle_before:.1f} / {idle_ours:.1f} | {same} | "
                f"{peer_ms} | {rays_ms} |"
            )
    if peer is not None:
        print(f"peer: trimesh {trimesh.__version__} ray casting, embree: {peer.uses_embree}")
    print("\ndvs per-kernel budget, CPU ms per frame (both threads; the 'noisy' rows add the camera noise):")
    _print_budget(budgets)
    print("\nthe same frames on one thread, drawn stage by stage, CPU ms per frame:")
    _print_budget(stages)
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f}")
    return 0
