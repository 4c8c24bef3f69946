"""``dvs bench registration --startup``: the estimator's start-up, this tree against an older revision.

One Fig. 2 start pair (saddle, 640×480, template 216×216 = 46 656 px, K̂ = 900/800) and a few tracking
frames after it.  Each source tree is timed in fresh processes by :mod:`dvs_core.bench.startup_worker`
with an empty numba cache directory: the first process's first ``initialise`` compiles the kernels
("first call, compiling"), the second process loads them from that cache ("first call, cached") and
then repeats constructor → ``initialise`` → ``track`` × frames; the table gives the medians of those warm
repeats as wall / CPU ms (CPU of all threads: the figure robust to other jobs on a shared machine) and
the error of ``initialise`` against the true correspondences.  ``--before REV`` exports the older
revision's ``dvs_core`` with ``git archive`` into a temporary directory.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dvs_core.bench import startup_worker
from dvs_core.camera import Camera
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import make_scene, reference_pose

F64 = NDArray[np.float64]

OPTIONS: dict[str, dict[str, object]] = {
    "defaults": {},
    "auto, surface, ρ* deg 5": {"parallax": "auto", "photometric": "surface", "parallax_degree": 5},
    "robust (Tukey)": {"robust": True, "robust_kernel": "tukey"},
}
"""Option sets timed: the library's defaults, the registration bench's "own initialise" row, and robust
weights (what they cost, against the defaults)."""
FRAMES = 8
"""Tracking frames after the start pair, each 3 mm and 0.3° further along the way back to the reference."""
_ROOT = Path(__file__).resolve().parent.parent.parent


def _export(rev: str, into: Path) -> str:
    """``dvs_core`` of revision ``rev`` extracted under ``into``; returns the abbreviated commit."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(_ROOT), "rev-parse", "--short", f"{rev}^{{commit}}"],
            check=True, capture_output=True, text=True,
        ).stdout.strip()
        tar = subprocess.run(
            ["git", "-C", str(_ROOT), "archive", "--format=tar", commit, "dvs_core"],
            check=True, capture_output=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        msg = f"dvs bench registration: --before needs a git checkout and a known revision ({exc})"
        raise SystemExit(msg) from None
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(into, filter="data")
    return commit


def _worker(tree: Path, data: Path, cache: Path, out: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache)}
    source = Path(startup_worker.__file__).read_text()
    subprocess.run([sys.executable, "-c", source, str(data), str(out)], cwd=tree, env=env, check=True)
    return json.loads(out.read_text())


def _frames(renderer: Renderer, T_start: F64) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The current image at ``T_start`` and :data:`FRAMES` frames moving back towards the reference."""
    t, w = T_start[:3, 3] - reference_pose()[:3, 3], np.ones(3)
    step = make_pose(so3_exp(np.radians(-0.3 * w / np.sqrt(3))), -0.003 * t / np.linalg.norm(t))
    poses = [T_start]
    for _ in range(FRAMES):
        poses.append(poses[-1] @ step)
    images = [renderer.render(T).image for T in poses]
    return images[0], np.stack(images[1:])


def _row(tree: Path, tmp: Path, inputs: dict[str, NDArray], repeats: int) -> dict[str, F64]:
    """(wall, CPU) ms: the warm medians per phase and the first ``initialise`` (compiling, cached);
    and the pixels warped by the first ``initialise``."""
    cache = Path(tempfile.mkdtemp(dir=tmp, prefix="numba-"))
    data = tmp / "data.npz"
    np.savez(data, repeats=np.array(0), allow_pickle=True, **inputs)  # numpy's default
    compiling = _worker(tree, data, cache, tmp / "out.json")
    np.savez(data, repeats=np.array(repeats), allow_pickle=True, **inputs)
    cached = _worker(tree, data, cache, tmp / "out.json")
    times = {phase: 1e3 * np.array(v) for phase, v in cached["times"].items()}
    out = {phase: np.median(v[1:], axis=0) for phase, v in times.items()}
    out["first compiling"] = 1e3 * np.array(compiling["times"]["initialise"][0])
    out["first cached"] = times["initialise"][0]
    out["warped"] = np.array(cached["warped"])
    return out


def run(
    camera: Camera, k_hat: Camera, region: tuple[int, int, int, int], T_start: F64, repeats: int,
    before: str | None, supersample: int,
) -> None:
    """Print the start-up table (see the module docstring)."""
    renderer = Renderer(make_scene("saddle", size=0.5), camera, supersample=supersample)
    ref: Frame = renderer.render(reference_pose())
    cur, frames = _frames(renderer, T_start)
    x0, y0, w, h = region
    gu, gv = np.meshgrid(np.arange(x0, x0 + w, 2), np.arange(y0, y0 + h, 2))
    flat = (gv * camera.width + gu).ravel()
    truth, ok = true_correspondences(ref, T_start)
    truth, ok = truth[flat], ok[flat]
    inputs = {
        "reference": ref.image, "current": cur, "frames": frames, "region": np.array(region),
        "k_hat": np.array([k_hat.width, k_hat.height, k_hat.au, k_hat.av, k_hat.u0, k_hat.v0]),
        "pixels": camera.pixel_grid()[flat],
    }
    print(
        f"start-up at {camera.width}×{camera.height}, template {w}×{h} = {w * h} px, Fig. 2 start pair "
        f"(saddle), {FRAMES} tracking frames; medians of {repeats} warm repeats in a fresh process, "
        "wall/CPU ms"
    )
    head = (
        f"{'options':<24} {'tree':<9} {'constructor':>13} {'initialise':>13} {'track/frame':>13} "
        f"{'init err px':>11} {'1st init, compiling':>20} {'cached':>13}"
    )
    print(head)
    print("-" * len(head))
    with tempfile.TemporaryDirectory(prefix="dvs-startup-") as name:
        tmp = Path(name)
        trees = [("this tree", _ROOT)]
        if before is not None:
            (tmp / "before").mkdir()
            trees.insert(0, (_export(before, tmp / "before"), tmp / "before"))
        for oname, opts in OPTIONS.items():
            for tname, tree in trees:
                r = _row(tree, tmp, {**inputs, "options": np.array(json.dumps(opts))}, repeats)
                d = r["warped"][ok] - truth[ok]
                err = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
                cells = " ".join(_cell(r[p]) for p in ("constructor", "initialise", "track"))
                print(
                    f"{oname:<24} {tname:<9} {cells} {err:11.4f} {_cell(r['first compiling']):>20} "
                    f"{_cell(r['first cached'])}"
                )
    print("1st init: the first initialise of a fresh process, numba compiling its kernels / loading them")


def _cell(ms: F64) -> str:
    return f"{ms[0]:6.0f}/{ms[1]:<6.0f}"
