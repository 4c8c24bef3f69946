"""``dvs bench registration --must-show``: the registration must-shows on any shipped texture.

The cases of ``tests/estimation/test_registration.py`` rendered by :mod:`dvs_core.world` with the object
textured by each named texture (the shipped photographs by default, and ``pebbles`` for comparison):
a plane after a small motion (auto mode must pick the plane), the saddle after a larger one with the
parallax model on, off and auto, the saddle under a gain, a bias and a light spot (gain surface), the
paper's Fig. 2 start pair (auto), and a 110 px occluder over ~20 % of the template (Tukey weights and
least squares).  Error = RMS over the template of |warp(p*) − true p| in pixels; "inf" when the
estimator reports a failure.  The thresholds the tests apply to the procedural textures are printed
under the table, with the number of textures that meet each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.estimation import DirectEstimator, EstimatorOptions, Registration
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.scenarios import FIG2_INITIAL
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.lighting import Lighting, Spot
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import make_scene, reference_pose

F64 = NDArray[np.float64]

SMALL = ([1.5, -1.0, -2.0], [1.0, -1.5, 2.0])
MEDIUM = ([14.0, -10.0, -4.0], [2.0, 3.0, 4.0])
NEAR = ([3.0, -2.0, -3.0], [1.0, 2.0, 3.0])
FIG2 = (FIG2_INITIAL.translation_cm, FIG2_INITIAL.rotation_deg)
PAR4 = {"parallax": "on", "parallax_degree": 4}
LIGHT = Lighting(gain=0.6, bias=25.0, spot=Spot(position=(0.05, -0.05, 0.0), radius=0.12, strength=0.4))


@dataclass(frozen=True)
class Case:
    """One must-show registration: scene, displacement T_c*c (cm, θu deg), options, image changes."""

    shape: str
    pose: tuple[Sequence[float], Sequence[float]]
    options: dict[str, Any]  # EstimatorOptions' keywords
    lighting: Lighting | None = None
    occlude: bool = False


CASES: dict[str, Case] = {
    "plane": Case("plane", SMALL, {}),
    "saddle par": Case("saddle", MEDIUM, PAR4),
    "saddle planar": Case("saddle", MEDIUM, {"parallax": "off"}),
    "saddle auto": Case("saddle", MEDIUM, {"parallax_degree": 4}),
    "lighting": Case("saddle", NEAR, {**PAR4, "photometric": "surface"}, lighting=LIGHT),
    "Fig. 2": Case("saddle", FIG2, {"parallax_degree": 4}),
    "occl. tukey": Case("saddle", NEAR, {**PAR4, "robust": True, "robust_kernel": "tukey"}, occlude=True),
    "occl. LS": Case("saddle", NEAR, PAR4, occlude=True),
}

CHECKS: dict[str, tuple[str, Callable[[dict[str, tuple[float, bool]]], bool]]] = {
    "plane": ("plane ≤ 0.02 px and planar", lambda r: r["plane"][0] <= 0.02 and r["plane"][1]),
    "saddle": (
        "saddle par ≤ 0.1 px, planar > 5× par",
        lambda r: r["saddle par"][0] <= 0.1 and r["saddle planar"][0] > 5 * r["saddle par"][0],
    ),
    "auto": (
        "saddle auto ≤ 0.1 px, not planar",
        lambda r: r["saddle auto"][0] <= 0.1 and not r["saddle auto"][1],
    ),
    "lighting": ("lighting ≤ 0.1 px", lambda r: r["lighting"][0] <= 0.1),
    "fig2": ("Fig. 2 ≤ 0.1 px, not planar", lambda r: r["Fig. 2"][0] <= 0.1 and not r["Fig. 2"][1]),
    "occlusion": (
        "occl. tukey ≤ 0.2 px and < LS",
        lambda r: r["occl. tukey"][0] <= 0.2 and r["occl. tukey"][0] < r["occl. LS"][0],
    ),
}


def _error(ref: Frame, T_wc: F64, r: Registration, region: tuple[int, int, int, int]) -> float:
    if not r.ok:
        return float("inf")
    pix, ok = true_correspondences(ref, T_wc)
    x0, y0, w, h = region
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    sel = grid.ravel() & ok
    d = r.warp(ref.camera.pixel_grid()[sel]) - pix[sel]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _occlude(image: NDArray[np.float32], ref: Frame, T_wc: F64, region: tuple[int, int, int, int]) -> None:
    """A 110 px square of grey 200 from the 55th percentile of the template's true positions on."""
    pix, ok = true_correspondences(ref, T_wc)
    x0, y0, w, h = region
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    u, v = np.percentile(pix[grid.ravel() & ok], 55, axis=0).astype(int)
    image[v : v + 110, u : u + 110] = 200.0


def run_texture(
    texture: str, camera: Camera, k_hat: Camera, region: tuple[int, int, int, int], supersample: int
) -> dict[str, tuple[float, bool]]:
    """(error px, planar chosen) of every case with the object textured by ``texture``."""
    renderers = {
        s: Renderer(make_scene(s, size=0.5, texture=texture), camera, supersample=supersample)
        for s in ("plane", "saddle")
    }
    refs = {s: rd.render(reference_pose()) for s, rd in renderers.items()}
    out: dict[str, tuple[float, bool]] = {}
    for name, case in CASES.items():
        t, w = case.pose
        T = reference_pose() @ make_pose(so3_exp(np.radians(w)), np.asarray(t) / 100.0)
        ref = refs[case.shape]
        cur = renderers[case.shape].render(T, lighting=case.lighting).image
        if case.occlude:
            _occlude(cur, ref, T, region)
        est = DirectEstimator(ref.image, region, k_hat, options=EstimatorOptions(**case.options))
        r = est.initialise(cur)
        out[name] = (_error(ref, T, r, region), r.planar)
    return out


def run(
    textures: list[str], camera: Camera, k_hat: Camera, region: tuple[int, int, int, int], supersample: int
) -> None:
    """Print the table of :data:`CASES` by texture and how many textures meet each :data:`CHECKS`."""
    print(
        f"registration must-shows by texture (object textured, granite background), {camera.width}×"
        f"{camera.height}, template {region[2]}×{region[3]} px; error px, (P) = planar model chosen"
    )
    head = f"{'texture':<10} " + " ".join(f"{c:>13}" for c in CASES)
    print(head)
    print("-" * len(head))
    results = {}
    for tex in textures:
        res = run_texture(tex, camera, k_hat, region, supersample)
        results[tex] = res
        cells = " ".join(f"{res[c][0]:9.4f} {'(P)' if res[c][1] else '   '}" for c in CASES)
        print(f"{tex:<10} {cells}", flush=True)
    for label, check in CHECKS.values():
        passed = [tex for tex, res in results.items() if check(res)]
        missed = sorted(set(results) - set(passed))
        note = f"  (not: {', '.join(missed)})" if missed else ""
        print(f"{label:<40} {len(passed)}/{len(results)}{note}")
