"""bridge.failures: a failure logged once with its traceback and counted; a stream of events logged
as one line per interval with its count (a manual clock: exact windows)."""

from __future__ import annotations

import logging

from bridge.failures import FailureLog, RateLimitedLog, never_raises

LOG = logging.getLogger("tests.failures")


def test_a_failure_log_logs_the_first_with_its_traceback_and_counts_the_rest(caplog):
    failures = FailureLog(LOG, "the widget")
    with caplog.at_level(logging.WARNING, logger="tests.failures"):
        for k in range(5):
            try:
                raise OSError(28, f"No space left on device ({k})")
            except OSError as exc:
                failures.record(exc, f"at step {k}")
    assert failures.count == 5 and bool(failures)
    assert failures.first == "OSError: [Errno 28] No space left on device (0)"
    (record,) = caplog.records
    assert record.levelno == logging.ERROR and record.exc_info[0] is OSError
    assert record.getMessage().startswith("the widget failed at step 0 (OSError: [Errno 28]")
    assert "Traceback" in caplog.text and caplog.text.count("Traceback") == 1


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_rate_limited_events_are_one_line_per_interval_with_the_count(caplog):
    clock = Clock()
    log = RateLimitedLog(LOG, "api link: bad packet", interval_s=1.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="tests.failures"):
        log.event("from 1.2.3.4:5 (bad CRC)")  # the first: at once
        for k in range(999):  # 999 more within 0.999 s: no line
            clock.now += 0.001
            log.event(f"from 1.2.3.4:5 (#{k})")
        lines = [r.getMessage() for r in caplog.records]
        assert lines == ["api link: bad packet from 1.2.3.4:5 (bad CRC); 1 so far"]
        clock.now += 0.002  # the second is over: the next event (or flush) writes the count
        log.flush(force=False)
        clock.now += 5.0
        log.flush(force=False)  # nothing pending: nothing written
        log.event("from 1.2.3.4:5 (late)")
        log.event("from 1.2.3.4:5 (later)")
        log.flush()  # closing: what is pending goes out now
    lines = [r.getMessage() for r in caplog.records]
    assert lines[1] == "api link: bad packet: 999 in the last 1.0 s (the last from 1.2.3.4:5 (#998)); 1000 so far"
    assert lines[2] == "api link: bad packet from 1.2.3.4:5 (late); 1001 so far"  # alone in its second
    assert lines[3] == "api link: bad packet from 1.2.3.4:5 (later); 1002 so far"
    assert len(lines) == 4 and log.total == 1002 and log.lines == 4


def test_never_raises_records_what_a_method_raises():
    class Part:
        def __init__(self):
            self.failures = FailureLog(LOG, "part")

        @never_raises(lambda self: self.failures)
        def work(self, x):
            return 1 / x

    part = Part()
    assert part.work(2) == 0.5 and part.work(0) is None and part.work(0) is None
    assert part.failures.count == 2 and part.failures.first.startswith("ZeroDivisionError")
