"""Who may drive the demonstrator: the request checks in front of the REST API and viser's websocket.

* **Host** — every request must name one of the server's own hosts: the loopback names and the bind
  address; beyond loopback also this machine's addresses and host names (what a student on the
  same network types) and the names given with ``--allow-host`` (a name behind a proxy).  A page of
  another site that rebinds its DNS name to this machine's address is refused (403).
* **Origin** — a state-changing request (POST, PUT, DELETE, PATCH) or a websocket that carries an
  ``Origin`` must come from the server's own origin (scheme://Host); ``Sec-Fetch-Site: cross-site``
  is refused as well (403).  Clients that send no Origin (curl, scripts) are not browsers: allowed.
* **Body** — a body must be JSON (``Content-Type: application/json``, else 415) and at most
  ``max_body`` bytes (else 413): a cross-site HTML form can send neither.
* **Token** — optional (``dvs serve --token`` or the DVS_TOKEN environment variable), for a bind
  beyond loopback: every REST request but the docs must carry ``Authorization: Bearer <token>`` (401).
  The browser view cannot send one (viser's client has no such option): with a token, only the
  views opened with the presenter's link (``?key=TOKEN``) drive the run, the others watch
  (app.presenter).

viser has no option for Origin or Host checks, so :func:`guarded_websockets` wraps the handshake hook
(``process_request``) of the websockets server viser starts.
"""

from __future__ import annotations

import hmac
import json
import re
import socket
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any
from urllib.parse import urlsplit

LOOPBACK = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARD = frozenset({"0.0.0.0", "::", ""})  # a bind on every interface
ALLOW_ENV = "DVS_ALLOW_HOSTS"  # comma-separated --allow-host names (e.g. for the Docker image)
_HOSTNAME = re.compile(r"[a-z0-9]([a-z0-9.-]{0,251}[a-z0-9])?|[0-9a-f:.]{2,45}")
MAX_BODY = 64 * 1024  # bytes
TOKEN_ENV = "DVS_TOKEN"
CHANGES = frozenset({"POST", "PUT", "DELETE", "PATCH"})
# readable without the token
PUBLIC = frozenset({"/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"})
PUBLIC_PREFIX = "/docs-static/"  # the docs' own assets (app/docs_offline.py)


def _hostname(netloc: str) -> str | None:
    """'127.0.0.1:8000' → '127.0.0.1', '[::1]:80' → '::1', '[fe80::1%eth0]' → 'fe80::1', None if
    malformed."""
    try:
        parts = urlsplit(f"//{netloc}")
        parts.port  # noqa: B018 - raises ValueError on a bad port
    except ValueError:
        return None
    return parts.hostname.split("%", 1)[0] if parts.hostname else None


def allowed_name(name: str) -> str:
    """``name`` lower-cased if it can be a Host name (a DNS name or an IP address), else ValueError."""
    bare = name.strip().strip("[]").lower()
    if not _HOSTNAME.fullmatch(bare):
        raise ValueError(f"--allow-host {name[:100]!r} is not a host name or an address")
    return bare


def machine_addresses() -> frozenset[str]:
    """This machine's own IP addresses, on every interface (loopback included)."""
    import psutil

    families = (socket.AF_INET, socket.AF_INET6)
    nics = psutil.net_if_addrs().values()
    return frozenset(a.address.split("%", 1)[0].lower() for nic in nics for a in nic if a.family in families)


def machine_names() -> frozenset[str]:
    """This machine's host name and its mDNS name (``NAME.local``); no DNS lookup, which can hang on
    a network without a resolver."""
    name = socket.gethostname().lower()
    return frozenset({name, f"{name.split('.', 1)[0]}.local"})


def room_hosts(host: str) -> list[str]:
    """What to give the class for a server bound to ``host``: the machine's addresses beyond
    loopback and its names for a bind on every interface, else the bind address itself."""
    bare = host.strip("[]").lower()
    if bare not in WILDCARD:
        return [bare]
    ips = sorted(machine_addresses() - LOOPBACK, key=lambda a: (":" in a, a))
    return [*ips, *sorted(machine_names())]


@dataclass(frozen=True)
class Policy:
    """The checks of one server: its allowed host names, the optional token and the body bound."""

    hosts: frozenset[str] = LOOPBACK
    token: str | None = None
    max_body: int = MAX_BODY

    @classmethod
    def for_bind(cls, host: str, token: str | None = None, allow: tuple[str, ...] = ()) -> Policy:
        """Loopback names, the bind address (a browser may be pointed at it, even at 0.0.0.0) and the
        ``allow`` names; beyond loopback also this machine's own addresses and names."""
        bare = host.strip("[]").lower()
        hosts = LOOPBACK | {bare} | {allowed_name(n) for n in allow}
        if bare not in LOOPBACK:
            hosts |= machine_addresses() | machine_names()
        return cls(frozenset(hosts), token or None)

    def refuse(
        self, path: str, headers: Mapping[str, str], *, token: bool, origin: bool
    ) -> tuple[int, str] | None:
        """(status, reason) if the request must be refused, None if it may go on; ``token``: check
        the token (if any), ``origin``: check Origin and Sec-Fetch-Site (a change or a websocket)."""
        host = headers.get("host", "")
        if _hostname(host) not in self.hosts:
            return 403, f"Host {host[:100]!r} is not this server (allowed: {', '.join(sorted(self.hosts))})"
        if token and self.token and path not in PUBLIC and not path.startswith(PUBLIC_PREFIX):
            given = headers.get("authorization", "")
            if not hmac.compare_digest(given.encode(), f"Bearer {self.token}".encode()):
                return 401, "this server needs 'Authorization: Bearer <token>'"
        if origin:
            sent_origin = headers.get("origin")
            if sent_origin is not None:
                parts = urlsplit(sent_origin)
                if parts.scheme not in ("http", "https") or parts.netloc.lower() != host.lower():
                    return 403, f"Origin {sent_origin[:100]!r} is not this server's"
            if headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
                return 403, "cross-site requests are refused"
        return None


# ---------------------------------------------------------------------------------------- REST (ASGI)
async def _answer(send: Any, status: int, detail: str, headers: tuple = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    head = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers]
    await send({"type": "http.response.start", "status": status, "headers": head})
    await send({"type": "http.response.body", "body": body})


def _is_json(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


class Guard:
    """ASGI middleware: the checks of :class:`Policy`, and a bounded, JSON-only request body."""

    def __init__(self, app: Any, policy: Policy) -> None:
        self.app, self.policy = app, policy

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        method = scope["method"]
        refused = self.policy.refuse(scope["path"], headers, token=True, origin=method in CHANGES)
        if refused:
            auth = ((b"www-authenticate", b"Bearer"),) if refused[0] == 401 else ()
            await _answer(send, *refused, auth)
            return
        ctype = headers.get("content-type")
        length = headers.get("content-length", "0")
        limit = self.policy.max_body
        has_body = ctype is not None or length != "0" or "transfer-encoding" in headers
        if method in CHANGES and has_body and not _is_json(ctype or ""):
            await _answer(send, 415, "a request body must be JSON (Content-Type: application/json)")
            return
        if not length.isdigit() or int(length) > limit:
            await _answer(send, 413, f"the request body is limited to {limit} bytes")
            return
        body, more = b"", True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                return  # the client went away
            body += msg.get("body", b"")
            more = msg.get("more_body", False)
            if len(body) > limit:
                await _answer(send, 413, f"the request body is limited to {limit} bytes")
                return
        sent = False

        async def replay() -> dict:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


# ------------------------------------------------------------------------------ viser's websocket
Page = Callable[[Any, Any], Any]  # (connection, request) → a response of its own, or None
Stamp = Callable[[Any, Any], None]  # (request, response): headers added to the server's own answer


@contextmanager
def guarded_websockets(
    policy: Policy, page: Page | None = None, stamp: Stamp | None = None
) -> Iterator[None]:
    """Within the block, websockets servers (viser's) check :class:`Policy` in their handshake:
    Host on every request, Origin on every websocket; then ``page`` may answer a request that passed
    (the presenter's link, app.presenter), and ``stamp`` may add headers to the server's own answer
    (the seat cookie).  Start the ViserServer inside it."""
    import websockets.asyncio.server as wss

    real = wss.serve
    wrapped: list[bool] = []

    def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        wrapped.append(True)

        def check(connection: Any, request: Any) -> Any:
            headers = {k.lower(): v for k, v in request.headers.raw_items()}
            websocket = headers.get("upgrade", "").lower() == "websocket"
            refused = policy.refuse(request.path, headers, token=False, origin=websocket)
            if refused:
                return connection.respond(HTTPStatus(refused[0]), refused[1] + "\n")
            answer = page(connection, request) if page else None
            if answer is not None:
                return answer
            response = process_request(connection, request) if process_request else None
            if response is not None and stamp is not None:
                stamp(request, response)
            return response

        return real(*args, process_request=check, **kwargs)

    # A monkeypatch: websockets types ``serve`` as a class, and the wrapper is a function.
    wss.serve = serve  # type: ignore[misc, assignment]
    try:
        yield
    finally:
        wss.serve = real  # type: ignore[misc]
    if not wrapped:  # a viser that starts its server another way: refuse to run unguarded
        raise RuntimeError("the viewer's websocket server did not start through the Origin/Host guard")
