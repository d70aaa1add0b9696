"""Safe writes into the shared on-disk cache (compiled C, offline sets) by concurrent processes.

Several processes (campaign workers on one host, or on hosts sharing a file system) may build the
same cache entry at the same time on an empty cache. Two rules keep the cache whole:

- `entry_lock(path)`: an exclusive advisory lock (`fcntl.flock`) on `<path>.lock` while an entry is
  built, so one process builds it and the others wait, then find it built (no work done twice).
  On file systems without `flock` (or on Windows) the lock is a no-op and the next rule suffices.
- `write_atomically(path, write)`: the content goes to a temporary file with a unique name in the
  entry's own directory (so the final rename never crosses file systems), is flushed to disk, and is
  renamed onto `path` with `os.replace`, which is atomic: a reader sees the old entry, no entry, or
  the whole new one, never a partial file. Two writers never share a temporary name.

The lock files stay next to their entries (a few bytes each): removing a lock file that another
process may be about to lock would break the lock.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

LOG = logging.getLogger(__name__)

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows: atomic renames only
    fcntl = None


@contextlib.contextmanager
def entry_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the cache entry `path` (blocking until it is free)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if fcntl is None:
        yield
        return
    with open(path.with_name(path.name + ".lock"), "a+b") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        except OSError as exc:  # e.g. a network file system without flock: renames still keep entries whole
            LOG.debug("no lock on %s (%s); relying on atomic renames", path, exc)
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def write_atomically(path: Path, write: Callable[[BinaryIO], None], mode: int = 0o644) -> None:
    """Create or replace `path` with the bytes `write(file)` writes, atomically (see module docstring)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def copy_atomically(source: Path, path: Path, mode: int = 0o644) -> None:
    """Copy the file `source` onto `path` atomically."""

    def write(handle: BinaryIO) -> None:
        with open(source, "rb") as src:
            while chunk := src.read(1 << 20):
                handle.write(chunk)

    write_atomically(path, write, mode)
