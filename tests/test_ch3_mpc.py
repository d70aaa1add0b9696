"""Chapter 3 MPCs: condensed prediction, known answers (LQR, closed form, LMI), constraints, flights."""

from __future__ import annotations

import numpy as np
import pytest
from support.refs import QuinticMove

from controllers.base import Status
from controllers.linear.condensed import condensed_cost, prediction_matrices
from controllers.linear.riccati import riccati_terminal
from controllers.tracking.mpc import LtiMpc, LtvMpc
from controllers.tracking.tuning import Chapter3Tuning
from missions import ConstantReference
from plant.coordinates import LOAD, Perspective
from plant.sensors import SensorNoise, measure


@pytest.fixture(scope="module")
def lti(vehicle):
    return LtiMpc(vehicle)


def test_prediction_matches_step_by_step_simulation(lti, rng):
    N_p, N_c = 15, 4
    A = np.broadcast_to(lti.A_bar, (N_p, 28, 28))
    B = np.broadcast_to(lti.B_bar, (N_p, 28, 4))
    for K in (None, lti.K):
        pred = prediction_matrices(A, B, N_c, K)
        x0, z = rng.normal(size=28) * 0.01, rng.normal(size=N_c * 4) * 0.1
        x = x0.copy()
        for i in range(N_p):
            du = (np.zeros(4) if K is None else K @ x) + (z[4 * i : 4 * i + 4] if i < N_c else 0)
            assert np.allclose(pred.P_u[i] @ x0 + pred.H_u[i] @ z, du)
            x = lti.A_bar @ x + lti.B_bar @ du
            assert np.allclose(pred.P[i] @ x0 + pred.H[i] @ z, x, atol=1e-12)


def test_unconstrained_thesis_parametrisation_equals_closed_form(lti, rng):
    N_p, N_c = 20, 5
    pred = prediction_matrices(
        np.broadcast_to(lti.A_bar, (N_p, 28, 28)), np.broadcast_to(lti.B_bar, (N_p, 28, 4)), N_c, None
    )
    Lambda, F = condensed_cost(pred, lti.Q, lti.R, lti.P_terminal)
    x0 = rng.normal(size=28) * 1e-3
    z_star = -np.linalg.solve(Lambda, F @ x0)

    # brute force: the cost as a function of z, minimised by least squares on its square-root form
    def cost(z):
        x, J = x0.copy(), 0.0
        for i in range(N_p):
            du = z[4 * i : 4 * i + 4] if i < N_c else np.zeros(4)
            J += du @ lti.R @ du
            x = lti.A_bar @ x + lti.B_bar @ du
            J += x @ (lti.P_terminal if i == N_p - 1 else lti.Q) @ x
        return J

    J_star = cost(z_star)
    for _ in range(5):
        assert cost(z_star + rng.normal(size=z_star.size) * 1e-4) > J_star
    assert np.allclose(Lambda, Lambda.T)


def test_unconstrained_dual_mode_mpc_is_the_lqr(vehicle, lti, simulator):
    """With the closed-loop parametrisation and the Riccati terminal cost, the unconstrained MPC is the
    LQR for any horizon: the optimal perturbations vanish and delta_u = K x_bar."""
    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    ref = ConstantReference(state.xi_L, tracks="load")
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    x = meas.x_load.copy()
    x[LOAD.q("x_L")] += 0.05  # a small error: no constraint active
    meas = type(meas)(t=meas.t, x_uav=meas.x_uav, x_load=x, rope_length=meas.rope_length)
    for tuning in (Chapter3Tuning(), Chapter3Tuning(N_p=2, N_c=1)):
        mpc = LtiMpc(vehicle, tuning)
        mpc.reset(meas, ref)
        command = mpc.update(meas.t, meas, ref)
        assert command.diagnostics.status is Status.OPTIMAL
        x_bar = np.zeros(28)
        x_bar[:20] = x - np.concatenate([mpc.trim.q + np.r_[state.xi_L - mpc.trim.q[:3], np.zeros(7)], np.zeros(10)])
        u_lqr = mpc.trim.u + mpc.K @ x_bar
        assert np.allclose(command.u, u_lqr, atol=1e-6)


def test_riccati_terminal_cost_satisfies_lmi_3_16(lti):
    """P from the Riccati equation makes the LMI (3.16) (with S = P^-1, Y = K S) positive semidefinite."""
    A, B, Q, R, P, K = lti.A_bar, lti.B_bar, lti.Q, lti.R, lti.P_terminal, lti.K
    S = np.linalg.inv(P)
    Y = K @ S
    n, m = B.shape
    Qh, Rh = np.sqrt(Q), np.sqrt(R)  # diagonal weights
    Z = np.zeros
    lmi = np.block(
        [
            [S, (A @ S + B @ Y).T, S @ Qh, Y.T @ Rh],
            [A @ S + B @ Y, S, Z((n, n)), Z((n, m))],
            [Qh @ S, Z((n, n)), np.eye(n), Z((n, m))],
            [Rh @ Y, Z((m, n)), Z((m, n)), np.eye(m)],
        ]
    )
    eig = np.linalg.eigvalsh(0.5 * (lmi + lmi.T))
    assert eig.min() > -1e-7 * eig.max()
    # and it is tight: P is the smallest such matrix (a slightly smaller P violates (3.14))
    A_f = A + B @ K
    P_small = 0.99 * P
    assert np.linalg.eigvalsh(P_small - A_f.T @ P_small @ A_f - Q - K.T @ R @ K).min() < 0


def test_min_trace_lmi_solution_is_the_riccati_solution(rng):
    """(3.17) on a small system solved with an SDP solver equals the discrete Riccati solution."""
    import cvxpy as cp

    n, m = 4, 2
    A = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    Q, R = np.diag(rng.uniform(0.5, 2, n)), np.diag(rng.uniform(0.5, 2, m))
    P_are, _ = riccati_terminal(A, B, Q, R)
    S, Y = cp.Variable((n, n), symmetric=True), cp.Variable((m, n))
    Qh, Rh = np.sqrt(Q), np.sqrt(R)
    lmi = cp.bmat(
        [
            [S, (A @ S + B @ Y).T, S @ Qh, Y.T @ Rh],
            [A @ S + B @ Y, S, np.zeros((n, n)), np.zeros((n, m))],
            [Qh @ S, np.zeros((n, n)), np.eye(n), np.zeros((n, m))],
            [Rh @ Y, np.zeros((m, n)), np.zeros((m, n)), np.eye(m)],
        ]
    )
    # min Tr(P) = min Tr(S^-1): maximise log det S is not the same; use the epigraph of Tr(S^-1)
    T = cp.Variable((n, n), symmetric=True)
    problem = cp.Problem(
        cp.Minimize(cp.trace(T)), [0.5 * (lmi + lmi.T) >> 0, cp.bmat([[T, np.eye(n)], [np.eye(n), S]]) >> 0]
    )
    problem.solve(solver="CLARABEL")
    assert problem.status == "optimal"
    assert np.allclose(np.linalg.inv(S.value), P_are, rtol=1e-3, atol=1e-4)


def test_constraints_hold_on_the_solution_and_infeasibility_is_a_fallback(vehicle, simulator):
    """Hard rows (3.48), as printed (`soft_state_constraints=False`): a load 0.95 m from its reference
    and moving away at 0.2 m/s: the position bound, 1 m, is active on the prediction and holds; at
    1.3 m no prediction can meet it (the error cannot drop by 0.3 m in one step): the QP is infeasible
    and the MPC falls back, counted, with a command inside the limits. (DAQP's warm-started workspace
    once reported "optimal" on this one, with the bound violated by 0.30 m: it had solved the previous
    problem; `controllers.linear.qp` reports DAQP's update code and checks the rows.) With the default soft rows (`controllers.linear.soft`) the 1.3 m case is no failure:
    the relaxed QP answers, the bound relaxed (slack > 0), the input rows still hard."""
    import dataclasses

    def first_command(offset: float, speed: float, tuning: Chapter3Tuning):
        state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
        ref = ConstantReference(state.xi_L + np.array([offset, 0.0, 0.0]), tracks="load")
        mpc = LtiMpc(vehicle, tuning)
        meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
        x = meas.x_load.copy()
        x[LOAD.qdot("x_L")] = -speed  # away from the reference
        meas = dataclasses.replace(meas, x_load=x)
        mpc.reset(meas, ref)
        command = mpc.update(meas.t, meas, ref)
        assert np.all(command.u >= vehicle.limits.u_min - 1e-9) and np.all(command.u <= vehicle.limits.u_max + 1e-9)
        assert mpc.x_max[LOAD.q("x_L")] == 1.0
        return mpc, command

    hard = Chapter3Tuning(soft_state_constraints=False)
    mpc, command = first_command(0.95, 0.2, hard)
    predicted, lo, hi = command.diagnostics.extra["x_bar_predicted"], mpc.x_min, mpc.x_max
    assert command.diagnostics.status is Status.OPTIMAL
    assert np.all(predicted <= hi + 1e-6) and np.all(predicted >= lo - 1e-6)
    assert np.abs(predicted[:, LOAD.q("x_L")]).max() == pytest.approx(1.0, abs=1e-6)  # active
    mpc, command = first_command(1.3, 0.0, hard)
    assert command.diagnostics.status is Status.FALLBACK and "infeasible" in command.diagnostics.detail
    assert command.diagnostics.extra["x_bar_predicted"] is None and command.diagnostics.solver_failures == 1
    mpc, command = first_command(1.3, 0.0, Chapter3Tuning())
    predicted = command.diagnostics.extra["x_bar_predicted"]
    assert command.diagnostics.status is Status.OPTIMAL and command.diagnostics.solver_failures == 0
    assert command.diagnostics.extra["slack"] > 0.0
    assert np.abs(predicted[:, LOAD.q("x_L")]).max() > 1.0 + 1e-3  # the bound relaxed, not met


@pytest.mark.parametrize("kind", ["lti-mpc", "lti-mpc-short", "ltv-mpc"])
def test_short_closed_loop_flight_completes(vehicle, simulator, kind):
    tuning = Chapter3Tuning(N_p=2, N_c=1) if kind == "lti-mpc-short" else Chapter3Tuning()
    mpc = LtvMpc(vehicle) if kind == "ltv-mpc" else LtiMpc(vehicle, tuning)
    state = simulator.reset_hover((0, 0, 1.0), 0.0, Perspective.LOAD)
    ref = QuinticMove(state.xi_L, state.xi_L + np.array([0.5, -0.3, 0.4]), t_start=0.3, T=2.5)
    noise, rng = SensorNoise(enabled=False), np.random.default_rng(1)
    mpc.reset(measure(state, noise, rng), ref)
    failures = 0
    while state.t < 6.0:
        command = mpc.update(state.t, measure(state, noise, rng), ref)
        failures = command.diagnostics.solver_failures
        assert np.all(command.u >= vehicle.limits.u_min - 1e-9) and np.all(command.u <= vehicle.limits.u_max + 1e-9)
        state = simulator.step(command.u)
        assert state.outcome is None
    target = ref.at(state.t).p_d[0]
    assert np.linalg.norm(state.xi_L - target) < 0.1
    assert failures == 0


def test_ltv_prestabilising_gain_is_rotated_with_the_yaw(vehicle):
    """The model is yaw-equivariant: the gain designed at psi = 0, rotated into the heading, gives the
    same closed-loop spectrum at every yaw (the unrotated gain does not stabilise at psi = pi)."""
    mpc = LtvMpc(vehicle)
    rho = []
    for psi in (0.0, 1.0, np.pi, 4.5):
        q = mpc.trim.q.copy()
        q[LOAD.q("psi_L")] = psi
        A, B = mpc.step_model(q, np.zeros(10), np.zeros(10), vehicle.l)
        rho.append(np.abs(np.linalg.eigvals(A + B @ mpc._gain(vehicle.l, psi))).max())
        if psi == np.pi:
            assert np.abs(np.linalg.eigvals(A + B @ mpc._gain(vehicle.l, 0.0))).max() > 1.0
    assert max(rho) < 1.0 and np.allclose(rho, rho[0], atol=1e-9)


@pytest.mark.parametrize("offset", [0.0, 0.95])
def test_lti_qp_in_the_deviation_from_the_unconstrained_minimiser_is_the_printed_qp(vehicle, simulator, offset):
    """The LTI-MPC solves its QP in z' = z - L x_bar (no linear term, `LtiMpc`): its plan is the
    solution of the QP (3.12), (3.30) as printed (`step_problem`: 1/2 z^T H z + f^T z, lower <= A z
    <= upper) solved with its linear term, at rest and with the position bound active (0.95 m away,
    moving away at 0.2 m/s, hard rows)."""
    import dataclasses

    from controllers.linear.qp import DaqpBackend

    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    ref = ConstantReference(state.xi_L + np.array([offset, 0.0, 0.0]), tracks="load")
    mpc = LtiMpc(vehicle, Chapter3Tuning(soft_state_constraints=False))
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    x = meas.x_load.copy()
    x[LOAD.qdot("x_L")] = -0.2 if offset else 0.0
    meas = dataclasses.replace(meas, x_load=x)
    mpc.reset(meas, ref)
    command = mpc.update(meas.t, meas, ref)
    sp = mpc.step_problem()
    printed = DaqpBackend()
    printed.setup(sp.H, sp.A_rows, sp.lower, sp.upper)
    result = printed.solve(sp.f, sp.lower, sp.upper)
    assert result.ok and command.diagnostics.status is Status.OPTIMAL
    assert command.diagnostics.active_constraints == result.active
    assert (result.active > 0) == (offset > 0)
    np.testing.assert_allclose(sp.z, result.z, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(result.z).max()))


def test_lti_reference_states_sampled_in_blocks_are_the_per_step_samples(vehicle, lti):
    """`LtiMpc.reference_block`: the reference states come from one window per 256 steps; the
    prepared reference and feed-forward are those of one window per step (to round-off: the sample
    times t_k + j T against t_{k+j}); while the rope length changes only the missing steps are sampled."""
    ref = QuinticMove([0.0, 0.0, 1.0], [1.0, 0.5, 1.5], t_start=0.1, T=2.0)
    calls = []
    sample = lti._reference

    def counted(reference, t, n, l):
        calls.append(n)
        return sample(reference, t, n, l)

    lti._reference = counted
    try:
        T = lti.period_s
        for l_step in (0.0, 1e-3):  # a constant rope length, then one that changes every step
            lti._ff.clear()
            lti._ff_reference, lti._states, calls[:] = None, None, []
            for k in range(300):
                l = vehicle.l - l_step * (300 - k)
                blocked = lti._prepare_reference(k * T, l, ref)
                Q, Qd, Qdd = sample(ref, k * T, lti.tuning.N_c, l)
                u_tr = np.array([lti._feedforward(q, qd, qdd, l)[0] for q, qd, qdd in zip(Q, Qd, Qdd, strict=True)])
                np.testing.assert_allclose(blocked.q_tr, Q[0], rtol=0, atol=1e-12)
                np.testing.assert_allclose(blocked.qd_tr, Qd[0], rtol=0, atol=1e-12)
                np.testing.assert_allclose(blocked.u_tr, u_tr, rtol=1e-12, atol=1e-12)
            if l_step == 0.0:
                # the first step (a new reference) its horizon 0..9, then 10..265 and 266..521
                assert calls == [lti.tuning.N_c, 256, 256]
            else:
                assert len(calls) == 300 and set(calls) == {lti.tuning.N_c}  # the whole horizon, as before
    finally:
        lti._reference = sample
