"""Checks shared by the telemetry fault tests and the combination matrix: what a flight's summary
must keep whatever its telemetry does, every message of a recording against its JSON schema, and a
disk that fills (a real file-size limit on a child process)."""

from __future__ import annotations

import collections
import resource
import signal
from pathlib import Path

import jsonschema

from bridge.telemetry.mcap_io import MCAP_MAGIC, read_messages
from bridge.telemetry.topics import TOPICS, schema_json, topic_for_key

# summary keys that depend on the wall clock or on the telemetry itself, not on the flight
WALL_CLOCK_KEYS = ("wall_time_s", "real_time_factor", "step_time_ms", "telemetry_errors")


def flight_metrics(summary: dict) -> dict:
    """The summary without its wall-clock keys: equal for two flights of one mission, controller and
    seed, whatever their telemetry did."""
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}


def validators() -> dict:
    """{schema name: a Draft 2020-12 validator} of every topic of the table."""
    return {t.schema: jsonschema.Draft202012Validator(schema_json(t.schema)) for t in TOPICS}


def validate_recording(path: Path) -> collections.Counter:
    """Read every message of an MCAP file (it must end with the magic: a closed file) and validate
    each against the JSON schema of its channel's topic; returns the message count per key."""
    data = Path(path).read_bytes()
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC), f"{path} is not a closed MCAP file"
    checks = validators()
    counts = collections.Counter()
    for record in read_messages(path):
        row = topic_for_key(record.key)
        assert row is not None, record.key
        assert record.schema == row.schema, (record.key, record.schema)
        checks[row.schema].validate(record.json())
        counts[record.key] += 1
    return counts


def file_size_limit(nbytes: int):
    """A `preexec_fn` that limits every file the child writes to `nbytes` (RLIMIT_FSIZE): a write
    beyond it fails with EFBIG, as a write to a full disk fails with ENOSPC (SIGXFSZ, which would
    kill the child, is ignored; an ignored signal stays ignored across exec)."""

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))

    return limit
