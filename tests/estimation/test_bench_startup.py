"""``dvs bench registration --startup``: its worker times and scores a tree, and older trees export."""

from __future__ import annotations

import json

import cv2
import numpy as np

from dvs_core.bench import startup, startup_worker


def test_worker_times_every_phase_and_returns_the_warped_pixels(tmp_path):
    rng = np.random.default_rng(0)
    ref = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 2.0) * 3 - 250
    shift = np.float32([[1, 0, 1.5], [0, 1, -1.0]])  # the current image is the reference moved by (1.5, −1)
    cur = cv2.warpAffine(ref, shift, (320, 240), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    pixels = np.array([[120.0, 90.0], [200.0, 150.0], [160.0, 120.0]])
    np.savez(
        tmp_path / "data.npz",
        reference=ref,
        current=cur,
        frames=np.stack([cur, cur]),
        region=np.array([100, 70, 120, 100]),
        k_hat=np.array([320, 240, 450.0, 400.0, 159.5, 119.5]),
        options=np.array(json.dumps({})),
        pixels=pixels,
        repeats=np.array(2),
    )
    startup_worker.run(str(tmp_path / "data.npz"), str(tmp_path / "out.json"))
    out = json.loads((tmp_path / "out.json").read_text())
    for phase in ("constructor", "initialise", "track"):
        t = np.array(out["times"][phase])
        assert t.shape == (3, 2) and np.all(t > 0)  # first call + 2 repeats, (wall, CPU) seconds
    err = np.abs(np.array(out["warped"]) - pixels - np.array([1.5, -1.0])).max()
    print(f"initialise on a (1.5, -1) px shift: max error {err:.4f} px")
    assert err < 0.05


def test_an_older_revision_exports_its_package(tmp_path):
    commit = startup._export("HEAD", tmp_path)
    assert len(commit) >= 7
    assert (tmp_path / "dvs_core" / "estimation" / "estimator.py").is_file()
