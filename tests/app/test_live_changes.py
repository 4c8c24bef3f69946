"""The live demonstrator's headline experiment over REST on the real server: K̂ changed mid-run.

The direct method's equilibrium does not depend on K̂ (ε = 0 at the reference whatever K̂), so a run
whose calibration is changed at step 20 must still end at the reference (the issue's repro reported
"converged" 140 mm away before the fix).
"""

import time

import pytest

FIG2_SMALL = {"assumed.au": 450.0, "assumed.av": 400.0}  # Fig. 2's coarse K̂ (900/800) at 320×240


def _wait(api, pred, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = api.get("/state").json()
        if pred(s):
            return s
        time.sleep(0.1)
    raise TimeoutError(f"last state {s}")


@pytest.mark.slow
def test_fig2_with_calibration_changed_at_step_20_ends_at_the_reference(api):
    r = api.put("/scenario", json={"name": "paper-fig2-saddle", "overrides": FIG2_SMALL})
    assert r.status_code == 200, r.text
    try:
        s = api.get("/state").json()
        assert s["rms_grey"] is None and s["rms_floor_grey"] is None  # nothing seen yet
        for _ in range(20):
            assert api.post("/run/step").status_code == 200
        s = api.get("/state").json()  # what the method sees: ‖ε‖, RMS and its start-of-run floor
        assert s["eps_v_norm"] > 0.1 and 0 < s["rms_grey"] < 1.5 * s["rms_floor_grey"] + 1.0
        doc = api.get("/openapi.json").json()["components"]["schemas"]["State"]["properties"]
        assert "GROUND TRUTH" in doc["translation_error_mm"]["description"]
        assert "suspect" in doc["phase"]["enum"]
        # focal ×0.6 and ×1.8 of the true 250 px (anisotropic), principal point 40 px off on each axis
        cal = api.put("/calibration", json={"au": 150.0, "av": 450.0, "u0": 199.5, "v0": 79.5})
        assert cal.status_code == 200 and cal.json()["au"] == 150.0
        s = api.get("/state").json()
        assert (s["step"], s["phase"]) == (20, "running")  # live: the run goes on, no reset
        api.post("/run/start")
        s = _wait(api, lambda s: s["phase"] not in ("ready", "running"), timeout=400.0)
        assert s["phase"] == "converged", s
        assert s["translation_error_mm"] < 1.0 and s["rotation_error_deg"] < 0.1, s
        assert s["step"] > 100  # a real run, not an immediate stop
    finally:
        api.put("/scenario", json={"name": "plane"})
