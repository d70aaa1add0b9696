"""What `tiltrotor sitl` does when one of its children ends on its own.

- **The companion ends** (killed, crashed, exited): the autopilot stays up, so the ground station
  keeps the vehicle and watches its offboard-loss failsafe fly (HOLD after COM_OF_LOSS_T of
  simulated time without setpoints, then COM_OBL_RC_ACT: land by default). The wrapper says what
  died on one line ("tiltrotor sitl: the companion (pid 123) was killed by SIGKILL; the autopilot
  stays up and flies its offboard-loss failsafe"). With `--restart-companion` it starts the
  companion again with the same command line (after `RESTART_DELAY_S`; a companion that dies
  within `QUICK_DEATH_S` of its start `MAX_QUICK_DEATHS` times in a row is not restarted again);
  the new companion finds the autopilot, loads its plan and flies again.
- **The autopilot ends**: there is no vehicle any more; the companion is stopped and the exit
  code is non-zero (the autopilot's code, or 1).
- **Ctrl-C or SIGTERM**: everything is stopped, exit code 0 (the caller of `supervise` does it).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable

RESTART_DELAY_S = 1.0  # wait before restarting a companion that ended [wall s]
QUICK_DEATH_S = 10.0  # a companion that ends this soon after its start died "quickly" [wall s]
MAX_QUICK_DEATHS = 3  # quick deaths in a row after which it is not restarted again
POLL_S = 0.2


def how_it_ended(code: int | None) -> str:
    """'exited with code 1' / 'was killed by SIGKILL' for a Popen return code."""
    if code is not None and code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def supervise(
    children: dict,
    stop: threading.Event,
    start_companion: Callable[[], object] | None = None,
    out=None,
) -> int | None:
    """Watch `children` ({"companion": child, "autopilot": child}, each with `proc` and `poll()`)
    until `stop` is set (returns None) or the autopilot ends (returns its exit code, 1 for 0 or None:
    it must not end on its own). `start_companion()` (given with --restart-companion) starts a new
    companion child and is called after the old one ended. Messages go to `out` (stderr)."""
    out = out or sys.stderr
    quick_deaths = 0
    companion_started = time.monotonic()
    restart_at: float | None = None
    while not stop.is_set():
        autopilot = children["autopilot"]
        code = autopilot.poll()
        if code is not None:
            print(
                f"tiltrotor sitl: the autopilot (pid {autopilot.proc.pid}) {how_it_ended(code)}; stopping the companion",
                file=out,
                flush=True,
            )
            return code if code not in (0, None) and code > 0 else 1
        companion = children.get("companion")
        if companion is not None and companion.poll() is not None:
            lived = time.monotonic() - companion_started
            quick_deaths = quick_deaths + 1 if lived < QUICK_DEATH_S else 0
            then = "it is restarted" if start_companion is not None else "restart it with --restart-companion"
            if start_companion is not None and quick_deaths >= MAX_QUICK_DEATHS:
                then = f"it died {quick_deaths} times within {QUICK_DEATH_S:.0f} s of its start: not restarted again"
                start_companion = None
            print(
                f"tiltrotor sitl: the companion (pid {companion.proc.pid}) {how_it_ended(companion.poll())}; "
                f"the autopilot stays up and flies its offboard-loss failsafe ({then})",
                file=out,
                flush=True,
            )
            children.pop("companion")
            restart_at = time.monotonic() + RESTART_DELAY_S if start_companion is not None else None
        if restart_at is not None and time.monotonic() >= restart_at:
            restart_at = None
            child = start_companion()
            children["companion"] = child
            companion_started = time.monotonic()
            print(f"tiltrotor sitl: restarted the companion (pid {child.proc.pid})", file=out, flush=True)
        stop.wait(POLL_S)
    return None
