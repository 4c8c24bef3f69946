"""``dvs bench registration``: ESM photogeometric registration vs OpenCV's ECC (MOTION_HOMOGRAPHY).

Pairs are rendered by :mod:`dvs_core.world` (true α = 500 px, 640×480; the estimator gets K̂ = 900/800)
and scored with the true correspondences: error = RMS over the template of |warp(p*) − true p|.
Reported per pair family and method, over ``--trials`` random poses around the nominal one: the success
rate (error < 0.5 px) and, as medians over the successful trials (over all of them when none succeeds),
ms per iteration, iterations and total ms to converge (wall and CPU time) and the final error.
"ECC homography" is one call on the full-resolution images (OpenCV's API has no pyramid); "ECC
homography, 4 levels" runs it coarse to fine on cv2.pyrDown levels, as many as the ESM rows that start
from the same homography (:data:`LEVELS`).
Both ECC rows and the rows "ESM 10 par (30k px)" (8 SL(3) + gain + bias on 30 000 selected pixels)
and "ESM full (parallax+surface)" (ρ* of degree 5 + e, cubic gain surface, all 46 656 pixels) start
from the SAME homography: the identity for the small-motion pairs, the features' RANSAC homography
(:mod:`dvs_core.estimation.features`: ORB, SIFT as fallback) for the Fig. 2 family (its time is added
to every row).  ECC's iteration count is total time / time per iteration (measured with a fixed
count); ESM's ms/iter is the median time of one iteration on the finest level.  "ESM full, own
initialise" is the estimator's ``initialise`` (features, H and F seeds, model selection).

``--startup`` times the estimator's constructor, ``initialise`` and ``track`` instead, for this tree and
with ``--before REV`` an older revision (:mod:`dvs_core.bench.startup`); ``--must-show`` runs the
registration must-shows with the object textured by each ``--texture`` (:mod:`dvs_core.bench.mustshow`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.bench import machine_line, mustshow, startup
from dvs_core.camera import Camera
from dvs_core.cli import Parser
from dvs_core.estimation import DirectEstimator, EstimatorOptions, Registration
from dvs_core.estimation.features import ReferenceFeatures
from dvs_core.estimation.solver import solve_level
from dvs_core.estimation.warp import GeoState
from dvs_core.geometry import make_pose, sl3_exp, so3_exp
from dvs_core.scenarios import FIG2_INITIAL
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import make_scene, reference_pose
from dvs_core.world.textures import PHOTOS, TEXTURES

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Row = tuple[float, float, float, float, float, float]
"""(wall ms/iter, CPU ms/iter, iterations, wall ms, CPU ms, error px)."""


def _clock() -> F64:
    """(wall, CPU) seconds: CPU time (all threads of the process) is the figure robust to other jobs on
    the shared 2-core machine; wall time is what a caller waits (and shows the second ESM thread)."""
    return np.array([time.perf_counter(), time.process_time()])


def _settle() -> None:
    """Let OpenCV's worker threads go idle before a timed section: they spin for a while after a parallel
    call (ECC, rendering), and on the 2-core machine that spinning steals the next method's cores (it
    doubled the ESM time measured right after ECC)."""
    time.sleep(0.05)


CAMERA = Camera.centred(640, 480, 500.0)
K_HAT = CAMERA.with_intrinsics(au=900.0, av=800.0)
REGION = (212, 132, 216, 216)
FAMILIES: dict[str, tuple[str, list[float], list[float], float]] = {
    # name: (shape, t cm, θu deg, random spread)
    "plane-small": ("plane", [1.5, -1.0, -2.0], [1.0, -1.5, 2.0], 0.5),
    "saddle-small": ("saddle", [14.0, -10.0, -4.0], [2.0, 3.0, 4.0], 0.3),
    "saddle-fig2": ("saddle", list(FIG2_INITIAL.translation_cm), list(FIG2_INITIAL.rotation_deg), 0.1),
}


def _pose(t_cm: list[float], rot_deg: list[float], spread: float, rng: np.random.Generator) -> F64:
    t = np.asarray(t_cm) * (1 + spread * rng.uniform(-1, 1, 3))
    w = np.asarray(rot_deg) * (1 + spread * rng.uniform(-1, 1, 3))
    return reference_pose() @ make_pose(so3_exp(np.radians(w)), t / 100.0)


def _error(ref: Frame, T_wc: F64, warp: Callable[[F64], F64]) -> float:
    pix, ok = true_correspondences(ref, T_wc)
    x0, y0, w, h = REGION
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    sel = grid.ravel() & ok
    d = warp(CAMERA.pixel_grid()[sel]) - pix[sel]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _homography_warp(W: F64) -> Callable[[F64], F64]:
    def f(p: F64) -> F64:
        q = np.c_[p, np.ones(len(p))] @ W.T
        return q[:, :2] / q[:, 2:]

    return f


def _ecc(ref: Frame, cur: F32, W0: F64, levels: int = 1) -> tuple[F64 | None, F64, F64]:
    """(W, total (wall, CPU) ms, (wall, CPU) ms per iteration) of cv2.findTransformECC on the template;
    with ``levels`` > 1 coarse to fine on cv2.pyrDown pyramids of the template and the image (level l
    pixel = 2^l pixels, so W_l = S W S⁻¹ with S = diag(2^-l, 2^-l, 1)).  Per iteration: 10 iterations
    on the finest level from the result (from W0 when ECC failed; NaN when those raise too)."""
    x0, y0, w, h = REGION
    tmpl = [ref.image[y0 : y0 + h, x0 : x0 + w].astype(np.float32)]
    shift = np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-6)
    _settle()
    t0 = _clock()
    imgs = [np.asarray(cur, dtype=np.float32)]
    for _ in range(1, levels):
        tmpl.append(np.asarray(cv2.pyrDown(tmpl[-1]), dtype=np.float32))
        imgs.append(np.asarray(cv2.pyrDown(imgs[-1]), dtype=np.float32))
    W: F64 | None = W0 @ shift
    for lv in range(levels - 1, -1, -1):
        S = np.diag([0.5**lv, 0.5**lv, 1.0])
        Wl = (S @ W @ np.linalg.inv(S)).astype(np.float32)
        try:
            _, Wl = cv2.findTransformECC(  # type: ignore[call-overload]  # OpenCV's stub: the mask may be None
                tmpl[lv], imgs[lv], Wl, cv2.MOTION_HOMOGRAPHY, crit, None, 1
            )
        except cv2.error:
            W = None
            break
        W = np.linalg.inv(S) @ Wl.astype(float) @ S
    total = 1e3 * (_clock() - t0)
    start = (W0 @ shift if W is None else W).astype(np.float32)
    _settle()
    t0 = _clock()
    try:
        fixed = (cv2.TERM_CRITERIA_COUNT, 10, 0.0)
        cv2.findTransformECC(  # type: ignore[call-overload]  # OpenCV's stub: the mask may be None
            tmpl[0], imgs[0], start, cv2.MOTION_HOMOGRAPHY, fixed, None, 1
        )
        per_it = 1e3 * (_clock() - t0) / 10
    except cv2.error:
        per_it = np.full(2, np.nan)
    return (None if W is None else W @ np.linalg.inv(shift)), total, per_it


def _ecc_row(ref: Frame, cur: F32, T: F64, W0: F64, levels: int, extra_ms: F64) -> Row:
    """ECC's row; its iterations are total CPU time / CPU time per iteration (one level only)."""
    W, total, per = _ecc(ref, cur, W0, levels)
    err = _error(ref, T, _homography_warp(W)) if W is not None else float("inf")
    iters = total[1] / per[1] if levels == 1 else float("nan")
    return per[0], per[1], iters, total[0] + extra_ms[0], total[1] + extra_ms[1], err


def _ms_per_iteration(est: DirectEstimator, cur: F32, r: Registration, n: int = 7) -> F64:
    """Median (wall, CPU) ms of one ESM iteration on the finest level: 10 iterations from the warp of
    ``r`` offset by 1 px."""
    t = est.template
    pb = replace(est.level_problem(cur, 0), max_iterations=10, tol_px=0.0)
    G = t.N @ r.G @ t.N_inv @ sl3_exp(np.r_[1.0, -1.0, 0, 0, 0, 0, 0, 0] / t.scale)
    start = GeoState(G, t.N @ r.e, r.coefficients, e_free=not r.planar, c_free=False)
    theta = np.asarray(r.photometric["theta"])
    times = []
    for _ in range(n):
        t0 = _clock()
        res = solve_level(pb, start, theta)
        times.append(1e3 * (_clock() - t0) / max(res.iterations, 1))
    return np.median(np.array(times), axis=0)


def _refine(ref: Frame, cur: F32, T: F64, W0: F64, opts: EstimatorOptions, extra_ms: F64) -> Row:
    """Coarse-to-fine ESM from ECC's starting homography W0 (:meth:`DirectEstimator.refine`: ρ* free
    from the first basis function and e = 0 when the options estimate parallax)."""
    est = DirectEstimator(ref.image, REGION, K_HAT, options=opts)
    _settle()
    t0 = _clock()
    r = est.refine(cur, W0)
    ms = 1e3 * (_clock() - t0)
    per = _ms_per_iteration(est, cur, r)
    err = _error(ref, T, r.warp) if r.ok else float("inf")
    return per[0], per[1], r.iterations, ms[0] + extra_ms[0], ms[1] + extra_ms[1], err


def _initialise(ref: Frame, cur: F32, T: F64, opts: EstimatorOptions) -> Row:
    """The estimator's own global initialisation (features + RANSAC H/F seeds, model selection, ESM)."""
    est = DirectEstimator(ref.image, REGION, K_HAT, options=opts)
    _settle()
    t0 = _clock()
    r = est.initialise(cur)
    ms = 1e3 * (_clock() - t0)
    per = _ms_per_iteration(est, cur, r)
    err = _error(ref, T, r.warp) if r.ok else float("inf")
    return per[0], per[1], r.iterations, ms[0], ms[1], err


LEVELS = 4
"""Pyramid levels of the rows that start from the identity, ESM and ECC alike: with 3, the plane pairs
that move the template by ~20 px (2 of 12 seeds) leave the basin of both methods.  The estimator's
``initialise`` starts from features and keeps its default of 3."""
TEN = EstimatorOptions(parallax="off", photometric="gain_bias", max_pixels=30000, pyramid_levels=LEVELS)
FULL = EstimatorOptions(parallax="on", photometric="surface", parallax_degree=5, pyramid_levels=LEVELS)
FULL_AUTO = EstimatorOptions(parallax="auto", photometric="surface", parallax_degree=5)
ESM_TEN = "ESM 10 par (30k px)"


def main(argv: list[str]) -> int:
    ap = Parser(prog="dvs bench registration", description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4, help="random poses per family (default 4)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--supersample", type=int, default=2, help="renderer supersampling (default 2)")
    ap.add_argument(
        "--family", action="append", choices=list(FAMILIES), help="pair family (repeatable; default all)"
    )
    ap.add_argument(
        "--startup", action="store_true",
        help="time the estimator's constructor, initialise and track instead (dvs_core.bench.startup)",
    )
    ap.add_argument("--repeats", type=int, default=5, help="--startup: warm repeats (default 5)")
    ap.add_argument(
        "--must-show", action="store_true",
        help="run the registration must-shows by texture instead (dvs_core.bench.mustshow)",
    )
    ap.add_argument(
        "--texture", action="append", choices=sorted(TEXTURES),
        help="--must-show: object texture (repeatable; default the shipped photographs and pebbles)",
    )
    ap.add_argument("--before", metavar="REV", help="--startup: also time this git revision's dvs_core")
    args = ap.parse_args(argv)
    if args.trials < 1 or args.repeats < 1:
        ap.error("--trials and --repeats must be at least 1")
    print(machine_line())
    if args.startup:
        _, t, w, _ = FAMILIES["saddle-fig2"]
        T = _pose(t, w, 0.0, rng=np.random.default_rng(0))
        startup.run(CAMERA, K_HAT, REGION, T, args.repeats, args.before, args.supersample)
        return 0
    if args.must_show:
        textures = args.texture or [*PHOTOS, "pebbles"]
        mustshow.run(textures, CAMERA, K_HAT, REGION, args.supersample)
        return 0
    rng = np.random.default_rng(args.seed)
    renderers = {
        s: Renderer(make_scene(s, size=0.5), CAMERA, supersample=args.supersample)
        for s in ("plane", "saddle")
    }
    refs = {s: r.render(reference_pose()) for s, r in renderers.items()}
    feats = {s: ReferenceFeatures(f.image, _mask()) for s, f in refs.items()}
    _warm_up(refs["plane"], renderers["plane"])
    rows: dict[tuple[str, str], list[Row]] = {}
    for fam in args.family or FAMILIES:
        shape, t, w, spread = FAMILIES[fam]
        ref = refs[shape]
        for _ in range(args.trials):
            T = _pose(t, w, spread, rng)
            cur = renderers[shape].render(T).image
            _settle()
            t0 = _clock()
            W0 = np.eye(3)
            sift_ms = np.zeros(2)
            if fam == "saddle-fig2":
                m = feats[shape].match(cur)
                W0 = m.H if m is not None and m.H is not None else np.eye(3)
                sift_ms = 1e3 * (_clock() - t0)
            out = {
                "ECC homography": _ecc_row(ref, cur, T, W0, 1, sift_ms),
                f"ECC homography, {LEVELS} levels": _ecc_row(ref, cur, T, W0, LEVELS, sift_ms),
                ESM_TEN: _refine(ref, cur, T, W0, TEN, sift_ms),
                "ESM full (parallax+surface)": _refine(ref, cur, T, W0, FULL, sift_ms),
                "ESM full, own initialise": _initialise(ref, cur, T, FULL_AUTO),
            }
            for name, row in out.items():
                rows.setdefault((fam, name), []).append(row)
    _print(rows)
    return 0


def _warm_up(ref: Frame, renderer: Renderer) -> None:
    """One untimed run of ECC and of each ESM row: the first call of a process loads the compiled numba
    kernels and OpenCV's thread pool, which no trial should be charged for."""
    T = reference_pose() @ make_pose(np.eye(3), np.array([0.01, 0.0, 0.0]))
    cur = renderer.render(T).image
    _ecc(ref, cur, np.eye(3))
    for opts in (TEN, FULL):
        _refine(ref, cur, T, np.eye(3), opts, np.zeros(2))


def _mask() -> NDArray[np.bool_]:
    x0, y0, w, h = REGION
    m = np.zeros((CAMERA.height, CAMERA.width), dtype=bool)
    m[y0 : y0 + h, x0 : x0 + w] = True
    return m


def _print(rows: dict[tuple[str, str], list[Row]]) -> None:
    print(
        f"template {REGION[2]}x{REGION[3]} = {REGION[2] * REGION[3]} px "
        "(30k selected for the 10-parameter row)"
    )
    cols = (
        ("ms/it", 6), ("cpu ms/it", 9), ("iters", 6), ("ms", 7), ("cpu ms", 7), ("err px", 8), ("success", 8)
    )
    head = f"{'family':<13} {'method':<28} " + " ".join(f"{c:>{n}}" for c, n in cols)
    print(head)
    print("-" * len(head))
    for (fam, name), vals in rows.items():
        a = np.array(vals)
        ok = np.isfinite(a[:, 5]) & (a[:, 5] < 0.5)
        m = np.median(a[ok] if ok.any() else a, axis=0)
        print(
            f"{fam:<13} {name:<28} {m[0]:6.2f} {m[1]:9.2f} {_count(m[2]):>6} {m[3]:7.1f} {m[4]:7.1f} "
            f"{m[5]:8.4f} {ok.mean():8.0%}"
        )
    print("medians over the successful trials (error < 0.5 px); over all trials in a row at 0 %")
    for fam in dict.fromkeys(f for f, _ in rows):
        esm = np.array(rows[(fam, ESM_TEN)])[:, 5]
        for name in (n for f, n in rows if f == fam and n.startswith("ECC")):
            ecc = np.array(rows[(fam, name)])[:, 5]
            both = (esm < 0.5) & (ecc < 0.5)
            if both.any():
                print(
                    f"{fam}: on the {both.sum()} trial(s) both succeed, median error {ESM_TEN} "
                    f"{np.median(esm[both]):.4f} px, {name} {np.median(ecc[both]):.4f} px"
                )


def _count(x: float) -> str:
    return "-" if np.isnan(x) else f"{x:.0f}"
