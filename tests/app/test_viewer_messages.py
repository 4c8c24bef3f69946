"""viser's websocket driven as a script would: hostile GUI messages change nothing, a valid one applies.

A script is let in as a browser is (app.security): the Host names this server, and an Origin, if
sent, is the server's own (a script sends none).  viser also wants the subprotocol
``viser-v<version>``; a message is a msgpack map with its class name under ``type``.  viser calls
a widget's callbacks only for a client that has sent its camera, as a browser does first.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import msgspec
import pytest
import viser
import websockets.sync.client as wsc

from app.viewers_bench import CAMERA  # a browser's first message: viser runs callbacks after it
from dvs_core.scenarios import SCENARIO_DIR

ROOT = Path(__file__).resolve().parents[2]
PATHS = (str(ROOT / "pyproject.toml"), "/etc/passwd", str(SCENARIO_DIR / "color.yaml"), "/no/such.yaml")
FILE_LINES = ("setuptools", "root:", "[project]", "description:")  # what the files above would show


@contextmanager
def viewer_socket(demo: Any, cookie: str | None = None) -> Iterator[wsc.ClientConnection]:
    """A websocket to the viewer, opened as a script would (no Origin, the Cookie header ``cookie``
    if given), that has announced its camera; the scene it receives is kept unread (no size or queue
    limit: the server never waits)."""
    url = demo.viewer_url.replace("http", "ws", 1)
    proto = [f"viser-v{viser.__version__}"]
    server = demo.viewer.server
    known = set(server.get_clients())
    headers = {} if cookie is None else {"Cookie": cookie}
    with wsc.connect(
        url, subprotocols=proto, max_size=None, max_queue=None, open_timeout=30, additional_headers=headers
    ) as ws:
        send(ws, "ViewerCameraMessage", **CAMERA)
        until(lambda: bool(set(server.get_clients()) - known), "the viewer is a connected client")
        yield ws


def send(ws: wsc.ClientConnection, kind: str, **fields: Any) -> None:
    ws.send(msgspec.msgpack.encode({"type": kind, **fields}))


def until(condition: Callable[[], bool], what: str | Callable[[], str], timeout: float = 60.0) -> None:
    """Poll ``condition`` until it holds (AssertionError naming ``what`` after ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout:g} s: {what if isinstance(what, str) else what()}")
        time.sleep(0.05)


def _stuck(demo: Any, lam: Any, new: float) -> str:
    """What the server holds when a valid λ did not reach the engine (the widget, the clients, the
    callback pool's backlog, the engine's state)."""
    server, snap = demo.viewer.server, demo.engine.snapshot
    pool = server._thread_executor
    return (
        f"λ {new} did not reach the engine: widget {lam.value}, engine {snap.scenario.control.lam}, "
        f"clients {sorted(server.get_clients())}, pool backlog {pool._work_queue.qsize()} of "
        f"{len(pool._threads)} threads, engine phase {snap.phase} playing {snap.playing}"
    )


def widget(controls: Any, field: str) -> Any:
    """The settings widget of ``field`` (its ``_impl.uuid`` is what a client names)."""
    return next(b.handle for b in controls.bindings if b.field == field)


def hostile(controls: Any) -> list[tuple[str, dict[str, Any]]]:
    """(message type, fields) of messages the guard must refuse, one warning line each."""
    lam, colour, law, error = (widget(controls, f)._impl.uuid for f in ("lam", "color_gain", "law", "error"))
    scenario, run = controls.scenario._impl.uuid, controls.run._impl.uuid

    def update(uuid: Any, updates: Any) -> tuple[str, dict[str, Any]]:
        return "GuiUpdateMessage", {"uuid": uuid, "updates": updates}

    return [
        *(update(scenario, {"value": path}) for path in PATHS),  # (a) a scenario read from disk
        update(lam, {"update_cb": []}),  # (b) every viewer's λ callbacks gone
        update(lam, {"__class__": "x"}),  # (c)
        update(lam, {"value": 20.0, "update_cb": []}),
        update(lam, {"value": float("nan")}),  # (d)
        update(lam, {"value": "20"}),
        update(lam, {"value": True}),
        update(lam, {}),
        update(lam, [1, 2]),
        update("no-such-widget", {"value": 1.0}),
        update({"not": "a uuid"}, {"value": 1.0}),
        update(colour, {"value": [1.0, 1.0]}),
        update(colour, {"value": [1.0, 9.0, 1.0]}),
        update(law, {"value": 1}),
        update(error, {"value": "/etc/passwd"}),
        update(run, {"value": "Explode"}),
        # zero bytes "uploaded" to λ: viser would make its value an UploadedFile
        (
            "FileTransferStartUpload",
            {
                "source_component_uuid": lam,
                "transfer_uuid": "t1",
                "filename": "f",
                "mime_type": "text/plain",
                "part_count": 0,
                "size_bytes": 0,
            },
        ),
    ]


def test_hostile_gui_messages_change_nothing_and_a_valid_one_applies(api, demo, caplog):
    caplog.set_level(logging.WARNING, logger="app.gui_guard")
    controls, engine = demo.viewer.controls, demo.engine
    lam = widget(controls, "lam")
    before = engine.snapshot
    lam0, callbacks = before.scenario.control.lam, list(lam._impl.update_cb)
    new = lam0 / 2.0 + 0.5  # in range, another value
    messages = hostile(controls)

    def refused() -> int:
        return sum(r.name == "app.gui_guard" and "refused" in r.getMessage() for r in caplog.records)

    try:
        with viewer_socket(demo) as ws:
            for kind, fields in messages:
                send(ws, kind, **fields)
            send(ws, "ShareUrlRequest")  # ignored: no public tunnel
            # out of λ's range: passed to the settings model, which refuses it on screen
            send(ws, "GuiUpdateMessage", uuid=lam._impl.uuid, updates={"value": 1e6})
            until(lambda: "λ = 1000000.0 (allowed: (0, 100])" in controls.error, lambda: controls.error)
            send(ws, "GuiUpdateMessage", uuid=lam._impl.uuid, updates={"value": new})  # (e) valid
            until(lambda: engine.snapshot.scenario.control.lam == new, lambda: _stuck(demo, lam, new))
            until(lambda: refused() >= len(messages), "every hostile message refused")
        assert refused() == len(messages), [r.getMessage() for r in caplog.records]  # once each
        assert all(r.exc_info is None for r in caplog.records)  # one line, no traceback
        after = engine.snapshot
        assert (after.scenario.name, after.run) == (before.scenario.name, before.run)  # no select, no reset
        assert after.scenario.with_overrides({"control.lam": lam0}) == before.scenario  # λ alone changed
        assert lam._impl.update_cb == callbacks and lam.value == new  # still bound, still a float
        assert controls.scenario.value == before.scenario.name
        assert demo.viewer.server._share_tunnel is None
        demo.viewer.refresh()
        assert not any(line in controls.status.content for line in FILE_LINES), controls.status.content
        assert httpx.get(f"{demo.api_url}/state", timeout=30).status_code == 200
    finally:
        assert api.put("/gains", json={"lam": lam0}).status_code == 200
        engine.wait(lambda s: s.scenario.control.lam == lam0, timeout=60)


def test_the_guard_covers_widgets_added_later(demo, caplog):
    caplog.set_level(logging.WARNING, logger="app.gui_guard")
    gui = demo.viewer.server.gui
    seen: list[str] = []
    late = gui.add_dropdown("late", ("a", "b"), initial_value="a")
    late.on_update(lambda ev: seen.append(ev.target.value))
    try:
        with viewer_socket(demo) as ws:
            send(ws, "GuiUpdateMessage", uuid=late._impl.uuid, updates={"value": "/etc/passwd"})
            send(ws, "GuiUpdateMessage", uuid=late._impl.uuid, updates={"value": "b"})
            until(lambda: seen == ["b"], lambda: f"the valid choice reaches its callback: {seen}")
        assert late.value == "b"
        assert sum("'late' = '/etc/passwd': not one of" in r.getMessage() for r in caplog.records) == 1
    finally:
        late.remove()


@pytest.mark.parametrize("name", [*PATHS, "plane.yaml", "../scenarios/plane", "x" * 300, None])
def test_the_engine_selects_shipped_scenarios_by_name_only(demo, name):
    with pytest.raises(ValueError, match=r"^unknown scenario .*; choose from color, ") as err:
        demo.engine.check("select", (name, None))
    assert not any(line in str(err.value) for line in FILE_LINES)
    assert len(str(err.value)) < 200


def test_lessons_are_opened_by_shipped_name_only(demo):
    with pytest.raises(ValueError, match=r"^unknown lesson '/etc/passwd'; choose from 01-fig2"):
        demo.viewer.lessons.open("/etc/passwd")
