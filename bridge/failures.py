"""Failures that must not stop a process: counted, and logged without flooding the log.

Two policies, each an object owned by the part that fails (no module-level state):

- `FailureLog`: a part that should not fail but may (a telemetry observer, a publisher, a
  recorder, a sink). Every failure is counted (`count`); the FIRST is logged at ERROR with its
  traceback, later ones only counted (the caller reports the count at the end, e.g. the flight
  summary's `telemetry_errors`). `first` keeps the first failure's text.

      failures = FailureLog(LOG, "telemetry")
      try:
          publish(...)
      except Exception as exc:
          failures.record(exc, "at t = 1.234 s")

- `RateLimitedLog`: events that are expected in bulk (bad packets on a MAVLink link under a fuzzer:
  62,000 WARNING lines in one run before this). The first event is logged at once; later ones are
  summed and logged as ONE line per `interval_s` [s] of wall time with the count of that interval
  ("42 more bad packets in the last 1.0 s ... 62000 so far"); `flush()` writes what is pending
  (call it when the caller is idle or closing, e.g. on every receive).

- `never_raises(failures_of)`: a method decorator for objects whose methods must never raise
  (the telemetry publisher, the SITL telemetry adapters): what the method raises is recorded in
  the `FailureLog` that `failures_of(self)` returns, and the method returns None.

`time.monotonic` is the clock of `RateLimitedLog`; tests may pass `clock`.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable


class FailureLog:
    """Counts the failures of one part; logs the first with its traceback (module docstring).

    logger: where to log; what: the part's name in the log line ("telemetry", "MCAP recording ...").
    """

    def __init__(self, logger: logging.Logger, what: str):
        self.logger = logger
        self.what = what
        self.count = 0
        self.first: str | None = None

    def record(self, exc: BaseException, context: str = "") -> None:
        """Count one failure; the first is logged at ERROR with its traceback."""
        self.count += 1
        if self.count == 1:
            self.first = f"{type(exc).__name__}: {exc}"
            where = f" {context}" if context else ""
            self.logger.error(
                "%s failed%s (%s); going on, later failures are only counted",
                self.what,
                where,
                self.first,
                exc_info=(type(exc), exc, exc.__traceback__),
            )

    def __bool__(self) -> bool:
        return self.count > 0


class RateLimitedLog:
    """At most one log line per `interval_s` for a stream of events of one kind (module docstring).

    logger, level: where and how to log; what: the events' name, first in every line ("api link:
    bad packet"); interval_s: the least wall time between two lines [s].
    """

    def __init__(
        self,
        logger: logging.Logger,
        what: str,
        level: int = logging.WARNING,
        interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.logger = logger
        self.what = what
        self.level = level
        self.interval_s = float(interval_s)
        self.clock = clock
        self.total = 0  # events since construction
        self.lines = 0  # log lines written
        self._pending = 0  # events not yet in a line
        self._pending_text = ""  # the last pending event's description
        self._last_line = -float("inf")

    def event(self, text: str) -> None:
        """One event described by `text` (e.g. "from 127.0.0.1:5000: invalid MAVLink CRC")."""
        self.total += 1
        self._pending += 1
        self._pending_text = text
        self.flush(force=False)

    def flush(self, force: bool = True) -> None:
        """Write the pending events as one line: at once if `force`, else only when `interval_s`
        passed since the last line."""
        if not self._pending:
            return
        now = self.clock()
        if not force and now - self._last_line < self.interval_s:
            return
        if self._pending == 1:
            self.logger.log(self.level, "%s %s; %d so far", self.what, self._pending_text, self.total)
        else:
            self.logger.log(
                self.level,
                "%s: %d in the last %.1f s (the last %s); %d so far",
                self.what,
                self._pending,
                now - self._last_line,
                self._pending_text,
                self.total,
            )
        self.lines += 1
        self._pending = 0
        self._last_line = now


def never_raises(failures_of: Callable[[object], FailureLog]):
    """Method decorator: exceptions are recorded in `failures_of(self)` and the method returns None."""

    def decorate(method):
        @functools.wraps(method)
        def guarded(self, *args, **kwargs):
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:  # noqa: BLE001 - the point of the decorator
                failures_of(self).record(exc, f"in {type(self).__name__}.{method.__name__}")
                return None

        return guarded

    return decorate
