"""MCAP recording and reading of the telemetry (the `mcap` library; JSON messages, JSON Schemas).

Writing (`McapRecorder`, and `McapSink` for `TelemetryPublisher`): profile "" with schemas of
encoding "jsonschema" (the files of `bridge/telemetry/schemas/`, named like the topic table) and
channels of message encoding "json", one per key expression; messages are chunked (`chunk_size`,
default 256 KiB) and zstd-compressed (the `mcap` library depends on `zstandard` and `lz4`, so no
extra dependency), and the open chunk is finished and flushed to the OS at least every
`flush_interval_s` (default 1 s of wall time). `close()` writes the summary section (statistics,
chunk and message indexes). Times: `log_time` = when the recorder got the message (for `fly
--record` the publisher's stamp), `publish_time` = the publisher's stamp.

A recording never ends a flight. The file is written unbuffered through `_Output`, which knows
the offset after the last complete record. When a write fails (a full disk: ENOSPC, a file-size
limit: EFBIG, an I/O error), the recorder stops writing (`failed` says why; every later message is
dropped and raised as `RecordingStopped`, so the publisher counts it), and `close()` cuts the file
back to the last complete record and ends it with a DataEnd record, a Footer without summary
section and the closing magic: a valid MCAP holding every chunk completed before the failure
(readers then read it linearly: `read_messages` does, `mcap info` does). If even that cannot be
written (no byte left), the file is left cut at the last complete record, and `recover_messages`
reads it. `close()` itself never raises for a failed disk.

Reading: `read_messages(path)` uses the indexed (seeking) reader and yields messages in log-time
order. A file whose writer was killed (SIGKILL, power loss) has no summary section and ends in the
middle of a record: `recover_messages(path)` reads it with the library's `NonSeekingReader`
(record by record from the start, validating chunk CRCs) and stops at the first incomplete record,
so every completed chunk is returned. The `mcap` CLI does the same: `mcap recover in.mcap -o
fixed.mcap` (or `mcap doctor` to see what is wrong).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from bridge.failures import FailureLog
from bridge.telemetry.topics import Topic, schema_text, topic_for_key

LOG = logging.getLogger(__name__)

PROFILE = ""
CHUNK_SIZE = 256 * 1024
MCAP_MAGIC = b"\x89MCAP0\r\n"  # the 8 bytes that open and close every MCAP file


@dataclasses.dataclass(frozen=True)
class Record:
    """One message of a recording: key (the MCAP topic), schema name, JSON payload, times [ns]."""

    key: str
    schema: str
    data: bytes
    log_time: int
    publish_time: int
    sequence: int = 0

    def json(self) -> dict:
        return json.loads(self.data)


class RecordingStopped(OSError):
    """A message dropped because the recording stopped at an earlier write failure."""


class _Output:
    """The recording's file, unbuffered, for `mcap.writer.Writer`: write / tell / flush, with the
    offset of the last complete record (`good`, set by the recorder after each complete writer call).

    The writer writes a record group at a time (a chunk, its message indexes, the summary), so an
    unbuffered file costs a few system calls per chunk; in exchange a failed write never leaves
    bytes in a Python buffer that a later flush would put after the cut."""

    def __init__(self, path: Path):
        self.file = open(path, "wb", buffering=0)
        self.position = 0
        self.good = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = self.file.write(view)  # a short write (disk full) writes the rest next round, or raises
            if n is None:
                raise BlockingIOError("the recording's file is non-blocking")
            self.position += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass  # unbuffered

    def end_after_failure(self) -> bool:
        """Cut the file back to the last complete record and end it (DataEnd, a Footer without
        summary, the magic); False when not even that could be written (then it stays cut)."""
        from mcap.opcode import Opcode

        fd = self.file.fileno()
        try:
            os.ftruncate(fd, self.good)
        except OSError:  # not a regular file (a pipe, /dev/full): nothing to cut
            return False
        tail = struct.pack("<BQI", Opcode.DATA_END, 4, 0)  # data section CRC 0: not computed
        tail += struct.pack("<BQQQI", Opcode.FOOTER, 20, 0, 0, 0)  # no summary section, offsets, CRC
        tail += MCAP_MAGIC
        try:
            os.lseek(fd, self.good, os.SEEK_SET)
            written = 0
            while written < len(tail):
                written += os.write(fd, tail[written:])
            return True
        except OSError:
            try:
                os.ftruncate(fd, self.good)
            except OSError:
                pass
            return False

    def close(self) -> None:
        self.file.close()


class McapRecorder:
    """Thread-safe MCAP writer keyed by key expression (channels registered on first use).

    A write that fails stops the recording (module docstring): `failed` holds the reason, later
    messages raise `RecordingStopped` (counted in `dropped`), `close()` ends the file at the last
    complete record."""

    def __init__(
        self,
        path: str | Path,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float = 1.0,
        compression: str = "zstd",
        register_table: bool = False,
    ):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.failed: str | None = None  # why the recording stopped ("" while it records)
        self.dropped = 0  # messages not recorded because it stopped
        try:
            self._file = _Output(self.path)
        except OSError as exc:
            from bridge.errors import UserError

            raise UserError(f"{path}: cannot write ({exc.strerror})") from None
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        try:
            self._writer.start(profile=PROFILE, library="tiltrotor-sitl telemetry")
        except OSError as exc:  # nothing recorded yet: the user's disk or path, say so before flying
            self._file.close()
            from bridge.errors import UserError

            raise UserError(f"{path}: cannot write ({exc.strerror or exc})") from None
        self._file.good = self._file.position
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()
        self.register_table = register_table
        self._vehicles: set[str] = set()
        self._controllers: set[tuple[str, str]] = set()
        self.count = 0
        self.closed = False

    def _guarded(self, action, *args):
        """Run a writer action; a failure stops the recording (raised once, then `RecordingStopped`)."""
        if self.failed is not None:
            self.dropped += 1
            raise RecordingStopped(f"{self.path}: the recording stopped ({self.failed})")
        try:
            out = action(*args)
        except Exception as exc:
            self.failed = f"{type(exc).__name__}: {exc}"  # raised to the caller, which logs it once
            raise
        self._file.good = self._file.position
        return out

    def channel(self, key: str, schema: str | None = None) -> int:
        """The channel id of `key`, registering it (and its schema) if new. Schema: from the topic
        table when None; keys outside the table get a channel without schema."""
        with self._lock:
            if key in self._channels:
                return self._channels[key]
            if self.failed is not None:  # the ids of a stopped recording are never written
                return self._channels.setdefault(key, -len(self._channels) - 1)
            return self._guarded(self._channel, key, schema)

    def _channel(self, key: str, schema: str | None) -> int:
        if key in self._channels:
            return self._channels[key]
        if schema is None:
            row = topic_for_key(key)
            schema = row.schema if row else ""
        schema_id = 0
        if schema:
            if schema not in self._schemas:
                self._schemas[schema] = self._writer.register_schema(schema, "jsonschema", schema_text(schema).encode())
            schema_id = self._schemas[schema]
        cid = self._writer.register_channel(key, "json", schema_id)
        self._channels[key] = cid
        self._sequence[cid] = 0
        return cid

    def _register_table(self, key: str, data: bytes) -> None:
        """With `register_table`: the first message of a vehicle registers every topic of the table for
        it (so topics without messages, e.g. a tube, are present); its `mission` names the controller."""
        from bridge.telemetry.topics import TOPICS, vehicle_of_key

        vehicle = vehicle_of_key(key)
        row = topic_for_key(key)
        if vehicle is None or row is None:
            return
        if vehicle not in self._vehicles:
            self._vehicles.add(vehicle)
            for t in TOPICS:
                if "{controller}" not in t.key:
                    self._channel(t.key_for(vehicle), t.schema)
        if row.name == "mission" and not any(v == vehicle for v, _ in self._controllers):
            try:
                controller = json.loads(data)["controller"]
            except (ValueError, KeyError, TypeError):
                return
            self._controllers.add((vehicle, controller))
            for t in TOPICS:
                if "{controller}" in t.key:
                    self._channel(t.key_for(vehicle, controller), t.schema)

    def write(self, key: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Record one message on key (its channel registered on first use); raises when the disk
        fails (the first time) or the recording stopped (`RecordingStopped`)."""
        with self._lock:
            if self.closed:
                return
            self._guarded(self._write_key, key, data, log_time, publish_time)

    def _write_key(self, key: str, data: bytes, log_time: int, publish_time: int | None) -> None:
        if self.register_table and (key not in self._channels or key.endswith("/mission")):
            self._register_table(key, data)
        cid = self._channel(key, None)
        self._write(cid, data, log_time, publish_time)

    def write_channel(self, cid: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Record one message on a channel id of `channel()` (raises like `write`)."""
        with self._lock:
            if not self.closed:
                self._guarded(self._write, cid, data, log_time, publish_time)

    def _write(self, cid: int, data: bytes, log_time: int, publish_time: int | None) -> None:
        seq = self._sequence[cid]
        self._sequence[cid] = seq + 1
        self._writer.add_message(
            cid,
            log_time=int(log_time),
            data=data,
            publish_time=int(log_time if publish_time is None else publish_time),
            sequence=seq,
        )
        self.count += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval:
            self._last_flush = now
            self._writer.flush()

    @property
    def channels(self) -> dict[str, int]:
        """{key: channel id} registered so far."""
        return dict(self._channels)

    def flush_if_idle(self) -> None:
        """Flush when messages wait longer than the flush interval (a quiet publisher); a failed
        disk stops the recording here too (raised once, like a failed write)."""
        with self._lock:
            if self.closed or self.failed is not None:
                return
            if time.monotonic() - self._last_flush >= self._flush_interval:
                self._last_flush = time.monotonic()
                self._guarded(self._writer.flush)

    def flush(self) -> None:
        with self._lock:
            if not self.closed and self.failed is None:
                self._guarded(self._writer.flush)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        with self._lock:
            if not self.closed:
                self._guarded(self._writer.add_metadata, name, {k: str(v) for k, v in data.items()})

    def close(self) -> None:
        """Finish the file: the last chunk, the summary section, the footer. After a write failure
        (now or before): the file ends at the last complete record (module docstring). A failure of
        the finish itself is raised once the file is ended and closed (so the caller counts it); an
        earlier failure is not raised again."""
        finish_error = None
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.failed is None:
                try:
                    self._guarded(self._writer.finish)
                except Exception as exc:  # noqa: BLE001 - ended below, raised after
                    finish_error = exc
            try:
                if self.failed is not None:
                    try:
                        ended = self._file.end_after_failure()
                    except Exception:  # noqa: BLE001 - never raise for the disk
                        ended = False
                    LOG.warning(
                        "%s: recording stopped (%s); the file keeps the %d bytes written before%s, %d messages dropped",
                        self.path,
                        self.failed,
                        self._file.good,
                        " and is a valid MCAP without index" if ended else " (no footer: use recover_messages)",
                        self.dropped,
                    )
            finally:
                try:
                    self._file.close()
                except OSError:
                    pass
        if finish_error is not None:
            raise finish_error


class McapSink:
    """`TelemetryPublisher` sink writing an MCAP file directly (no Zenoh): log time = publish time =
    the publisher's stamp. Every topic of the publisher is registered up front (present even
    without messages). Writes are synchronous by default: a chunk's zstd compression (~1-2 ms per
    256 KiB, every ~0.6 s of a flight) then runs in the caller's step. With `background` a writer
    thread drains a queue every `batch_s` [s] instead; measured, that halves the median cost but the
    drains take the GIL from the control loop (up to Python's 5 ms switch interval), so the p99 is
    no better. A recorder in another process (`tiltrotor record`, `tiltrotor sitl --record`) costs
    the control loop only the Zenoh put. `close()` drains the queue and finishes the file.

    Failures: synchronous writes raise to the publisher (which counts them); the background writer
    counts what it could not write in `errors` (the publisher adds it to its own count) and logs the
    first with its traceback."""

    _STOP = object()

    def __init__(self, path: str | Path, background: bool = False, batch_s: float = 0.25, **kwargs):
        import queue

        self.batch_s = batch_s
        self.recorder = McapRecorder(path, **kwargs)
        self._background_failures = FailureLog(LOG, f"the MCAP writer thread of {path}")
        self._queue = queue.SimpleQueue() if background else None
        self._thread = None
        if background:
            self._thread = threading.Thread(target=self._drain, name=f"mcap-writer {path}", daemon=True)
            self._thread.start()

    def _drain(self) -> None:
        import queue

        while True:
            time.sleep(self.batch_s)  # wake seldom: every wake-up competes for the GIL with the control loop
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is self._STOP:
                    return
                try:
                    self.recorder.write_channel(*item)
                except Exception as exc:  # noqa: BLE001 - one bad write never stops the writer
                    self._background_failures.record(exc, "(message dropped)")

    @property
    def errors(self) -> int:
        """Messages the background writer could not write (synchronous writes raise instead)."""
        return self._background_failures.count

    def register(self, topic: Topic, key: str):
        return self.recorder.channel(key, topic.schema)

    def write(self, handle, payload: bytes, time_ns: int) -> None:
        if self._queue is not None:
            self._queue.put((handle, payload, time_ns, time_ns))
        else:
            self.recorder.write_channel(handle, payload, time_ns, time_ns)

    def close(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self._queue.put(self._STOP)
            self._thread.join()
        self.recorder.close()


def _record(schema, channel, message) -> Record:
    return Record(
        channel.topic,
        schema.name if schema else "",
        bytes(message.data),
        message.log_time,
        message.publish_time,
        message.sequence,
    )


def read_messages(path: str | Path, keys=None) -> Iterator[Record]:
    """Messages of a complete recording in log-time order (`keys`: only these MCAP topics)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=keys, log_time_order=True):
            yield _record(schema, channel, message)


def recover_messages(path: str | Path) -> list[Record]:
    """Messages of every completed chunk of a possibly truncated recording, in file order."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    out: list[Record] = []
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                out.append(_record(schema, channel, message))
        except (McapError, EOFError, ValueError) as exc:  # the incomplete record at the end
            LOG.info("%s: stopped at an incomplete record after %d messages (%s)", path, len(out), type(exc).__name__)
    return out


def summary(path: str | Path):
    """The summary section (`mcap.summary.Summary`) or None if the file has none."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def open_messages(path: str | Path, keys=None) -> list[Record]:
    """All messages of a recording in log-time order, recovering a truncated file when needed."""
    from mcap.exceptions import McapError

    try:
        return list(read_messages(path, keys))
    except (McapError, EOFError, ValueError, OSError, AssertionError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        LOG.warning("%s has no usable index (%s); reading its completed chunks", path, exc)
        records = recover_messages(path)
        if keys is not None:
            records = [r for r in records if r.key in set(keys)]
        return sorted(records, key=lambda r: r.log_time)
