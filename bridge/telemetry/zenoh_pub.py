"""Zenoh transport of the telemetry: the session, a sink for `TelemetryPublisher`, a subscriber.

Default session (`open_session()` without arguments): an embedded PEER, multicast scouting OFF, on
loopback only — nothing leaves the machine. Peers of one machine meet at the rendezvous endpoint
`tcp/127.0.0.1:7447`: every default peer tries to LISTEN there and also CONNECTS there (both
without failing), so the first process holds the port and the others join it (and a local
`zenohd` router on its default port is joined too). Give `connect=["tcp/HOST:7447"]` (the CLI's
`--zenoh-connect`) to join a router or peer elsewhere (the session then listens only where
`listen` says: nowhere by default), `listen=[...]` (`--zenoh-listen`) to be the one others join,
or a Zenoh JSON5 config file (`--zenoh-config`), which then replaces these defaults.

Samples: payload = the JSON message (encoding application/json), attachment = the publisher's
stamp in nanoseconds, 8 bytes little-endian (`publisher.ATTACHMENT_BYTES`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path

from bridge.errors import UserError
from bridge.failures import FailureLog
from bridge.telemetry.publisher import ATTACHMENT_BYTES
from bridge.telemetry.topics import Topic

LOG = logging.getLogger(__name__)

RENDEZVOUS = "tcp/127.0.0.1:7447"


def make_config(
    connect: Sequence[str] | None = None, listen: Sequence[str] | None = None, config_file: str | Path | None = None
):
    """A `zenoh.Config` (see the module docstring); UserError for a bad file or endpoint."""
    import zenoh

    if config_file is not None:
        try:
            return zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError
            raise UserError(f"{config_file}: not a usable Zenoh config file ({exc})") from None
    if not listen and not connect:
        listen, connect = [RENDEZVOUS], [RENDEZVOUS]
    listen, connect = list(listen or []), list(connect or [])
    for endpoint in (*listen, *connect):
        if "/" not in endpoint or not endpoint.split("/", 1)[1]:
            raise UserError(f"Zenoh endpoint {endpoint!r}: expected PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447")
    config = zenoh.Config()
    try:
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps(listen))
        config.insert_json5("listen/exit_on_failure", "false")
        config.insert_json5("connect/endpoints", json.dumps(connect))
        config.insert_json5("connect/exit_on_failure", "false")
        config.insert_json5("connect/timeout_ms", "0")
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"Zenoh endpoints {listen + connect}: {exc}") from None
    return config


def open_session(
    connect: Sequence[str] | None = None, listen: Sequence[str] | None = None, config_file: str | Path | None = None
):
    """An open `zenoh.Session` (close it with `.close()`)."""
    import zenoh

    config = make_config(connect, listen, config_file)
    try:
        return zenoh.open(config)
    except Exception as exc:  # noqa: BLE001
        where = config_file or ", ".join([*(listen or [RENDEZVOUS]), *(connect or [])])
        raise UserError(f"cannot open a Zenoh session ({where}): {exc}") from None


def add_arguments(parser) -> None:
    """--zenoh-connect / --zenoh-listen / --zenoh-config for a command."""
    parser.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help="join a Zenoh router or peer, e.g. tcp/192.168.1.10:7447 (repeatable; default: "
        f"loopback rendezvous {RENDEZVOUS}, multicast scouting off)",
    )
    parser.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        help=f"listen on this endpoint (repeatable; default {RENDEZVOUS})",
    )
    parser.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file (replaces the defaults)")


def session_from_args(args):
    return open_session(args.zenoh_connect, args.zenoh_listen, args.zenoh_config)


class ZenohSink:
    """`TelemetryPublisher` sink: one Zenoh publisher per key. The session stays the caller's
    unless `owns_session` (then `close()` closes it)."""

    def __init__(self, session, owns_session: bool = False):
        self.session = session
        self.owns_session = owns_session
        self._publishers = []

    def register(self, topic: Topic, key: str):
        import zenoh

        publisher = self.session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON)
        self._publishers.append(publisher)
        return publisher

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait up to timeout_s [s] until every declared publisher has a matching subscriber."""
        import time

        deadline = time.monotonic() + timeout_s
        while not all(p.matching_status.matching for p in self._publishers):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def put(self, key: str, payload: bytes, time_ns: int) -> None:
        """Publish on any key (replay) without declaring a publisher."""
        import zenoh

        self.session.put(
            key,
            payload,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            attachment=int(time_ns).to_bytes(ATTACHMENT_BYTES, "little"),
        )

    def write(self, handle, payload: bytes, time_ns: int) -> None:
        """Put one sample (raises what Zenoh raises, e.g. ZError "session closed": the publisher counts it)."""
        handle.put(payload, attachment=int(time_ns).to_bytes(ATTACHMENT_BYTES, "little"))

    def close(self) -> None:
        for p in self._publishers:
            try:
                p.undeclare()
            except Exception:  # noqa: BLE001 - already closed
                pass
        self._publishers.clear()
        if self.owns_session:
            self.session.close()


def subscribe(session, key_expr: str, callback: Callable[[str, bytes, int | None], None]):
    """Subscribe to `key_expr`; callback(key, payload, publisher stamp [ns] or None) on Zenoh's thread.
    A sample whose callback raises is dropped and counted; the first is logged with its traceback."""
    failures = FailureLog(LOG, f"the telemetry subscriber of {key_expr}")

    def on_sample(sample) -> None:
        stamp = None
        if sample.attachment is not None:
            raw = sample.attachment.to_bytes()
            if len(raw) == ATTACHMENT_BYTES:
                stamp = int.from_bytes(raw, "little")
        try:
            callback(str(sample.key_expr), sample.payload.to_bytes(), stamp)
        except Exception as exc:  # noqa: BLE001 - a bad sample never kills the subscriber
            failures.record(exc, f"(a sample on {sample.key_expr} dropped)")

    try:
        return session.declare_subscriber(key_expr, on_sample)
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"--keys {key_expr!r}: not a valid Zenoh key expression ({exc})") from None
