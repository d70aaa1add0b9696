"""Tuning and gains of the inner loop (Appendix B): one mixed H2/H-inf design per output.

Each output i in {z, phi, theta, psi} has, after the feedback linearisation, the error chain
e~_i = [int e_i, e_i, e_i', e_i'', e_i'''] with input u~_i = e_i'''' (B.15): five integrators,
sampled with zero-order hold at T_s = 12 ms (B.16), pi_i entering like the input (B_pi = B_u).
The thesis's K = blkdiag(K_i, K_p, K_d, K_dd, K_ddd) (B.14), (B.15) couples no outputs, and the data
of (B.16)-(B.23) are block diagonal over the outputs, so the 20-state problem separates into four
5-state problems with the same structure (the norms are the sum (H2) and the maximum (H-inf) of
the channels'): each is solved on its own, fast and well conditioned.

Weights (the thesis gives no numbers; decisions, README):
  H = [diag(h_0 w^5, h_1 w^4, h_2 w^3, h_3 w^2, h_4 w); 0], D_u = [0; 1], D_pi = 0
with w the channel's bandwidth [rad/s] and h = (1, 3, 4, 3, 1): time-scale-free weights, so that
the H2 (LQR) poles scale with w. Regions: Re(lambda) > epsilon = 0.5 (no poles near the negative
real axis: no ringing at the sampling frequency, continuous-time speed below ~58 rad/s) and
|lambda| < varpi = exp(-sigma T_s) (decay rate at least sigma = w / 2). H-inf bound
rho = (hinf_factor * gamma_min)^2, gamma_min the smallest bound the LMIs (B.21)-(B.23) admit.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from controllers.inner.h2hinf import (
    LmiInfeasible,
    MixedProblem,
    MixedSolution,
    check_design,
    minimal_hinf_bound,
    solve_mixed,
)
from controllers.offline import cached_arrays
from plant.linearize import zoh

LOG = logging.getLogger(__name__)
CHAIN = 5  # [int e, e, e', e'', e''']


@dataclasses.dataclass(frozen=True)
class ChannelTuning:
    """Design data of one output's error chain.

    bandwidth: w [rad/s]; weights: h_0..h_4 (scaled by w^(5-j)); epsilon: Re(eig) > epsilon [-];
    decay: sigma [1/s], |eig| < exp(-sigma T_s) (None: w / 2); hinf_factor: rho = (factor *
    gamma_min)^2 (None: no H-inf constraint, H2 with the regions only).
    """

    bandwidth: float
    weights: tuple[float, ...] = (1.0, 3.0, 4.0, 3.0, 1.0)
    epsilon: float | None = 0.5
    decay: float | None = None
    hinf_factor: float | None = 1.5

    def __post_init__(self):
        if not (np.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise ValueError(f"bandwidth must be positive, got {self.bandwidth}")
        if len(self.weights) != CHAIN or any(w < 0 for w in self.weights):
            raise ValueError(f"weights must be {CHAIN} non-negative numbers, got {self.weights}")


@dataclasses.dataclass(frozen=True)
class InnerLoopTuning:
    """Tuning of the inner loop: one `ChannelTuning` per output and the sampling period."""

    z: ChannelTuning = ChannelTuning(bandwidth=4.0)
    phi: ChannelTuning = ChannelTuning(bandwidth=10.0)
    theta: ChannelTuning = ChannelTuning(bandwidth=12.0)
    psi: ChannelTuning = ChannelTuning(bandwidth=4.0)
    period_s: float = 0.012
    load_at_hinge: bool = True  # decoupled model with the load as a point mass at B (False: at the rope's end)
    compensate_hover: bool = True  # include the decoupled model's hover mismatch delta_hat (B.3) in b
    delta_hadamard_min: float = 1e-9  # |det Delta| / prod(column norms) below which Delta counts as singular

    def channels(self) -> tuple[ChannelTuning, ...]:
        return (self.z, self.phi, self.theta, self.psi)


def chain_model(period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B_u) of the ZOH-sampled chain of five integrators (B.16)."""
    A_c = np.diag(np.ones(CHAIN - 1), 1)
    B_c = np.zeros((CHAIN, 1))
    B_c[-1, 0] = 1.0
    return zoh(A_c, B_c, period_s)


def channel_problem(tuning: ChannelTuning, period_s: float, rho: float | None = None) -> MixedProblem:
    """The MixedProblem of one channel (rho: the H-inf bound; None: none)."""
    A, B = chain_model(period_s)
    w = tuning.bandwidth
    H = np.zeros((CHAIN + 1, CHAIN))
    H[:CHAIN, :CHAIN] = np.diag([tuning.weights[j] * w ** (CHAIN - j) for j in range(CHAIN)])
    D_u = np.zeros((CHAIN + 1, 1))
    D_u[CHAIN, 0] = 1.0
    decay = tuning.decay if tuning.decay is not None else 0.5 * w
    return MixedProblem(
        A=A,
        B_u=B,
        B_pi=B.copy(),
        H=H,
        D_u=D_u,
        D_pi=np.zeros((CHAIN + 1, 1)),
        rho=rho,
        epsilon=tuning.epsilon,
        varpi=float(np.exp(-decay * period_s)),
    )


def design_channel(tuning: ChannelTuning, period_s: float) -> tuple[MixedProblem, MixedSolution]:
    """Solve the channel's mixed problem (uncached). Falls back, logged, if infeasible:
    first without the H-inf bound, then without the regions (pure H2 = LQR)."""
    base = channel_problem(tuning, period_s)
    attempts = []
    if tuning.hinf_factor is not None:
        try:
            gamma_sq = minimal_hinf_bound(base)
            attempts.append(("mixed", dataclasses.replace(base, rho=float(tuning.hinf_factor**2 * gamma_sq))))
        except LmiInfeasible as exc:
            LOG.warning("inner loop: no H-inf bound is feasible in the region (%s)", exc)
    attempts.append(("H2 + regions", base))
    attempts.append(("H2", dataclasses.replace(base, epsilon=None, varpi=None)))
    last = None
    for label, problem in attempts:
        try:
            sol = solve_mixed(problem)
        except LmiInfeasible as exc:
            LOG.warning("inner loop design (%s) infeasible: %s", label, exc)
            last = exc
            continue
        check = check_design(problem, sol)
        if check.ok:
            if label != attempts[0][0]:
                LOG.warning("inner loop design relaxed to %s", label)
            return problem, sol
        LOG.warning("inner loop design (%s) failed its check: %s", label, check.min_eigenvalues)
    raise LmiInfeasible(f"no inner-loop design found: {last}")


@dataclasses.dataclass(frozen=True)
class InnerGains:
    """K (4 x 5): row i is the gain of output i on [int e, e, e', e'', e'''], u~ = -K_i e~_i;
    the (B.14) gains are K_i = -K[i, 0], K_p = -K[i, 1], ..., K_ddd = -K[i, 4]."""

    K: np.ndarray
    A: np.ndarray  # chain model (5 x 5)
    B: np.ndarray  # (5,)
    rho: np.ndarray  # H-inf bound used per channel (nan: none)
    epsilon: np.ndarray
    varpi: np.ndarray


def inner_gains(tuning: InnerLoopTuning) -> InnerGains:
    """The four channels' gains, designed once and then read from the offline cache."""
    T = tuning.period_s
    A, B = chain_model(T)
    rows, rhos, eps, varpis = [], [], [], []
    for name, ch in zip(("z", "phi", "theta", "psi"), tuning.channels(), strict=False):
        text = f"inner-loop-channel v2 T={T!r} {ch!r}"

        def compute(ch=ch, name=name):
            LOG.info("designing the inner loop's %s gains: mixed H2/H-inf LMIs (once; a few seconds)", name)
            problem, sol = design_channel(ch, T)
            return {
                "K": sol.K,
                "rho": np.array([np.nan if problem.rho is None else problem.rho]),
                "epsilon": np.array([np.nan if problem.epsilon is None else problem.epsilon]),
                "varpi": np.array([np.nan if problem.varpi is None else problem.varpi]),
            }

        data = cached_arrays("inner-h2hinf", [A, B], compute, text=text)
        rows.append(np.asarray(data["K"]).ravel())
        rhos.append(float(data["rho"][0]))
        eps.append(float(data["epsilon"][0]))
        varpis.append(float(data["varpi"][0]))
    return InnerGains(
        K=np.array(rows), A=A, B=B.ravel(), rho=np.array(rhos), epsilon=np.array(eps), varpi=np.array(varpis)
    )
