"""The live view's front door: a TCP relay that reads what each Foxglove client sends,
disconnects a client that sends anything the server's protocol does not take, and counts
it.

The Foxglove SDK's server answers a malformed message with a status message and keeps
the client; it drops only frames past 16 MiB. This relay listens on the public address
and passes each connection on to the SDK's server, which listens on an ephemeral
loopback port: the server's bytes go back untouched (one copy, no parsing), and the
client's are read frame by frame (RFC 6455) and passed on only when they are a
handshake of at most MAX_HANDSHAKE bytes and MAX_HEADER_LINES lines, from no Origin or
one of ALLOWED_ORIGINS (a web page elsewhere gets 403), its Sec-WebSocket-Extensions left
out (so no compression hides the frames from these checks), then masked frames with no
reserved bit and a known opcode, messages of at most MAX_MESSAGE bytes in at most
MAX_FRAGMENTS frames, text messages that are JSON objects with an ``op`` the server's
capabilities take (CLIENT_OPS), control frames as RFC 6455 5.5 has them, and at most
MAX_FRAMES_PER_S frames a second. Anything else (a binary message: no capability here
takes one; garbage; an oversized frame; no handshake within HANDSHAKE_TIMEOUT_S; a client
beyond MAX_CLIENTS) closes both sides at once and is counted by reason
(:attr:`FrameGuard.refused`). Closing the clients' sockets also lets the SDK's server stop
at once: a subscribed client that no longer reads otherwise holds its stop.
"""
from __future__ import annotations

import errno
import json
import socket
import threading
import time

from exo_common.errors import UsageError

MAX_HANDSHAKE = 16 * 1024  # bytes of the HTTP upgrade request
MAX_HEADER_LINES = 64  # of the upgrade request (Foxglove's: about 10)
MAX_MESSAGE = 64 * 1024  # bytes of one client message (a subscription to every topic: ~1 KiB)
MAX_FRAGMENTS = 64  # frames of one message (Foxglove sends each message in one)
MAX_CONTROL_PAYLOAD = 125  # RFC 6455 5.5
# frames a second, sustained and in a burst; Foxglove sends a few (subscriptions, parameters)
MAX_FRAMES_PER_S = 100
MAX_CLIENTS = 16  # at once; each has two threads here and a queue in the server
HANDSHAKE_TIMEOUT_S = 10.0  # for the whole upgrade request
ACCEPT_BACKOFF_S = 0.1  # after a failed accept (out of descriptors, an aborted connection)
# what a browser page may connect from: Foxglove's web app; the desktop app sends none,
# "file://" or "null" (native clients send none)
ALLOWED_ORIGINS = frozenset({b"https://app.foxglove.dev", b"https://studio.foxglove.dev",
                             b"file://", b"null"})
FORBIDDEN = b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
# what a client may send with the Parameters and Time capabilities (ws-protocol)
CLIENT_OPS = frozenset({"subscribe", "unsubscribe", "getParameters", "setParameters",
                        "subscribeParameterUpdates", "unsubscribeParameterUpdates"})
_CONTROL = {0x8, 0x9, 0xA}  # close, ping, pong
_TEXT, _CONTINUATION, _BINARY = 0x1, 0x0, 0x2
_OPCODES = _CONTROL | {_TEXT, _CONTINUATION, _BINARY}


class Refused(Exception):
    """What a client sent that ends its connection; the message is the reason, and
    ``response`` what the client is told first (HTTP), if anything."""

    def __init__(self, reason: str, response: bytes = b""):
        super().__init__(reason)
        self.response = response


class _Reader:
    """A socket's bytes read exactly as asked for (what a read took beyond is kept)."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.buffer = bytearray()

    def _fill(self) -> None:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise EOFError
        self.buffer += chunk

    def exactly(self, count: int) -> bytes:
        while len(self.buffer) < count:
            self._fill()
        data = bytes(self.buffer[:count])
        del self.buffer[:count]
        return data

    def handshake(self, timeout: float) -> bytes:
        """The client's HTTP upgrade request, up to its blank line, all of it within
        ``timeout`` seconds (TimeoutError): a deadline per read would let a client that
        sends a byte now and then hold its slot for ever."""
        deadline = time.monotonic() + timeout
        while (end := self.buffer.find(b"\r\n\r\n")) < 0:
            if len(self.buffer) > MAX_HANDSHAKE:
                raise Refused("oversized handshake")
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            self.sock.settimeout(left)
            self._fill()
        self.sock.settimeout(None)
        if end + 4 > MAX_HANDSHAKE:
            raise Refused("oversized handshake")
        if not self.buffer.startswith(b"GET "):
            raise Refused("garbage handshake")
        return self.exactly(end + 4)


def upgrade_request(handshake: bytes) -> bytes:
    """What of the client's upgrade request goes to the server: all but its
    Sec-WebSocket-Extensions (compressed frames could not be checked). Refused for too
    many header lines, a line that is no header or an Origin not allowed (403)."""
    request_line, *headers = handshake[:-4].split(b"\r\n")
    if len(headers) > MAX_HEADER_LINES:
        raise Refused("too many header lines")
    kept = [request_line]
    for line in headers:
        name, colon, value = line.partition(b":")
        name = name.strip().lower()
        if not colon or not name:
            raise Refused("garbage handshake")
        if name == b"origin" and value.strip().lower() not in ALLOWED_ORIGINS:
            raise Refused("origin not allowed", FORBIDDEN)
        if name != b"sec-websocket-extensions":
            kept.append(line)
    return b"\r\n".join(kept) + b"\r\n\r\n"


def unmask(mask: bytes, masked: bytes) -> bytes:
    """``masked`` XOR the 4-byte ``mask`` repeated, as one integer (a Python loop per byte
    costs ~12x as much, holding the GIL)."""
    count = len(masked)
    key = (mask * (count // 4 + 1))[:count]
    return (int.from_bytes(masked, "big") ^ int.from_bytes(key, "big")).to_bytes(count, "big")


def read_frame(reader: _Reader) -> tuple[bool, int, bytes, bytes]:
    """(fin, opcode, unmasked payload, the frame's bytes as received) of the next frame;
    Refused for an unmasked, oversized or otherwise malformed one."""
    _receive = reader.exactly
    head = _receive(2)
    fin, opcode = bool(head[0] & 0x80), head[0] & 0x0F
    if head[0] & 0x70:  # no extension is negotiated (upgrade_request)
        raise Refused("garbage frame (reserved bits)")
    if opcode not in _OPCODES:
        raise Refused("garbage frame (opcode)")
    if not head[1] & 0x80:
        raise Refused("garbage frame (unmasked)")
    length = head[1] & 0x7F
    if opcode in _CONTROL and (not fin or length > MAX_CONTROL_PAYLOAD):
        raise Refused("garbage frame (control)")
    extended = b""
    if length == 126:
        extended = _receive(2)
    elif length == 127:
        extended = _receive(8)
    if extended:
        length = int.from_bytes(extended, "big")
    if length > MAX_MESSAGE:
        raise Refused("oversized frame")
    mask = _receive(4)
    masked = _receive(length)
    return fin, opcode, unmask(mask, masked), head + extended + mask + masked


def check_message(opcode: int, payload: bytes) -> None:
    """Refused unless ``payload`` is a message the server takes."""
    if opcode == _BINARY:
        raise Refused("binary message")
    try:
        message = json.loads(payload)
    except (UnicodeDecodeError, ValueError, RecursionError):  # RecursionError: deep nesting
        raise Refused("garbage message (not JSON)") from None
    if not isinstance(message, dict) or message.get("op") not in CLIENT_OPS:
        raise Refused("garbage message (no op the server takes)")


class _Rate:
    """A token bucket: at most ``rate`` events a second, ``rate`` at once."""

    def __init__(self, rate: float):
        self.rate, self.tokens, self.last = rate, rate, time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.rate, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens < 1:
            return False
        self.tokens -= 1
        return True


class FrameGuard:
    """Listens on (``host``, ``port``; 0: any free port, then :attr:`port`) and relays
    each client to the server on ``upstream_port`` (loopback), as the module says.
    UsageError when the port is in use.
    """

    def __init__(self, host: str, port: int, upstream_port: int):
        self.upstream_port = upstream_port
        self.refused: dict[str, int] = {}
        self.clients = 0  # connections accepted
        self._lock = threading.Lock()
        self._sockets: set[socket.socket] = set()
        self._listener = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        # a run just ended leaves its connections in TIME_WAIT on the port; Linux still
        # refuses a port another socket listens on
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError as err:
            self._listener.close()
            raise UsageError(f"--foxglove {port}: port {port} on {host} is in use"
                             if err.errno == errno.EADDRINUSE
                             else f"--foxglove {port}: {host}: {err}") from None
        self._listener.listen(8)
        self.port = self._listener.getsockname()[1]
        self._closed = threading.Event()
        threading.Thread(target=self._accept, name="foxglove-guard", daemon=True).start()

    def close(self) -> None:
        """Stop listening and cut every connection (the SDK's server then stops at once)."""
        with self._lock:
            self._closed.set()
            sockets = list(self._sockets)
        _cut(self._listener)  # the shutdown wakes the accept (a close alone does not)
        for sock in sockets:
            _cut(sock)

    # -- inside ----------------------------------------------------------------------
    def _accept(self) -> None:
        while True:
            try:
                client, _address = self._listener.accept()
            except OSError:
                if self._closed.is_set():
                    return
                # transient (an aborted connection, out of descriptors): the queue waits
                self._closed.wait(ACCEPT_BACKOFF_S)
                continue
            with self._lock:
                full = len(self._sockets) >= 2 * MAX_CLIENTS
            if full:
                self._count("too many clients")
                _cut(client)
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.upstream_port))
            except OSError:
                client.close()
                continue
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._closed.is_set():
                    client.close()
                    upstream.close()
                    return
                self.clients += 1
                self._sockets.update((client, upstream))
            threading.Thread(target=self._from_client, args=(client, upstream),
                             name="foxglove-guard-in", daemon=True).start()
            threading.Thread(target=self._to_client, args=(upstream, client),
                             name="foxglove-guard-out", daemon=True).start()

    def _from_client(self, client: socket.socket, upstream: socket.socket) -> None:
        reader = _Reader(client)
        try:
            try:
                handshake = reader.handshake(HANDSHAKE_TIMEOUT_S)
            except TimeoutError:
                raise Refused("no handshake") from None
            upstream.sendall(upgrade_request(handshake))
            rate = _Rate(MAX_FRAMES_PER_S)
            raws, payloads, size, opcode = [], [], 0, None
            while True:
                fin, frame_opcode, payload, raw = read_frame(reader)
                if not rate.take():
                    raise Refused("too many frames")
                if frame_opcode in _CONTROL:
                    upstream.sendall(raw)
                    continue
                if (frame_opcode == _CONTINUATION) != (opcode is not None):
                    raise Refused("garbage frame (opcode)")
                opcode = frame_opcode if opcode is None else opcode
                raws.append(raw)
                payloads.append(payload)
                size += len(raw)  # the frames' heads too: empty fragments are not free
                if size > MAX_MESSAGE:
                    raise Refused("oversized message")
                if len(raws) > MAX_FRAGMENTS:
                    raise Refused("too many fragments")
                if fin:
                    check_message(opcode, b"".join(payloads))
                    upstream.sendall(b"".join(raws))
                    raws, payloads, size, opcode = [], [], 0, None
        except Refused as reason:
            self._count(str(reason))
            if reason.response:
                _tell(client, reason.response)
        except (EOFError, OSError):
            pass  # the client or the server went away
        except Exception as err:  # a relay thread outlives no client: this one ends too
            self._count(f"relay error ({type(err).__name__})")
        finally:
            self._end(client, upstream)

    def _to_client(self, upstream: socket.socket, client: socket.socket) -> None:
        try:
            while data := upstream.recv(65536):
                client.sendall(data)
        except OSError:
            pass
        finally:
            self._end(client, upstream)

    def _count(self, reason: str) -> None:
        with self._lock:
            self.refused[reason] = self.refused.get(reason, 0) + 1

    def _end(self, *sockets: socket.socket) -> None:
        with self._lock:
            self._sockets.difference_update(sockets)
        for sock in sockets:
            _cut(sock)


def _tell(sock: socket.socket, data: bytes) -> None:
    """``data`` to a client about to be cut, if it still takes it."""
    try:
        sock.sendall(data)
    except OSError:
        pass


def _cut(sock: socket.socket) -> None:
    """Shut a socket both ways (wakes a thread blocked on it) and close it."""
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
