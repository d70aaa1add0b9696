"""Disk cache of the controllers' offline products (terminal costs, terminal sets, gains).

`cached_arrays(kind, inputs, compute)` returns the arrays that `compute()` makes, read from
`<cache dir>/offline/<kind>-<sha256 of the inputs>.npz` when that file exists, and written there
when it does not. Concurrent processes (campaign workers on an empty cache) compute an entry once:
the first takes the entry's lock (`plant.cachefiles.entry_lock`), the others wait and read its file,
which is written to a uniquely named temporary file and renamed into place atomically. The key covers every input array (shape, dtype and bytes) and a text
of the other parameters, so a changed model, weight or bound gives a new file.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from plant.cachefiles import entry_lock, write_atomically
from plant.codegen import default_cache_dir

LOG = logging.getLogger(__name__)


def cache_key(inputs: list[np.ndarray], text: str = "") -> str:
    """SHA-256 (first 20 hex digits) of the input arrays and a parameter text."""
    h = hashlib.sha256(text.encode())
    for a in inputs:
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:20]


def cached_arrays(
    kind: str,
    inputs: list[np.ndarray],
    compute: Callable[[], dict[str, np.ndarray]],
    text: str = "",
    cache_dir: Path | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of `compute()` for these inputs, computed once and then read from the disk cache."""
    path = (cache_dir or default_cache_dir()) / "offline" / f"{kind}-{cache_key(inputs, text)}.npz"
    cached = _read(path)
    if cached is not None:
        return cached
    with entry_lock(path):
        cached = _read(path)  # another process may have computed it while this one waited
        if cached is not None:
            return cached
        result = compute()
        write_atomically(path, lambda handle: np.savez(handle, **result))
    return result


def _read(path: Path) -> dict[str, np.ndarray] | None:
    """The arrays of the cache file `path`, or None if it is absent or damaged (then recomputed)."""
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        LOG.warning("ignoring unreadable cache file %s (%s)", path, exc)
        return None
