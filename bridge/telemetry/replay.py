"""Replay of a recording: its messages, in log-time order, with the recorded timing scaled by `speed`.

The k-th message is sent at wall time start + (log_time_k - log_time_0) / speed (sleeping until
then; a late message is sent at once and the schedule is kept, so delays do not accumulate).
Outputs: `ZenohOutput` republishes every message on its recorded key (payload unchanged,
attachment = its recorded publish time); `bridge.telemetry.mavlink_out.MavlinkOutput` turns the
plant state into the autopilot's MAVLink telemetry so a ground station watches the flight.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable
from typing import Protocol

from bridge.telemetry.mcap_io import Record
from bridge.telemetry.publisher import ATTACHMENT_BYTES

LOG = logging.getLogger(__name__)


class Output(Protocol):
    def send(self, record: Record) -> None: ...

    def close(self) -> None: ...


class ZenohOutput:
    """Republish on Zenoh (one declared publisher per key)."""

    def __init__(self, session):
        self.session = session
        self._publishers: dict[str, object] = {}

    def _publisher(self, key: str):
        import zenoh

        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON)
        return pub

    def wait_for_subscribers(self, keys: Iterable[str], timeout_s: float) -> bool:
        """Declare the publishers of `keys` and wait up to timeout_s [s] until a subscriber matches one."""
        pubs = [self._publisher(k) for k in set(keys)]
        deadline = time.monotonic() + timeout_s
        while True:
            if any(p.matching_status.matching for p in pubs):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)

    def send(self, record: Record) -> None:
        pub = self._publisher(record.key)
        pub.put(record.data, attachment=int(record.publish_time).to_bytes(ATTACHMENT_BYTES, "little"))

    def close(self) -> None:
        for p in self._publishers.values():
            p.undeclare()
        self._publishers.clear()


def replay(
    records: Iterable[Record], outputs: list[Output], speed: float = 1.0, stop: threading.Event | None = None
) -> int:
    """Send the records to every output with the recorded timing / speed; the number sent."""
    if speed <= 0:
        raise ValueError("speed must be positive")
    sent = 0
    start = None
    first = 0
    for record in records:
        if stop is not None and stop.is_set():
            break
        if start is None:
            start, first = time.perf_counter(), record.log_time
        due = start + (record.log_time - first) * 1e-9 / speed
        delay = due - time.perf_counter()
        if delay > 0:
            if stop is not None:
                if stop.wait(delay):
                    break
            else:
                time.sleep(delay)
        for out in outputs:
            try:
                out.send(record)
            except Exception as exc:  # noqa: BLE001 - one bad message never ends a replay
                LOG.warning("replay: %s on %s not sent (%s)", type(out).__name__, record.key, exc)
        sent += 1
    return sent
