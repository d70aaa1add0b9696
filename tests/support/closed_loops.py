"""Seeded closed-loop problems shaped like the thesis's models, for the set-layer tests and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are


@dataclass(frozen=True)
class ClosedLoop:
    """A random discrete plant x+ = A x + B u with its LQR gain K (u = K x) and A_K = A + B K."""

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    A_K: np.ndarray


def lqr_gain(A: np.ndarray, B: np.ndarray, P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K = -(R + Bᵀ P B)⁻¹ Bᵀ P A, the gain of (4.42) for a given Lyapunov matrix P."""
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def random_closed_loop(n: int, m: int, rng: np.random.Generator, open_loop_radius: float = 1.02) -> ClosedLoop:
    """A random (A, B) with spectral radius open_loop_radius and its LQR closed loop (Q = I, R = I)."""
    A = rng.standard_normal((n, n))
    A *= open_loop_radius / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((n, m)) / np.sqrt(n)
    P = solve_discrete_are(A, B, np.eye(n), np.eye(m))
    K = lqr_gain(A, B, P, np.eye(m))
    return ClosedLoop(A, B, K, A + B @ K)


def mechanical_closed_loop(
    n: int, m: int, rng: np.random.Generator, period_s: float = 0.05, input_scale: float = 1.0
) -> ClosedLoop:
    """A plant shaped like the thesis's models: n/2 weakly coupled, lightly damped second-order
    degrees of freedom (positions and velocities, like (4.104)) sampled at period_s seconds, m inputs
    acting on the accelerations, LQR closed loop with Q = I, R = I. Its slow poles (near 1)
    make invariant-set iterations long, unlike a generic random matrix."""
    if n % 2:
        raise ValueError("n must be even (position and velocity per degree of freedom)")
    dof = n // 2
    stiffness = 0.2 * rng.standard_normal((dof, dof))
    stiffness = 0.5 * (stiffness + stiffness.T)
    damping = 0.1 * np.eye(dof)
    Ac = np.block([[np.zeros((dof, dof)), np.eye(dof)], [-stiffness, -damping]])
    Bc = np.vstack([np.zeros((dof, m)), input_scale * rng.standard_normal((dof, m))])
    M = expm(np.block([[Ac, Bc], [np.zeros((m, n + m))]]) * period_s)
    A, B = M[:n, :n], M[:n, n:]
    P = solve_discrete_are(A, B, np.eye(n), np.eye(m))
    K = lqr_gain(A, B, P, np.eye(m))
    return ClosedLoop(A, B, K, A + B @ K)
