"""The MAVSDK examples run against the real `tiltrotor sitl --lockstep` (autopilot + companion).

examples/mission_square.py runs in tests/test_sitl_acceptance.py (a mission uploaded through MAVSDK,
flown by the companion's MPC, reported finished), with checks of what the companion did.
"""

from __future__ import annotations

import pytest
from support.sitl_process import FIRST_INSTANCE, Sitl, run_example


@pytest.fixture
def sitl(request):
    instance = FIRST_INSTANCE + request.param
    with Sitl(instance, "--lockstep", "--controller", "ltv-mpc") as s:
        yield s
        assert s.proc.poll() is None, f"tiltrotor sitl died during the example:\n{s.log()}"
    assert s.proc.returncode == 0, s.log()


def _check(result, sitl, *expected):
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}\n--- sitl ---\n{sitl.log()}"
    for text in expected:
        assert text in result.stdout, result.stdout


@pytest.mark.parametrize("sitl", [0], indirect=True)
def test_telemetry_example(sitl):
    result = run_example("telemetry", "--url", sitl.api_url, "--duration", "3")
    _check(result, sitl, "home: lat -19.", "armed: False", "position: lat", "attitude: roll", "telemetry done")


@pytest.mark.parametrize("sitl", [1], indirect=True)
def test_parameters_example(sitl):
    result = run_example("parameters", "--url", sitl.api_url, "--name", "MIS_TAKEOFF_ALT", "--value", "3.5")
    _check(result, sitl, "MIS_TAKEOFF_ALT set to 3.5")


@pytest.mark.slow
@pytest.mark.parametrize("sitl", [2], indirect=True)
def test_takeoff_and_land_example(sitl):
    result = run_example("takeoff_and_land", "--url", sitl.api_url, "--altitude", "2.0", "--hold", "2")
    _check(result, sitl, "taking off", "landed and disarmed")


@pytest.mark.slow
@pytest.mark.parametrize("sitl", [4], indirect=True)
def test_geofence_example(sitl):
    result = run_example("geofence_obstacle", "--url", sitl.api_url, "--radius", "0.4", "--altitude", "2.0")
    _check(result, sitl, "uploaded an exclusion circle", "flew past the fence", "landed")
