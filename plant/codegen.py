"""Compile CasADi functions to C shared objects once, and cache them on disk.

The Python -> CasADi call overhead (~25 us) and the CasADi virtual machine are too slow for 1 kHz
integration, so the simulator's multi-step integrators are generated as C, compiled with the
system C compiler and loaded with `casadi.external`. The cache key is the SHA-256 of the generated
source and the compiler flags, so a changed model or vehicle gives a new file and an unchanged one
is never compiled twice. Concurrent processes on an empty cache (campaign workers) take a lock per
entry, so one compiles and the others wait, and the library is renamed into place atomically from a
uniquely named temporary file (`plant.cachefiles`): no process ever loads a partial file.

The compiled code is called through `ctypes` with preallocated numpy buffers (`NativeFunction`):
CasADi's own Python call converts every numpy argument to a DM (~50 us each), which would cost more
than the integration itself. Without a C compiler the CasADi function is wrapped in
`InterpretedFunction` with the same call signature and a warning is logged: everything still works,
only slower.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from plant.cachefiles import copy_atomically, entry_lock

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


class InterpretedFunction:
    """A CasADi function called with numpy arrays, returning a tuple of dense numpy arrays."""

    def __init__(self, function: ca.Function):
        self.function = function
        self.name = function.name()

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        out = self.function.call([ca.DM(np.asarray(a, dtype=float)) for a in args])
        result = []
        for o in out:
            buffer = _dense_buffer(o.shape)
            buffer[...] = np.asarray(o.full()).reshape(buffer.shape, order="F")
            result.append(buffer)
        return tuple(result)


def _dense_buffer(shape: tuple[int, int]) -> np.ndarray:
    """Column-major storage of a CasADi dense matrix: () for a scalar, (n,) for a row or column."""
    rows, cols = shape
    if rows == 1 and cols == 1:
        return np.zeros(())
    if rows == 1 or cols == 1:
        return np.zeros(rows * cols)
    return np.zeros((rows, cols), order="F")


class NativeFunction:
    """A compiled CasADi function called through ctypes with preallocated dense buffers.

    Arguments may be numpy arrays or floats of the function's input shapes; outputs are fresh
    dense numpy arrays of the output shapes. Not thread-safe (one set of buffers per instance).
    """

    def __init__(self, library: Path, function: ca.Function):
        self.name = function.name()
        self._lib = ctypes.CDLL(str(library))
        self._eval = getattr(self._lib, self.name)
        self._eval.restype = ctypes.c_int
        self._eval.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        work = getattr(self._lib, f"{self.name}_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sizes]) != 0:
            raise RuntimeError(f"{self.name}: work-size query failed")
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sizes)
        for i in range(function.n_in()):
            if not function.sparsity_in(i).is_dense():
                raise ValueError(f"{self.name}: input {i} is not dense")
        for i in range(function.n_out()):
            if not function.sparsity_out(i).is_dense():
                raise ValueError(f"{self.name}: output {i} is not dense")
        self._inputs = [_dense_buffer(function.size_in(i)) for i in range(function.n_in())]
        self._outputs = [_dense_buffer(function.size_out(i)) for i in range(function.n_out())]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        self._arg = (ctypes.c_void_p * max(sz_arg, 1))(*[a.ctypes.data for a in self._inputs])
        self._res = (ctypes.c_void_p * max(sz_res, 1))(*[o.ctypes.data for o in self._outputs])
        self._arg_p = ctypes.cast(self._arg, ctypes.c_void_p)
        self._res_p = ctypes.cast(self._res, ctypes.c_void_p)
        self._iw_p = self._iw.ctypes.data
        self._w_p = self._w.ctypes.data

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        for buffer, value in zip(self._inputs, args, strict=False):
            buffer[...] = value
        if self._eval(self._arg_p, self._res_p, self._iw_p, self._w_p, 0) != 0:
            raise RuntimeError(f"{self.name}: evaluation failed")
        return tuple(o.copy() for o in self._outputs)


def densified(function: ca.Function) -> ca.Function:
    """The same function with dense inputs and outputs (structural zeros stored as zeros)."""
    dense_in = all(function.sparsity_in(i).is_dense() for i in range(function.n_in()))
    dense_out = all(function.sparsity_out(i).is_dense() for i in range(function.n_out()))
    if dense_in and dense_out:
        return function
    args = [ca.MX.sym(function.name_in(i), *function.size_in(i)) for i in range(function.n_in())]
    outs = function.call(args)
    return ca.Function(function.name(), args, [ca.densify(o) for o in outs], function.name_in(), function.name_out())


def compile_function(function: ca.Function, cache_dir: Path | None = None) -> NativeFunction | InterpretedFunction:
    """The function compiled to C (cached on disk) and called natively; interpreted if that fails."""
    function = densified(function)
    cc = compiler()
    if cc is None:
        LOG.warning("no C compiler found: %s runs interpreted (slower)", function.name())
        return InterpretedFunction(function)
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
            with entry_lock(target):  # concurrent processes: one compiles, the others wait for it
                if not target.exists() and not _compile(cc, source, target, Path(tmp)):
                    return InterpretedFunction(function)
    return NativeFunction(target, function)


def _compile(cc: str, source: Path, target: Path, workdir: Path) -> bool:
    """Compile `source` in `workdir` and move the library onto `target` atomically; False on failure."""
    LOG.info("compiling %s (once; cached in %s)", target.stem.rsplit("-", 1)[0], target.parent)
    partial = workdir / target.name
    result = subprocess.run([cc, *CFLAGS, str(source), "-o", str(partial), "-lm"], capture_output=True, text=True)
    if result.returncode != 0:
        LOG.warning("compiling %s failed, running interpreted: %s", target.name, result.stderr.strip()[:300])
        return False
    copy_atomically(partial, target, mode=0o755)
    return True


def compile_c_library(name: str, source: str, cache_dir: Path | None = None, flags=("-O2", "-fPIC", "-shared")):
    """A small hand-written C library (`source`) compiled once and cached like the CasADi functions
    (key: SHA-256 of the source and the flags; built under the entry's lock and renamed into place
    atomically, as `compile_function`); the loaded `ctypes.CDLL`, or None without a C compiler or
    when compiling fails (the caller then uses its numpy path)."""
    cc = compiler()
    if cc is None:
        return None
    cache_dir = cache_dir or default_cache_dir()
    digest = hashlib.sha256(source.encode() + " ".join(flags).encode()).hexdigest()[:20]
    target = cache_dir / f"{name}-{digest}.so"
    if not target.exists():
        with entry_lock(target), tempfile.TemporaryDirectory() as tmp:  # one process compiles, the others wait
            if not target.exists():
                path = Path(tmp) / f"{name}.c"
                path.write_text(source)
                partial = Path(tmp) / target.name
                result = subprocess.run([cc, *flags, str(path), "-o", str(partial)], capture_output=True, text=True)
                if result.returncode != 0:
                    LOG.warning("compiling %s failed, using numpy: %s", name, result.stderr.strip()[:300])
                    return None
                copy_atomically(partial, target, mode=0o755)
    return ctypes.CDLL(str(target))
