"""Who may open the app's websocket: the page's own origin, and with the app served to the
network, only a browser that was given the per-run token.

The page is the robot's control panel. A browser lets any website open a websocket to
127.0.0.1 (cross-site WebSocket hijacking): only the ``Origin`` header tells the page's own
connection from another site's. viser has no option for it, so :func:`viser_server` builds the
server with a check in front of viser's own ``process_request`` (its static file server) on the
``websockets.asyncio.server.serve`` call its server thread makes. With a token (``--host
0.0.0.0``), the URL printed at start carries it (``/?token=…``, as Jupyter does); the page's
response sets it as a same-site cookie, which the browser sends with the page's websocket.
"""

from __future__ import annotations

import hmac
import http
import inspect
import ipaddress
import secrets
import socket
import threading
from dataclasses import dataclass
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

import viser
import viser.infra._infra as viser_infra
import websockets.asyncio.server

from reflexviz.app._empty_connections import ignore_empty_connections

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def is_local(host: str) -> bool:
    """Whether serving on ``host`` keeps the app on this machine."""
    try:
        return host == "localhost" or ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def free_port() -> int:
    """A TCP port nobody listens on now, for a server no one is meant to open by its address
    (a scenario's, an export's); the app binds the next free one if it is taken meanwhile."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def new_token() -> str:
    return secrets.token_urlsafe(18)


@dataclass(frozen=True)
class Access:
    """The rule for one server: its host and port, and the token it requires (None: local only)."""

    host: str
    port: int
    token: str | None = None

    @property
    def cookie(self) -> str:
        return f"reflexviz-token-{self.port}"

    def _names(self) -> set[str] | None:
        """Host names a page of this server may be loaded from (None: any, the token decides)."""
        if self.host in ("0.0.0.0", "::", ""):
            return None
        return {*LOCAL_HOSTS, self.host.strip("[]").lower()}

    def origin_refusal(self, origin: str | None, host_header: str | None) -> str | None:
        """Why a websocket with this ``Origin`` (asked of this ``Host``) is not the page's own, or None."""
        if not origin:
            return "a websocket without an Origin is not the app's page"
        try:
            o = urlsplit(origin)
            port = o.port or {"http": 80, "https": 443}.get(o.scheme)
        except ValueError:
            return f"malformed Origin {origin!r}"
        names = self._names()
        if o.scheme not in ("http", "https") or port != self.port or o.hostname is None:
            return f"Origin {origin} is not this app's page"
        if names is not None and o.hostname.lower() not in names:
            return f"Origin {origin} is not this app's page"
        if host_header is None or o.netloc.lower() != host_header.lower():
            return f"Origin {origin} does not match the address asked for ({host_header})"
        return None

    def token_given(self, path: str, cookie_header: str | None) -> str | None:
        """The token the request carries, in its query (``?token=``) or its cookie."""
        given = parse_qs(urlsplit(path).query).get("token", [None])[0]
        if given is None and cookie_header:
            try:
                morsel = SimpleCookie(cookie_header).get(self.cookie)
            except CookieError:
                morsel = None
            given = morsel.value if morsel is not None else None
        return given

    def token_refusal(self, path: str, cookie_header: str | None) -> str | None:
        if self.token is None:
            return None
        given = self.token_given(path, cookie_header)
        if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
            return "this app needs its token: open the URL it printed at start (…/?token=…)"
        return None

    def wrap(self, process_request):
        """viser's ``process_request`` with this rule in front: a refused request gets 403, a page
        loaded with the token in its query gets it as a cookie."""

        async def checked(connection, request):
            headers = request.headers
            refusal = self.token_refusal(request.path, headers.get("Cookie"))
            if refusal is None and headers.get("Upgrade", "").lower() == "websocket":
                refusal = self.origin_refusal(headers.get("Origin"), headers.get("Host"))
            if refusal is not None:
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"reflexviz: {refusal}\n")
            response = process_request(connection, request) if process_request is not None else None
            if inspect.isawaitable(response):
                response = await response
            query_token = parse_qs(urlsplit(request.path).query).get("token", [None])[0]
            if response is not None and self.token is not None and query_token is not None:
                response.headers["Set-Cookie"] = f"{self.cookie}={self.token}; Path=/; HttpOnly; SameSite=Strict"
            return response

        return checked


_building: list[str | None] = []  # the token of the server being built (under _build_lock)
_build_lock = threading.Lock()
_original_serve = websockets.asyncio.server.serve


class _Seen:
    """A module as viser's server code sees it: one attribute replaced, the rest forwarded."""

    def __init__(self, module, **replaced):
        self._module, self._replaced = module, replaced

    def __getattr__(self, name: str):
        return self._replaced[name] if name in self._replaced else getattr(self._module, name)


def _serve(handler, host, port, *args, process_request=None, **kwargs):
    """viser's ``serve`` call, with the access rule of the server being built (or the local-only
    rule for a viser server built some other way)."""
    token = _building[-1] if _building else None
    return _original_serve(handler, host, port, *args, process_request=Access(host, port, token).wrap(process_request),
                           **kwargs)


def _install() -> None:
    """Route viser's one ``websockets.asyncio.server.serve`` call through :func:`_serve`."""
    if isinstance(viser_infra.websockets, _Seen):
        return
    if viser_infra.websockets is not websockets:
        raise RuntimeError("viser's server no longer uses websockets.asyncio.server.serve: the origin check needs updating")
    ws = websockets
    viser_infra.websockets = _Seen(ws, asyncio=_Seen(ws.asyncio, server=_Seen(ws.asyncio.server, serve=_serve)))


def viser_server(host: str, port: int, token: str | None, **kwargs) -> viser.ViserServer:
    """A viser server that refuses other sites' websockets and, given a token, any request without
    it (and does not log a connection closed before it sent a byte as a failed handshake)."""
    _install()
    ignore_empty_connections()
    with _build_lock:  # viser's thread calls serve before the constructor returns
        _building.append(token)
        try:
            return viser.ViserServer(host=host, port=port, **kwargs)
        finally:
            _building.pop()
