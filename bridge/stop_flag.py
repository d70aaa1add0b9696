"""A stop request that a signal handler may set.

`threading.Event.set` takes the event's lock. Python runs a signal handler in the main thread
between two bytecodes, so a handler that calls `Event.set` while its own thread already holds that
lock deadlocks: a second signal arriving during the first handler's `set`, or a signal during the
main thread's own `Event.wait`. Found with `timeout -s INT 75 tiltrotor sitl ...`: GNU timeout sends
the signal to the command and to its process group, so the wrapper got SIGINT twice within
microseconds and hung in `on_signal -> Event.set -> Condition.__enter__` with its children alive.

`StopFlag` has the `Event` methods the flight loops use (`set`, `is_set`, `wait`) with no lock:
`set` is one attribute store, `wait` sleeps in slices of at most `POLL_S`, so a wait of a few
milliseconds (the autopilot's pacing) is as precise as `time.sleep` and a stop is seen within
`POLL_S` by every thread.
"""

from __future__ import annotations

import math
import time

POLL_S = 0.05  # the longest a waiting thread sleeps before it looks at the flag again [s]


class StopFlag:
    """Set once (by a signal handler or any thread); never cleared."""

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until set or `timeout` [s] passed (None: until set); returns whether it is set."""
        deadline = math.inf if timeout is None else time.monotonic() + max(0.0, float(timeout))
        while not self._set:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            time.sleep(min(remaining, POLL_S))
        return True
