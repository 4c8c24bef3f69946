"""What a viewer may change over viser's websocket: every GUI message is checked against its widget.

viser (1.1) applies what a client sends as it comes.  A ``GuiUpdateMessage`` sets *any* attribute
of a widget's internal state that it names (``{"update_cb": []}`` removes the widget's callbacks for
every viewer until a restart), casts the value to the type of the current one, and checks neither a
dropdown's options nor a number's bounds.  A ``FileTransferStartUpload`` of zero bytes turns the
value of *any* input (not only an upload button) into an ``UploadedFile``, after which the server's
own assignments to that widget raise.  A ``ShareUrlRequest`` opens a public tunnel to the viewer
through viser's share server.  The controls post their values to the engine, so a message is input
from the network like a REST body, and the Host/Origin checks (app.security) say only who may send.

:func:`guard_gui_updates` puts a check in front of viser's handlers, on the server's websocket and
on each client connection (whose ``client.gui`` registers handlers of its own).  The widget is
looked up when the message comes, so widgets added later (a comparison's) are covered.  A refused
message changes nothing, calls no callback, and costs one warning line in the log.  With a presenter
(app.presenter), a watcher's GUI messages are refused, but for the widgets of its own page's scope.
"""

from __future__ import annotations

import inspect
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import viser
from viser import _messages
from viser._gui_api import GuiApi
from viser.infra import ClientId, Message, WebsockClientConnection, WebsockMessageHandler

log = logging.getLogger(__name__)

MAX_TEXT = 1000  # characters of a text input
SHOWN = 80  # characters of a refused value quoted in the log

Check = Callable[[Any, Any], str | None]  # (widget, value) → why the value is refused, or None
# whether a viewer connection may change a widget, of its own page's scope or not (app.presenter)
Drives = Callable[[ClientId, bool], bool]
WATCHING = "this viewer watches: the presenter drives the run"


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= SHOWN else text[: SHOWN - 3] + "..."


def _number(value: Any) -> bool:
    """A finite int or float (a bool is not a number here: viser would cast True to 1.0)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _outside(value: float, lo: float | None, hi: float | None) -> bool:
    return (lo is not None and value < lo) or (hi is not None and value > hi)


def _bool(widget: Any, value: Any) -> str | None:
    return None if isinstance(value, bool) else "a bool is expected"


def _scalar(widget: viser.GuiNumberHandle | viser.GuiSliderHandle, value: Any) -> str | None:
    if not _number(value):
        return "a finite number is expected"
    if _outside(value, widget.min, widget.max):
        return f"outside [{widget.min}, {widget.max}]"
    if isinstance(widget.value, int) and value != int(value):  # viser would truncate it silently
        return "an integer is expected"
    return None


def _choice(widget: viser.GuiDropdownHandle | viser.GuiButtonGroupHandle, value: Any) -> str | None:
    # the options are the only values the callbacks expect: a scenario's name, never a path
    return None if isinstance(value, str) and value in widget.options else "not one of the options"


def _vector(widget: viser.GuiVector2Handle | viser.GuiVector3Handle, value: Any) -> str | None:
    n = len(widget.value)
    if not isinstance(value, list | tuple) or len(value) != n or not all(_number(v) for v in value):
        return f"{n} finite numbers are expected"
    lo: Sequence[float | None] = widget.min or (None,) * n
    hi: Sequence[float | None] = widget.max or (None,) * n
    if any(_outside(v, a, b) for v, a, b in zip(value, lo, hi, strict=True)):
        return f"outside [{widget.min}, {widget.max}]"
    return None


def _text(widget: viser.GuiTextHandle, value: Any) -> str | None:
    ok = isinstance(value, str) and len(value) <= MAX_TEXT
    return None if ok else f"a text of at most {MAX_TEXT} characters is expected"


# The widget kinds a viewer may set, each with its check.  Any other kind (multi-slider, colour,
# upload button, progress bar) takes no value from a viewer: the project has none it should set,
# and a kind without a check here is refused rather than passed unchecked.
CHECKS: tuple[tuple[tuple[type, ...], Check], ...] = (
    ((viser.GuiCheckboxHandle, viser.GuiButtonHandle), _bool),
    ((viser.GuiNumberHandle, viser.GuiSliderHandle), _scalar),
    ((viser.GuiDropdownHandle, viser.GuiButtonGroupHandle), _choice),
    ((viser.GuiVector2Handle, viser.GuiVector3Handle), _vector),
    ((viser.GuiTextHandle,), _text),
)


def _widget(gui: GuiApi, uuid: Any) -> tuple[Any, str | None]:
    """(the live, enabled input widget of ``uuid``, None), or (None, why not)."""
    widget = gui._gui_input_handle_from_uuid.get(uuid) if isinstance(uuid, str) else None
    if widget is None or widget._impl.removed:
        return None, f"no widget {_shown(uuid)}"
    if widget.disabled:
        return None, f"{widget.label!r} is disabled"
    return widget, None


def update_refusal(gui: GuiApi, message: Any) -> str | None:
    """Why a ``GuiUpdateMessage`` is refused: an update other than ``{"value": ...}`` (viser would
    set any attribute it names), no such enabled widget, or a value its widget cannot take."""
    updates = message.updates
    if not isinstance(updates, dict) or list(updates) != ["value"]:
        keys = list(updates) if isinstance(updates, dict) else type(updates).__name__
        return f"only {{'value': ...}} may be updated, got {_shown(keys)}"
    widget, why = _widget(gui, message.uuid)
    if widget is None:
        return why
    check = next((check for kinds, check in CHECKS if isinstance(widget, kinds)), None)
    if check is None:
        return f"{widget.label!r} ({type(widget).__name__}) takes no value from a viewer"
    why = check(widget, updates["value"])
    return None if why is None else f"{widget.label!r} = {_shown(updates['value'])}: {why}"


def upload_refusal(gui: GuiApi, message: Any) -> str | None:
    """Why a ``FileTransferStartUpload`` is refused: it must name an enabled upload button (viser
    accepts any input and would make its value an ``UploadedFile``)."""
    widget, why = _widget(gui, message.source_component_uuid)
    if widget is None:
        return why
    return None if isinstance(widget, viser.GuiUploadButtonHandle) else f"{widget.label!r} takes no file"


@dataclass(frozen=True)
class Guarded:
    """A checked message type: viser's handler of it (a GuiApi method), the message field naming
    the widget, and why a message is refused (None: it may pass)."""

    handler: Callable[..., Any]
    widget_field: str
    refusal: Callable[[GuiApi, Any], str | None]


GUARDED: dict[type[Message], Guarded] = {
    _messages.GuiUpdateMessage: Guarded(GuiApi._handle_gui_updates, "uuid", update_refusal),
    _messages.FileTransferStartUpload: Guarded(
        GuiApi._handle_file_transfer_start, "source_component_uuid", upload_refusal
    ),
}


def _holds(gui: GuiApi, uuid: Any) -> bool:
    return isinstance(uuid, str) and uuid in gui._gui_input_handle_from_uuid


def _concerns(gui: GuiApi, client_id: ClientId, uuid: Any) -> bool:
    """Whether a message naming widget ``uuid`` is this scope's to check and report: a client
    scope's (``client.gui``) if it holds the widget, else the server scope's.  viser hands every
    message to both scopes, so a message is refused, and logged, once."""
    if isinstance(gui._owner, viser.ViserServer):
        sender = gui._resolve_client(client_id)  # a client's scope is known once it sent its camera
        return sender is None or not _holds(sender.gui, uuid)
    return _holds(gui, uuid)


def _checked(
    gui: GuiApi, original: Callable[..., Any], guarded: Guarded, drives: Drives
) -> Callable[..., Any]:
    """``original`` (viser's handler on ``gui``) behind the check of ``guarded``, for the viewers
    that ``drives``."""

    async def handler(client_id: ClientId, message: Any) -> None:
        if not _concerns(gui, client_id, getattr(message, guarded.widget_field)):
            return  # another scope's widget: checked there
        try:
            own = not isinstance(gui._owner, viser.ViserServer)  # the sender's own ``client.gui``
            why = guarded.refusal(gui, message) if drives(client_id, own) else WATCHING
        except Exception as exc:  # a message of an unforeseen shape: refused, not passed unchecked
            why = f"unreadable ({type(exc).__name__})"
        if why is not None:
            log.warning("viewer %s: %s refused: %s", client_id, type(message).__name__, why)
            return
        result = original(client_id, message)
        if inspect.isawaitable(result):
            await result

    return handler


def _guard(interface: WebsockMessageHandler, drives: Drives) -> int:
    """Put the checks in front of every viser GUI handler registered on ``interface`` (the server's
    websocket or one client connection); the number of handlers guarded."""
    count = 0
    for kind, guarded in GUARDED.items():
        for original in list(interface._incoming_handlers.get(kind, [])):
            gui = getattr(original, "__self__", None)
            if isinstance(gui, GuiApi) and getattr(original, "__func__", None) is guarded.handler:
                interface.unregister_handler(kind, original)
                interface.register_handler(kind, _checked(gui, original, guarded, drives))
                count += 1
    return count


def guard_gui_updates(server: viser.ViserServer, drives: Drives) -> None:
    """Check every GUI message of ``server``'s viewers against its widget before viser applies it,
    refuse every GUI message of a viewer that does not ``drives`` (a watcher, app.presenter), and
    refuse share-URL requests (a viewer must not publish the server on the internet).

    Call once, after the ViserServer is created; it covers widgets added at any time and every
    client connection opened afterwards.  Raises RuntimeError if viser's handlers are not where
    this viser version keeps them (a viser that changed them must not run unguarded)."""
    websock = server._websock_server
    if _guard(websock, drives) != len(GUARDED):
        raise RuntimeError("viser's GUI message handlers were not found: the viewer would be unguarded")
    websock.unregister_handler(_messages.ShareUrlRequest)

    def guard_connection(connection: WebsockClientConnection) -> None:
        _guard(connection, drives)  # the checks on a new connection's ``client.gui`` handlers

    # viser builds a client's ``client.gui`` (with its own handlers) in its connect callback, which
    # runs before this one, and both run before the connection's first message is read
    websock.on_client_connect(guard_connection)
