"""A Foxglove WebSocket client (foxglove.sdk.v1) on `websockets`, for the live view's tests."""
import contextlib
import json
import socket
import struct
import time

from websockets.sync.client import connect

from exo_bringup.live_view import SERVED_TOPICS

SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Client:
    """A Foxglove WebSocket client: the channels the server advertises (``served``),
    subscriptions, message data (binary opcode 1) and the JSON ops. ``url``: what it
    opens (default ws://127.0.0.1:PORT), with ``origin`` as a browser's page sends it."""

    def __init__(self, port: int, timeout: float = 60.0, served=SERVED_TOPICS,
                 url: str | None = None, origin: str | None = None):
        deadline = time.monotonic() + timeout
        self._held = contextlib.ExitStack()
        while True:  # the server may not be up yet
            try:
                self.ws = self._held.enter_context(connect(
                    url or f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                    max_size=None, open_timeout=5, origin=origin))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.info = json.loads(self.ws.recv(timeout=10))
        self.channels = {}  # topic: advertised channel
        while set(self.channels) != set(served):
            message = self.ws.recv(timeout=10)
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                for channel in json.loads(message)["channels"]:
                    self.channels[channel["topic"]] = channel
        self.topics = {}  # subscription id: topic

    def subscribe(self, *topics: str) -> None:
        for topic in topics:
            self.topics[self.channels[topic]["id"]] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": self.channels[t]["id"], "channelId": self.channels[t]["id"]}
            for t in topics]}))

    def send(self, **op) -> None:
        self.ws.send(json.dumps(op))

    def next(self, timeout: float = 10.0):
        """("data", topic, payload) or ("json", op dict); skips the time messages."""
        while True:
            message = self.ws.recv(timeout=timeout)
            if isinstance(message, str):
                return "json", json.loads(message)
            if message[0] == 1:
                (sub,) = struct.unpack_from("<I", message, 1)
                return "data", self.topics[sub], message[13:]

    def until(self, accept, timeout: float = 20.0):
        """The first message ``accept`` takes (returns not None for)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = accept(self.next(timeout=deadline - time.monotonic()))
            if found is not None:
                return found
        raise TimeoutError

    def until_each(self, *accepts, timeout: float = 20.0) -> list:
        """What each of ``accepts`` takes first, the messages arriving in any order (a
        reply and a report it causes may pass each other)."""
        deadline = time.monotonic() + timeout
        found = [None] * len(accepts)
        while any(f is None for f in found):
            if time.monotonic() >= deadline:
                raise TimeoutError(f"not all arrived: {found}")
            message = self.next(timeout=deadline - time.monotonic())
            found = [f if f is not None else accept(message)
                     for f, accept in zip(found, accepts, strict=True)]
        return found

    def close(self) -> None:
        self._held.close()


def _data_on(topic):
    return lambda message: message[2] if message[:2] == ("data", topic) else None


def _reply(request_id):
    """The parameter values the server answers the request ``request_id`` with."""
    def accept(message):
        if message[0] == "json" and message[1].get("id") == request_id:
            return {p["name"]: p["value"] for p in message[1]["parameters"]}
        return None
    return accept


def _status(message):
    """A status message's fields."""
    return message[1] if message[0] == "json" and message[1]["op"] == "status" else None


def _stamp_ns(payload: bytes) -> int:
    sec, nanosec = struct.unpack_from("<iI", payload, 4)
    return sec * 1_000_000_000 + nanosec
