"""The EMPC's forming of its QP and its command around the DAQP solve, partly compiled (C, cached).

Apart from its QP solve (~15 us) and the no-fly geometry near obstacles, the EMPC's step
(`controllers.economic.empc.Empc.update`) is some forty small numpy calls of 1-3 us each on
vectors of 3 to 140 entries: more call overhead than arithmetic (issue 15). Here the parts whose
numpy calls cost most per useful operation are two compiled calls, the parts where BLAS wins
stay numpy (the decision layout of `EmpcLayout`, the frames of `controllers.economic.empc`):

- `start(x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c, s)` (C): the state error
  Delta x_hat = [x - x^tr, integrals] with the yaw error wrapped (`plant.rotations.wrap_angle`),
  its horizontal pairs rotated into the heading frame (psi^tr: c = cos, s = sin), the guess v_bar
  (Delta x_hat_0, eta_0 = R3^T eta0 and eta_i = rho^i eta_0 (4.13) while no obstacle acts, z the
  previous plan shifted with a zero last entry) and the previous goal plan shifted, in the
  heading frame (eta_guess, for steps that avoid); 5 us where numpy took 15;
- `vectors(v_bar, u_flat, mode)` (numpy): the QP's linear term f = W_DF v_F and the constant
  rows' bounds lo - (U u_tr + C_F v_F), hi - (U u_tr + C_F v_F) of one mode (`Empc._mode`);
- `candidate(w, v_bar, D)` (numpy): v = v_bar with v_D = w (the solution), Delta x_tilde_{N_p} =
  T_e[N_p] v and the sufficient terminal-set test's sum_j c_j |x_j| (`Empc._inside_terminal_set`);
- `finish(v, u0, c, s)` (C): u = u^tr_0 + T_u[0] v clipped to the actuator limits, whether it was
  clipped, and the goal offsets in the world frame eta_world = R3 eta_i (i = 0..N_p); 4 us where
  numpy took 8.

The compiled operations per entry are those of the numpy expressions they replace (the same wrap,
the same subtractions in the same order, the same clip); only the products (T_u[0] v, the 2x2 and
3x3 rotations) sum in a different order than BLAS (a plain sum over the columns): the same
numbers to round-off (the commands of ch3_square and ch4_obstacles within 3e-14 of numpy's).
Calls through ctypes cost about 1-3 us per array argument, so the kernels work in buffers of
their own whose addresses are taken once (`lti_kernels`' pattern); `EmpcKernels(...)` compiles
them once (`plant.codegen.compile_c_library`) and falls back on the numpy expressions the
controller used before, bit for bit, without a C compiler (`compiled`). All arrays are
C-contiguous float64 (index arrays intp).
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np

from controllers.linear.lti_kernels import WRAP_C
from plant.codegen import compile_c_library
from plant.rotations import wrap_angle

_VOID_P, _INT, _DOUBLE = ctypes.c_void_p, ctypes.c_int, ctypes.c_double

SOURCE = (
    "\n#include <math.h>\n"
    + WRAP_C
    + r"""

/* y = M v, M (rows, n) row-major: each entry a plain sum over s = 0..n-1 */
static void matvec(const double *M, const double *v, double *y, int rows, int n) {
    for (int r = 0; r < rows; ++r) {
        const double *a = M + (long)r * n;
        double c = 0.0;
        for (int s = 0; s < n; ++s) c += a[s] * v[s];
        y[r] = c;
    }
}


/* in = [x (n_x), q_tr (n_q), qdot_tr (n_q), integral (n - n_x), eta0 (3), eta_plan (N_p 3), z_plan (N_c 4)];
   out = [v_bar (n_v), eta_guess (N_p 3), dx (n)]; pairs (6): the horizontal pairs (a, b) of dx rotated
   by R^T, R = [[c, -s], [s, c]]: (a, b) -> (a c + b s, -a s + b c) (row vector times R) */
void empc_start(const double *in, double *out, int n_x, int n_q, int n, int N_p, int N_c, int i_psi,
                const long *pairs, const double *decay, double c, double s, double pi, double two_pi) {
    const double *x = in, *q_tr = in + n_x, *qd_tr = q_tr + n_q, *integral = qd_tr + n_q;
    const double *eta0 = integral + (n - n_x), *eta_plan = eta0 + 3, *z_plan = eta_plan + 3 * N_p;
    const int n_v = n + 3 * (N_p + 1) + 4 * N_c;
    double *v = out, *eta_guess = out + n_v, *dx = eta_guess + 3 * N_p;
    for (int i = 0; i < n_q; ++i) dx[i] = x[i] - q_tr[i];
    for (int i = n_q; i < n_x; ++i) dx[i] = x[i] - qd_tr[i - n_q];
    for (int i = n_x; i < n; ++i) dx[i] = integral[i - n_x];
    dx[i_psi] = wrap(dx[i_psi], pi, two_pi);
    for (int i = 0; i < n; ++i) v[i] = dx[i];
    for (int p = 0; p < 3; ++p) {
        const double a = dx[pairs[2 * p]], b = dx[pairs[2 * p + 1]];
        v[pairs[2 * p]] = a * c + b * s;
        v[pairs[2 * p + 1]] = a * (-s) + b * c;
    }
    /* eta_0 = eta0 R3 (R3 = [[c, -s, 0], [s, c, 0], [0, 0, 1]]), eta_i = rho^i eta_0 */
    double *eta = v + n;
    eta[0] = eta0[0] * c + eta0[1] * s + eta0[2] * 0.0;
    eta[1] = eta0[0] * (-s) + eta0[1] * c + eta0[2] * 0.0;
    eta[2] = eta0[0] * 0.0 + eta0[1] * 0.0 + eta0[2] * 1.0;
    for (int i = 1; i <= N_p; ++i)
        for (int j = 0; j < 3; ++j) eta[3 * i + j] = decay[i - 1] * eta[j];
    /* the goal plan shifted (its last entry held), in the heading frame */
    for (int i = 0; i < N_p; ++i) {
        const double *e = eta_plan + 3 * (i + 1 < N_p ? i + 1 : N_p - 1);
        eta_guess[3 * i] = e[0] * c + e[1] * s + e[2] * 0.0;
        eta_guess[3 * i + 1] = e[0] * (-s) + e[1] * c + e[2] * 0.0;
        eta_guess[3 * i + 2] = e[0] * 0.0 + e[1] * 0.0 + e[2] * 1.0;
    }
    double *z = eta + 3 * (N_p + 1);
    for (int i = 0; i < 4 * (N_c - 1); ++i) z[i] = z_plan[4 + i];
    for (int i = 4 * (N_c - 1); i < 4 * N_c; ++i) z[i] = 0.0;
}

/* out = [u_sat (m), clipped (1), eta_world ((N_p + 1) 3)] from v (n_v) and u0 = u^tr_0 (m) */
void empc_finish(const double *v, const double *u0, double *out, const double *T_u0, int m, int n_v, int eta0,
                 int N_p, const double *u_min, const double *u_max, double c, double s) {
    double *u = out, *eta_world = out + m + 1;
    matvec(T_u0, v, u, m, n_v);
    int clipped = 0;
    for (int i = 0; i < m; ++i) {
        const double a = u0[i] + u[i];
        if (a < u_min[i] || a > u_max[i]) clipped = 1;
        const double b = a > u_min[i] ? a : (a < u_min[i] ? u_min[i] : a);  /* np.maximum (NaN stays) */
        u[i] = b < u_max[i] ? b : (b > u_max[i] ? u_max[i] : b);          /* np.minimum */
    }
    out[m] = (double)clipped;
    /* eta_world_i = eta_i R3^T: (e0 c - e1 s, e0 s + e1 c, e2) */
    for (int i = 0; i <= N_p; ++i) {
        const double *e = v + eta0 + 3 * i;
        eta_world[3 * i] = e[0] * c + e[1] * (-s) + e[2] * 0.0;
        eta_world[3 * i + 1] = e[0] * s + e[1] * c + e[2] * 0.0;
        eta_world[3 * i + 2] = e[0] * 0.0 + e[1] * 0.0 + e[2] * 1.0;
    }
}
"""
)


class EmpcKernels:
    """The EMPC's step around its QP (see module) for one controller's layout `L` (`EmpcLayout`):
    n_x state entries, n_q coordinates, i_psi the yaw's, pairs (3, 2) the horizontal pairs of
    Delta x_hat, decay (N_p,) rho^i, T_eN (n, n_v) = T_e[N_p], T_u0 (m, n_v) = T_u[0], l1 (n,) the
    terminal set's sufficient-test weights (None: no test), u_min, u_max (m,) the actuator limits."""

    def __init__(self, L, n_x, n_q, i_psi, pairs, decay, T_eN, T_u0, l1, u_min, u_max, cache_dir: Path | None = None):
        c = np.ascontiguousarray
        self.L = L
        self.n_x, self.n_q, self.i_psi = int(n_x), int(n_q), int(i_psi)
        self.pairs = c(np.asarray(pairs).reshape(-1), dtype=np.intp)
        self.decay = c(np.asarray(decay).reshape(-1), dtype=float)
        self.T_eN, self.T_u0 = c(T_eN, dtype=float), c(T_u0, dtype=float)
        self.l1 = None if l1 is None else c(l1, dtype=float)
        self.u_min, self.u_max = c(u_min, dtype=float), c(u_max, dtype=float)
        n, N_p, N_c, m, n_v = L.n, L.N_p, L.N_c, L.m, L.n_v
        self._in = np.zeros(n_x + 2 * n_q + (n - n_x) + 3 + 3 * N_p + 4 * N_c)
        self._start_out = np.zeros(n_v + 3 * N_p + n)
        self._fin_in = np.zeros(n_v + m)  # v, u^tr_0
        self._fin_out = np.zeros(m + 1 + 3 * (N_p + 1))
        self._lib = compile_c_library("empc_step", SOURCE, cache_dir)
        if self._lib is None:
            return
        lib = self._lib
        lib.empc_start.argtypes = [_VOID_P, _VOID_P] + [_INT] * 6 + [_VOID_P, _VOID_P] + [_DOUBLE] * 4
        lib.empc_finish.argtypes = [_VOID_P] * 4 + [_INT] * 4 + [_VOID_P, _VOID_P, _DOUBLE, _DOUBLE]
        for fn in (lib.empc_start, lib.empc_finish):
            fn.restype = None
        self._start_args = (self._in.ctypes.data, self._start_out.ctypes.data, self.n_x, self.n_q, n, N_p, N_c)
        self._start_args += (self.i_psi, self.pairs.ctypes.data, self.decay.ctypes.data)
        self._fin_args = (self._fin_in.ctypes.data, self._fin_in.ctypes.data + 8 * n_v, self._fin_out.ctypes.data)
        self._fin_args += (self.T_u0.ctypes.data, m, n_v, n, N_p, self.u_min.ctypes.data, self.u_max.ctypes.data)

    @property
    def compiled(self) -> bool:
        return self._lib is not None

    # ------------------------------------------------------------------ start
    def start(self, x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c: float, s: float):
        """(v_bar (n_v), eta_guess (N_p, 3), dx (n,)) of the step (new arrays; see module): x (n_x,)
        the (filtered) state, q_tr, qdot_tr (n_q,) the reference now, integral (n - n_x,), eta0 (3,),
        eta_plan (N_p, 3) the last goal plan (world frame), z_plan (N_c, 4), c, s: cos, sin psi^tr.
        dx is the world-frame Delta x_hat with the wrapped yaw error."""
        L = self.L
        if self._lib is None:
            return self._start_numpy(x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c, s)
        np.concatenate((x, q_tr, qdot_tr, integral, eta0, eta_plan.reshape(-1), z_plan.reshape(-1)), out=self._in)
        self._lib.empc_start(*self._start_args, c, s, math.pi, 2.0 * math.pi)
        out = self._start_out.copy()
        n_v = L.n_v
        return out[:n_v], out[n_v : n_v + 3 * L.N_p].reshape(L.N_p, 3), out[n_v + 3 * L.N_p :]

    def _start_numpy(self, x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c, s):
        L, n_q, n_x = self.L, self.n_q, self.n_x
        dx = np.empty(L.n)
        np.subtract(x[:n_q], q_tr, out=dx[:n_q])
        np.subtract(x[n_q:], qdot_tr, out=dx[n_q:n_x])
        dx[n_x:] = integral
        dx[self.i_psi] = wrap_angle(float(dx[self.i_psi]))
        R2 = np.array([[c, -s], [s, c]])
        pairs = self.pairs.reshape(3, 2)
        x0 = dx.copy()
        x0[pairs] = dx[pairs] @ R2
        R3 = np.eye(3)
        R3[:2, :2] = R2
        v_bar = np.zeros(L.n_v)
        v_bar[L.x0] = x0
        eta_bar = v_bar[L.eta_block].reshape(L.N_p + 1, 3)
        eta_bar[0] = eta0 @ R3
        eta_bar[1:] = self.decay[:, None] * eta_bar[0]
        eta_shifted = np.empty((L.N_p, 3))
        eta_shifted[:-1] = eta_plan[1:]
        eta_shifted[-1] = eta_plan[-1]
        z_bar = v_bar[L.z_block].reshape(L.N_c, 4)
        z_bar[:-1] = z_plan[1:]
        return v_bar, eta_shifted @ R3, dx

    # ------------------------------------------------------------------ vectors
    @staticmethod
    def vectors(v_bar, u_flat, mode: dict):
        """(f (n_d,), lo (n_c,), hi (n_c,)) of the QP of `mode` (`Empc._mode`) along v_bar (new arrays):
        f = W_DF v_F, the constant rows' bounds less U u_tr + C_F v_F. u_flat: u^tr stacked (m N_p,).
        In numpy (BLAS): a compiled loop over C_F (140 x 57) is slower than BLAS, and the call's
        overhead is what the four numpy calls cost (measured: 6.0 against 5.5 us)."""
        v_F = v_bar[mode["F"]]
        u_padded = np.zeros(u_flat.size + 1)  # U u_tr on the input rows: the appended zero elsewhere
        u_padded[:-1] = u_flat
        shift = u_padded[mode["u_padded_index"]] + mode["C_F"] @ v_F
        return mode["WF"] @ v_F, mode["lo"] - shift, mode["hi"] - shift

    # ------------------------------------------------------------------ candidate
    def candidate(self, w, v_bar, D):
        """(v (n_v,), x_N (n,), l1 sum or None) of a solution w (its first len(D) entries: v_D) along
        v_bar (new arrays): x_N = T_e[N_p] v, the sufficient test's sum_j c_j |x_N_j| (None: no test).
        In numpy (BLAS): 3 us, where a compiled call with its argument conversions took 9."""
        v = v_bar.copy()
        v[D] = w[: len(D)]
        x_N = self.T_eN @ v
        return v, x_N, None if self.l1 is None else float(np.abs(x_N) @ self.l1)

    # ------------------------------------------------------------------ finish
    def finish(self, v, u0, c: float, s: float):
        """(u_sat (m,), clipped, eta_world (N_p + 1, 3)) of the plan v (new arrays): the command
        u^tr_0 + T_u[0] v clipped to the limits, whether any entry lay strictly outside them, and
        the goal offsets eta_i in the world frame."""
        L = self.L
        if self._lib is None:
            u = u0 + self.T_u0 @ v
            u_sat = np.minimum(np.maximum(u, self.u_min), self.u_max)
            clipped = any(a < lo or a > hi for a, lo, hi in zip(u.tolist(), self.u_min, self.u_max, strict=True))
            R3 = np.eye(3)
            R3[:2, :2] = np.array([[c, -s], [s, c]])
            return u_sat, clipped, v[L.eta_block].reshape(L.N_p + 1, 3) @ R3.T
        self._fin_in[: L.n_v] = v
        self._fin_in[L.n_v :] = u0
        self._lib.empc_finish(*self._fin_args, c, s)
        out = self._fin_out.copy()
        m = L.m
        return out[:m], bool(out[m]), out[m + 1 :].reshape(L.N_p + 1, 3)
