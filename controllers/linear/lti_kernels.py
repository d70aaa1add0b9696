"""The LTI-MPC's feedback step around its QP solve, compiled (C, cached), in two calls.

The LTI-MPC's feedback phase (`controllers.tracking.mpc.LtiMpc`) is, apart from the QP solve, about
forty small numpy calls of 1-3 us each on vectors of 4 to ~1000 entries: more call overhead than
arithmetic. Here it is two compiled calls and one BLAS product:

- `feedback(x, x_tr, integral, du_prev, u_flat)`: the state error dx = x - x_tr with the yaw error
  wrapped (`plant.rotations.wrap_angle`), the incremental state x_bar = [dx, integral, du_prev]
  (3.8), (3.53) (compiled), G x_bar (numpy's BLAS product, as before: a compiled loop over the
  ~3000 x 28 G of the LTI-MPC is 2x slower than BLAS), then (compiled) the QP's linear term
  f = F x_bar (3.12), its bounds
  `finite_bounds(lower0 - U u_tr - G x_bar, upper0 - U u_tr - G x_bar)` (3.30), with U u_tr on the
  input rows only (the feed-forward's part, (3.20)-(3.22)), and P_u0 x_bar (the first increment's
  response to x_bar, (3.19));
- `command(plan, T, hold)`: delta_u =
  P_u0 x_bar + H_u0 z (3.19), du_k = du_{k-1} + delta_u, u = u_tr + du_k, and the integral of the
  regulated errors (held while the rope is slack).

The operations per entry are those of the numpy expressions they replace (the same wrap, the same
two differences of the bounds in the same order, the same clip); only the small products F x_bar,
P_u0 x_bar and H_u0 z sum in a different order than BLAS (a plain sum over the columns, four rows
at a time): the same numbers to round-off (~1e-16 relative; the commands of ch3_square and
ch3_fast_square within 2e-13 of numpy's, docs/decisions.md).

Calls through ctypes cost about 1-3 us per array argument (`ndarray.ctypes.data`), so the
kernels work in buffers of their own whose addresses are taken once: the step's inputs are copied
into one input buffer (one `np.concatenate`), the outputs come from one output buffer (one copy,
then views), and `command` reads dx, P_u0 x_bar, du_{k-1}, the integral and u_tr from the buffers
of the `feedback` call before it (call it after `feedback` of the same step). `LtiKernels(cache_dir)` compiles them once
(`plant.codegen.compile_c_library`) and falls back on the same expressions in numpy (the exact
expressions the controller used before, bit for bit) when there is no C compiler. All arrays are
C-contiguous float64 (the index array intp).
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np

from controllers.linear.qp import INFINITE_BOUND
from plant.codegen import compile_c_library
from plant.rotations import wrap_angle

_VOID_P, _INT, _DOUBLE = ctypes.c_void_p, ctypes.c_int, ctypes.c_double

WRAP_C = r"""
/* (angle + pi) mod 2 pi - pi with Python's / numpy's floor-mod (fmod moved to the divisor's sign) */
static double wrap(double a, double pi, double two_pi) {
    double m = fmod(a + pi, two_pi);
    if (m != 0.0) { if (m < 0.0) m += two_pi; } else m = 0.0;
    return m - pi;
}
"""
"""The yaw wrap of `plant.rotations.wrap_angle` in C (shared by the compiled controller steps)."""

SOURCE = (
    "\n#include <math.h>\n"
    + WRAP_C
    + r"""

/* y = M v, M (rows, n) row-major: each entry a plain sum over s = 0..n-1, four rows at a time */
static void matvec(const double *M, const double *v, double *y, int rows, int n) {
    int r = 0;
    for (; r + 3 < rows; r += 4) {
        const double *a0 = M + (long)r * n, *a1 = a0 + n, *a2 = a1 + n, *a3 = a2 + n;
        double c0 = 0.0, c1 = 0.0, c2 = 0.0, c3 = 0.0;
        for (int s = 0; s < n; ++s) {
            const double x = v[s];
            c0 += a0[s] * x; c1 += a1[s] * x; c2 += a2[s] * x; c3 += a3[s] * x;
        }
        y[r] = c0; y[r + 1] = c1; y[r + 2] = c2; y[r + 3] = c3;
    }
    for (; r < rows; ++r) {
        const double *a = M + (long)r * n;
        double c = 0.0;
        for (int s = 0; s < n; ++s) c += a[s] * v[s];
        y[r] = c;
    }
}


/* in = [x (n_x), x_tr (n_x), integral (n_i), du_prev (m), u_flat (n_u)];
   out = [x_bar (n), dx (n_x), f (k), pux (m), lower (r), upper (r)] (x_bar and dx here) */
void lti_state(const double *in, double *out, int n_x, int n_i, int m, int i_psi, double pi, double two_pi) {
    const double *x = in, *x_tr = in + n_x, *rest = in + 2 * n_x;
    double *x_bar = out, *dx = out + n_x + n_i + m;
    for (int i = 0; i < n_x; ++i) dx[i] = x[i] - x_tr[i];
    dx[i_psi] = wrap(dx[i_psi], pi, two_pi);
    for (int i = 0; i < n_x; ++i) x_bar[i] = dx[i];
    for (int i = 0; i < n_i + m; ++i) x_bar[n_x + i] = rest[i];
}

/* the rest of out (see lti_state) from x_bar and shift = G x_bar */
void lti_vectors(const double *in, double *out, const double *shift, int n_x, int n_i, int m,
                 const double *F, int k, const double *Pu0, const double *lo0, const double *hi0, int r,
                 int n_u, double bound) {
    const int n = n_x + n_i + m;
    const double *x_bar = out, *u_flat = in + 2 * n_x + n_i + m;
    double *f = out + n + n_x, *pux = f + k, *lo = pux + m, *hi = lo + r;
    matvec(F, x_bar, f, k, n);
    matvec(Pu0, x_bar, pux, m, n);
    for (int i = 0; i < r; ++i) {
        double l0 = lo0[i], h0 = hi0[i];
        if (i < n_u) { l0 -= u_flat[i]; h0 -= u_flat[i]; }  /* lower0 - U u_tr (as prepared before) */
        const double l = l0 - shift[i], h = h0 - shift[i];
        lo[i] = l < -bound ? -bound : l;  /* np.maximum(l, -bound): NaN stays NaN */
        hi[i] = h > bound ? bound : h;
    }
}

/* cmd = [delta_u (m), du (m), u (m), integral (n_i)] from plan (k) and the buffers of lti_state */
void lti_command(const double *in, const double *out, const double *plan, double *cmd, const double *Hu0,
                 const long *regulated, int n_x, int n_i, int m, int k, double T, int hold) {
    const int n = n_x + n_i + m;
    const double *integral = in + 2 * n_x, *du_prev = integral + n_i, *u_tr0 = du_prev + m;
    const double *dx = out + n, *pux = out + n + n_x + k;
    double *delta_u = cmd, *du = cmd + m, *u = cmd + 2 * m, *new_integral = cmd + 3 * m;
    matvec(Hu0, plan, delta_u, m, k);
    for (int i = 0; i < m; ++i) {
        delta_u[i] = pux[i] + delta_u[i];
        du[i] = du_prev[i] + delta_u[i];
        u[i] = u_tr0[i] + du[i];
    }
    for (int i = 0; i < n_i; ++i) new_integral[i] = hold ? integral[i] : integral[i] + T * dx[regulated[i]];
}
"""
)


class LtiKernels:
    """The LTI-MPC's feedback step before and after its QP solve (see module), for one controller:
    the constant matrices F (k, n), G (r, n), P_u0 (m, n), H_u0 (m, k) and the bounds lower0,
    upper0 (r,) are held (C-contiguous copies); n_x: entries of the state, i_psi: the yaw's,
    regulated: the entries of dx integrated (n_i,); n_u: the input rows (N_c m)."""

    def __init__(
        self, F, G, Pu0, Hu0, lower0, upper0, n_x: int, i_psi: int, regulated, n_u: int, cache_dir: Path | None = None
    ):
        c = np.ascontiguousarray
        self.F, self.G, self.Pu0, self.Hu0 = (c(a, dtype=float) for a in (F, G, Pu0, Hu0))
        self.lower0, self.upper0 = c(lower0, dtype=float), c(upper0, dtype=float)
        self.regulated = c(regulated, dtype=np.intp)
        self.n_x, self.i_psi, self.n_u = int(n_x), int(i_psi), int(n_u)
        self.k, self.r, self.m = self.F.shape[0], self.G.shape[0], self.Pu0.shape[0]
        self.n_i = len(self.regulated)
        n = self.n_x + self.n_i + self.m
        if self.F.shape[1] != n or self.G.shape[1] != n or self.Hu0.shape != (self.m, self.k):
            raise ValueError("F, G, P_u0 need n_x + n_i + m columns and H_u0 (m, k)")
        # the buffers (see module): input, output, G x_bar, the plan, the command's output
        self._in = np.zeros(2 * self.n_x + self.n_i + self.m + self.n_u)
        self._out = np.zeros(n + self.n_x + self.k + self.m + 2 * self.r)
        self._shift = np.zeros(self.r)
        self._plan = np.zeros(self.k)
        self._cmd = np.zeros(3 * self.m + self.n_i)
        self._x_bar = self._out[:n]  # the view G x_bar reads
        ends = np.cumsum([n, self.n_x, self.k, self.m, self.r, self.r])
        self._slices = [slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        self._lib = compile_c_library("lti_mpc_step", SOURCE, cache_dir)
        if self._lib is None:
            return
        lib = self._lib
        lib.lti_state.argtypes = [_VOID_P, _VOID_P] + [_INT] * 4 + [_DOUBLE] * 2
        lib.lti_vectors.argtypes = [_VOID_P] * 3 + [_INT] * 3 + [_VOID_P, _INT] + [_VOID_P] * 3 + [_INT] * 2
        lib.lti_vectors.argtypes += [_DOUBLE]
        lib.lti_command.argtypes = [_VOID_P] * 6 + [_INT] * 4 + [_DOUBLE, _INT]
        for fn in (lib.lti_state, lib.lti_vectors, lib.lti_command):
            fn.restype = None
        p = {name: getattr(self, name).ctypes.data for name in ("_in", "_out", "_shift", "_plan", "_cmd")}
        self._state_args = (p["_in"], p["_out"], self.n_x, self.n_i, self.m, self.i_psi, math.pi, 2.0 * math.pi)
        self._vector_args = (
            p["_in"], p["_out"], p["_shift"], self.n_x, self.n_i, self.m, self.F.ctypes.data, self.k,
            self.Pu0.ctypes.data, self.lower0.ctypes.data, self.upper0.ctypes.data, self.r, self.n_u, INFINITE_BOUND,
        )  # fmt: skip
        self._command_args = (
            p["_in"],
            p["_out"],
            p["_plan"],
            p["_cmd"],
            self.Hu0.ctypes.data,
            self.regulated.ctypes.data,
        )
        self._command_args += (self.n_x, self.n_i, self.m, self.k)

    @property
    def compiled(self) -> bool:
        return self._lib is not None

    def feedback(self, x, x_tr, integral, du_prev, u_flat):
        """(x_bar, dx, f, lower, upper, P_u0 x_bar) of the step (see module; new arrays): x (n_x,)
        the measured state, x_tr (n_x,) the reference state (3.57), integral (n_i,), du_prev (m,),
        u_flat (n_u,) the feed-forward inputs of the control horizon, stacked (3.58)."""
        if self._lib is None:
            self._numpy_step = (x, x_tr, integral, du_prev, u_flat)
            dx = x - x_tr
            dx[self.i_psi] = wrap_angle(dx[self.i_psi])
            x_bar = np.concatenate([dx, integral, du_prev])
            lower, upper = self.lower0.copy(), self.upper0.copy()
            lower[: self.n_u] -= u_flat
            upper[: self.n_u] -= u_flat
            shift = self.G @ x_bar
            bounds = np.maximum(lower - shift, -INFINITE_BOUND), np.minimum(upper - shift, INFINITE_BOUND)
            self._numpy_step += (dx, self.Pu0 @ x_bar)
            return x_bar, dx, self.F @ x_bar, *bounds, self._numpy_step[-1]
        np.concatenate((x, x_tr, integral, du_prev, u_flat), out=self._in)
        self._lib.lti_state(*self._state_args)
        np.dot(self.G, self._x_bar, out=self._shift)  # BLAS, as numpy's G @ x_bar
        self._lib.lti_vectors(*self._vector_args)
        out = self._out.copy()
        s = self._slices
        return out[s[0]], out[s[1]], out[s[2]], out[s[4]], out[s[5]], out[s[3]]

    def command(self, plan, T: float, hold: bool):
        """(delta_u, du_k, u, integral_k) after the `feedback` of this step (new arrays): the first
        increment (3.19) of the plan z (k,), the new du, the command u_tr + du and the integral,
        advanced by T [s] times the regulated errors unless hold."""
        if self._lib is None:
            x, x_tr, integral, du_prev, u_flat, dx, pux = self._numpy_step
            delta_u = pux + self.Hu0 @ plan
            du = du_prev + delta_u
            u = u_flat[: self.m] + du
            return delta_u, du, u, integral if hold else integral + T * dx[self.regulated]
        self._plan[:] = plan
        self._lib.lti_command(*self._command_args, T, int(hold))
        cmd = self._cmd.copy()
        m = self.m
        return cmd[:m], cmd[m : 2 * m], cmd[2 * m : 3 * m], cmd[3 * m :]
