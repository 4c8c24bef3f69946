"""The viser view is updated in place: fixed scene nodes, growing trajectory, panels and plots."""

from __future__ import annotations

import time

import numpy as np

from app.controls import HOLD_S
from app.viewer import NODES


def test_steps_update_handles_in_place_without_new_nodes(api, demo):
    viewer = demo.viewer
    viewer.refresh()
    nodes = set(viewer.server.scene._handle_from_node_name)  # viser keeps no public node list
    assert set(NODES) <= nodes
    for k in range(1, 4):
        api.post("/run/step")
        viewer.refresh()
        assert set(viewer.server.scene._handle_from_node_name) == nodes  # never a node per step
        # k telemetry rows + the current pose: k segments of one line-segments node
        assert viewer.trajectory.points.shape == (k, 2, 3)
    snap = demo.engine.snapshot
    np.testing.assert_allclose(viewer.frustum.position, snap.T_wc[:3, 3], atol=1e-6)
    np.testing.assert_allclose(viewer.trajectory.points[-1, 1], snap.T_wc[:3, 3], atol=1e-6)
    assert viewer.img_current.image.shape == (240, 320, 3)  # 320-px panel of the 320×240 test camera
    assert viewer.plot_eps.data[0].tolist() == [0.0, 0.01, 0.02]  # t of the 3 steps
    np.testing.assert_allclose(
        np.stack(viewer.plot_eps.data[1:], axis=1), demo.engine.snapshot.telemetry()["eps"]
    )
    assert "step 3" in viewer.controls.status.content


def test_a_rejected_gui_edit_is_reported_and_put_back(api, demo):
    controls = demo.viewer.controls
    before = demo.engine.snapshot.scenario
    controls.set_value("calibration", "au", 5.0)  # below the allowed 10 < αu
    assert controls.error == "rejected: αu = 5.0 (allowed: (10, 10000]): au: Input should be greater than 10"
    time.sleep(HOLD_S + 0.1)
    demo.viewer.refresh()
    assert controls.value("calibration", "au") == before.assumed.au  # the engine's value again
    assert "rejected: αu = 5.0 (allowed: (10, 10000])" in controls.status.content
    assert demo.engine.snapshot.scenario == before
