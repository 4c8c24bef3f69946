"""Keyboard shortcuts and the presentation view of the browser page (viser has neither).

A lecturer at a projector drives the run from the keyboard: space starts or pauses it, → runs one
step, r resets it.  A key press clicks the page's own Run button, so it goes through viser and the
GUI guard exactly as a click does, and the key does nothing while a text or number field has the
focus (typing 5 into αu must not reset the run).  Opening the page with ``?present`` enlarges its
text by PRESENT_SCALE for the back of a lecture hall (the panel keeps its width: its images are as
wide as before).

The script reaches the page as viser's own JavaScript message, recorded with the scene so that a
page opened later or reloaded runs it too.
"""

from __future__ import annotations

import viser
from viser import _messages

KEYS = (("space", "Start / Pause"), ("→", "Step"), ("r", "Reset"))
PRESENT_SCALE = 1.3  # the presentation view's size of the page's root font (viser's sizes are in rem)
HELP = (
    "Keys: " + " · ".join(f"<b>{key}</b> {what}" for key, what in KEYS) + ". For a projector, open this page "
    "with <code>?present</code> (larger text)."
)

SCRIPT = """
(() => {
  if (window.__dvsKeys) return;
  window.__dvsKeys = true;
  if (new URLSearchParams(location.search).has("present")) {
    document.documentElement.style.fontSize = "SCALE%";
  }
  // the shown one: a page on a student's own run keeps the presenter's panel, hidden (app.sandbox)
  const shown = (el) => el.offsetParent !== null;
  const click = (label) => {
    const button = [...document.querySelectorAll("button")].find(
      (b) => shown(b) && b.innerText.trim() === label,
    );
    if (button) button.click();
  };
  document.addEventListener("keydown", (ev) => {
    const t = ev.target;
    const fields = ["INPUT", "TEXTAREA", "SELECT"];
    const typing = t instanceof HTMLElement && (t.isContentEditable || fields.includes(t.tagName));
    if (typing || ev.ctrlKey || ev.metaKey || ev.altKey || ev.repeat) return;
    const status = [...document.querySelectorAll("[data-dvs-playing]")].find(shown);
    if (ev.key === " ") click(status && status.dataset.dvsPlaying === "1" ? "Pause" : "Start");
    else if (ev.key === "ArrowRight") click("Step");
    else if (ev.key === "r" || ev.key === "R") click("Reset");
    else return;
    ev.preventDefault();
  });
})();
""".replace("SCALE", str(round(100 * PRESENT_SCALE)))


def install_keys(server: viser.ViserServer) -> None:
    """Send the script to every page, now and later (viser replays it to a page that connects)."""
    server.gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=SCRIPT))
