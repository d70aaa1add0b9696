"""`tiltrotor bench versus` and the timing fields of `tiltrotor bench` (known answers, not timings)."""

from __future__ import annotations

import numpy as np
import pytest
from support.refs import QuinticMove

from bridge.commands.bench import bench_controllers
from bridge.commands.versus import FIRST_MOVE_TOL, bench_versus
from controllers.linear.qp import make_backend
from controllers.tracking.mpc import LtiMpc, LtvMpc
from plant.coordinates import Perspective
from plant.sensors import SensorNoise, measure


def test_peers_find_our_first_move_on_the_short_lti_mpc():
    """Peers formulated independently (sparse multistage) reach our condensed QP's first move."""
    peers = ["cvxpy-clarabel", "casadi-opti-qpoases", "ours-osqp"]
    result = bench_versus(["lti-mpc-short"], ["ch3_square"], steps=25, peer_steps=2, only=peers)
    assert {r["peer"] for r in result["rows"]} == set(peers), result["errors"]
    for row in result["rows"]:
        assert set(row) >= {"peer", "controller", "p50", "p99", "ratio_p50", "first_move_max_abs_diff"}
        assert row["first_move_max_abs_diff"] <= FIRST_MOVE_TOL and row["first_move_equal"]
    floor = result["floor"]["lti-mpc-short/ch3_square"]
    assert floor["kkt_matches_solution"]


@pytest.mark.parametrize("controller", ["lti-mpc-short", "ltv-mpc"])
def test_hpipm_through_opti_solves_the_stage_ordered_qp(controller):
    """CasADi's HPIPM interface needs the QP in stage order (`OptiHpipmPeer`); so written, with the
    soft rows' slacks carried as states, it reaches our first move (the row used to fail in the
    interface's structure check)."""
    result = bench_versus([controller], ["ch3_square"], steps=25, peer_steps=2, only=["casadi-opti-hpipm"])
    assert not result["errors"], result["errors"]
    (row,) = result["rows"]
    assert row["steps"] == 2 and row["first_move_equal"] and "failed_steps_note" not in row


def test_bench_reports_solve_time_split_and_active_share():
    result = bench_controllers(["lti-mpc-short"], "ch3_square", steps=30)
    s = result["controllers"]["lti-mpc-short"]
    assert 0 < s["solve_ms"]["p50"] <= s["p50"]
    assert s["feedback_ms"]["p50"] > 0 and s["preparation_ms"]["p50"] > 0
    assert s["active_share"] == 0.0  # the thesis square: no constraint is ever active
    assert s["outside_solver_ratio"] > 0 and result["load"] is not None
    # the same ratio in thread CPU time (the solver's CPU time reported by the QP back-end)
    assert s["outside_solver_ratio_cpu"] > 0 and 0 < s["solve_cpu_ms"]["p50"] <= s["cpu_ms"]["p50"]


@pytest.mark.parametrize("name", ["empc", "rmpc", "rempc"])
def test_economic_and_tube_mpcs_report_their_solver_cpu_time(name):
    """The EMPC (its DAQP solves) and the cascades' outer MPCs (DAQP's set-up and solves) report the
    thread CPU time of the same spans as their wall solve time: the CPU ratio is theirs too."""
    s = bench_controllers([name], "ch3_square", steps=30)["controllers"][name]
    # a cascade solves on its outer steps only: compare with the CPU time of those
    step_cpu = s["outer_cpu"] if "outer_cpu" in s else s["cpu_ms"]
    assert s["solve_cpu_ms"] is not None and 0 < s["solve_cpu_ms"]["p50"] <= step_cpu["p50"]
    assert s["outside_solver_ratio_cpu"] > 0


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_active_rows_are_counted_where_the_bound_binds(backend):
    """min 1/2 |z|^2 - c^T z on the box [-1, 1]^4: rows with |c_i| > 1 bind (z_i = sign c_i), the others not."""
    qp = make_backend(backend)
    c = np.array([2.0, 0.5, -3.0, -0.2])
    qp.setup(np.eye(4), np.eye(4), -np.ones(4), np.ones(4))
    result = qp.solve(-c, -np.ones(4), np.ones(4))
    assert result.ok and np.allclose(result.z, np.clip(c, -1, 1), atol=1e-4)
    assert result.solve_cpu_s is not None and result.solve_cpu_s >= 0.0  # thread CPU time of the solve
    assert result.active == 2


def test_lti_mpc_reports_no_active_row_in_hover(vehicle, simulator):
    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    mpc = LtiMpc(vehicle)
    here = QuinticMove(state.xi_L, state.xi_L, t_start=100.0)
    mpc.reset(meas, here)
    assert mpc.update(meas.t, meas, here).diagnostics.active_constraints == 0


@pytest.mark.parametrize("kind", ["lti-mpc", "ltv-mpc"])
def test_prepare_after_the_command_gives_the_same_commands(vehicle, simulator, kind):
    """update() alone and update() + prepare() (real-time iteration split) command the same inputs."""
    state = simulator.reset_hover((0, 0, 1.0), 0.0, Perspective.LOAD)
    ref = QuinticMove(state.xi_L, state.xi_L + np.array([0.5, -0.3, 0.4]), t_start=0.05, T=1.0)
    noise, rng = SensorNoise(enabled=False), np.random.default_rng(1)
    a, b = (LtvMpc(vehicle), LtvMpc(vehicle)) if kind == "ltv-mpc" else (LtiMpc(vehicle), LtiMpc(vehicle))
    meas = measure(state, noise, rng)
    a.reset(meas, ref)
    b.reset(meas, ref)
    for _ in range(15):
        meas = measure(state, noise, rng)
        ua = a.update(meas.t, meas, ref).u
        assert a.prepare() is not None
        ub = b.update(meas.t, meas, ref).u
        assert np.allclose(ua, ub, atol=1e-12)
        state = simulator.step(ua)


def _short_lti_problem(vehicle, simulator):
    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    mpc = LtiMpc(vehicle)
    here = QuinticMove(state.xi_L, state.xi_L + np.array([0.3, 0.0, 0.0]), t_start=0.0, T=1.0)
    mpc.reset(meas, here)
    mpc.update(meas.t, meas, here)
    return mpc.step_problem()


def test_a_peer_runs_in_its_own_process_and_agrees(vehicle, simulator):
    """`run_peer`: the peer built and solved in a child process gives our first move."""
    from bridge.commands.versus import run_peer

    sp = _short_lti_problem(vehicle, simulator)
    run = run_peer("ours-osqp", [sp, sp], budget_s=120.0)
    assert run.build_error is None and not run.timed_out and len(run.times) == 2
    assert np.max(np.abs(run.moves[0] - sp.delta_u)) <= FIRST_MOVE_TOL


def test_a_peer_over_its_budget_gives_a_lower_bound_row():
    """A peer whose first step does not finish in its wall budget is a row with `lower_bound` (its
    time so far), not a run that waits for it: the do-mpc and dense-solver peers take minutes per step
    on the N_p = 100 problem. A budget of 1 ms cannot hold a cvxpy build and step."""
    result = bench_versus(
        ["lti-mpc-short"], ["ch3_square"], steps=25, peer_steps=1, only=["cvxpy-clarabel"], budget_s=1e-3
    )
    (row,) = result["rows"]
    assert row["lower_bound"] and row["steps"] == 0 and row["first_move_equal"] is None
    assert row["p50"] > 0 and "wall budget" in row["note"]


def test_a_peer_over_its_memory_cap_is_reported_not_fatal(vehicle, simulator):
    """A peer's process is capped (RLIMIT_AS): one that needs more is an error of that peer, and the
    caller goes on (an unbounded peer once took 23.8 GB and the kernel killed the whole bench)."""
    from bridge.commands.versus import run_peer

    sp = _short_lti_problem(vehicle, simulator)
    run = run_peer("cvxpy-clarabel", [sp], budget_s=120.0, memory_bytes=64 * 2**20)
    assert not run.times and (run.build_error or run.failure)  # MemoryError, or a library that cannot map
