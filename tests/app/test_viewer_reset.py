"""A reset or a scenario switch leaves nothing of the previous run on screen: not its object, its last
frame, its charts nor a "nan" status."""

from __future__ import annotations

import numpy as np

from dvs_core.sim.overlay import to_rgb8


def _chart_lengths(viewer) -> list[int]:
    return [len(p.data[0]) for p in viewer.charts]


def test_reset_shows_the_new_initial_image_clears_the_charts_and_reads_dashes(api, demo):
    viewer, eng = demo.viewer, demo.engine
    for _ in range(3):
        api.post("/run/step")
    viewer.refresh()
    assert _chart_lengths(viewer) == [3] * 5
    last = np.array(viewer.img_current.image)
    assert api.post("/run/reset").status_code == 200
    viewer.refresh()
    snap = eng.snapshot
    assert _chart_lengths(viewer) == [1] * 5  # the charts clear: one placeholder sample …
    assert all(p.data[0].tolist() == [0.0] for p in viewer.charts)  # … at t = 0 (see chart_data)
    status = viewer.controls.status.content
    assert "nan" not in status.lower()
    assert "‖εv‖ — · ‖εω‖ — · RMS — grey" in status and "simulated t —" in status
    assert "ground truth: pose error" in status  # known before step 0 (the initial offset)
    # the panels show the new run's initial image and its error, not the last frame nor I*
    panel = np.asarray(viewer.img_current.image)
    assert np.array_equal(panel, snap.views.initial)
    assert not np.array_equal(panel, last)
    assert np.abs(panel.astype(float) - snap.views.reference).mean() > 5.0
    err = np.asarray(viewer.img_error.image, dtype=float)
    assert err.std() > 5.0 and not np.array_equal(err, snap.views.reference)
    # that initial image is exactly the one step 0 sees (rendered with the run's own noise state)
    api.post("/run/step")
    assert np.array_equal(to_rgb8(eng.sim.initial_image), snap.views.initial)
    viewer.refresh()
    status = viewer.controls.status.content
    assert "step 1 · simulated t 0.00 s" in status and "RMS — grey" not in status


def test_switching_scenario_replaces_the_object_node(api, demo):
    viewer = demo.viewer
    nodes = viewer.server.scene._handle_from_node_name  # viser keeps no public node list
    viewer.refresh()
    assert "/world/plane" in nodes
    try:
        assert api.put("/scenario", json={"name": "paper-fig2-saddle"}).status_code == 200
        viewer.refresh()
        assert "/world/plane" not in nodes and "/world/saddle" in nodes
        assert np.array_equal(viewer.img_current.image, demo.engine.snapshot.views.initial)
        assert "<b>paper-fig2-saddle</b> · <b>ready</b> · step 0" in viewer.controls.status.content
    finally:
        assert api.put("/scenario", json={"name": "plane"}).status_code == 200
    viewer.refresh()
    assert "/world/plane" in nodes and "/world/saddle" not in nodes
