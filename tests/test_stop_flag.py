"""bridge.stop_flag.StopFlag: set from a signal handler while the main thread waits on it, as the
commands' Ctrl-C handlers do; a wait is as precise as time.sleep."""

from __future__ import annotations

import signal
import threading
import time

from bridge.stop_flag import POLL_S, StopFlag


def test_a_handler_sets_it_while_the_main_thread_waits_and_again_inside_the_handler():
    flag = StopFlag()
    calls = []

    def handler(signum, _frame):
        calls.append(signum)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGUSR1)  # a second signal while the first handler runs
        flag.set()

    previous = signal.signal(signal.SIGUSR1, handler)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        signal.signal(signal.SIGALRM, lambda *_: signal.raise_signal(signal.SIGUSR1))
        start = time.monotonic()
        assert flag.wait(10.0) is True
        assert time.monotonic() - start < 0.2 + 2 * POLL_S + 0.5 and len(calls) == 2
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGUSR1, previous)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)


def test_wait_times_out_precisely_and_another_thread_sees_the_set():
    flag = StopFlag()
    start = time.monotonic()
    assert flag.wait(0.003) is False
    assert 0.003 <= time.monotonic() - start < 0.003 + POLL_S
    seen = []
    thread = threading.Thread(target=lambda: seen.append(flag.wait()))
    thread.start()
    time.sleep(0.1)
    assert thread.is_alive() and not flag.is_set()
    flag.set()
    thread.join(2 * POLL_S + 1.0)
    assert seen == [True] and flag.is_set()
