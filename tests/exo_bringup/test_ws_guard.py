"""The live view's relay (exo_bringup.ws_guard) alone, in front of an echo server: what a
client sends is refused and counted, or reaches the server (and comes back)."""
import json
import logging
import os
import socket
import struct
import threading
import time

import pytest

from exo_bringup import ws_guard
from exo_bringup.ws_guard import Admission, FrameGuard, Refused, normalize_origin, view_url
from exo_common.errors import UsageError

WAIT_S = 30.0  # for anything the relay does at once, on a loaded machine
KEY = b"\x01\x02\x03\x04"
TOKEN = "the-run-s-token"
LISTED = "https://listed.example"  # the guard fixture's --foxglove-origin
UPGRADE = (b"Upgrade: websocket\r\n"
           b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
           b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n")
SUBSCRIBE = json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 1}]})


def frame(payload: bytes | str, opcode: int = 0x1, fin: bool = True, rsv: int = 0) -> bytes:
    """A masked client frame."""
    if isinstance(payload, str):
        payload = payload.encode()
    length = len(payload)
    head = bytes([(0x80 if fin else 0) | rsv | opcode])
    if length < 126:
        head += bytes([0x80 | length])
    elif length < 1 << 16:
        head += bytes([0x80 | 126]) + struct.pack(">H", length)
    else:
        head += bytes([0x80 | 127]) + struct.pack(">Q", length)
    return head + KEY + bytes(b ^ KEY[i % 4] for i, b in enumerate(payload))


class Echo:
    """The SDK's server's stand-in: sends back what each connection sends, and keeps the
    first bytes of each (the handshake as forwarded)."""

    def __init__(self):
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.received: list[bytes] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                sock, _ = self.listener.accept()
            except OSError:
                return
            threading.Thread(target=self._echo, args=(sock,), daemon=True).start()

    def _echo(self, sock):
        with sock:
            first = True
            try:
                while data := sock.recv(65536):
                    if first:
                        self.received.append(data)
                        first = False
                    sock.sendall(data)
            except OSError:
                pass

    def close(self):
        self.listener.shutdown(socket.SHUT_RDWR)
        self.listener.close()


def _relay_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("foxglove-guard-")]


def _until(condition, what: str):
    deadline = time.monotonic() + WAIT_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {WAIT_S} s: {what}")
        time.sleep(0.01)


@pytest.fixture
def escaped(monkeypatch):
    """Exceptions that escaped a thread."""
    found = []
    monkeypatch.setattr(threading, "excepthook", lambda args: found.append(args.exc_value))
    return found


@pytest.fixture
def echo():
    server = Echo()
    yield server
    server.close()


@pytest.fixture
def guard(escaped, echo):
    before = len(_relay_threads())
    relay = FrameGuard("127.0.0.1", 0, echo.port, TOKEN, [LISTED])
    yield relay
    relay.close()
    _until(lambda: len(_relay_threads()) <= before, "the relay's client threads end")
    assert not escaped


def handshake(port: int, *headers: bytes, target: bytes = b"/",
              host: bytes | None = None) -> bytes:
    """An upgrade request to the relay on ``port`` (its Host, unless ``host``), with
    ``headers`` (lines) after the Host."""
    host = b"127.0.0.1:%d" % port if host is None else host
    return (b"GET " + target + b" HTTP/1.1\r\nHost: " + host + b"\r\n" + UPGRADE
            + b"".join(line + b"\r\n" for line in headers) + b"\r\n")


def connect(guard: FrameGuard, request: bytes | None = None) -> socket.socket:
    """A connection to ``guard`` that has sent ``request`` (default: a good handshake)."""
    sock = socket.create_connection(("127.0.0.1", guard.port))
    sock.settimeout(WAIT_S)
    sock.sendall(handshake(guard.port) if request is None else request)
    return sock


def send_bad(sock: socket.socket, data: bytes) -> None:
    """``data`` to the relay, which may cut the connection before it has all of it."""
    try:
        sock.sendall(data)
    except (BrokenPipeError, ConnectionResetError):
        pass


def read_until_closed(sock: socket.socket) -> bytes:
    """What the relay sent until it closed the connection."""
    received = bytearray()
    with sock:
        try:
            while data := sock.recv(65536):
                received += data
        except ConnectionResetError:
            pass
    return bytes(received)


def assert_refused(guard: FrameGuard, sock: socket.socket, reason: str) -> bytes:
    """The client is cut, the reason counted once, and a good client is served after."""
    received = read_until_closed(sock)
    _until(lambda: guard.refused == {reason: 1}, f"{reason!r} counted: {guard.refused}")
    assert_served(guard)
    return received


def read_at_least(sock: socket.socket, count: int) -> bytes:
    received = b""
    while len(received) < count:
        data = sock.recv(65536)
        assert data, f"closed after {received!r}"
        received += data
    return received


def assert_served(guard: FrameGuard) -> None:
    good = connect(guard)
    with good:
        message = frame(SUBSCRIBE)
        good.sendall(message)
        expected = handshake(guard.port) + message
        assert read_at_least(good, len(expected)) == expected


# -- one test per defect the review found ------------------------------------------------
def test_a_good_client_is_relayed_both_ways(guard):
    assert_served(guard)
    assert guard.refused == {} and guard.clients == 1


def test_endless_empty_fragments_are_refused(guard):
    bad = connect(guard)
    send_bad(bad, frame("{", fin=False)
                + frame(b"", opcode=0x0, fin=False) * (ws_guard.MAX_FRAGMENTS + 10))
    assert_refused(guard, bad, "too many fragments")


def test_a_message_over_the_limit_in_fragments_is_refused(guard):
    bad = connect(guard)
    part = "x" * (ws_guard.MAX_MESSAGE // 4)
    send_bad(bad, frame(part, fin=False) + frame(part, opcode=0x0, fin=False) * 4)
    assert_refused(guard, bad, "oversized message")


def test_unmasking_is_the_xor_of_the_repeated_mask():
    payload = os.urandom(70_001)
    assert ws_guard.unmask(KEY, payload) == bytes(b ^ KEY[i % 4] for i, b in enumerate(payload))
    assert ws_guard.unmask(KEY, b"") == b""


def test_a_flood_of_messages_is_refused(guard):
    bad = connect(guard)
    # sent at once: the relay would have to take 10 s over them to stay within the rate
    send_bad(bad, frame(SUBSCRIBE) * (10 * ws_guard.MAX_FRAMES_PER_S))
    assert_refused(guard, bad, "too many frames")


def test_deeply_nested_json_is_refused_not_a_dead_thread(guard, escaped):
    bad = connect(guard)
    send_bad(bad, frame(b"[" * 60_000))
    assert_refused(guard, bad, "garbage message (not JSON)")
    assert not escaped


def test_the_handshake_has_one_deadline_not_one_per_read(guard, monkeypatch):
    monkeypatch.setattr(ws_guard, "HANDSHAKE_TIMEOUT_S", 0.5)
    slow = connect(guard, b"GET / HTTP/1.1\r\nX-Slow: ")
    slow.settimeout(0.1)  # a byte every 0.1 s: each read on time, the whole never
    start = time.monotonic()
    with slow:
        while True:
            assert time.monotonic() - start < WAIT_S, "still connected"
            try:
                slow.sendall(b"a")
                if slow.recv(1) == b"":
                    break
            except TimeoutError:
                continue
            except (BrokenPipeError, ConnectionResetError):
                break
    _until(lambda: guard.refused == {"no handshake": 1}, "counted")
    assert_served(guard)


def test_the_port_is_taken_again_after_a_run_whose_clients_were_cut():
    echo = Echo()
    first = FrameGuard("127.0.0.1", 0, echo.port)
    port = first.port
    client = socket.create_connection(("127.0.0.1", port))
    client.sendall(handshake(port))
    client.settimeout(WAIT_S)
    assert client.recv(65536)  # relayed: the connection is up
    first.close()  # the relay closes first: its side of the connection is in TIME_WAIT
    read_until_closed(client)
    again = FrameGuard("127.0.0.1", port, echo.port)
    try:
        assert again.port == port
        assert_served(again)
    finally:
        again.close()
        echo.close()


def test_a_port_another_socket_listens_on_is_still_refused_in_one_line():
    with socket.socket() as taken:
        taken.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # even so
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(UsageError) as refused:
            FrameGuard("127.0.0.1", port, 1)
    assert str(refused.value) == f"--foxglove {port}: port {port} on 127.0.0.1 is in use"


def test_close_ends_the_accept_thread():
    echo = Echo()
    before = {t for t in threading.enumerate() if t.name == "foxglove-guard"}
    relay = FrameGuard("127.0.0.1", 0, echo.port)
    (accepting,) = {t for t in threading.enumerate() if t.name == "foxglove-guard"} - before
    relay.close()
    accepting.join(WAIT_S)
    echo.close()
    assert not accepting.is_alive()


@pytest.mark.parametrize("bad_frame, reason", [
    (frame(b"x" * 126, opcode=0x9), "garbage frame (control)"),  # a ping over 125 bytes
    (frame(b"", opcode=0x9, fin=False), "garbage frame (control)"),  # a fragmented ping
    (frame(SUBSCRIBE, rsv=0x40), "garbage frame (reserved bits)"),  # RSV1: "compressed"
    (frame(SUBSCRIBE, opcode=0x3), "garbage frame (opcode)"),  # reserved opcode
    (frame(SUBSCRIBE, opcode=0xB), "garbage frame (opcode)"),  # reserved control opcode
], ids=["long ping", "fragmented ping", "rsv1", "opcode 3", "opcode 11"])
def test_a_malformed_frame_is_refused(guard, bad_frame, reason):
    bad = connect(guard)
    send_bad(bad, bad_frame)
    assert_refused(guard, bad, reason)


def test_a_good_ping_passes(guard):
    client = connect(guard)
    with client:
        ping = frame(b"hello", opcode=0x9)
        client.sendall(ping)
        expected = handshake(guard.port) + ping
        assert read_at_least(client, len(expected)) == expected
    assert guard.refused == {}


def test_compression_is_not_negotiated_past_the_relay(guard, echo):
    client = connect(guard, handshake(guard.port,
                                      b"Sec-WebSocket-Extensions: permessage-deflate"))
    with client:  # the server's echo: the handshake as the server got it
        expected = handshake(guard.port)
        assert read_at_least(client, len(expected)) == expected
    assert b"permessage-deflate" not in b"".join(echo.received)


# -- who may connect: Host, Origin, token (ws_guard.Admission) -----------------------------
def assert_let_in(guard: FrameGuard, echo: Echo, request: bytes, forwarded: bytes) -> None:
    """``request`` reaches the server as ``forwarded`` and the connection is relayed."""
    client = connect(guard, request)
    with client:
        assert read_at_least(client, len(forwarded)) == forwarded
    assert guard.refused == {}
    assert forwarded in echo.received


def assert_told(guard: FrameGuard, request: bytes, reason: str, status: bytes) -> bytes:
    """``request`` is answered ``status`` with the reason, counted, and never reaches the
    server; the reason's body is returned."""
    received = assert_refused(guard, connect(guard, request), reason)
    head, _, body = received.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 " + status + b" ")
    assert body.decode().startswith(reason + ": ")
    return body


@pytest.mark.parametrize("origin", [
    b"null",  # a sandboxed frame of any page (and perhaps Foxglove's desktop app)
    b"file://",
    b"https://evil.example",
    b"http://127.0.0.1:8080",  # another server of this host
    b"https://app.foxglove.dev",  # Foxglove's web app: a page too; with the token or listed
    b"https://listed.example.evil.example",
])
def test_a_page_without_the_token_from_an_origin_not_listed_gets_403(guard, echo, origin):
    body = assert_told(guard, handshake(guard.port, b"Origin: " + origin),
                       "origin not allowed", b"403")
    assert b"--foxglove-origin" in body and b"token" in body
    assert len(echo.received) == 1  # assert_served's: the refused one never reached it


@pytest.mark.parametrize("origin", [b"null", b"https://app.foxglove.dev"])
def test_a_page_with_the_right_token_is_let_in_and_the_token_goes_no_further(
        guard, echo, origin):
    request = handshake(guard.port, b"Origin: " + origin,
                        target=b"/?token=" + TOKEN.encode())
    assert_let_in(guard, echo, request, handshake(guard.port, b"Origin: " + origin))
    assert not any(TOKEN.encode() in data for data in echo.received)


@pytest.mark.parametrize("origin", [LISTED.encode(), b"HTTPS://Listed.Example"])
def test_a_page_from_a_listed_origin_is_let_in_without_the_token(guard, echo, origin):
    request = handshake(guard.port, b"Origin: " + origin)
    assert_let_in(guard, echo, request, request)


@pytest.mark.parametrize("headers", [[b"Origin: null"], []], ids=["page", "native"])
@pytest.mark.parametrize("target", [b"/?token=not-it", b"/?token=", b"/?token=" + TOKEN.encode()
                                    + b"&token=" + TOKEN.encode()])
def test_a_wrong_token_is_refused_with_or_without_an_origin(guard, target, headers):
    assert_told(guard, handshake(guard.port, *headers, target=target), "wrong token", b"403")


def test_a_native_client_without_an_origin_needs_no_token(guard, echo):
    assert_let_in(guard, echo, handshake(guard.port), handshake(guard.port))


@pytest.mark.parametrize("host", [b"evil.example:%d", b"127.0.0.1", b"127.0.0.1:1",
                                  b"127.0.0.2:%d", b"[::2]:%d", b"10.0.0.1:%d", b""])
def test_a_host_not_the_address_bound_gets_421(guard, echo, host):
    """Against DNS rebinding: a page whose name was made to resolve to 127.0.0.1 sends its
    name, with the token too if it had one."""
    host = host.replace(b"%d", str(guard.port).encode())
    body = assert_told(guard, handshake(guard.port, target=b"/?token=" + TOKEN.encode(),
                                        host=host), "host not allowed", b"421")
    assert f"127.0.0.1:{guard.port}".encode() in body
    assert len(echo.received) == 1  # assert_served's: the refused one never reached it


def test_two_host_headers_or_none_get_421(guard):
    two = handshake(guard.port, b"Host: evil.example:%d" % guard.port)
    assert_told(guard, two, "host not allowed", b"421")
    guard.refused.clear()
    none = handshake(guard.port).replace(b"Host: 127.0.0.1:%d\r\n" % guard.port, b"")
    assert_told(guard, none, "host not allowed", b"421")


@pytest.mark.parametrize("host", [b"127.0.0.1:%d", b"localhost:%d", b"LocalHost:%d",
                                  b"[::1]:%d"])
def test_the_loopback_names_with_the_port_are_let_in(guard, echo, host):
    request = handshake(guard.port, host=host.replace(b"%d", str(guard.port).encode()))
    assert_let_in(guard, echo, request, request)


def test_each_refusal_is_one_line_in_the_log_and_a_flood_is_counted_only(
        guard, caplog, monkeypatch):
    monkeypatch.setattr(ws_guard, "MAX_LOGGED_PER_REASON", 2)
    caplog.set_level(logging.WARNING, logger=ws_guard.LOG.name)
    for _ in range(3):
        read_until_closed(connect(guard, handshake(guard.port, b"Origin: null")))
    _until(lambda: guard.refused == {"origin not allowed": 3}, "counted")
    lines = [r.getMessage() for r in caplog.records if r.name == ws_guard.LOG.name]
    assert len(lines) == 2 and all("\n" not in line for line in lines)
    assert lines[0].startswith("refused a client from 127.0.0.1:")
    assert "origin not allowed: Origin 'null'" in lines[0]
    assert lines[1].endswith("(further ones counted only)")


def test_admission_by_the_address_bound():
    """A named or other address answers to itself only; a wildcard to any IP address
    (rebinding needs a name) and localhost, never to a name."""
    def host_refused(admission, host):
        try:
            admission.check("/", [host], [])
        except Refused as refused:
            assert str(refused) == "host not allowed"
            return True
        return False

    lan = Admission("192.168.1.5", 8765)
    assert not host_refused(lan, "192.168.1.5:8765")
    assert host_refused(lan, "localhost:8765") and host_refused(lan, "192.168.1.6:8765")
    anywhere = Admission("0.0.0.0", 8765)
    for host in ("192.168.1.5:8765", "[fe80::1]:8765", "localhost:8765"):
        assert not host_refused(anywhere, host)
    assert host_refused(anywhere, "evil.example:8765")
    named = Admission("robot.local", 8765)
    assert not host_refused(named, "Robot.Local:8765")
    assert host_refused(named, "127.0.0.1:8765")
    ipv6 = Admission("::1", 8765)
    assert not host_refused(ipv6, "[::1]:8765") and not host_refused(ipv6, "localhost:8765")


def test_without_a_token_no_page_connects_but_from_a_listed_origin():
    admission = Admission("127.0.0.1", 8765, None, ["null"])
    with pytest.raises(Refused, match="wrong token"):
        admission.check("/?token=", ["127.0.0.1:8765"], ["https://evil.example"])
    with pytest.raises(Refused, match="origin not allowed"):
        admission.check("/", ["127.0.0.1:8765"], ["https://evil.example"])
    assert admission.check("/ws", ["127.0.0.1:8765"], ["null"]) == "/ws"


def test_the_url_printed_and_the_origins_a_user_lists():
    assert view_url("127.0.0.1", 8765, "abc") == "ws://127.0.0.1:8765/?token=abc"
    assert view_url("::1", 8765, "abc") == "ws://[::1]:8765/?token=abc"
    assert len(ws_guard.new_token()) >= 43 and ws_guard.new_token() != ws_guard.new_token()
    assert normalize_origin("https://App.Foxglove.dev/") == "https://app.foxglove.dev"
    assert normalize_origin("http://localhost:3000") == "http://localhost:3000"
    assert normalize_origin("null") == "null" and normalize_origin("file:///") == "file://"
    for bad in ("app.foxglove.dev", "https://app.foxglove.dev/studio", "https://a/?q=1",
                "https://user@a", "", "*"):
        with pytest.raises(UsageError, match="--foxglove-origin .*expected an origin"):
            normalize_origin(bad)
    with pytest.raises(UsageError, match="--foxglove-origin"):  # before the port is bound
        FrameGuard("127.0.0.1", 0, 1, origins=["https://a/b"])

def test_too_many_header_lines_are_refused(guard):
    bad = connect(guard, handshake(guard.port, *[b"X: y"] * (ws_guard.MAX_HEADER_LINES + 1)))
    assert_refused(guard, bad, "too many header lines")


def test_an_oversized_handshake_is_refused(guard):
    bad = connect(guard, handshake(guard.port, b"X: " + b"y" * ws_guard.MAX_HANDSHAKE))
    assert_refused(guard, bad, "oversized handshake")
