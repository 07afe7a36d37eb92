"""Who may drive the robot: the app's websocket refuses other sites (cross-site WebSocket
hijacking) and, served to the network, anyone without the per-run token; the page writes only
inside the output folder and reads only there, in the scenes and at paths given on the command line."""

import logging
import urllib.error
import urllib.request

import pytest
import viser
import websockets.exceptions
from websockets.server import ServerProtocol
from websockets.sync.client import connect

from reflexviz.app._empty_connections import EmptyConnections
from reflexviz.app.access import Access
from reflexviz.app.app import App
from reflexviz.runtime.session import Session

PROTOCOL = f"viser-v{viser.__version__}"


def handshake(url: str, origin: str | None, **kwargs) -> bytes:
    """Open the app's websocket as a browser at ``origin`` would, and read its first message."""
    with connect(url, origin=origin, subprotocols=[PROTOCOL], open_timeout=10, **kwargs) as ws:
        return ws.recv(timeout=10)


@pytest.fixture(scope="module")
def local_app(tmp_path_factory):
    session = Session.simulated(record_dir=None)
    app = App(session, port=8870, presets_dir=tmp_path_factory.mktemp("out") / "presets")
    yield app
    app.close()
    session.close()


def test_a_foreign_origin_is_refused_and_the_pages_own_is_accepted(local_app):
    port = local_app.server.get_port()
    url = f"ws://127.0.0.1:{port}"
    for foreign in ("http://evil.example", f"http://evil.example:{port}", "null", f"https://127.0.0.1:{port + 1}"):
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            handshake(url, foreign)
        assert refused.value.response.status_code == 403, foreign
        assert b"not this app's page" in refused.value.response.body
    with pytest.raises(websockets.exceptions.InvalidStatus):
        handshake(url, None)  # every browser sends an Origin with a websocket
    assert len(handshake(url, f"http://127.0.0.1:{port}")) > 0  # the page's own: the scene streams
    assert len(handshake(f"ws://localhost:{port}", f"http://localhost:{port}")) > 0
    with pytest.raises(websockets.exceptions.InvalidStatus):  # DNS rebinding: right port, foreign name
        handshake(url, f"http://evil.example:{port}", additional_headers={"Host": f"evil.example:{port}"})
    assert b"<html" in urllib.request.urlopen(f"http://127.0.0.1:{port}/").read(2000).lower()  # the page itself


def _failed_handshake(data: bytes) -> logging.LogRecord:
    """websockets' log record for a connection that sent ``data`` and closed."""
    protocol = ServerProtocol()
    protocol.receive_data(data)
    protocol.receive_eof()
    exc = protocol.handshake_exc
    return logging.LogRecord("websockets.server", logging.ERROR, __file__, 0, "opening handshake failed", (),
                             (type(exc), exc, exc.__traceback__))


def test_a_connection_closed_before_sending_a_byte_is_not_logged_as_a_failed_handshake(local_app):
    """As Chromium's unused preconnected sockets and port probes are (viser silences every failed
    handshake itself, but only from the first page it serves); a request cut short or garbled still is."""
    assert any(isinstance(f, EmptyConnections) for f in logging.getLogger("websockets.server").filters)
    empty = EmptyConnections()
    assert not empty.filter(_failed_handshake(b""))
    assert empty.filter(_failed_handshake(b"GET /")) and empty.filter(_failed_handshake(b"hello\r\n\r\n"))


def test_served_to_the_network_the_token_is_required():
    session = Session.simulated(record_dir=None)
    app = App(session, host="0.0.0.0", port=8880)
    try:
        port = app.server.get_port()
        assert app.token and app.url == f"http://127.0.0.1:{port}/?token={app.token}"
        own = f"http://127.0.0.1:{port}"
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            handshake(f"ws://127.0.0.1:{port}", own)
        assert b"needs its token" in refused.value.response.body
        with pytest.raises(urllib.error.HTTPError) as page:
            urllib.request.urlopen(own + "/")
        assert page.value.code == 403
        with pytest.raises(websockets.exceptions.InvalidStatus):
            handshake(f"ws://127.0.0.1:{port}/?token=wrong", own)
        # The page loaded with the token gets it as a cookie, which its websocket then carries.
        response = urllib.request.urlopen(app.url)
        cookie = response.headers["Set-Cookie"]
        assert cookie.startswith(f"reflexviz-token-{port}={app.token};") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert len(handshake(f"ws://127.0.0.1:{port}", own, additional_headers={"Cookie": cookie.split(";")[0]})) > 0
        assert len(handshake(f"ws://127.0.0.1:{port}/?token={app.token}", own)) > 0
        with pytest.raises(websockets.exceptions.InvalidStatus):  # the token does not excuse another site
            handshake(f"ws://127.0.0.1:{port}/?token={app.token}", "http://evil.example")
    finally:
        app.close()
        session.close()


def test_the_origin_rule():
    local = Access("127.0.0.1", 8080)
    assert local.origin_refusal("http://127.0.0.1:8080", "127.0.0.1:8080") is None
    assert local.origin_refusal("http://[::1]:8080", "[::1]:8080") is None
    assert local.origin_refusal("http://localhost:8080", "127.0.0.1:8080") is not None  # not what was asked for
    assert local.origin_refusal("http://192.168.1.5:8080", "192.168.1.5:8080") is not None
    lan = Access("0.0.0.0", 8080, token="t")
    assert lan.origin_refusal("http://192.168.1.5:8080", "192.168.1.5:8080") is None
    assert lan.origin_refusal("http://evil.example", "192.168.1.5:8080") is not None
    assert lan.token_refusal("/?token=t", None) is None and lan.token_refusal("/", "reflexviz-token-8080=t") is None
    assert lan.token_refusal("/", "reflexviz-token-8081=t") is not None


def test_the_page_writes_and_reads_only_where_it_may(tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "p.toml").write_text("[controller]\n")
    (outside / "given.toml").write_text("[controller]\nadjust_speed = 0.002\n")
    session = Session.simulated(record_dir=None)
    app = App(session, port=8890, presets_dir=tmp_path / "out" / "presets", page_reads=(outside / "given.toml",))
    try:
        for path in (outside / "new" / "p.toml", tmp_path / "out" / ".." / "escape.toml", "/etc/reflexviz.toml"):
            app.preset_path.value = str(path)
            app.btn_save.value = True
            assert "Refused" in app.message.content and "writes only inside" in app.message.content, path
        assert not (outside / "new").exists() and not (tmp_path / "escape.toml").exists()
        app.preset_path.value = str(tmp_path / "out" / "presets" / "mine.toml")
        app.btn_save.value = True
        assert (tmp_path / "out" / "presets" / "mine.toml").exists()
        app.preset_path.value = str(outside / "p.toml")
        app.btn_load.value = True
        assert "reads only inside" in app.message.content
        app.preset_path.value = str(outside / "given.toml")  # given on the command line
        app.btn_load.value = True
        session.tick()
        assert session.params.adjust_speed == 0.002, app.message.content
        app.timeline.path.value = "/etc/passwd"
        app.timeline.btn_open.value = True
        assert "reads only inside" in app.message.content
        app.object_spec.value = f"mesh:{outside / 'cube.stl'}"
        app.btn_object.value = True
        assert "reads only inside" in app.message.content
    finally:
        app.close()
        session.close()
