"""A headless Chromium driven over the DevTools protocol: open the view, wait in real time, screenshot.

Used by the browser tests and by the loop-rate measurement (``python -m app.loop_rate``).  The CLI's
``--screenshot`` flag runs on virtual time, which races the websocket that fills viser's scene;
DevTools lets the page load for real.
"""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.sync.client import connect

CHROMIUM = "/usr/bin/chromium"
FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--remote-debugging-port=0",
)


def available() -> str | None:
    """Path of the chromium binary, or None."""
    return shutil.which("chromium") or (CHROMIUM if Path(CHROMIUM).exists() else None)


def _shown_text(selector: str, text: str) -> str:
    """JS naming the first shown element matching ``selector`` whose text is ``text``."""
    return (
        f"[...document.querySelectorAll('{selector}')]"
        f".find(e => e.offsetParent !== null && e.innerText.trim() === '{text}')"
    )


class Browser:
    """``with Browser() as b: b.open(url); b.wait_for("…js…"); png = b.screenshot()``."""

    def __init__(self, *, width: int = 1280, height: int = 800, timeout: float = 30.0) -> None:
        exe = available()
        if exe is None:
            raise RuntimeError("chromium is not installed (apt-get install chromium)")
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="dvs-chromium-")
        self._proc = subprocess.Popen(
            [
                exe,
                *FLAGS,
                f"--window-size={width},{height}",
                f"--user-data-dir={self._profile}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self._ids = itertools.count(1)
        try:
            self._ws = connect(self._page_socket(), max_size=64 * 2**20, open_timeout=timeout)
            self.send(
                "Emulation.setDeviceMetricsOverride",
                width=width,
                height=height,
                deviceScaleFactor=1,
                mobile=False,
            )
        except Exception:
            self.close()
            raise

    def _page_socket(self) -> str:
        marker = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text().count("\n") >= 1:
                port = int(marker.read_text().splitlines()[0])
                pages = [
                    t for t in httpx.get(f"http://127.0.0.1:{port}/json/list").json() if t["type"] == "page"
                ]
                if pages:
                    return pages[0]["webSocketDebuggerUrl"]
            if self._proc.poll() is not None:
                raise RuntimeError(f"chromium exited with code {self._proc.returncode}")
            time.sleep(0.1)
        raise TimeoutError("chromium's DevTools endpoint did not appear")

    @property
    def pid(self) -> int:
        return self._proc.pid

    def send(self, method: str, **params: Any) -> dict[str, Any]:
        """One DevTools command; returns its result (events in between are skipped)."""
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        deadline = time.monotonic() + self.timeout
        while True:
            msg = json.loads(self._ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def open(self, url: str) -> None:
        self.send("Page.navigate", url=url)

    def evaluate(self, expression: str) -> Any:
        return self.send("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def wait_for(self, expression: str, *, timeout: float | None = None) -> Any:
        """Poll a JS expression until truthy; returns its value."""
        deadline = time.monotonic() + (timeout or self.timeout)
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.25)
        raise TimeoutError(f"page condition not met: {expression}")

    def centre(self, element_js: str) -> tuple[float, float]:
        """Wait for the element a JS expression names to be laid out; its centre in the viewport."""
        return tuple(
            self.wait_for(
                f"(() => {{ const e = {element_js}; if (!e) return null; const r = e.getBoundingClientRect();"
                " return r.width ? [r.x + r.width / 2, r.y + r.height / 2] : null; })()"
            )
        )

    def click(self, element_js: str) -> None:
        """A real mouse click (pressed + released) on the centre of the element ``element_js`` names."""
        x, y = self.centre(element_js)
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def click_text(self, selector: str, text: str) -> None:
        """A real mouse click on the first shown element matching ``selector`` whose text is ``text``."""
        self.click(_shown_text(selector, text))

    def click_until(self, element_js: str, done: str, *, settle: float, timeout: float, failure: str) -> None:
        """Click the element ``element_js`` names until the JS expression ``done`` holds, looking
        first (a click may toggle what is already so) and again ``settle`` s after each click, the
        time the page takes to answer it (a folder to finish opening): a click while the panel still
        lays out may miss.  TimeoutError ``failure`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not self.evaluate(done):
            if time.monotonic() > deadline:
                raise TimeoutError(failure)
            self.click(element_js)
            time.sleep(settle)

    def click_text_until(self, selector: str, text: str, done: str, *, timeout: float = 60.0) -> None:
        """:meth:`click_text` until the JS expression ``done`` holds."""
        self.click_until(
            _shown_text(selector, text),
            done,
            settle=2.0,
            timeout=timeout,
            failure=f"clicking {text!r} did not make {done} hold",
        )

    def hover(self, element_js: str) -> None:
        """Move the mouse off the page's content, then onto the element (a fresh hover)."""
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=1, y=1)
        x, y = self.centre(element_js)
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)

    def select_tab(self, title: str, timeout: float = 30.0) -> None:
        """Click a viser tab until it is selected (the panel may still be laying out)."""
        tab = f"document.querySelector('[role=tab][title=\"{title}\"]')"
        selected = f"{tab} !== null && {tab}.getAttribute('aria-selected') === 'true'"
        self.click_until(
            tab, selected, settle=0.5, timeout=timeout, failure=f"the {title!r} tab could not be selected"
        )

    def fold(self, folder: str, inside: str, *, shown: bool, timeout: float = 60.0) -> None:
        """Click the viser folder titled ``folder`` until the text ``inside`` it is ``shown`` (or
        hidden): a folder's state is the page's."""
        texts = "[...document.querySelectorAll('div, p, span, button')].filter(e => e.innerText"
        visible = (
            f"{texts} && e.innerText.trim().startsWith('{inside}'))"
            ".some(e => e.getBoundingClientRect().height > 0)"
        )
        self.click_until(
            f"{texts} && e.innerText.trim() === '{folder}').at(-1)",
            visible if shown else f"!({visible})",
            settle=1.0,
            timeout=timeout,
            failure=f"the folder {folder!r} did not {'open' if shown else 'close'}",
        )

    def screenshot(self) -> bytes:
        return base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        if getattr(self, "_ws", None) is not None:
            self._ws.close()
        self._proc.terminate()
        try:
            self._proc.wait(10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5)
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
