"""A real headless Chromium types into the view's settings fields: a value outside a
field's interval is refused with that interval on screen, playing or paused, and is never clamped into
it and applied; the field then shows the value in use again (one set over REST included), and an
allowed value typed in is the one the run uses."""

from __future__ import annotations

import pytest

from app.browser import Browser, available

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

AU = (
    "document.getElementById([...document.querySelectorAll('label')]"
    ".find(l => l.innerText.trim() === 'αu').htmlFor)"
)
STATUS = "document.body.innerText"


def _type(b: Browser, text: str) -> None:
    """Replace the αu field's text as a user does (focus, select all, type), then leave the field."""
    b.click(AU)
    b.evaluate(f"{AU}.select()")
    b.send("Input.insertText", text=text)
    b.evaluate(f"{AU}.blur()")  # where viser's number input would clamp to its bounds


def _au_in_use(api) -> float:
    return float(api.get("/calibration").json()["au"])


def test_an_out_of_range_value_is_refused_with_its_interval_and_the_field_shows_the_value_in_use(
    api, demo, lasting
):
    eng = demo.engine
    original_au = _au_in_use(api)
    try:
        with Browser(width=1400, height=900, timeout=60) as b:
            b.open(demo.viewer_url)
            b.wait_for(f"{STATUS}.includes('plane ·')")
            b.select_tab("Settings")
            for playing in (False, True):
                assert api.put("/calibration", json={"au": 300.0}).status_code == 200
                b.wait_for(f"{AU}.value === '300'")  # a REST change shows in the field
                if playing:
                    assert api.post("/run/start").status_code == 200
                    eng.wait(lambda s: s.k >= 5, timeout=180)

                _type(b, "5")
                refusal = b.wait_for(f"{STATUS}.includes('rejected: αu = 5') && {STATUS}", timeout=30)
                assert "allowed: (10, 10000]" in refusal
                b.wait_for(f"{AU}.value === '300'", timeout=30)  # back to the value in use
                assert _au_in_use(api) == 300.0 and eng.snapshot.scenario.assumed.au == 300.0
                assert eng.snapshot.playing == playing

                _type(b, "280")
                b.wait_for(f"{AU}.value === '280'", timeout=30)
                eng.wait(lambda s: s.scenario.assumed.au == 280.0, timeout=30)
                assert _au_in_use(api) == 280.0
                b.wait_for(f"!{STATUS}.includes('rejected:')", timeout=30)  # the refusal is cleared
            assert api.post("/run/pause").status_code == 200
    finally:
        api.put("/calibration", json={"au": original_au})
