"""A small ULog writer (PX4's log format, "ULog File Format" of the PX4 user guide, file version 1).

    writer = ULogWriter()
    writer.info("sys_name", "tiltrotor-sitl")
    writer.parameter("MAV_TYPE", 21)
    pos = writer.topic("vehicle_local_position", [("uint64_t", "timestamp"), ("float", "x"), ...])
    writer.data(pos, timestamp_us, x, ...)               # in any order; written sorted by timestamp
    writer.log(6, timestamp_us, "takeoff")               # a logged string (syslog level 0..7)
    writer.write("flight.ulg")

Layout written: the 16-byte header (magic "ULog" 0x01 0x12 0x35, version 1, start timestamp [us]);
the flag bits message 'B' (no flags set: nothing appended, no incompatible features); the
definitions: 'F' formats ("name:type field;type field;..." with `uint64_t timestamp` first), 'I'
info messages ("type key" and the value), 'P' parameters (int32_t or float); then the data section:
'A' subscriptions (multi id, message id, format name) followed by the 'D' data messages (message
id and the packed fields) and 'L' logged strings, in timestamp order. All little-endian; every
message starts with its uint16 size (without the 3-byte header) and its uint8 type.

Why our own writer: pyulog (1.3) reads ULog and can write back a file it parsed (`ULog.write_ulog`),
but has no API to build a log from scratch (it would mean filling its private attributes). This
module writes only what the format needs; pyulog reads its files back in the tests.

Fields need no padding for readers (PX4 pads its structs for its own memory layout; pyulog,
PlotJuggler and Flight Review parse the format message's field list).
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
VERSION = 1
_CODES = {
    "int8_t": "b",
    "uint8_t": "B",
    "int16_t": "h",
    "uint16_t": "H",
    "int32_t": "i",
    "uint32_t": "I",
    "int64_t": "q",
    "uint64_t": "Q",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}


@dataclasses.dataclass(frozen=True)
class Topic:
    """A subscribed topic: its format name, multi id, message id and the struct of its data."""

    name: str
    multi_id: int
    msg_id: int
    fields: tuple[tuple[str, str], ...]
    packer: struct.Struct

    def field_names(self) -> list[str]:
        return [name for _, name in self.fields]


def _base(type_: str) -> tuple[str, int]:
    """('float', 4) of 'float[4]', ('double', 0) of 'double'."""
    if type_.endswith("]"):
        base, count = type_[:-1].split("[")
        return base, int(count)
    return type_, 0


def _struct_code(type_: str) -> str:
    base, count = _base(type_)
    if base not in _CODES:
        raise ValueError(f"ULog: unknown field type {type_!r}")
    if base == "char":
        return f"{max(count, 1)}s"
    return f"{count}{_CODES[base]}" if count else _CODES[base]


def _message(kind: str, body: bytes) -> bytes:
    if len(body) > 0xFFFF:
        raise ValueError(f"ULog message {kind!r} of {len(body)} bytes is longer than 65535")
    return struct.pack("<HB", len(body), ord(kind)) + body


class ULogWriter:
    """Collects definitions and data, then writes one ULog file (see the module docstring)."""

    def __init__(self, start_us: int = 0):
        self.start_us = int(start_us)
        self._formats: dict[str, tuple[tuple[str, str], ...]] = {}
        self._infos: list[bytes] = []
        self._parameters: list[bytes] = []
        self._topics: list[Topic] = []
        self._data: list[tuple[int, int, bytes]] = []  # (timestamp, order, message)

    # ------------------------------------------------------------------ definitions
    def topic(self, name: str, fields, multi_id: int = 0) -> Topic:
        """Define format `name` (fields [(type, field name), ...], `uint64_t timestamp` first) if new
        and subscribe to it as instance `multi_id`."""
        fields = tuple((str(t), str(n)) for t, n in fields)
        if not fields or fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"ULog topic {name}: the first field must be 'uint64_t timestamp'")
        known = self._formats.setdefault(name, fields)
        if known != fields:
            raise ValueError(f"ULog topic {name}: defined twice with different fields")
        packer = struct.Struct("<" + "".join(_struct_code(t) for t, _ in fields))
        topic = Topic(name, int(multi_id), len(self._topics), fields, packer)
        self._topics.append(topic)
        return topic

    def _key_value(self, key: str, value) -> bytes:
        if isinstance(value, str):
            raw = value.encode()
            type_, data = f"char[{len(raw)}]", raw
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"ULog info/parameter {key}: str, int or float, not {type(value).__name__}")
        elif isinstance(value, int):
            type_, data = "int32_t", struct.pack("<i", value)
        else:
            type_, data = "float", struct.pack("<f", value)
        field = f"{type_} {key}".encode()
        return struct.pack("<B", len(field)) + field + data

    def info(self, key: str, value) -> None:
        """An information message ('I'): str -> char[n], int -> int32_t, float -> float."""
        self._infos.append(_message("I", self._key_value(key, value)))

    def parameter(self, name: str, value) -> None:
        """An initial parameter ('P'): int -> int32_t, float -> float."""
        if isinstance(value, str):
            raise TypeError(f"ULog parameter {name}: int or float")
        self._parameters.append(_message("P", self._key_value(name, value)))

    # ------------------------------------------------------------------ data
    def data(self, topic: Topic, *values) -> None:
        """One sample of `topic`: values in the order of its fields (arrays as sequences), timestamp first."""
        flat = []
        for (type_, _), value in zip(topic.fields, values, strict=True):
            base, count = _base(type_)
            if base == "char":
                flat.append(str(value).encode()[: max(count, 1)])
            elif count:
                items = list(value)
                if len(items) != count:
                    raise ValueError(f"ULog {topic.name}: {type_} needs {count} values, got {len(items)}")
                flat.extend(items)
            else:
                flat.append(value)
        body = struct.pack("<H", topic.msg_id) + topic.packer.pack(*flat)
        self._data.append((int(values[0]), len(self._data), _message("D", body)))

    def log(self, level: int, timestamp_us: int, text: str) -> None:
        """A logged string ('L'); level as syslog: 0 emergency ... 3 error, 4 warning, 6 info, 7 debug
        (stored as the ASCII digit, as PX4 does)."""
        body = struct.pack("<BQ", ord(str(int(level))), int(timestamp_us)) + text.encode()
        self._data.append((int(timestamp_us), len(self._data), _message("L", body)))

    # ------------------------------------------------------------------ file
    def write(self, path: str | Path) -> Path:
        """Write the file (definitions, subscriptions, data in timestamp order)."""
        path = Path(path)
        flags = _message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        with open(path, "wb") as f:
            f.write(MAGIC + struct.pack("<BQ", VERSION, self.start_us))
            f.write(flags)
            for name, fields in self._formats.items():
                f.write(_message("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode()))
            for message in (*self._infos, *self._parameters):
                f.write(message)
            for topic in self._topics:
                f.write(_message("A", struct.pack("<BH", topic.multi_id, topic.msg_id) + topic.name.encode()))
            for _, _, message in sorted(self._data, key=lambda item: (item[0], item[1])):
                f.write(message)
        return path
