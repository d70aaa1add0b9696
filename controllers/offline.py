"""Disk cache of the controllers' offline products (terminal costs, terminal sets, gains).

`cached_arrays(kind, inputs, compute)` returns the arrays that `compute()` makes, read from
`<cache dir>/offline/<kind>-<sha256 of the inputs>.npz` when that file exists, and written there
(atomically) when it does not. The key covers every input array (shape, dtype and bytes) and a text
of the other parameters, so a changed model, weight or bound gives a new file.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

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
    if path.exists():
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:  # a damaged file is recomputed
            LOG.warning("ignoring unreadable cache file %s (%s)", path, exc)
    result = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **result)
    tmp.replace(path)
    return result
