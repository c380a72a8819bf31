"""The live view's relay (exo_bringup.ws_guard) alone, in front of an echo server: what a
client sends is refused and counted, or reaches the server (and comes back)."""
import json
import os
import socket
import struct
import threading
import time

import pytest

from exo_bringup import ws_guard
from exo_bringup.ws_guard import FrameGuard
from exo_common.errors import UsageError

WAIT_S = 30.0  # for anything the relay does at once, on a loaded machine
KEY = b"\x01\x02\x03\x04"
HANDSHAKE = (b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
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
    relay = FrameGuard("127.0.0.1", 0, echo.port)
    yield relay
    relay.close()
    _until(lambda: len(_relay_threads()) <= before, "the relay's client threads end")
    assert not escaped


def connect(guard: FrameGuard, handshake: bytes = HANDSHAKE + b"\r\n") -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", guard.port))
    sock.settimeout(WAIT_S)
    if handshake:
        sock.sendall(handshake)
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
        expected = HANDSHAKE + b"\r\n" + message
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
    client.sendall(HANDSHAKE + b"\r\n")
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
        expected = HANDSHAKE + b"\r\n" + ping
        assert read_at_least(client, len(expected)) == expected
    assert guard.refused == {}


def test_compression_is_not_negotiated_past_the_relay(guard, echo):
    client = connect(guard, HANDSHAKE + b"Sec-WebSocket-Extensions: permessage-deflate\r\n\r\n")
    with client:  # the server's echo: the handshake as the server got it
        assert read_at_least(client, len(HANDSHAKE) + 2) == HANDSHAKE + b"\r\n"
    assert b"permessage-deflate" not in b"".join(echo.received)


@pytest.mark.parametrize("origin", [b"https://evil.example", b"http://127.0.0.1:8080",
                                    b"https://app.foxglove.dev.evil.example"])
def test_a_page_from_another_origin_gets_403_and_is_counted(guard, origin):
    bad = connect(guard, HANDSHAKE + b"Origin: " + origin + b"\r\n\r\n")
    received = assert_refused(guard, bad, "origin not allowed")
    assert received.startswith(b"HTTP/1.1 403 ")


@pytest.mark.parametrize("origin", [b"https://app.foxglove.dev", b"https://studio.foxglove.dev",
                                    b"file://", b"null"])
def test_foxglove_s_own_origins_are_let_in(guard, origin):
    request = HANDSHAKE + b"Origin: " + origin + b"\r\n\r\n"
    client = connect(guard, request)
    with client:
        assert read_at_least(client, len(request)) == request
    assert guard.refused == {}


def test_too_many_header_lines_are_refused(guard):
    bad = connect(guard, HANDSHAKE + b"X: y\r\n" * (ws_guard.MAX_HEADER_LINES + 1) + b"\r\n")
    assert_refused(guard, bad, "too many header lines")


def test_an_oversized_handshake_is_refused(guard):
    bad = connect(guard, HANDSHAKE + b"X: " + b"y" * ws_guard.MAX_HANDSHAKE + b"\r\n\r\n")
    assert_refused(guard, bad, "oversized handshake")
