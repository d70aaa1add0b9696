"""The start-up freeze of the garbage collector (`bridge.heap`) and the late-frame runs of the
autopilot's real-time statistics (`AutopilotStats.count_realtime_frame`, `late_frames`)."""

from __future__ import annotations

import gc

from bridge.commands.autopilot import late_frames
from bridge.heap import freeze_startup_objects, frozen_startup_objects
from bridge.sitl.autopilot import LATE_RUNS_KEPT, AutopilotStats


def test_frozen_block_gives_the_objects_back():
    before = gc.get_freeze_count()
    kept = [[i] for i in range(1000)]  # tracked objects alive at the freeze
    with frozen_startup_objects():
        assert gc.get_freeze_count() >= before + len(kept)
    assert gc.get_freeze_count() == 0
    assert len(kept) == 1000


def test_freeze_counts_the_permanent_generation():
    try:
        assert freeze_startup_objects() == gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_late_frames_in_a_row_make_one_run():
    stats = AutopilotStats()
    answered = [False, False, False, True, True, False, True]
    for k, ok in enumerate(answered):
        stats.count_realtime_frame(0.012 * k, ok)
    assert stats.realtime_frames == 7 and stats.realtime_late == 4
    assert stats.late_runs == [[0.0, 0.024, 3], [0.06, 0.06, 1]]
    assert late_frames(stats) == " (at t = 0.000-0.024 s (3 in a row), 0.060 s)"
    assert late_frames(AutopilotStats()) == ""


def test_only_the_first_runs_are_kept():
    stats = AutopilotStats()
    for k in range(2 * LATE_RUNS_KEPT + 4):
        stats.count_realtime_frame(0.012 * k, k % 2 == 1)  # every other frame late
    assert len(stats.late_runs) == LATE_RUNS_KEPT and all(run[2] == 1 for run in stats.late_runs)
    assert stats.realtime_late == LATE_RUNS_KEPT + 2
    assert late_frames(stats).endswith(", ...)")
