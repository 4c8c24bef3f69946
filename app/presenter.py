"""One presenter, many watchers: with a token, only the views opened with the presenter's link drive.

A lecturer serving a class starts ``dvs serve --token TOKEN`` and opens the presenter's link,
``http://HOST:PORT/?key=TOKEN`` (the banner prints it).  That page request is answered with a
redirect to the same address without the key, so that it does not stay on a projected address bar,
and a cookie (HttpOnly, SameSite=Strict, for this port) holding a digest of the token.  The page's
websocket handshake carries the cookie, and the role of each viewer connection is read from its
handshake before any of its messages is handled:

* a **presenter** drives the run as every viewer did before (each GUI message still checked against
  its widget, app.gui_guard), and its page says how many watch;
* a **watcher** drives nothing that is shared: the GUI guard refuses its messages to the widgets
  every page shows, and its page shows those controls disabled with a note.  It sees what the
  presenter does (there is one engine): the run, the lesson step, the comparisons; a page opened
  late or reloaded gets the current state, as viser replays it.  The widgets of its own page's scope
  (``client.gui``) are its own: a student's own run (app.sandbox) is driven there.

Each page also gets a seat cookie (a random id, HttpOnly, SameSite=Strict) with its first answer,
so that a student who reloads or reopens the page finds their own run again.

Without a token every view drives, as on loopback.  A wrong key is refused (403), so that a lecturer
who mistyped it is not left watching their own lecture without knowing why.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
from collections.abc import Callable
from http import HTTPStatus
from http.cookies import CookieError, SimpleCookie
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

import viser
from viser import _messages
from viser.infra import WebsockClientConnection

KEY_PARAM = "key"  # the presenter link's query parameter
COOKIE = "dvs_presenter"  # + "_<port>": cookies are per host, not per port
SEAT_COOKIE = "dvs_seat"  # + "_<port>": which browser a page is, across reloads (app.sandbox)
PAGES = ("/", "/index.html")  # the page's own address (viser serves its scripts beside it)
NOTE_ORDER = -1.0  # the role note comes first in the panel (viser orders by this number)

WATCH_NOTE = (
    '<div class="dvs-watch-note" style="font-size:0.85em;padding:0.4em 0.75em;margin:0 0.75rem 0.5rem;'
    'border-left:3px solid #1f77b4;background:rgba(31,119,180,0.08)">'
    "<b>Watching.</b> The presenter drives this run: the controls are disabled on this page. You see "
    "the same run, lesson step and comparisons as the presenter.</div>"
)
PRESENT_NOTE = (
    '<div class="dvs-present-note" style="font-size:0.85em;padding:0.4em 0.75em;margin:0 0.75rem 0.5rem;'
    'border-left:3px solid #2ca02c;background:rgba(44,160,44,0.08)">'
    "<b>Presenting.</b> You drive this run; {watchers} read-only{aside}.</div>"
)

# A watcher's page: every input of the panel disabled (tabs, folders and the charts' legends stay
# usable: they change only what this page shows), kept so as viser adds or redraws widgets.  The
# guard refuses a watcher's messages whatever its page does; this is what the student sees.
WATCH_SCRIPT = """
(() => {
  if (window.__dvsWatching) return;
  window.__dvsWatching = true;
  const style = document.createElement("style");
  style.textContent = ".dvs-locked{opacity:0.5 !important;pointer-events:none !important}";
  document.head.appendChild(style);
  const controls = "input, textarea, select, button, [role=slider]";
  const panel = () => {  // the GUI's own container: the one that holds this note and the status
    const status = document.querySelector("[data-dvs-playing]");
    let el = document.querySelector(".dvs-watch-note");
    while (el && status && !el.contains(status)) el = el.parentElement;
    return status ? el : null;
  };
  // the buttons of the page's own scope (window.__dvsFree, sent by app.sandbox) stay usable
  const free = (el) => (window.__dvsFree ?? []).includes(el.innerText?.trim());
  const lock = () => {
    if (document.querySelector(".dvs-own-run")) return;  // the student's own run: theirs to drive
    for (const el of panel()?.querySelectorAll(controls) ?? []) {
      if (el.closest("[role=tablist]") || free(el)) continue;
      if ("disabled" in el && !el.disabled) el.disabled = true;  // again if a redraw enabled it
      if (el.classList.contains("dvs-locked")) continue;
      el.setAttribute("aria-disabled", "true");
      el.setAttribute("tabindex", "-1");
      el.classList.add("dvs-locked");
    }
  };
  const watched = { childList: true, subtree: true, attributes: true, attributeFilter: ["disabled"] };
  new MutationObserver(lock).observe(document.documentElement, watched);
  lock();
})();
"""


def _cookie(header: str, name: str) -> str | None:
    """The value of cookie ``name`` in a Cookie header, or None (also for a malformed header)."""
    try:
        morsel = SimpleCookie(header).get(name)
    except CookieError:
        return None
    return None if morsel is None else morsel.value


def _digest(token: str) -> str:
    """The cookie's value: a digest of the token, so that the cookie does not carry the REST token."""
    return hmac.new(token.encode(), b"dvs presenter", hashlib.sha256).hexdigest()


class Roles:
    """Who drives the view of one server: presenters and watchers (with a token), or everyone."""

    def __init__(self, token: str | None, port: int) -> None:
        self.token = token or None
        self.cookie = f"{COOKIE}_{port}"
        self._digest = None if self.token is None else _digest(self.token)
        self.seat_cookie = f"{SEAT_COOKIE}_{port}"
        self._presenters: set[int] = set()
        self._watchers: set[int] = set()
        self._seats: dict[int, str] = {}  # each connection's seat cookie, if its handshake had one
        self._notes: dict[int, viser.GuiHtmlHandle] = {}  # each presenter's note
        self.watch_notes: dict[int, viser.GuiHtmlHandle] = {}  # each watcher's note
        self.aside: Callable[[], str] | None = None  # more for the presenter's note (app.sandbox)
        self._lock = threading.Lock()

    @property
    def locked(self) -> bool:
        """Whether only presenters drive (a token is set)."""
        return self._digest is not None

    def drives(self, client_id: int, own: bool = False) -> bool:
        """Whether the viewer connection ``client_id`` may change a widget: one of its own page's
        scope (``own``) always, a shared one if it presents (or there is no key)."""
        if own or not self.locked:
            return True
        with self._lock:
            return client_id in self._presenters

    def watches(self, client_id: int) -> bool:
        """Whether ``client_id`` is a watcher's connection."""
        with self._lock:
            return client_id in self._watchers

    def seat(self, client_id: int) -> str | None:
        """The seat cookie of connection ``client_id`` (None if its handshake had none)."""
        with self._lock:
            return self._seats.get(client_id)

    def counts(self) -> dict[str, int]:
        """The connected viewers by role (without a token, all are presenters)."""
        with self._lock:
            return {"presenters": len(self._presenters), "watchers": len(self._watchers)}

    # -------------------------------------------------------------- the page and the handshake
    def page(self, connection: Any, request: Any) -> Any:
        """The answer to a page request that carries ``?key=``, or None (viser answers): with the
        right key a redirect to the page without it that sets the presenter's cookie, else 403."""
        parts = urlsplit(request.path)
        query = parse_qsl(parts.query, keep_blank_values=True)
        keys = [value for name, value in query if name == KEY_PARAM]
        if not keys or request.headers.get("upgrade", "").lower() == "websocket":
            return None
        if self._digest is None:
            return connection.respond(HTTPStatus.FORBIDDEN, "this server has no presenter key (no --token)\n")
        assert self.token is not None
        if not hmac.compare_digest(keys[0].encode(), self.token.encode()):
            return connection.respond(HTTPStatus.FORBIDDEN, "wrong presenter key\n")
        rest = urlencode([(name, value) for name, value in query if name != KEY_PARAM])
        response = connection.respond(HTTPStatus.SEE_OTHER, "presenting\n")
        response.headers["Location"] = (parts.path or "/") + (f"?{rest}" if rest else "")
        response.headers["Set-Cookie"] = f"{self.cookie}={self._digest}; Path=/; HttpOnly; SameSite=Strict"
        response.headers["Cache-Control"] = "no-store"
        return response

    def stamp(self, request: Any, response: Any) -> None:
        """Give the page a seat cookie with its answer if it has none (the page itself: its scripts
        and images need none)."""
        if urlsplit(request.path).path not in PAGES or getattr(response, "status_code", 0) != 200:
            return
        if _cookie(request.headers.get("cookie", ""), self.seat_cookie) is None:
            seat = secrets.token_urlsafe(16)
            response.headers["Set-Cookie"] = f"{self.seat_cookie}={seat}; Path=/; HttpOnly; SameSite=Strict"

    def _presents(self, cookie_header: str) -> bool:
        """Whether a handshake's Cookie header holds the presenter's cookie."""
        if self._digest is None:
            return True
        value = _cookie(cookie_header, self.cookie)
        return value is not None and hmac.compare_digest(value.encode(), self._digest.encode())

    # ---------------------------------------------------------------------------- connections
    def attach(self, server: viser.ViserServer) -> None:
        """Read each connection's role from its handshake (before any of its messages is handled)
        and give each page its note.  Call once, after the ViserServer is created."""
        websock = server._websock_server

        def opened(connection: WebsockClientConnection) -> None:
            request = websock._live_connections[connection.client_id].request
            cookies = request.headers.get("cookie", "") if request else ""
            presents, seat = self._presents(cookies), _cookie(cookies, self.seat_cookie)
            with self._lock:
                (self._presenters if presents else self._watchers).add(connection.client_id)
                if seat is not None:
                    self._seats[connection.client_id] = seat

        def closed(connection: WebsockClientConnection) -> None:
            with self._lock:
                self._presenters.discard(connection.client_id)
                self._watchers.discard(connection.client_id)
                self._seats.pop(connection.client_id, None)
                self._notes.pop(connection.client_id, None)
                self.watch_notes.pop(connection.client_id, None)
            self.recount()

        websock.on_client_connect(opened)
        websock.on_client_disconnect(closed)
        if self.locked:
            server.on_client_connect(self._welcome)

    def _welcome(self, client: viser.ClientHandle) -> None:
        """A page's note (and, for a watcher, the script that shows its controls disabled)."""
        if self.drives(client.client_id):
            note = client.gui.add_html("", order=NOTE_ORDER)  # its text: recount() below
            with self._lock:
                self._notes[client.client_id] = note
        else:
            note = client.gui.add_html(WATCH_NOTE, order=NOTE_ORDER)
            with self._lock:
                self.watch_notes[client.client_id] = note
            client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=WATCH_SCRIPT))
        self.recount()

    def recount(self) -> None:
        """Tell each presenter how many watch (and what ``aside`` adds: the own runs in use)."""
        with self._lock:
            n, notes = len(self._watchers), list(self._notes.values())
        watchers = "no one watches" if n == 0 else "1 viewer watches" if n == 1 else f"{n} viewers watch"
        aside = f"; {self.aside()}" if self.aside is not None else ""
        for note in notes:
            content = PRESENT_NOTE.format(watchers=watchers, aside=aside)
            if note.content != content:
                note.content = content
