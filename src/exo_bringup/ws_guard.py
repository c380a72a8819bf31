"""The live view's front door: a TCP relay that reads what each Foxglove client sends,
disconnects a client that sends anything the server's protocol does not take, and counts
it.

The Foxglove SDK's server answers a malformed message with a status message and keeps
the client; it drops only frames past 16 MiB. This relay listens on the public address
and passes each connection on to the SDK's server, which listens on an ephemeral
loopback port: the server's bytes go back untouched (one copy, no parsing), and the
client's are read frame by frame (RFC 6455) and passed on only when they are a handshake
of at most MAX_HANDSHAKE bytes and MAX_HEADER_LINES lines that :class:`Admission` lets in
(the Host names the address bound; a request with an Origin, a browser's page, presents
the run's token or comes from a listed origin; else 403 or 421 with the reason), its
Sec-WebSocket-Extensions and its query left out (so no compression hides the frames from
these checks, and the token goes no further), then masked frames with no reserved bit
and a known opcode, messages of at most MAX_MESSAGE bytes in at most MAX_FRAGMENTS
frames, text messages that are JSON objects with an ``op`` the server's capabilities
take (CLIENT_OPS), control frames as RFC 6455 5.5 has them, and at most
MAX_FRAMES_PER_S frames a second. Anything else (a binary message: no capability here
takes one; garbage; an oversized frame; no handshake within HANDSHAKE_TIMEOUT_S; a client
beyond MAX_CLIENTS) closes both sides at once, is counted by reason
(:attr:`FrameGuard.refused`) and logged in one line (LOG). Closing the clients' sockets
also lets the SDK's server stop at once: a subscribed client that no longer reads
otherwise holds its stop.
"""
from __future__ import annotations

import errno
import hmac
import ipaddress
import json
import logging
import re
import secrets
import socket
import threading
import time
from urllib.parse import parse_qs, urlsplit

from exo_common.errors import UsageError

from .network import is_loopback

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
TOKEN_BYTES = 32  # of the per-run token a browser's page presents (43 characters)
# Host names a loopback server answers to; any other name may be a DNS rebinding
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "[::1]"})
# the refusals logged per reason; beyond, a flood of connections is counted only
MAX_LOGGED_PER_REASON = 100
SHOWN_CHARS = 80  # of a header value a refusal quotes
LOG = logging.getLogger("exo_bringup.foxglove")  # one line per refusal (exo run: logs/)
# what a client may send with the Parameters and Time capabilities (ws-protocol)
CLIENT_OPS = frozenset({"subscribe", "unsubscribe", "getParameters", "setParameters",
                        "subscribeParameterUpdates", "unsubscribeParameterUpdates"})
_CONTROL = {0x8, 0x9, 0xA}  # close, ping, pong
_TEXT, _CONTINUATION, _BINARY = 0x1, 0x0, 0x2
_OPCODES = _CONTROL | {_TEXT, _CONTINUATION, _BINARY}


class Refused(Exception):
    """What a client sent that ends its connection; the message is the reason (what is
    counted), ``detail`` what is logged after it, and ``response`` what the client is told
    first (HTTP), if anything."""

    def __init__(self, reason: str, response: bytes = b"", detail: str = ""):
        super().__init__(reason)
        self.response = response
        self.detail = detail

    @property
    def told(self) -> str:
        return f"{self}: {self.detail}" if self.detail else str(self)


def _http_refusal(status: str, reason: str) -> bytes:
    """An HTTP response refusing the upgrade, with ``reason`` as its body."""
    body = reason.encode() + b"\n"
    return (f"HTTP/1.1 {status}\r\nContent-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode() + body


def new_token() -> str:
    """A run's token: what a browser's page must present to connect (as Jupyter's)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def url_host(host: str) -> str:
    """``host`` as a URL and a Host header write it (an IPv6 address in brackets)."""
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return host.lower()
    return f"[{address}]" if address.version == 6 else str(address)


def view_url(host: str, port: int, token: str) -> str:
    """The URL a client opens: the server's address and the run's token."""
    return f"ws://{url_host(host)}:{port}/?token={token}"


def normalize_origin(text: str) -> str:
    """An origin as a browser sends it (``scheme://host[:port]``, lower case), ``file://``
    or ``null``; UsageError naming --foxglove-origin for anything else (a path, a query)."""
    origin = text.strip().lower().removesuffix("/")
    if origin in ("null", "file:/", "file://"):
        return "file://" if origin.startswith("file") else origin
    parts = urlsplit(origin)
    if (not re.fullmatch(r"[a-z][a-z0-9+.-]*", parts.scheme) or not parts.netloc
            or parts.path or parts.query or parts.fragment or "@" in parts.netloc
            or origin != f"{parts.scheme}://{parts.netloc}"):
        raise UsageError(f"--foxglove-origin {text!r}: expected an origin, scheme://host"
                         f"[:port] with no path (e.g. https://app.foxglove.dev), file:// "
                         f"or null")
    return origin


def _shown(value: str) -> str:
    """A header value quoted in a refusal: short, and its control characters escaped."""
    return repr(value[:SHOWN_CHARS] + ("..." if len(value) > SHOWN_CHARS else ""))


class Admission:
    """Who may open a connection, decided on the upgrade request before the server sees
    it. The Host header names the address bound (``host``, the loopback names when it is
    loopback, any IP address when it is a wildcard) with ``port``: a page whose name was
    made to resolve to this host (DNS rebinding) sends its own name. A request with an
    Origin (a browser's page: WebSockets have no CORS, so any page may try) presents the
    run's ``token`` in its query (``?token=...``) or comes from one of ``origins``; one
    without (a native client: ``websockets``, scripts, the SDK's tools) is
    let in. A token presented is always the run's. ``token`` None: no page connects but
    from ``origins``."""

    def __init__(self, host: str, port: int, token: str | None = None, origins=()):
        self.port = port
        self.token = token.encode() if token else None
        self.origins = frozenset(normalize_origin(origin) for origin in origins)
        try:
            self.any_address = ipaddress.ip_address(host.strip("[]")).is_unspecified
        except ValueError:  # a host name
            self.any_address = False
        self.hosts = {url_host(host)} | (LOOPBACK_HOSTS if is_loopback(host)
                                         or self.any_address else set())

    def check(self, target: str, hosts: list[str], origins: list[str]) -> str:
        """The request ``target`` to pass on (without its query: the token goes no
        further), given the request's Host and Origin header values; Refused with the
        reason (403, or 421 for a Host not this server's) otherwise."""
        self._check_host(hosts)
        parts = urlsplit(target)
        tokens = parse_qs(parts.query, keep_blank_values=True).get("token")
        if tokens is not None and not (
                self.token is not None and len(tokens) == 1
                and hmac.compare_digest(tokens[0].encode(), self.token)):
            raise _forbidden("wrong token", "the token is not this run's: open the URL "
                             "exo run printed (foxglove: ws://...?token=...)")
        if len(origins) > 1:
            raise _forbidden("origin not allowed", "more than one Origin header")
        origin = origins[0].strip().lower() if origins else None
        if origin is not None and tokens is None and origin not in self.origins:
            raise _forbidden("origin not allowed", f"Origin {_shown(origin)}: a page "
                             f"connects with the URL exo run printed (ws://...?token=...) "
                             f"or from an origin listed with --foxglove-origin URL")
        return (parts.path or "/") if parts.query else target

    def _check_host(self, hosts: list[str]) -> None:
        answers = " or ".join([f"{name}:{self.port}" for name in sorted(self.hosts)]
                              + ([f"any IP address of this host:{self.port}"]
                                 if self.any_address else []))
        if len(hosts) != 1:
            raise _misdirected(f"{len(hosts)} Host headers; this server answers to one "
                               f"Host: {answers}")
        host = hosts[0].strip().lower()
        match = re.fullmatch(r"(\[[0-9a-f:.]+\]|[^:\[\]]+):([0-9]{1,5})", host)
        if match is not None and int(match[2]) == self.port and (
                match[1] in self.hosts or self.any_address and _is_address(match[1])):
            return
        raise _misdirected(f"Host {_shown(host)}: this server answers to Host {answers}")


def _is_address(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


def _forbidden(reason: str, detail: str) -> Refused:
    return Refused(reason, _http_refusal("403 Forbidden", f"{reason}: {detail}"), detail)


def _misdirected(detail: str) -> Refused:
    reason = "host not allowed"
    return Refused(reason, _http_refusal("421 Misdirected Request", f"{reason}: {detail}"),
                   detail)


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


def upgrade_request(handshake: bytes, admission: Admission) -> bytes:
    """What of the client's upgrade request goes to the server: all but its
    Sec-WebSocket-Extensions (compressed frames could not be checked) and its query (the
    token). Refused for too many header lines, a line that is no header or what
    ``admission`` does not let in."""
    request_line, *headers = handshake[:-4].split(b"\r\n")
    if len(headers) > MAX_HEADER_LINES:
        raise Refused("too many header lines")
    words = request_line.split(b" ")
    if len(words) != 3 or not words[2].startswith(b"HTTP/"):
        raise Refused("garbage handshake")
    method, target, version = words
    kept = []
    values: dict[bytes, list[str]] = {b"host": [], b"origin": []}
    for line in headers:
        name, colon, value = line.partition(b":")
        name = name.strip().lower()
        if not colon or not name:
            raise Refused("garbage handshake")
        if name in values:
            values[name].append(value.decode("latin-1"))
        if name != b"sec-websocket-extensions":
            kept.append(line)
    passed = admission.check(target.decode("latin-1"), values[b"host"], values[b"origin"])
    return b"\r\n".join([b" ".join((method, passed.encode("latin-1"), version)), *kept]
                         ) + b"\r\n\r\n"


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
    each client to the server on ``upstream_port`` (loopback), as the module says, those
    :class:`Admission` lets in with ``token`` and ``origins``. UsageError when the port is
    in use or an origin is not one.
    """

    def __init__(self, host: str, port: int, upstream_port: int, token: str | None = None,
                 origins=()):
        origins = frozenset(normalize_origin(origin) for origin in origins)  # before binding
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
        self.admission = Admission(host, self.port, token, origins)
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
                client, address = self._listener.accept()
            except OSError:
                if self._closed.is_set():
                    return
                # transient (an aborted connection, out of descriptors): the queue waits
                self._closed.wait(ACCEPT_BACKOFF_S)
                continue
            with self._lock:
                full = len(self._sockets) >= 2 * MAX_CLIENTS
            if full:
                self._count(Refused("too many clients", detail=f"{MAX_CLIENTS} at once"),
                            address)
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
            threading.Thread(target=self._from_client, args=(client, upstream, address),
                             name="foxglove-guard-in", daemon=True).start()
            threading.Thread(target=self._to_client, args=(upstream, client),
                             name="foxglove-guard-out", daemon=True).start()

    def _from_client(self, client: socket.socket, upstream: socket.socket,
                     address) -> None:
        reader = _Reader(client)
        try:
            try:
                handshake = reader.handshake(HANDSHAKE_TIMEOUT_S)
            except TimeoutError:
                raise Refused("no handshake") from None
            upstream.sendall(upgrade_request(handshake, self.admission))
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
        except Refused as refused:
            self._count(refused, address)
            if refused.response:
                _tell(client, refused.response)
        except (EOFError, OSError):
            pass  # the client or the server went away
        except Exception as err:  # a relay thread outlives no client: this one ends too
            self._count(Refused(f"relay error ({type(err).__name__})", detail=str(err)),
                        address)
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

    def _count(self, refused: Refused, address) -> None:
        """Counted by reason, and one line in the log (the first MAX_LOGGED_PER_REASON)."""
        reason = str(refused)
        with self._lock:
            count = self.refused[reason] = self.refused.get(reason, 0) + 1
        if count <= MAX_LOGGED_PER_REASON:
            LOG.warning("refused a client from %s: %s%s", _peer(address), refused.told,
                        " (further ones counted only)" if count == MAX_LOGGED_PER_REASON
                        else "")

    def _end(self, *sockets: socket.socket) -> None:
        with self._lock:
            self._sockets.difference_update(sockets)
        for sock in sockets:
            _cut(sock)


def _peer(address) -> str:
    """A client's address as host:port."""
    return f"{url_host(address[0])}:{address[1]}"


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
