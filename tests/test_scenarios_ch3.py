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


@pytest.mark.parametrize("controller", ["lti-mpc", "ltv-mpc"])
def test_scenario_1_square_without_noise(controller):
    result = fly(load_mission(resolve_mission("ch3_square")), controller)
    s = result.summary
    assert result.outcome.ok, result.detail
    assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0
    assert s["mse"]["x"] < 1e-2 and s["mse"]["y"] < 5e-2  # Table 3.1: x ~ 1e-3, y ~ 1e-2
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
    result = fly(load_mission(resolve_mission("ch3_takeoff_yaw_landing")), "lti-mpc")
    assert not result.outcome.ok


def test_scenario_3_short_horizon_tracks_as_well_with_noise():
    mission = load_mission(resolve_mission("ch3_square"))
    noisy = dataclasses.replace(mission, noise=dataclasses.replace(mission.noise, enabled=True))
    long_, short = fly(noisy, "lti-mpc"), fly(noisy, "lti-mpc-short")
    assert long_.outcome.ok and short.outcome.ok
    for axis in ("x", "y", "z"):
        assert short.summary["mse"][axis] < 2.0 * long_.summary["mse"][axis] + 1e-4


def test_sample_qgc_plan_flies_as_a_reference():
    """The shipped .plan (take-off, waypoints, yaw turns) flown by the LTV-MPC up to its descent. The
    LTV-MPC ignores obstacles and the first leg goes through the plan's exclusion circle, which is solid
    (docs/obstacles.md): it is left out here (the EMPC flies round it: tests/test_empc.py)."""
    mission = load_mission(resolve_mission("sample_plan"))
    result = fly(dataclasses.replace(mission, duration=100.0, obstacles=()), "ltv-mpc")
    assert result.outcome.ok, result.detail
    s = result.summary
    assert s["mse"]["x"] < 0.01 and s["mse"]["y"] < 0.01 and s["mse"]["z"] < 0.01 and s["mse"]["psi"] < 1e-3
