"""Keep the start-up objects out of the cyclic garbage collector's full collections.

A process of this project builds its controller and plant (CasADi functions, the controllers'
matrices, scipy and pymavlink modules) before its loop starts: about 100,000 objects that live
until the end. CPython's full (generation 2) collection walks every tracked object, and it runs
whenever the objects that survived younger collections grow by a quarter: measured at 90-170 ms
per full collection at the start-up of the companion and the autopilot (2-core machine, load 3-6),
8-14 real-time periods of 12 ms if one came inside the loop. None came inside a 75 s run (the loop
does not grow the heap that much): this is insurance for long sessions.

`freeze_startup_objects()` collects once and then moves every surviving object into the permanent
generation (`gc.freeze`), which no collection walks: a full collection in the loop then costs what
the loop's own objects cost. Objects frozen are still freed by reference counting; only a
reference cycle among them that becomes garbage later is not collected (the start-up objects are
not dropped before exit, so none is lost in practice). `frozen_startup_objects()` is the same
around a block, undone at its end (`gc.unfreeze`), for `bridge.flight.fly`, which a campaign worker
calls many times in one process.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


def freeze_startup_objects(collect: bool = True) -> int:
    """Collect (unless `collect` is False) and freeze every object alive now; returns how many
    objects the permanent generation holds."""
    if collect:
        gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


@contextlib.contextmanager
def frozen_startup_objects() -> Iterator[None]:
    """Freeze the objects alive now for the block (no collection first: it would cost a full
    collection), and give them back to the collector after it."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
