"""What each lesson tells the class it will see is what the runs it serves do.

The runs are the lesson's own (:meth:`Lesson.served_runs`): its scenario at the settings its file
fixes (320×240 images), the settings its 'set' steps made by then, the live run of each 'start'
step and every variant of each 'compare' step — what the view serves, whatever the session's image
size.  Every claim of a step's text is asserted here, one test per lesson; a figure the text gives
as "about N" is checked to ±10 %, an "under X" as a bound.  No run is timed: a text says nothing
about speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.lessons import list_lessons, load_lesson
from dvs_core.sim.compare import run_scenarios
from dvs_core.sim.telemetry import RunResult

pytestmark = pytest.mark.slow


# What a step's "your turn" asks the class to try and says will happen: (lesson, name, overrides).
TRIED = (("05-lighting", "photometric none", {"estimator.photometric": "none"}),)


@pytest.fixture(scope="module")
def served() -> dict[str, dict[str, RunResult]]:
    """{lesson: {run name: result}} of every shipped lesson (and of TRIED), each distinct run once."""
    runs = [
        (lesson, name, sc) for lesson in list_lessons() for _, name, sc in load_lesson(lesson).served_runs()
    ]
    runs += [(lesson, name, load_lesson(lesson).base().with_overrides(o)) for lesson, name, o in TRIED]
    results = run_scenarios([sc for *_, sc in runs], workers=2)
    out: dict[str, dict[str, RunResult]] = {}
    for (lesson, name, _), result in zip(runs, results, strict=True):
        out.setdefault(lesson, {})[name] = result
    return out


def about(value: float, quoted: float) -> bool:
    """The text's "about ``quoted``": within 10 %."""
    return abs(value - quoted) <= 0.1 * abs(quoted)


def speed(r: RunResult) -> np.ndarray:
    return np.linalg.norm(r.arrays["twist"][:, :3], axis=1)


def turn_rate(r: RunResult) -> np.ndarray:
    return np.linalg.norm(r.arrays["twist"][:, 3:], axis=1)


def top_speed_step(r: RunResult) -> int:
    """The first step at 99 % of the run's top speed (not the argmax: while the speed is saturated
    the largest sample is a matter of rounding)."""
    v = speed(r)
    return int(np.argmax(v >= 0.99 * v.max()))


def eps_norm(r: RunResult) -> np.ndarray:
    return np.linalg.norm(r.arrays["eps"], axis=1)


def camera_bend(r: RunResult) -> float:
    """The camera centre's largest distance from the straight line start → goal, over the start's
    distance (0 for a straight path)."""
    t = r.arrays["t_err"]  # the camera centre in the reference frame: the goal is 0
    d = t[0] / np.linalg.norm(t[0])
    off = t - np.outer(t @ d, d)
    return float(np.max(np.linalg.norm(off, axis=1)) / np.linalg.norm(t[0]))


def image_bend_px(r: RunResult) -> float:
    """Mean distance (px) of the control point's actual path from the straight image line start → p*."""
    cp = r.arrays["cp_actual"]
    cp = cp[np.all(np.isfinite(cp), axis=1)]
    goal = np.asarray(r.control_point)
    d = (goal - cp[0]) / np.linalg.norm(goal - cp[0])
    rel = cp - cp[0]
    return float(np.mean(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])))


def lag_px(r: RunResult) -> float:
    """Mean distance (px) of the control point's actual path from its planned one."""
    return float(np.nanmean(np.linalg.norm(r.arrays["cp_planned"] - r.arrays["cp_actual"], axis=1)))


def converged_close(r: RunResult, mm: float, deg: float = 0.1) -> bool:
    return r.status == "converged" and r.final_translation_mm < mm and r.final_rotation_deg < deg


def test_the_lessons_fix_their_image_size():
    for name in list_lessons():
        sc = load_lesson(name).base({"camera.width": 640, "camera.height": 480})  # a session's size
        assert (sc.camera.width, sc.camera.height, sc.camera.au) == (320, 240, 250.0), name


def starts_mm_deg(r: RunResult) -> tuple[float, float]:
    return 1000.0 * float(r.arrays["t_err_norm"][0]), float(r.arrays["r_err_deg"][0])


def test_01_fig2(served):
    live = served["01-fig2"]["live"]
    mm, deg = starts_mm_deg(live)
    assert about(mm, 660.0) and about(deg, 34.0)  # "starts 66 cm and 34° away"
    assert converged_close(live, 0.2)  # "under 0.2 mm and a tenth of a degree"
    assert "ε" in live.reason  # "stops when ‖ε_v‖ and ‖ε_ω‖ fall below the tolerances"
    assert lag_px(live) < 8.0  # "the actual path follows it, a few pixels behind"
    assert about(live.steps, 310)
    # "the speed starts at about 0.4 m/s and builds up to its 1 m/s limit over the first 50 steps"
    v, limit = speed(live), load_lesson("01-fig2").base().control.max_linear
    reached = int(np.argmax(v >= 0.99 * limit))
    assert limit == 1.0 and about(v[0], 0.4) and about(reached, 50) and np.all(np.diff(v[:reached]) > 0)


def test_02_calibration(served):
    runs = served["02-calibration"]
    assert runs["live"].arrays["t_err"].shape == runs["K̂ = K"].arrays["t_err"].shape
    k, off = runs["K̂ = K"], runs["K̂ +80 %"]
    assert converged_close(runs["live"], 0.2) and converged_close(k, 0.2) and converged_close(off, 0.2)
    n = min(k.steps, off.steps)
    apart_mm = 1000.0 * np.max(np.linalg.norm(k.arrays["t_err"][:n] - off.arrays["t_err"][:n], axis=1))
    assert about(apart_mm, 45.0)  # "visibly different camera trajectories: up to about 4.5 cm apart"


def test_03_control_errors(served):
    runs = served["03-control-errors"]
    nonmetric, plane, pose = runs["nonmetric (12)"], runs["plane (9)"], runs["pose oracle (4)"]
    mm, deg = starts_mm_deg(pose)
    assert about(mm, 660.0) and about(deg, 71.0)  # "rotated by 71° … and 66 cm away"
    assert all(r.status == "converged" for r in runs.values())  # "all three converge"
    # when (9) and (12) meet the tolerance depends on rounding (their error hovers near it at the end):
    # the text gives a bound, not a count
    assert min(nonmetric.steps, plane.steps) >= 300 and about(pose.steps, 225)
    assert converged_close(nonmetric, 0.2) and converged_close(plane, 0.2) and converged_close(pose, 0.01)
    assert pose.steps < min(nonmetric.steps, plane.steps)  # "(4) is the fastest"
    assert pose.final_translation_mm < min(nonmetric.final_translation_mm, plane.final_translation_mm)
    # "with (4) the camera centre goes in a straight line; with (9) and (12) it curves"
    assert camera_bend(pose) < 0.05 and min(camera_bend(nonmetric), camera_bend(plane)) > 2 * camera_bend(
        pose
    )


def test_04_path_planning(served):
    runs = served["04-path-planning"]
    planned, proportional = runs["planned (24)/(26)"], runs["proportional (20)"]
    assert load_lesson("04-path-planning").base().control.waypoints == 100  # "in T = 100 steps"
    assert converged_close(planned, 0.2) and converged_close(proportional, 0.2)
    assert about(planned.steps, 300) and about(proportional.steps, 300)  # "both in about 300 steps"
    bends = image_bend_px(planned), image_bend_px(proportional)
    assert bends[0] < 0.75 * bends[1]  # "the planned control point stays nearer the straight line"
    assert about(bends[0], 3.0) and about(bends[1], 5.0)  # "on average about 3 px from it … 5 px"
    # "the proportional run starts at its largest velocities (v at its 1 m/s limit, ω at its peak),
    # the planned one at about 0.4 m/s, building up to the limit over about 50 steps"
    limit = load_lesson("04-path-planning").base().control.max_linear
    assert limit == 1.0 and speed(proportional)[0] >= 0.99 * limit
    w = turn_rate(proportional)
    assert w[0] >= 0.99 * w.max()
    assert about(speed(planned)[0], 0.4) and about(top_speed_step(planned), 50)


def test_05_lighting(served):
    runs = served["05-lighting"]
    live, surface, global_ = runs["live"], runs["gain surface S (30)"], runs["global gain + bias"]
    assert live.arrays["t_err"].shape == surface.arrays["t_err"].shape
    change = load_lesson("05-lighting").base().world.lighting_changes[0]
    to = change.to  # "from step 20 the light … dims (×0.8, +20 grey levels) … over 80 steps"
    assert (change.at_step, change.ramp_steps, to.gain, to.bias, to.spot is not None) == (
        20,
        80,
        0.8,
        20,
        True,
    )
    for r in (live, surface):
        assert r.status == "converged"  # "converges about 1.7 mm and 0.1° from the goal"
        assert about(r.final_translation_mm, 1.7) and about(r.final_rotation_deg, 0.1)
        rms = r.arrays["rms"]  # "falls from about 3.3 to about 1.8 … never climbs back to its start"
        assert about(rms[0], 3.3) and about(rms[-1], 1.8) and np.max(rms[change.at_step :]) < rms[0]
    assert global_.status == "failed" and global_.reason.startswith("the registration is diverging")
    # "at about step 75, several centimetres from the goal" (moving: a step more is a few mm more)
    assert about(global_.steps, 75) and 30.0 < global_.final_translation_mm < 150.0
    none = runs["photometric none"]  # "set Photometric (30) to none and watch the registration fail"
    assert none.status == "failed" and "registration" in none.reason


def test_06_parallax(served):
    runs = served["06-parallax"]
    parallax, planar = runs["parallax ρ* (29)"], runs["planar (ρ* = 0)"]
    assert converged_close(parallax, 0.2)
    assert planar.status == "failed" and planar.steps == 1  # "refused at its first step"
    assert "misregistration" in planar.reason
    assert planar.final_translation_mm > 600.0  # the robot has not moved: the start's 66 cm


def test_07_direct_vs_features(served):
    runs = served["07-direct-vs-features"]
    direct, features = runs["direct (29)-(30)"], runs["feature-based (ML association)"]
    assert converged_close(direct, 0.2) and about(direct.steps, 310)
    assert features.status in ("failed", "budget")  # "does not converge"
    assert features.final_translation_mm > 1.0  # "more than a millimetre away"
    near = [eps_norm(r)[-50:] for r in (direct, features)]  # the last 50 steps: near the goal
    assert np.median(near[1]) > 3.0 * np.median(near[0])  # "its ε stays several times larger"
    assert np.std(near[1]) > 3.0 * np.std(near[0])  # "and noisier"


def test_08_dvs_vs_photometric(served):
    runs = served["08-dvs-vs-photometric"]
    far_dvs, far_photo = runs["DVS (12), far"], runs["photometric, far"]
    near_dvs, near_photo = runs["DVS (12), near"], runs["photometric, near"]
    for run, cm, deg in ((far_dvs, 22.0, 16.0), (near_dvs, 5.6, 4.4)):  # "22 cm and 16°", "5.6 cm and 4.4°"
        start = run.scenario["initial"]
        assert round(float(np.linalg.norm(start["translation_cm"])), 1) == pytest.approx(cm, abs=0.5)
        assert round(float(np.linalg.norm(start["rotation_deg"])), 1) == pytest.approx(deg, abs=0.5)
    assert converged_close(far_dvs, 0.5) and about(far_dvs.steps, 260)
    assert far_photo.status == "budget" and far_photo.steps == 600  # "spends its budget of 600 steps"
    assert far_photo.final_translation_mm > 10.0  # "more than 1 cm away"
    rms = far_photo.arrays["rms"]
    assert rms[-1] > rms[0] / 4.0  # "more than a quarter of its start value"
    assert rms[-1] < rms[0]  # the "your turn": "shrinks but does not clear"
    assert converged_close(near_dvs, 0.5) and converged_close(near_photo, 0.5)  # "both converge"
    assert about(near_photo.steps, 85) and about(near_dvs.steps, 225)
    assert far_photo.meta["method"] == near_photo.meta["method"] == "photometric"
