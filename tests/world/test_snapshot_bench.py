import cv2
import numpy as np
import pytest

from dvs_core.bench import render as render_bench
from dvs_core.cli import snapshot
from dvs_core.geometry import relative_rt, so3_log
from dvs_core.scenarios import FIG2_INITIAL


def test_fig2_displaced_pose_is_the_papers_initial_pose():
    T = snapshot.displaced_pose()
    T_rel = np.linalg.inv(snapshot.reference_pose(1.0)) @ T  # T_c*c
    assert np.allclose(T_rel[:3, 3] * 100, FIG2_INITIAL.translation_cm)
    assert np.allclose(np.degrees(so3_log(T_rel[:3, :3])), FIG2_INITIAL.rotation_deg)
    assert np.isclose(np.linalg.norm(T_rel[:3, 3]) * 100, 66.2, atol=0.05)
    R, t = relative_rt(T, snapshot.reference_pose(1.0))  # the paper's (R, t) is the inverse of T_c*c
    assert np.allclose(R, T_rel[:3, :3].T) and np.allclose(t, -T_rel[:3, :3].T @ T_rel[:3, 3])


def test_snapshot_writes_both_views_with_the_saddle_fully_in_view(tmp_path, capsys):
    assert snapshot.main(["--out", str(tmp_path), "--supersample", "1"]) == 0
    printed = capsys.readouterr().out
    for name in ("reference", "displaced"):
        path = tmp_path / f"{name}.png"
        assert str(path) in printed
        img = cv2.imread(str(path))
        assert img.shape == (480, 640, 3) and img.std() > 20
    # the saddle stays inside the image in both views (its bounding box is printed)
    for line in printed.splitlines():
        box = line.split("bounding box ")[1]
        u, v = box.split(", ")
        u0, u1 = (int(x) for x in u[2:].split("–"))
        v0, v1 = (int(x) for x in v[2:].split("–"))
        assert 0 < u0 < u1 < 639 and 0 < v0 < v1 < 479


def test_render_bench_prints_previous_and_new_side_by_side_with_the_same_images(capsys):
    assert render_bench.main(["--runs", "10", "--peer-runs", "1", "--size", "320x240"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("machine:")
    split = next(i for i, line in enumerate(out) if "per-kernel budget" in line)
    rows = [line.strip("|").split("|") for line in out[:split] if line.startswith("| 320x240")]
    assert [r[0].strip() for r in rows] == ["320x240 grey", "320x240 RGB"]
    for row in rows:
        previous, ours, speed_up = float(row[1]), float(row[2]), float(row[3].strip(" x"))
        assert previous > 0 and ours > 0 and np.isclose(speed_up, previous / ours, rtol=0.01)
        largest, rms = (float(v) for v in row[7].split("/"))
        assert largest <= 1 and rms <= 0.01  # the same image to the tolerance
        assert float(row[8]) > 0  # the ray-casting peer ran
    split2 = next(i for i, line in enumerate(out) if "on one thread" in line)
    columns = {
        split: ["frame", "other", "faces", "frame", "total"],  # two passes on both cores
        split2: ["frame", "other", "faces", "scan", "texture", "finish", "total"],  # one thread, by stage
    }
    for start, names in columns.items():
        budget = [line.strip("|").split("|") for line in out[start:] if line.startswith("| ")][:5]
        assert [c.strip() for c in budget[0]] == names
        labels = [r[0].strip() for r in budget[1:]]
        assert labels == ["320x240 grey", "320x240 grey noisy", "320x240 RGB", "320x240 RGB noisy"]
        for row in budget[1:]:
            cells = [float(c) for c in row[1:]]
            assert min(cells) > 0 and np.isclose(sum(cells[:-1]), cells[-1], atol=0.02)


def test_render_bench_rejects_a_bad_size():
    with pytest.raises(SystemExit):
        render_bench.main(["--size", "640by480"])
