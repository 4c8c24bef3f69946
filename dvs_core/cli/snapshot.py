"""``dvs snapshot --out DIR``: render the reference and the displaced image of a scene to PNG.

Defaults reproduce the paper's Fig. 2 set-up: a 640×480 camera with αu = αv = 500 px, the saddle at
1 m, and the displaced camera at the paper's initial pose T_c*c (66.2 cm, 33.7°,
:data:`dvs_core.scenarios.FIG2_INITIAL`), i.e. T_wc = T_wc* · T_c*c (docs/design.md §2).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.cli import Parser, output_folder
from dvs_core.scenarios import FIG2_INITIAL, InitialPose
from dvs_core.world.renderer import Renderer
from dvs_core.world.scene import make_scene, reference_pose
from dvs_core.world.shapes import SHAPES
from dvs_core.world.textures import TEXTURES


def displaced_pose(initial: InitialPose = FIG2_INITIAL, distance: float = 1.0) -> NDArray[np.float64]:
    """T_wc = T_wc* · T_c*c for a displacement given in the reference camera frame (cm, θu in °)."""
    return reference_pose(distance) @ initial.pose()


def _write(path: Path, image: NDArray[np.float32]) -> None:
    img = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    if not cv2.imwrite(str(path), bgr):
        raise OSError(f"cannot write {path}")


def main(argv: list[str]) -> int:
    parser = Parser(prog="dvs snapshot", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory (created)")
    parser.add_argument("--shape", default="saddle", choices=sorted(SHAPES))
    parser.add_argument("--texture", default="pebbles", choices=sorted(TEXTURES))
    parser.add_argument("--size", type=float, default=0.5, help="object side in metres")
    parser.add_argument("--curvature", type=float, default=1.0, help="saddle z = c (x² − y²)")
    parser.add_argument("--distance", type=float, default=1.0, help="reference distance in metres")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--focal", type=float, default=500.0, help="αu = αv in pixels")
    parser.add_argument("--supersample", type=int, default=2)
    parser.add_argument("--grey", action="store_true", help="write grey images instead of RGB")
    args = parser.parse_args(argv)
    try:
        output_folder(args.out)
    except ValueError as exc:
        print(f"dvs snapshot: {exc}", file=sys.stderr)
        return 2
    scene = make_scene(args.shape, size=args.size, curvature=args.curvature, texture=args.texture)
    camera = Camera.centred(args.width, args.height, args.focal)
    renderer = Renderer(scene, camera, supersample=args.supersample)
    poses = {"reference": reference_pose(args.distance), "displaced": displaced_pose(distance=args.distance)}
    for name, T_wc in poses.items():
        frame = renderer.render(T_wc, color=not args.grey)
        path = args.out / f"{name}.png"
        _write(path, frame.image)
        rows, cols = np.nonzero(frame.mask)
        box = f"u {cols.min()}–{cols.max()}, v {rows.min()}–{rows.max()}" if rows.size else "none"
        print(f"{path}  object pixels {rows.size}, bounding box {box}")
    return 0
