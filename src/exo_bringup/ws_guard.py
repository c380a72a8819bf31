"""The live view's front door: a TCP relay that reads what each Foxglove client sends,
disconnects a client that sends anything the server's protocol does not take, and counts
it.

The Foxglove SDK's server answers a malformed message with a status message and keeps
the client; it drops only frames past 16 MiB. This relay listens on the public address
and passes each connection on to the SDK's server, which listens on an ephemeral
loopback port: the server's bytes go back untouched (one copy, no parsing), and the
client's are read frame by frame (RFC 6455) and passed on only when they are a
handshake of at most MAX_HANDSHAKE bytes, then masked frames, no message longer than
MAX_MESSAGE, text messages that are JSON objects with an ``op`` the server's
capabilities take (CLIENT_OPS), and control frames. Anything else (a binary message:
no capability here takes one; garbage; an oversized frame; no handshake within
HANDSHAKE_TIMEOUT_S; a client beyond MAX_CLIENTS) closes both sides at once and is
counted by reason (:attr:`FrameGuard.refused`). Closing the clients' sockets also
lets the SDK's server stop at once: a subscribed client that no longer reads otherwise
holds its stop.
"""
from __future__ import annotations

import json
import socket
import threading

from exo_common.errors import UsageError

MAX_HANDSHAKE = 16 * 1024  # bytes of the HTTP upgrade request
MAX_MESSAGE = 64 * 1024  # bytes of one client message (a subscription to every topic: ~1 KiB)
MAX_CLIENTS = 16  # at once; each has two threads here and a queue in the server
HANDSHAKE_TIMEOUT_S = 10.0
# what a client may send with the Parameters and Time capabilities (ws-protocol)
CLIENT_OPS = frozenset({"subscribe", "unsubscribe", "getParameters", "setParameters",
                        "subscribeParameterUpdates", "unsubscribeParameterUpdates"})
_CONTROL = {0x8, 0x9, 0xA}  # close, ping, pong
_TEXT, _CONTINUATION, _BINARY = 0x1, 0x0, 0x2


class Refused(Exception):
    """What a client sent that ends its connection; the message is the reason."""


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

    def handshake(self) -> bytes:
        """The client's HTTP upgrade request, up to its blank line."""
        while (end := self.buffer.find(b"\r\n\r\n")) < 0:
            if len(self.buffer) > MAX_HANDSHAKE:
                raise Refused("oversized handshake")
            self._fill()
        if end + 4 > MAX_HANDSHAKE:
            raise Refused("oversized handshake")
        if not self.buffer.startswith(b"GET "):
            raise Refused("garbage handshake")
        return self.exactly(end + 4)


def read_frame(reader: _Reader) -> tuple[bool, int, bytes, bytes]:
    """(fin, opcode, unmasked payload, the frame's bytes as received) of the next frame;
    Refused for an unmasked or oversized one."""
    _receive = reader.exactly
    head = _receive(2)
    fin, opcode = bool(head[0] & 0x80), head[0] & 0x0F
    if head[0] & 0x70:
        raise Refused("garbage frame (reserved bits)")
    if not head[1] & 0x80:
        raise Refused("garbage frame (unmasked)")
    length = head[1] & 0x7F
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
    payload = bytes(b ^ mask[i % 4] for i, b in enumerate(masked))
    return fin, opcode, payload, head + extended + mask + masked


def check_message(opcode: int, payload: bytes) -> None:
    """Refused unless ``payload`` is a message the server takes."""
    if opcode == _BINARY:
        raise Refused("binary message")
    try:
        message = json.loads(payload)
    except (UnicodeDecodeError, ValueError):
        raise Refused("garbage message (not JSON)") from None
    if not isinstance(message, dict) or message.get("op") not in CLIENT_OPS:
        raise Refused("garbage message (no op the server takes)")


class FrameGuard:
    """Listens on (``host``, ``port``) and relays each client to the server on
    ``upstream_port`` (loopback), as the module says. UsageError when the port is in use.
    """

    def __init__(self, host: str, port: int, upstream_port: int):
        self.upstream_port = upstream_port
        self.refused: dict[str, int] = {}
        self.clients = 0  # connections accepted
        self._lock = threading.Lock()
        self._sockets: set[socket.socket] = set()
        self._listener = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        try:
            self._listener.bind((host, port))
        except OSError as err:
            self._listener.close()
            raise UsageError(f"--foxglove {port}: port {port} on {host} is in use"
                             if err.errno == 98 else f"--foxglove {port}: {host}: {err}") \
                from None
        self._listener.listen(8)
        self.port = self._listener.getsockname()[1]
        self._closed = False
        threading.Thread(target=self._accept, name="foxglove-guard", daemon=True).start()

    def close(self) -> None:
        """Stop listening and cut every connection (the SDK's server then stops at once)."""
        with self._lock:
            self._closed = True
            sockets = list(self._sockets)
        self._listener.close()
        for sock in sockets:
            _cut(sock)

    # -- inside ----------------------------------------------------------------------
    def _accept(self) -> None:
        while True:
            try:
                client, _address = self._listener.accept()
            except OSError:
                return  # closed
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
                if self._closed:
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
            client.settimeout(HANDSHAKE_TIMEOUT_S)
            try:
                handshake = reader.handshake()
            except TimeoutError:
                raise Refused("no handshake") from None
            client.settimeout(None)
            upstream.sendall(handshake)
            parts, opcode = [], None
            while True:
                fin, frame_opcode, payload, raw = read_frame(reader)
                if frame_opcode in _CONTROL:
                    upstream.sendall(raw)
                    continue
                if frame_opcode not in (_TEXT, _BINARY, _CONTINUATION) or (
                        (frame_opcode == _CONTINUATION) != (opcode is not None)):
                    raise Refused("garbage frame (opcode)")
                opcode = frame_opcode if opcode is None else opcode
                parts.append((payload, raw))
                if sum(len(p) for p, _ in parts) > MAX_MESSAGE:
                    raise Refused("oversized frame")
                if fin:
                    check_message(opcode, b"".join(p for p, _ in parts))
                    upstream.sendall(b"".join(r for _, r in parts))
                    parts, opcode = [], None
        except Refused as reason:
            self._count(str(reason))
        except (EOFError, OSError):
            pass  # the client or the server went away
        self._end(client, upstream)

    def _to_client(self, upstream: socket.socket, client: socket.socket) -> None:
        try:
            while True:
                data = upstream.recv(65536)
                if not data:
                    break
                client.sendall(data)
        except OSError:
            pass
        self._end(client, upstream)

    def _count(self, reason: str) -> None:
        with self._lock:
            self.refused[reason] = self.refused.get(reason, 0) + 1

    def _end(self, *sockets: socket.socket) -> None:
        with self._lock:
            self._sockets.difference_update(sockets)
        for sock in sockets:
            _cut(sock)


def _cut(sock: socket.socket) -> None:
    """Shut a socket both ways (wakes a thread blocked on it) and close it."""
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
