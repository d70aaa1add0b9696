"""Compile CasADi functions to C shared objects once, and cache them on disk.

The Python -> CasADi call overhead (~25 us) and the CasADi virtual machine are too slow for 1 kHz
integration, so the simulator's multi-step integrators are generated as C, compiled with the
system C compiler and loaded with `casadi.external`. The cache key is the SHA-256 of the generated
source and the compiler flags, so a changed model or vehicle gives a new file and an unchanged one
is never compiled twice. Without a C compiler the original (interpreted) function is returned and a
warning is logged: everything still works, only slower.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

LOG = logging.getLogger(__name__)
CFLAGS = ("-O1", "-fPIC", "-shared")


def default_cache_dir() -> Path:
    """$TILTROTOR_CACHE, else $XDG_CACHE_HOME/tiltrotor-sitl, else ~/.cache/tiltrotor-sitl."""
    if os.environ.get("TILTROTOR_CACHE"):
        return Path(os.environ["TILTROTOR_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tiltrotor-sitl"


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on the PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


def compile_function(function: ca.Function, cache_dir: Path | None = None) -> ca.Function:
    """The same function as a compiled shared object (cached), or itself if compiling fails."""
    cc = compiler()
    if cc is None:
        LOG.warning("no C compiler found: %s runs interpreted (slower)", function.name())
        return function
    cache_dir = cache_dir or default_cache_dir()
    name = function.name()
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / f"{name}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        generator.add(function)
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            generator.generate()
        finally:
            os.chdir(cwd)
        code = source.read_bytes()
        digest = hashlib.sha256(code + " ".join(CFLAGS).encode() + ca.__version__.encode()).hexdigest()[:20]
        target = cache_dir / f"{name}-{digest}.so"
        if not target.exists():
            cache_dir.mkdir(parents=True, exist_ok=True)
            LOG.info("compiling %s (once; cached in %s)", name, cache_dir)
            partial = Path(tmp) / target.name
            result = subprocess.run([cc, *CFLAGS, str(source), "-o", str(partial), "-lm"],
                                    capture_output=True, text=True)
            if result.returncode != 0:
                LOG.warning("compiling %s failed, running interpreted: %s", name, result.stderr.strip()[:300])
                return function
            shutil.move(str(partial), str(target.with_suffix(".tmp")))
            os.replace(target.with_suffix(".tmp"), target)
    return ca.external(name, str(target))
