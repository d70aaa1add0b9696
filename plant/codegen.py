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

Generating the source to find its key costs start-up time (CasADi's common-subexpression pass and
code generation: about 0.4 s for the LTV-MPC's Jacobian, 0.5 s for the plant's three integrators).
`compile_memoised` skips it: a small memo file, keyed by what the caller says the function depends
on and by the text of the Python sources that build it, names the library and its signature, so a
flight with an unchanged model loads the library without building the symbolic function at all.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import casadi as ca
import numpy as np

from plant.cachefiles import copy_atomically, entry_lock, write_atomically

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


@dataclasses.dataclass(frozen=True)
class Signature:
    """What calling a compiled function needs besides its library: its name and the (rows, cols) of
    each dense input and output."""

    name: str
    inputs: tuple[tuple[int, int], ...]
    outputs: tuple[tuple[int, int], ...]

    @classmethod
    def of(cls, function: ca.Function) -> Signature:
        """The signature of a function with dense inputs and outputs (ValueError otherwise)."""
        name = function.name()
        for i in range(function.n_in()):
            if not function.sparsity_in(i).is_dense():
                raise ValueError(f"{name}: input {i} is not dense")
        for i in range(function.n_out()):
            if not function.sparsity_out(i).is_dense():
                raise ValueError(f"{name}: output {i} is not dense")
        return cls(
            name,
            tuple(tuple(function.size_in(i)) for i in range(function.n_in())),
            tuple(tuple(function.size_out(i)) for i in range(function.n_out())),
        )


class NativeFunction:
    """A compiled CasADi function called through ctypes with preallocated dense buffers.

    Arguments may be numpy arrays or floats of the function's input shapes; outputs are fresh
    dense numpy arrays of the output shapes. Not thread-safe (one set of buffers per instance).
    `function`: the CasADi function the library was generated from, or its `Signature`.
    """

    def __init__(self, library: Path, function: ca.Function | Signature):
        signature = function if isinstance(function, Signature) else Signature.of(function)
        self.name, self.signature, self.library = signature.name, signature, Path(library)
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
        self._inputs = [_dense_buffer(shape) for shape in signature.inputs]
        self._outputs = [_dense_buffer(shape) for shape in signature.outputs]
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


def plant_sources() -> list[Path]:
    """The Python sources of the `plant` package (the models every compiled function is built from)."""
    return sorted(Path(__file__).parent.glob("*.py"))


def memo_key(name: str, key: str, sources: Iterable[Path]) -> str:
    """The memo's key: SHA-256 of the function's name, the caller's `key`, the text of `sources`, the
    compiler flags and the CasADi version (the parts that decide the generated code)."""
    digest = hashlib.sha256()
    for part in (name, key, " ".join(CFLAGS), ca.__version__):
        digest.update(part.encode() + b"\0")
    for path in sorted({Path(p).resolve() for p in sources}):
        digest.update(str(path.name).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:20]


def compile_memoised(
    name: str,
    key: str,
    build: Callable[[], ca.Function],
    sources: Iterable[Path] = (),
    cache_dir: Path | None = None,
) -> NativeFunction | InterpretedFunction:
    """`compile_function(build())`, without calling `build` when an earlier call with the same key
    left a memo: the library and signature are read from `<name>-memo-<key>.json` in the cache.

    key: text of everything the function depends on besides code (e.g. `Vehicle.fingerprint()`);
    sources: the Python files whose code builds it, besides the `plant` package's own (always
    included): a changed source, vehicle, CasADi or flag gives a new memo. `build()` must return a
    function named `name`. Without a C compiler: `build()` interpreted, as `compile_function`.
    """
    if compiler() is None:
        return compile_function(build(), cache_dir)
    cache_dir = cache_dir or default_cache_dir()
    memo = cache_dir / f"{name}-memo-{memo_key(name, key, [*plant_sources(), *sources])}.json"
    known = _read_memo(memo)
    if known is not None:
        return NativeFunction(*known)
    compiled = compile_function(build(), cache_dir)
    if isinstance(compiled, NativeFunction):
        entry = {"library": compiled.library.name, "signature": dataclasses.asdict(compiled.signature)}
        write_atomically(memo, lambda handle: handle.write(json.dumps(entry).encode()))
    return compiled


def _read_memo(memo: Path) -> tuple[Path, Signature] | None:
    """(library, signature) of a memo whose library is in the cache, else None."""
    try:
        entry = json.loads(memo.read_text())
        library = memo.parent / entry["library"]
        raw = entry["signature"]
        signature = Signature(
            raw["name"], tuple(tuple(s) for s in raw["inputs"]), tuple(tuple(s) for s in raw["outputs"])
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return (library, signature) if library.exists() else None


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
