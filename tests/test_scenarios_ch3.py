"""The thesis's chapter 3 scenarios flown end to end (slow: run with `pytest -m slow`).

Known answers: Table 3.1 gives the order of the MSE (LTI-MPC: x 2.4e-3, y 1.1e-2, z 3.1e-5,
psi 2.6e-6; LTV-MPC: x 3.4e-3, y 1.8e-2, z 1.7e-4, psi 7.6e-7); the thesis reports the LTI-MPC
unstable in scenario 2.
"""

from __future__ import annotations

import dataclasses

import pytest

from bridge.flight import fly
from missions import load_mission, resolve_mission

pytestmark = pytest.mark.slow


TABLE_3_1 = {"lti-mpc": {"x": 2.4e-3, "y": 1.1e-2}, "ltv-mpc": {"x": 3.4e-3, "y": 1.8e-2}}  # MSE [m^2]


@pytest.mark.parametrize("controller", ["lti-mpc", "ltv-mpc"])
def test_scenario_1_square_without_noise(controller):
    """x and y within a factor of 10 of Table 3.1, both ways (measured: LTI x 4.0e-3, y 2.3e-3; LTV
    x 6.8e-3, y 4.9e-3). z and psi are bounded only: ours are below the thesis's in z (3.5e-6 and
    6.9e-6 against 3.1e-5 and 1.7e-4) and the LTV's psi is 27x above (2.1e-5 against 7.6e-7)."""
    result = fly(load_mission(resolve_mission("ch3_square")), controller)
    s = result.summary
    assert result.outcome.ok, result.detail
    assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0 and s["saturated_steps"] == 0
    for axis, thesis in TABLE_3_1[controller].items():
        assert thesis / 10 < s["mse"][axis] < 10 * thesis, axis
    assert s["mse"]["z"] < 1e-3
    assert s["mse"]["psi"] < (1e-5 if controller == "lti-mpc" else 1e-4)


def test_scenario_2_ltv_takes_off_tracks_yaw_and_sets_the_load_down():
    result = fly(load_mission(resolve_mission("ch3_takeoff_yaw_landing")), "ltv-mpc")
    assert result.outcome.ok, result.detail
    modes = result.log.mode
    assert modes[0] == "slack" and "carried" in modes  # the load starts on the ground and is lifted
    lifted = modes.index("carried")
    assert "slack" in modes[lifted:]  # ... and is set down on the ground again at the end
    assert abs(result.log.x_load[-1][2]) < 0.05
    s = result.summary
    assert s["mse"]["psi"] < 1e-3 and s["mse"]["z"] < 1e-2


def test_scenario_2_lti_goes_unstable_as_the_thesis_reports():
    """The thesis (3.3.2): the LTI-MPC "became unstable ... due to the inability to cope with the rope's
    length variation at take-off and landing and, mainly, ... yaw". Here it loses the plant during the
    take-off with the load still on the ground (the state leaves its bounds at 0.1 s, the QP
    infeasible from the sixth step), long before the first yaw turn (t = 25 s): the rope-length
    reason. A loss of control, not any failure: no controller error, no time-out."""
    from plant.outcome import RunOutcome

    result = fly(load_mission(resolve_mission("ch3_takeoff_yaw_landing")), "lti-mpc")
    assert result.outcome in (RunOutcome.STATE_BOUND, RunOutcome.GROUND_IMPACT, RunOutcome.NAN), result.outcome
    assert result.summary["controller_errors"] == 0
    assert result.summary["duration_s"] < 6.0  # during the take-off (the rope slack), before any yaw
    assert result.log.mode[0] == "slack"


def test_scenario_3_short_horizon_tracks_as_well_with_noise():
    """N_p = 2 against N_p = 100 with the thesis's noise: the same MSEs (measured: to 1e-11)."""
    mission = load_mission(resolve_mission("ch3_square"))
    noisy = dataclasses.replace(mission, noise=dataclasses.replace(mission.noise, enabled=True))
    long_, short = fly(noisy, "lti-mpc"), fly(noisy, "lti-mpc-short")
    assert long_.outcome.ok and short.outcome.ok
    # "as well" exactly: no constraint becomes active, so both are the LQR of the terminal cost
    # (the dual-mode MPC with the Riccati terminal weight, test_ch3_mpc.py): the same flight
    for axis in ("x", "y", "z", "psi"):
        assert short.summary["mse"][axis] == pytest.approx(long_.summary["mse"][axis], rel=1e-6), axis


def test_sample_qgc_plan_flies_as_a_reference():
    """The shipped .plan (take-off, waypoints, yaw turns) flown by the LTV-MPC up to its descent. The
    LTV-MPC ignores obstacles and the first leg goes through the plan's exclusion circle, which is solid
    (docs/obstacles.md): it is left out here (the EMPC flies round it: tests/test_empc.py)."""
    mission = load_mission(resolve_mission("sample_plan"))
    result = fly(dataclasses.replace(mission, duration=100.0, obstacles=()), "ltv-mpc")
    assert result.outcome.ok, result.detail
    s = result.summary
    assert s["mse"]["x"] < 0.01 and s["mse"]["y"] < 0.01 and s["mse"]["z"] < 0.01 and s["mse"]["psi"] < 1e-3
