"""The view explains itself (server side, the real demonstrator): a hint naming an equation on every
control, the error names with their equations, the legend, the scenario's description, the true K
beside K̂, p* placed on the object, log-scale charts in the figures' units, and the whole planned
path drawn from step 0."""

from __future__ import annotations

import re
import time

import cv2
import numpy as np

from app.controls import HOLD_S
from app.settings import DOCS, ERROR_LABELS
from app.viewer import LEGEND, LOG_FLOOR, log_values
from dvs_core.sim.overlay import whole_planned_path

EQUATION = re.compile(r"\(\d{1,2}\)|Collewet & Marchand 2011")
"""A hint names its equation of the paper, or, for photometric visual servoing, its paper."""


def _hinted(viewer) -> dict[str, str | None]:
    c, tab = viewer.controls, viewer.lessons
    handles = [c.scenario, c.run, *(b.handle for b in c.bindings)]
    handles += [tab.choice, tab.nav, tab.against, tab.compare_button]
    return {h.label: h.hint for h in handles}


def test_every_control_has_a_hint_naming_its_equation(demo):
    hints = _hinted(demo.viewer)
    assert len(hints) >= 25
    missing = sorted(label for label, hint in hints.items() if not (hint and EQUATION.search(hint)))
    assert missing == []
    assert "(28)" in hints["γ"] and "(20)-(21)" in hints["λv"] and "(30)" in hints["Photometric (30)"]
    assert all(EQUATION.search(text) for text in DOCS.values())  # the REST descriptions, the same texts


def test_the_error_dropdown_names_the_equations_and_sets_the_error(api, demo):
    controls = demo.viewer.controls
    handle = next(b.handle for b in controls.bindings if b.field == "error")
    assert set(handle.options) == {
        "nonmetric (12)-(15)",
        "modified (16)-(17)",
        "plane (9)-(10)",
        "pose (4)-(7), oracle",
    }
    try:
        controls.set_value("method", "error", "plane")
        demo.engine.wait(lambda s: s.scenario.control.error == "plane", timeout=30)
        demo.viewer.refresh()
        assert handle.value == ERROR_LABELS["plane"] == "plane (9)-(10)"
        assert demo.viewer.plot_eps.title == "control error ε: plane (9)-(10)"
    finally:
        demo.engine.call("update", {"control.error": "nonmetric"})
    time.sleep(HOLD_S + 0.1)  # the GUI leaves a handle the user just touched alone for HOLD_S
    demo.viewer.refresh()
    assert handle.value == "nonmetric (12)-(15)"  # a change from elsewhere shows under its label


def test_legend_description_and_true_k(api, demo):
    viewer = demo.viewer
    viewer.refresh()
    for _, _, text in LEGEND:
        assert text in viewer.legend.content
    for item in ("reference camera c*", "current camera c", "camera trajectory", "p*"):
        assert item in viewer.legend.content
    sc = demo.engine.snapshot.scenario
    about = viewer.controls.about.content
    assert sc.description and sc.description.strip() in about
    # the description is the file's: what this session changed from it is said beside it
    assert "Changed from the scenario file:" in about and "camera.width = 320" in about
    true_k = viewer.controls.true_k.content
    K = sc.camera.camera()  # the test camera: true 250 px, assumed 275 / 260 px (conftest.SMALL)
    assert "ground truth" in true_k and f"αu {K.au:g}" in true_k and f"v0 {K.v0:g}" in true_k
    assert "αu +10 %" in true_k and "αv +4 %" in true_k


def test_p_star_is_placed_on_the_object_where_the_reference_camera_sees_it(api, demo):
    viewer = demo.viewer
    viewer.refresh()
    assert not viewer.p_star.visible  # not chosen before step 0
    api.post("/run/step")
    viewer.refresh()
    snap = demo.engine.snapshot
    assert viewer.p_star.visible
    hit = np.asarray(viewer.p_star.position)
    assert abs(hit[2]) < 1e-4  # on the plane object, at z = 0 of the world
    K, T = snap.scene.camera, snap.scene.T_wc_ref
    m = T[:3, :3].T @ (hit - T[:3, 3])  # in c*: projects back onto p* with the true K
    np.testing.assert_allclose([K.au * m[0] / m[2] + K.u0, K.av * m[1] / m[2] + K.v0], snap.p_star, atol=1e-3)


def test_charts_are_log_scale_in_the_figures_units(api, demo):
    viewer = demo.viewer
    for _ in range(3):
        api.post("/run/step")
    viewer.refresh()
    tel = demo.engine.snapshot.telemetry()
    assert viewer.plot_pose.scales["mm"]["distr"] == 3 and viewer.plot_pose.scales["deg"]["distr"] == 3
    assert viewer.plot_rms.scales["y"]["distr"] == 3
    np.testing.assert_allclose(viewer.plot_pose.data[1], 1000.0 * tel["t_err_norm"])  # mm
    np.testing.assert_allclose(viewer.plot_w.data[1], np.degrees(tel["twist"][:, 3]))  # deg/s
    assert [s["label"] for s in viewer.plot_w.series[1:]] == ["ωx deg/s", "ωy deg/s", "ωz deg/s"]
    # 0.1 mm stays visible: nothing is clipped above the floor, zeros and NaN go to the floor
    np.testing.assert_array_equal(log_values(np.array([0.1, 0.0, np.nan]), "mm"), [0.1, 1e-3, 1e-3])
    assert LOG_FLOOR["mm"] < 0.1


def test_the_whole_planned_path_is_drawn_from_step_0(api, demo):
    viewer = demo.viewer
    api.post("/run/step")
    viewer.refresh()
    snap = demo.engine.snapshot
    tel = snap.telemetry()
    path = whole_planned_path(tel, snap.p_star, "planned")
    np.testing.assert_allclose(path, [tel["cp_planned"][0], snap.p_star])
    assert whole_planned_path(tel, snap.p_star, "proportional") is None
    assert np.linalg.norm(path[1] - path[0]) > 20  # far enough for a midpoint away from both ends
    mid = np.round(path.mean(axis=0)).astype(int)  # not reached at step 1: only the whole path is there
    img = np.asarray(viewer.img_current.image, dtype=int)  # 320-px panel of the 320-px camera: scale 1
    patch = img[mid[1] - 1 : mid[1] + 2, mid[0] - 1 : mid[0] + 2].reshape(-1, 3)
    green = patch[:, 1] - np.maximum(patch[:, 0], patch[:, 2])
    assert green.max() > 60, patch  # a green line pixel there
    # the REST image draws the same whole path (GET /images/current.png, the camera's 320 px)
    rest = cv2.imdecode(np.frombuffer(api.get("/images/current.png").content, np.uint8), cv2.IMREAD_COLOR)
    patch = rest[mid[1] - 1 : mid[1] + 2, mid[0] - 1 : mid[0] + 2].reshape(-1, 3).astype(int)  # BGR
    assert (patch[:, 1] - np.maximum(patch[:, 0], patch[:, 2])).max() > 60, patch
