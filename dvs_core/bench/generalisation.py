"""``dvs bench generalisation``: the estimator on random pairs it was never tuned on.

Pair families of ``--pairs`` random pairs per shape (plane, saddle, sphere cap, cylinder, terrain), each
with a random shipped texture (procedural or photograph), random shape parameters and one random
condition: clean, lighting (gain, bias, colour gains, a local spot), Gaussian noise (σ 2–10), an
occluding rectangle over 10–40 % of the template's current pixels, saturation (gain and bias clipping
at 255), or a large Fig. 2-sized motion (0.3–0.7 m, 15–40°, object in view); the other conditions use
moderate motions (2–15 cm, 1–6°).  Images 640×480 rendered by :mod:`dvs_core.world` (true α = 500 px; the
estimator gets K̂ = 900/800), estimator ``initialise`` with ``parallax="auto"`` and the gain surface.
Ground truth scores only: error = RMS over the template of |warp(p*) − true p| (points hidden in the
current view excluded); parallax = largest distance of the true correspondences to their best
homography.  Printed: the model-choice confusion matrix (truth: plane, parallax ≥ 1 px, parallax
< 1 px); by shape and by condition the ok rate, the ok-but-wrong count (ok with error > 1 px), the
rejected-but-usable count (not ok, error ≤ 1 px), the error distribution (median / p90 / max) over the
pairs reported ``ok`` and the model chosen; and on planes OpenCV's ECC (homography, 4 levels from the
same SIFT homography) side by side.  Each pair has its own random stream (seed, shape, index), so
``--pair KIND:I`` re-runs one pair of a run alone; ``--out`` saves one JSON line per pair and
``--report`` prints the tables of saved runs together (several seeds or processes).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.bench import machine_line
from dvs_core.bench.registration import CAMERA, K_HAT, REGION, _ecc
from dvs_core.cli import Parser
from dvs_core.estimation import DirectEstimator, EstimatorOptions
from dvs_core.estimation.features import ReferenceFeatures
from dvs_core.geometry import inv_pose, make_pose, rotation_angle_deg, so3_exp
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.lighting import Lighting, Spot
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import look_at, make_scene, reference_pose
from dvs_core.world.textures import TEXTURES

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

KINDS = ("plane", "saddle", "sphere_cap", "cylinder", "terrain")
CONDITIONS = ("clean", "lighting", "noise", "occluder", "saturation", "large motion")
WRONG_PX = 1.0
"""An estimate reported ok with a larger error is a silent failure."""


@dataclass(frozen=True)
class Outcome:
    kind: str
    condition: str
    texture: str
    parallax_px: float
    ok: bool
    planar: bool
    error: float
    ms: float
    failure: str | None
    ecc_error: float = float("nan")
    misregistration_px: float = float("nan")
    inliers: float = float("nan")


@lru_cache(maxsize=4)
def _renderer(kind: str, texture: str, shape_param: float, seed: int) -> Renderer:
    kw: dict[str, Any] = {}  # make_scene's shape keywords
    if kind == "terrain":
        kw["amplitude"] = shape_param
    background = "pebbles" if texture == "granite" else "granite"  # the object's texture would match there
    scene = make_scene(
        kind, size=0.5, curvature=shape_param, texture=texture, background_texture=background, seed=seed, **kw
    )
    return Renderer(scene, CAMERA, supersample=2)


def _shape_param(kind: str, rng: np.random.Generator) -> float:
    """Curvature (1/m) of the curved shapes, relief amplitude (m) of the terrain."""
    lo, hi = {
        "plane": (1.0, 1.0),
        "saddle": (0.5, 1.5),
        "sphere_cap": (0.8, 2.0),
        "cylinder": (0.8, 2.5),
    }.get(kind, (0.01, 0.03))
    return float(np.round(rng.uniform(lo, hi), 2))


def _template_points(ref: Frame) -> NDArray[np.bool_]:
    x0, y0, w, h = REGION
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    return grid.ravel()


def _in_view(ref: Frame, T_wc: F64) -> bool:
    pix, ok = true_correspondences(ref, T_wc)
    sel = _template_points(ref)
    q = pix[sel & ok]
    return bool(ok[sel].mean() > 0.99 and np.all((q >= 5) & (q <= [CAMERA.width - 6, CAMERA.height - 6])))


def _pose(ref: Frame, large: bool, rng: np.random.Generator) -> F64:
    """A moderate displacement (2–15 cm, 1–6°) or a Fig. 2-sized one (0.3–0.7 m, 15–40°, looking at the
    object), resampled until the whole template is in view."""
    for _ in range(200):
        if large:
            d = rng.standard_normal(3)
            d[2] = -abs(d[2])  # move back or sideways, not through the object
            eye = reference_pose()[:3, 3] + rng.uniform(0.3, 0.7) * d / np.linalg.norm(d)
            T = look_at(eye, rng.uniform(-0.05, 0.05, 3) * [1, 1, 0])
            T = T @ make_pose(so3_exp([0.0, 0.0, np.radians(rng.uniform(-25, 25))]))
            angle = rotation_angle_deg(inv_pose(reference_pose())[:3, :3] @ T[:3, :3])
            if not 15.0 <= angle <= 40.0:
                continue
        else:
            t = rng.standard_normal(3)
            t *= rng.uniform(0.02, 0.15) / np.linalg.norm(t)
            w = rng.standard_normal(3)
            w *= np.radians(rng.uniform(1.0, 6.0)) / np.linalg.norm(w)
            T = reference_pose() @ make_pose(so3_exp(w), t)
        if _in_view(ref, T):
            return T
    raise RuntimeError("no pose keeps the template in view")


def _lighting(condition: str, rng: np.random.Generator) -> Lighting | None:
    if condition == "lighting":
        x, y = rng.uniform(-0.12, 0.12, 2)
        spot = Spot((float(x), float(y), 0.0), rng.uniform(0.05, 0.15), rng.uniform(0.3, 1.0))
        return Lighting(
            gain=rng.uniform(0.6, 1.3),
            bias=rng.uniform(-20, 20),
            color_gain=tuple(rng.uniform(0.8, 1.2, 3).tolist()),
            spot=spot if rng.uniform() < 0.7 else None,
        )
    if condition == "saturation":
        return Lighting(gain=rng.uniform(1.4, 1.8), bias=rng.uniform(20, 50))
    return None


def _occlude(img: F32, ref: Frame, T_wc: F64, rng: np.random.Generator) -> F32:
    """A constant rectangle over a random 10–40 % of the template's current pixels."""
    pix, ok = true_correspondences(ref, T_wc)
    q = pix[_template_points(ref) & ok]
    target = rng.uniform(0.1, 0.4)
    centre = q[rng.integers(len(q))]
    aspect = rng.uniform(0.5, 2.0)
    lo, hi = 1.0, 800.0
    for _ in range(20):
        side = 0.5 * (lo + hi)
        half = 0.5 * side * np.array([aspect, 1.0 / aspect])
        inside = np.all(np.abs(q - centre) < half, axis=1).mean()
        lo, hi = (side, hi) if inside < target else (lo, side)
    half = 0.5 * hi * np.array([aspect, 1.0 / aspect])
    a, b = np.maximum(centre - half, 0).astype(int), (centre + half).astype(int)
    out = img.copy()
    out[a[1] : b[1], a[0] : b[0]] = rng.uniform(0, 255)
    return out


def _parallax(ref: Frame, T_wc: F64, renderer: Renderer) -> float:
    pix, ok = true_correspondences(ref, T_wc, renderer=renderer)
    sel = _template_points(ref) & ok
    p, q = CAMERA.pixel_grid()[sel][::7], pix[sel][::7]
    H, _ = cv2.findHomography(p, q, 0)
    ph = np.c_[p, np.ones(len(p))] @ H.T
    return float(np.max(np.linalg.norm(ph[:, :2] / ph[:, 2:] - q, axis=1)))


def _error(ref: Frame, T_wc: F64, renderer: Renderer, warp: Callable[[F64], F64]) -> float:
    pix, ok = true_correspondences(ref, T_wc, renderer=renderer)
    sel = _template_points(ref) & ok
    d = warp(CAMERA.pixel_grid()[sel]) - pix[sel]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _homography(W: F64) -> Callable[[F64], F64]:
    def f(p: F64) -> F64:
        q = np.c_[p, np.ones(len(p))] @ W.T
        return q[:, :2] / q[:, 2:]

    return f


def pair_rng(seed: int, kind: str, index: int) -> np.random.Generator:
    """The random stream of pair ``index`` of ``kind``: each pair is reproducible alone (``--pair``)."""
    return np.random.default_rng([seed, KINDS.index(kind), index])


def run_pair(kind: str, rng: np.random.Generator, options: EstimatorOptions, ecc: bool) -> Outcome:
    """One random pair of ``kind``: render, register with ``initialise``, score with the ground truth."""
    texture = str(rng.choice(list(TEXTURES)))
    condition = str(rng.choice(CONDITIONS))
    rd = _renderer(kind, texture, _shape_param(kind, rng), int(rng.integers(4)) if kind == "terrain" else 0)
    ref = rd.render(reference_pose())
    T = _pose(ref, condition == "large motion", rng)
    noise = rng.uniform(2.0, 10.0) if condition == "noise" else 0.0
    cur = rd.render(T, lighting=_lighting(condition, rng), noise_sigma=noise, rng=rng).image
    if condition == "occluder":
        cur = _occlude(cur, ref, T, rng)
    est = DirectEstimator(ref.image, REGION, K_HAT, options=options)
    t0 = time.perf_counter()
    r = est.initialise(cur)
    ms = 1e3 * (time.perf_counter() - t0)
    err = _error(ref, T, rd, r.warp)
    ecc_err = float("nan")
    if ecc:
        t = est.template  # ECC starts from the homography of the same SIFT matches as initialise
        m = ReferenceFeatures(t.image, t.mask).match(np.asarray(cur, np.float32))
        W0 = m.H if m is not None and m.H is not None else np.eye(3)
        W, _, _ = _ecc(ref, cur, W0, 4)
        ecc_err = _error(ref, T, rd, _homography(W)) if W is not None else float("inf")
    parallax = _parallax(ref, T, rd)
    return Outcome(
        kind, condition, texture, parallax, r.ok, r.planar, err, ms, r.failure, ecc_err,
        r.misregistration_px, r.inlier_fraction,
    )  # fmt: skip


def main(argv: list[str]) -> int:
    ap = Parser(prog="dvs bench generalisation", description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=50, help="random pairs per shape (default 50)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kind", action="append", choices=KINDS, help="shape (repeatable; default all)")
    ap.add_argument("--robust", action="store_true", help="robust (Tukey) weights in the estimator")
    ap.add_argument("--no-ecc", action="store_true", help="skip the ECC rows on planes")
    ap.add_argument("--verbose", action="store_true", help="one line per pair as it is done")
    ap.add_argument("--pair", action="append", metavar="KIND:I", help="only pair I of KIND (repeatable)")
    ap.add_argument("--out", metavar="FILE", help="also write one JSON line per pair to FILE")
    ap.add_argument("--report", nargs="+", metavar="FILE", help="only print the tables of --out files")
    args = ap.parse_args(argv)
    if args.pairs < 1:
        ap.error("--pairs must be at least 1")
    if args.report:
        report(load(args.report))
        return 0
    try:
        todo = [_parse_pair(p) for p in args.pair] if args.pair else None
    except ValueError as exc:
        ap.error(str(exc))
    if todo is None:
        todo = [(kind, i) for kind in args.kind or KINDS for i in range(args.pairs)]
    print(machine_line())
    opts = EstimatorOptions(parallax="auto", photometric="surface", robust=args.robust, robust_kernel="tukey")
    out = []
    for kind, i in todo:
        o = run_pair(kind, pair_rng(args.seed, kind, i), opts, ecc=kind == "plane" and not args.no_ecc)
        out.append(o)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps({"seed": args.seed, "index": i, **asdict(o)}) + "\n")
        if args.verbose or args.pair:
            print(
                f"{o.kind}:{i} / {o.condition} / {o.texture}: parallax {o.parallax_px:.1f} px, ok={o.ok}, "
                f"planar={o.planar}, error {o.error:.3f} px (read {o.misregistration_px:.3f}, inliers "
                f"{o.inliers:.2f}), {o.ms:.0f} ms, ECC {o.ecc_error:.3f} px; {o.failure}",
                flush=True,
            )
    report(out)
    return 0


def load(paths: list[str]) -> list[Outcome]:
    """The outcomes saved by ``--out`` (several runs, seeds or shapes may be combined)."""
    out = []
    for path in paths:
        with open(path) as f:
            for line in f:
                row = json.loads(line)
                out.append(Outcome(**{k: v for k, v in row.items() if k not in ("seed", "index")}))
    return out


def _parse_pair(text: str) -> tuple[str, int]:
    kind, _, index = text.partition(":")
    if kind not in KINDS or not index.isdigit():
        raise ValueError(f"--pair must be KIND:I with KIND one of {', '.join(KINDS)}, got {text!r}")
    return kind, int(index)


def _truth(o: Outcome) -> str:
    if o.kind == "plane":
        return "plane"
    return "parallax >= 1 px" if o.parallax_px >= 1.0 else "parallax < 1 px"


def _dist(x: F64) -> str:
    if len(x) == 0:
        return f"{'-':>8} {'-':>8} {'-':>8}"
    return f"{np.median(x):8.3f} {np.percentile(x, 90):8.3f} {np.max(x):8.3f}"


def report(out: list[Outcome]) -> None:
    """Print the confusion matrix, the error distributions, the ok-but-wrong count and ECC on planes."""
    print(f"{len(out)} pairs; template {REGION[2]}x{REGION[3]} px; errors in px over the pairs reported ok")
    print("\nmodel choice (rows: truth; columns: estimate)")
    print(f"{'truth':<18} {'planar':>7} {'parallax':>9} {'not ok':>7} {'right':>7}")
    for truth in ("plane", "parallax >= 1 px", "parallax < 1 px"):
        rows = [o for o in out if _truth(o) == truth]
        if not rows:
            continue
        pl = sum(o.ok and o.planar for o in rows)
        par = sum(o.ok and not o.planar for o in rows)
        right = pl if truth == "plane" else par
        ok = pl + par
        share = f"{100 * right / ok:.0f} %" if ok and truth != "parallax < 1 px" else "-"
        print(f"{truth:<18} {pl:>7} {par:>9} {len(rows) - ok:>7} {share:>7}")
    head = [("pairs", 5), ("ok", 5), ("ok>1px", 7), ("rej<=1px", 9), ("median", 8), ("p90", 8), ("max", 8)]
    head += [("planar", 7), ("parallax", 9), ("ms med", 7)]
    print(f"\n{'group':<14} " + " ".join(f"{c:>{n}}" for c, n in head))
    groups = [(k, [o for o in out if o.kind == k]) for k in KINDS]
    groups += [(c, [o for o in out if o.condition == c]) for c in CONDITIONS] + [("all", out)]
    for name, rows in groups:
        if not rows:
            continue
        err = np.array([o.error for o in rows if o.ok])
        wrong = int(np.sum(err > WRONG_PX))
        rejected = sum(not o.ok and o.error <= WRONG_PX for o in rows)
        planar = sum(o.ok and o.planar for o in rows)
        ms = np.median([o.ms for o in rows])
        print(
            f"{name:<14} {len(rows):>5} {len(err) / len(rows):5.0%} {wrong:>7} {rejected:>9} {_dist(err)} "
            f"{planar:>7} {len(err) - planar:>9} {ms:7.0f}"
        )
    print(
        f"(ok: share reported ok; ok>1px: ok with error > {WRONG_PX} px; rej<=1px: not ok although the "
        "error is within it; errors over the pairs reported ok; planar / parallax: the model of those)"
    )
    ok_but_wrong = [o for o in out if o.ok and o.error > WRONG_PX]
    print(f"\nok but wrong (ok=True, error > {WRONG_PX} px): {len(ok_but_wrong)} of {len(out)}")
    for o in sorted(ok_but_wrong, key=lambda o: -o.error)[:5]:
        print(f"  {o.kind} / {o.condition} / {o.texture}: {o.error:.2f} px, planar={o.planar}")
    reasons: dict[str, int] = {}
    for o in out:
        if not o.ok:
            key = (o.failure or "").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    if reasons:
        print(
            "not ok, by reason: "
            + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))
        )
    planes = [o for o in out if o.kind == "plane" and np.isfinite(o.ecc_error)]
    if planes:
        esm = np.array([o.error if o.ok else np.inf for o in planes])
        ecc = np.array([o.ecc_error for o in planes])
        print(f"\nplanes, {len(planes)} pairs: ESM vs ECC homography (4 levels, same SIFT start)")
        print(f"{'method':<10} {'< 0.5 px':>9} {'median':>8} {'p90':>8} {'max':>8}")
        for name, e in (("ESM", esm), ("ECC", ecc)):
            fin = e[np.isfinite(e)]
            print(f"{name:<10} {np.mean(e < 0.5):9.0%} {_dist(fin)}")
        print("(ESM not ok counts as a failure here; ECC reports no verdict)")
