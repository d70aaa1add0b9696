"""The LTV-MPC's per-step recursions through the window of step models, compiled (C, cached).

Both are chains of N_p small products that numpy runs as N_p separate calls (~1-2 us of call
overhead each, more than the arithmetic):

- `propagate(A_K, C, first)`: C[i] = A_K[i] C[i-1] for i = first..N_p-1 (the response of the
  predictions to the newest free increment, `controllers.linear.sliding`), C (N_p, n, m);
- `free_response(A_K, x0, X)`: X[0] = x0, X[i+1] = A_K[i] X[i] (the free response of the measured
  x_bar, the feedback phase), X (N_p + 1, n);
- `shifted_bounds(lower0, upper0, values, index, offset)`: the QP's bounds of the feedback phase,
  `finite_bounds(lower0 - s, upper0 - s)` with the state's shift s = values[index] (s[:len(offset)]
  += offset): one pass instead of six numpy calls (gather, add, two differences, two clips), the
  same operations on every entry (bit for bit).

`Kernels(cache_dir)` compiles them once (`plant.codegen.compile_c_library`) and falls back on the
same loops in numpy when there is no C compiler; the results agree to round-off (tests/test_sliding.py).
Arrays must be C-contiguous float64.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from controllers.linear.qp import INFINITE_BOUND, finite_bounds
from plant.codegen import compile_c_library

SOURCE = r"""
/* row-major: A (N, n, n), C (N, n, m), X (N + 1, n). Every entry is summed in the order
   s = 0..n-1 (the order of the plain loops); rows are computed in pairs or fours only so that
   independent sums overlap in the pipeline (a single sum chain waits on each addition). */
static void propagate4(const double *A, double *C, int N, int n, int first) {
    for (int i = first; i < N; ++i) {
        const double *a = A + (long)i * n * n;
        const double *prev = C + (long)(i - 1) * n * 4;
        double *out = C + (long)i * n * 4;
        int r = 0;
        for (; r + 1 < n; r += 2) {
            double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, b0 = 0.0, b1 = 0.0, b2 = 0.0, b3 = 0.0;
            const double *ar = a + r * n, *br = ar + n;
            for (int s = 0; s < n; ++s) {
                const double x = ar[s], y = br[s];
                const double *p = prev + s * 4;
                const double p0 = p[0], p1 = p[1], p2 = p[2], p3 = p[3];
                a0 += x * p0; a1 += x * p1; a2 += x * p2; a3 += x * p3;
                b0 += y * p0; b1 += y * p1; b2 += y * p2; b3 += y * p3;
            }
            double *o = out + r * 4;
            o[0] = a0; o[1] = a1; o[2] = a2; o[3] = a3; o[4] = b0; o[5] = b1; o[6] = b2; o[7] = b3;
        }
        for (; r < n; ++r) {
            double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
            const double *ar = a + r * n;
            for (int s = 0; s < n; ++s) {
                const double x = ar[s];
                const double *p = prev + s * 4;
                a0 += x * p[0]; a1 += x * p[1]; a2 += x * p[2]; a3 += x * p[3];
            }
            double *o = out + r * 4;
            o[0] = a0; o[1] = a1; o[2] = a2; o[3] = a3;
        }
    }
}

void propagate(const double *A, double *C, int N, int n, int m, int first) {
    if (m == 4) { propagate4(A, C, N, n, first); return; }  /* the chapter 3 MPCs' four inputs */
    for (int i = first; i < N; ++i) {
        const double *a = A + (long)i * n * n;
        const double *prev = C + (long)(i - 1) * n * m;
        double *out = C + (long)i * n * m;
        for (int r = 0; r < n; ++r) {
            double acc[64];
            for (int c = 0; c < m; ++c) acc[c] = 0.0;
            for (int s = 0; s < n; ++s) {
                const double ars = a[r * n + s];
                const double *p = prev + s * m;
                for (int c = 0; c < m; ++c) acc[c] += ars * p[c];
            }
            for (int c = 0; c < m; ++c) out[r * m + c] = acc[c];
        }
    }
}

void shifted_bounds(const double *lo0, const double *hi0, const double *values, const long *index,
                    const double *offset, int n_offset, int n, double bound, double *lo, double *hi) {
    for (int i = 0; i < n; ++i) {
        double s = index ? values[index[i]] : values[i];
        if (i < n_offset) s += offset[i];
        const double l = lo0[i] - s, h = hi0[i] - s;
        lo[i] = l < -bound ? -bound : l;  /* np.maximum(l, -bound): NaN stays NaN */
        hi[i] = h > bound ? bound : h;
    }
}

void free_response(const double *A, const double *x0, double *X, int N, int n) {
    for (int s = 0; s < n; ++s) X[s] = x0[s];
    for (int i = 0; i < N; ++i) {
        const double *a = A + (long)i * n * n;
        const double *x = X + (long)i * n;
        double *y = X + (long)(i + 1) * n;
        int r = 0;
        for (; r + 3 < n; r += 4) {
            const double *a0 = a + r * n, *a1 = a0 + n, *a2 = a1 + n, *a3 = a2 + n;
            double c0 = 0.0, c1 = 0.0, c2 = 0.0, c3 = 0.0;
            for (int s = 0; s < n; ++s) {
                const double xs = x[s];
                c0 += a0[s] * xs; c1 += a1[s] * xs; c2 += a2[s] * xs; c3 += a3[s] * xs;
            }
            y[r] = c0; y[r + 1] = c1; y[r + 2] = c2; y[r + 3] = c3;
        }
        for (; r < n; ++r) {
            double acc = 0.0;
            for (int s = 0; s < n; ++s) acc += a[r * n + s] * x[s];
            y[r] = acc;
        }
    }
}
"""
MAX_COLUMNS = 64  # m of `propagate` (the C accumulator)


class Kernels:
    """The two recursions, compiled if possible (see module)."""

    def __init__(self, cache_dir: Path | None = None):
        self._lib = compile_c_library("ltv_window_kernels", SOURCE, cache_dir)
        if self._lib is not None:
            double_p = ctypes.POINTER(ctypes.c_double)
            self._lib.propagate.argtypes = [double_p, double_p] + [ctypes.c_int] * 4
            self._lib.propagate.restype = None
            self._lib.free_response.argtypes = [double_p, double_p, double_p, ctypes.c_int, ctypes.c_int]
            self._lib.free_response.restype = None
            void_p, c_int = ctypes.c_void_p, ctypes.c_int
            self._lib.shifted_bounds.argtypes = [void_p] * 5 + [c_int, c_int, ctypes.c_double, void_p, void_p]
            self._lib.shifted_bounds.restype = None
            self._p = double_p

    @property
    def compiled(self) -> bool:
        return self._lib is not None

    def propagate(self, A_K: np.ndarray, C: np.ndarray, first: int) -> None:
        N, n, m = C.shape
        if self._lib is None or m > MAX_COLUMNS:
            for i in range(first, N):
                np.matmul(A_K[i], C[i - 1], out=C[i])
            return
        p = self._p
        self._lib.propagate(A_K.ctypes.data_as(p), C.ctypes.data_as(p), N, n, m, first)

    def free_response(self, A_K: np.ndarray, x0: np.ndarray, X: np.ndarray) -> None:
        N, n = A_K.shape[0], A_K.shape[1]
        if self._lib is None:
            X[0] = x0
            for i in range(N):
                np.dot(A_K[i], X[i], out=X[i + 1])
            return
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = self._p
        self._lib.free_response(A_K.ctypes.data_as(p), x0.ctypes.data_as(p), X.ctypes.data_as(p), N, n)

    def shifted_bounds(
        self,
        lower0: np.ndarray,
        upper0: np.ndarray,
        values: np.ndarray,
        index: np.ndarray | None = None,
        offset: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) = `finite_bounds(lower0 - s, upper0 - s)`, s = values[index] (values when
        index is None) with s[:len(offset)] += offset. lower0, upper0, values, offset: C-contiguous
        float64; index: C-contiguous intp."""
        if self._lib is None:
            s = values if index is None else values[index]
            if offset is not None:
                s = s.copy()
                s[: len(offset)] += offset
            return finite_bounds(lower0 - s, upper0 - s)
        n = lower0.shape[0]
        lower, upper = np.empty(n), np.empty(n)
        n_offset = 0 if offset is None else offset.shape[0]
        self._lib.shifted_bounds(
            lower0.ctypes.data,
            upper0.ctypes.data,
            values.ctypes.data,
            None if index is None else index.ctypes.data,
            None if offset is None else offset.ctypes.data,
            n_offset,
            n,
            INFINITE_BOUND,
            lower.ctypes.data,
            upper.ctypes.data,
        )
        return lower, upper
