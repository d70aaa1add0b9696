"""Live view in Foxglove: a Foxglove WebSocket server (the `foxglove-sdk` package) as a telemetry sink.

    from bridge.telemetry.foxglove_ws import FoxgloveSink
    sink = FoxgloveSink(port=8765)                # ws://127.0.0.1:8765, subprotocol foxglove.sdk.v1
    pub = TelemetryPublisher("provant2_load", TeeSink([McapSink("out.mcap"), sink]), controller="rempc")

`FoxgloveSink` is one more sink of `publisher.TelemetryPublisher` (beside Zenoh and MCAP): every
topic of the table becomes a Foxglove channel named like its key expression (the MCAP topic, so
one layout serves the live view and a recording), with the table's JSON Schema (encoding
"jsonschema", message encoding "json"), advertised as soon as the publisher registers it. A
message is the publisher's JSON bytes unchanged, logged with the publisher's stamp as log time.
The SDK serves only the channels a client subscribed to, so an unwatched server costs the control
loop one call per message.

Subprotocol: foxglove-sdk's server (0.30) speaks the Foxglove WebSocket protocol under the name
`foxglove.sdk.v1` and refuses a handshake that offers only the older name `foxglove.websocket.v1`
(HTTP 400); the two are the same protocol (serverInfo, advertise, subscribe, binary message data),
and current Foxglove apps offer both names. An old viewer that knows only `foxglove.websocket.v1`
(e.g. Lichtblick before its 2025 release that added the new name) cannot connect.

The server binds to loopback (127.0.0.1) unless `host` says otherwise, and it has its own
`foxglove.Context`, so several servers (or tests) in one process do not share channels.

A Foxglove failure never ends a flight: a server that cannot start (port taken, SDK missing)
logs one warning and the sink drops every message (`failed` says why); an error while logging is
raised to the publisher, which counts it and goes on (and `TeeSink` still writes the other sinks).

`relay(session, key_expr, sink)` feeds the sink from Zenoh instead of a publisher: `tiltrotor
foxglove` and `tiltrotor sitl --foxglove` use it, because in SITL two processes (autopilot and
companion) publish and one server must show both.
"""

from __future__ import annotations

import logging
import threading

from bridge.telemetry.topics import Topic, schema_text, topic_for_key

LOG = logging.getLogger(__name__)

DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
LOOPBACK = "127.0.0.1"
SUBPROTOCOL = "foxglove.sdk.v1"  # the Foxglove WebSocket protocol's name in foxglove-sdk (see the module doc)
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
SERVER_NAME = "tiltrotor-sitl"


class FoxgloveSink:
    """`TelemetryPublisher` sink serving the telemetry over the Foxglove WebSocket protocol.

    port: TCP port (0: any free port; `port` then tells which); host: the address to bind
    (default loopback). `url` is the address a Foxglove client opens (ws://host:port).
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = LOOPBACK, name: str = SERVER_NAME):
        self.host = host
        self.failed: str | None = None
        self.server = None
        self._context = None
        self._channels: dict[str, object] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.subscribed = threading.Event()  # set when a client subscribes to a channel
        try:
            import foxglove

            self._foxglove = foxglove
            self._context = foxglove.Context()
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=int(port),
                context=self._context,
                server_listener=_listener(self.subscribed),
            )
        except Exception as exc:  # noqa: BLE001 - a live view never stops a flight
            self.failed = f"cannot serve Foxglove on {host}:{port} ({exc})"
            LOG.warning("%s; flying without the live view", self.failed)

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    @property
    def url(self) -> str | None:
        return None if self.server is None else f"ws://{self.host}:{self.port}"

    def channel(self, key: str, schema: str | None = None):
        """The Foxglove channel of a key expression, created (and advertised) on first use; schema
        from the topic table when None (keys outside the table get a schemaless JSON channel)."""
        with self._lock:
            if self.server is None or self._closed:
                return None
            found = self._channels.get(key)
            if found is not None:
                return found
            if schema is None:
                row = topic_for_key(key)
                schema = row.schema if row is not None else None
            fx = self._foxglove
            described = (
                None
                if schema is None
                else fx.Schema(name=schema, encoding="jsonschema", data=schema_text(schema).encode())
            )
            channel = fx.Channel(key, schema=described, message_encoding="json", context=self._context)
            self._channels[key] = channel
            return channel

    def wait_for_client(self, timeout_s: float) -> bool:
        """Wait up to timeout_s [s] until a client subscribed to a channel (False if none did)."""
        return self.server is not None and self.subscribed.wait(timeout_s)

    # ------------------------------------------------------------------ Sink protocol
    def register(self, topic: Topic, key: str):
        try:
            return self.channel(key, topic.schema)
        except Exception as exc:  # noqa: BLE001 - the publisher must be built even when Foxglove is not
            LOG.warning("Foxglove: cannot advertise %s (%s)", key, exc)
            return None

    def write(self, handle, payload: bytes, time_ns: int) -> None:
        if handle is not None and not self._closed:
            handle.log(payload, log_time=int(time_ns))

    def write_key(self, key: str, payload: bytes, time_ns: int) -> None:
        """Log on any key (the Zenoh relay), registering its channel on first use."""
        self.write(self.channel(key), payload, time_ns)

    def close(self) -> None:
        """Stop the server (once)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            channels, self._channels = list(self._channels.values()), {}
        for channel in channels:
            try:
                channel.close()
            except Exception:  # noqa: BLE001
                pass
        if self.server is not None:
            self.server.stop()


def _listener(subscribed: threading.Event):
    """The server's callbacks: a `foxglove.websocket.ServerListener` (defaults for every callback) that
    notes the first subscription."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            subscribed.set()

    return Listener()


def relay(session, key_expr: str, sink: FoxgloveSink):
    """Subscribe to `key_expr` on a Zenoh session and log every sample on the sink (log time = the
    publisher's stamp from the sample's attachment, else the arrival time). Returns the subscriber
    (undeclare it to stop)."""
    import time

    from bridge.telemetry import zenoh_pub

    def on_sample(key: str, data: bytes, stamp: int | None) -> None:
        sink.write_key(key, data, stamp if stamp is not None else time.time_ns())

    return zenoh_pub.subscribe(session, key_expr, on_sample)


def add_arguments(parser) -> None:
    """`--foxglove [PORT]` and `--foxglove-host HOST` of a command."""
    parser.add_argument(
        "--foxglove",
        nargs="?",
        type=_port,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the live telemetry to Foxglove over WebSocket (ws://127.0.0.1:PORT, default port {DEFAULT_PORT})",
    )
    parser.add_argument(
        "--foxglove-host",
        default=LOOPBACK,
        metavar="HOST",
        help="with --foxglove: the address to listen on (default 127.0.0.1, this machine only; 0.0.0.0: every interface)",
    )


def _port(text: str) -> int:
    import argparse

    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a port number (0..65535)")
    return port
