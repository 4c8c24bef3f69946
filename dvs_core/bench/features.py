"""``dvs bench features``: the feature-based baseline vs direct registration (Section IV).

Random small displacements of the camera from the reference pose in front of the rendered saddle
(dvs_core.world); per pair: correspondence error over the template (RMS |w(p*) − true p|, pixels,
ground truth from the renderer) and time of the direct estimator's and the feature estimator's
``initialise``, then one ``track`` step of the feature estimator for each association
{NN, JCBB} × {SMD, ML} (pairings wrong by > 1.5 px, search nodes of the first association pass).
Medians over the pairs.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from dvs_core.association import Method, Metric
from dvs_core.bench import machine_line
from dvs_core.camera import Camera
from dvs_core.cli import Parser
from dvs_core.estimation import DirectEstimator, FeatureEstimator, FeatureEstimatorOptions
from dvs_core.estimation.result import Registration
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Renderer, make_scene, reference_pose
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.renderer import Frame

COMBOS: tuple[tuple[Method, Metric], ...] = (("nn", "smd"), ("nn", "ml"), ("jcbb", "smd"), ("jcbb", "ml"))


class Scorer:
    """True correspondences of a reference frame (ground truth for scoring only)."""

    def __init__(self, ref: Frame, box: tuple[int, int, int, int]) -> None:
        self.ref, self.box = ref, box

    def error(self, reg: Registration, T_wc: np.ndarray) -> float:
        pix, ok = true_correspondences(self.ref, T_wc)
        x0, y0, w, h = self.box
        grid = np.zeros(self.ref.image.shape[:2], dtype=bool)
        grid[y0 : y0 + h, x0 : x0 + w] = True
        sel = grid.ravel() & ok
        d = reg.warp(self.ref.camera.pixel_grid()[sel]) - pix[sel]
        return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))

    def wrong(self, est: FeatureEstimator, T_wc: np.ndarray) -> int:
        feat, z = est.last_pairs
        pix, _ = true_correspondences(self.ref, T_wc)
        H, W = self.ref.image.shape[:2]
        maps = pix.reshape(H, W, 2).astype(np.float32)
        pts = est.points[feat].astype(np.float32)
        mx, my = pts[:, 0].reshape(1, -1), pts[:, 1].reshape(1, -1)
        truth = np.stack([cv2.remap(maps[..., k], mx, my, cv2.INTER_LINEAR)[0] for k in (0, 1)], axis=1)
        return int(np.sum(np.linalg.norm(z - truth, axis=1) > 1.5))


def run(pairs: int, seed: int, width: int, height: int, focal: float) -> dict[str, list[float]]:
    cam = Camera.centred(width, height, focal)
    K_hat = cam.with_intrinsics(au=1.1 * focal, av=1.04 * focal)
    rd = Renderer(make_scene("saddle"), cam)
    ref = rd.render(reference_pose(1.0))
    s = width / 320
    box = (int(110 * s), int(70 * s), int(100 * s), int(100 * s))
    score = Scorer(ref, box)
    rng = np.random.default_rng(seed)
    first = ("direct init error px", "direct init ms", "features init error px", "features init ms")
    out: dict[str, list[float]] = {k: [] for k in first}
    for _ in range(pairs):
        T1 = reference_pose(1.0) @ make_pose(
            so3_exp(np.radians(rng.uniform(-5, 5, 3))), rng.uniform(-0.08, 0.08, 3)
        )
        xi = np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.05, 0.05, 3)]
        T2 = T1 @ make_pose(so3_exp(xi[3:] * 0.02), xi[:3] * 0.02)
        img1, img2 = rd.render(T1).image, rd.render(T2).image
        d = DirectEstimator(ref.image, box, K_hat).initialise(img1)
        out["direct init error px"].append(score.error(d, T1) if d.ok else np.nan)
        out["direct init ms"].append(d.ms)
        for method, metric in COMBOS:
            opts = FeatureEstimatorOptions(method=method, metric=metric, reinitialise=False)
            est = FeatureEstimator(ref.image, box, K_hat, options=opts)
            r = est.initialise(img1)
            if (method, metric) == ("jcbb", "ml"):
                out["features init error px"].append(score.error(r, T1) if r.ok else np.nan)
                out["features init ms"].append(r.ms)
            if not r.ok:
                continue
            t = est.track(img2, twist=xi, dt=0.02)
            key = f"{method}-{metric}"
            out.setdefault(f"{key} track error px", []).append(score.error(t, T2) if t.ok else np.nan)
            out.setdefault(f"{key} track ms", []).append(t.ms)
            out.setdefault(f"{key} pairings", []).append(len(est.last_pairs[0]))
            out.setdefault(f"{key} wrong pairings", []).append(score.wrong(est, T2))
            if est.core_association is not None:  # the first pass (JCBB: nodes, and budget hits)
                out.setdefault(f"{key} nodes", []).append(est.core_association.nodes)
                out.setdefault(f"{key} budget hits", []).append(float(est.core_association.budget_hit))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = Parser(
        prog="dvs bench features",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--pairs", type=int, default=10, help="random image pairs")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--width", type=int, default=320, help="image width (height = 3/4 of it)")
    args = parser.parse_args(argv)
    if args.pairs < 1 or args.width < 160:
        parser.error("--pairs must be positive and --width at least 160")
    print(machine_line())
    width, height, focal = args.width, args.width * 3 // 4, args.width * 250 / 320
    print(f"saddle at 1 m, {width}x{height}, alpha {focal:g} px, K_hat +10 %/+4 %, {args.pairs} pairs, "
          f"displacement up to 8 cm / 5 deg per axis, one tracking step of 0.02 s")  # fmt: skip
    res = run(args.pairs, args.seed, width, height, focal)
    print(f"{'quantity':34s} {'median':>9s} {'max':>9s} {'n':>4s}")
    for k, v in res.items():
        a = np.asarray(v, dtype=float)
        ok = a[np.isfinite(a)]
        med = float(np.median(ok)) if ok.size else float("nan")
        mx = float(ok.max()) if ok.size else float("nan")
        failed = "" if ok.size == a.size else f"  ({a.size - ok.size} failed)"
        print(f"{k:34s} {med:9.3f} {mx:9.3f} {ok.size:4d}{failed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
