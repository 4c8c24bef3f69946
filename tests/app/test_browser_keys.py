"""Headless Chromium: the presentation view and the keyboard shortcuts.  Keys are
real key events sent to the page; each must act on the live run as its Run button would (space
Start / Pause, → Step, r Reset), never while a field has the focus, and the page says so."""

from __future__ import annotations

import pytest

from app.browser import Browser, available
from app.page_keys import PRESENT_SCALE

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

KEYS = {  # CDP key events: key, code, Windows key code, text
    "space": (" ", "Space", 32, " "),
    "right": ("ArrowRight", "ArrowRight", 39, ""),
    "r": ("r", "KeyR", 82, "r"),
}
AU = (
    "document.getElementById([...document.querySelectorAll('label')]"
    ".find(l => l.innerText.trim() === 'αu').htmlFor)"
)


def press(b: Browser, name: str) -> None:
    key, code, vk, text = KEYS[name]
    down = {"key": key, "code": code, "windowsVirtualKeyCode": vk, "nativeVirtualKeyCode": vk}
    b.send("Input.dispatchKeyEvent", type="keyDown", text=text, **down)
    b.send("Input.dispatchKeyEvent", type="keyUp", **down)


def test_keys_drive_the_run_and_present_enlarges_the_page(api, demo, lasting):
    eng = demo.engine
    with Browser(width=1400, height=900, timeout=60) as b:
        b.open(demo.viewer_url + "/?present")
        b.wait_for(
            "document.body.innerText.includes('plane ·') && !!document.querySelector('[data-dvs-playing]')"
        )
        root_px = b.evaluate("parseFloat(getComputedStyle(document.documentElement).fontSize)")
        assert root_px == pytest.approx(16.0 * PRESENT_SCALE, abs=0.1)  # the browser's 16 px, enlarged
        assert "Keys: space Start / Pause · → Step · r Reset" in b.evaluate("document.body.innerText")

        press(b, "space")
        eng.wait(lambda s: s.playing, timeout=60)
        b.wait_for("document.querySelector('[data-dvs-playing]').dataset.dvsPlaying === '1'", timeout=60)
        press(b, "space")
        eng.wait(lambda s: not s.playing, timeout=60)
        k = eng.snapshot.k
        assert k > 0
        press(b, "right")
        eng.wait(lambda s: s.k == k + 1, timeout=60)
        press(b, "r")
        eng.wait(lambda s: s.k == 0, timeout=60)

        press(b, "right")
        eng.wait(lambda s: s.k == 1, timeout=60)
        b.select_tab("Settings")
        b.evaluate(f"{AU}.focus()")  # a field has the focus: r is typed there (a number drops it), no reset
        assert b.evaluate(f"document.activeElement === {AU}")
        press(b, "r")
        b.evaluate(f"{AU}.blur()")
        press(b, "right")  # the next key after the field's r: a step from 1, not from a reset
        eng.wait(lambda s: s.k == 2, timeout=60)
        assert not eng.snapshot.playing
