"""Acceptance of issue 6 on the real processes (slow: each flies a mission in lockstep).

- a mission uploaded through MAVSDK is flown by the companion's MPC and reported finished;
- the same thesis mission flown by `tiltrotor sitl --lockstep --autostart` and by `tiltrotor fly`
  (same controller, same seed, measurement noise on) gives MSEs within 10 % of each other;
- killing the companion mid-flight: the autopilot holds within COM_OF_LOSS_T + one control period,
  then lands, touching down slower than 1 m/s;
- two instances run side by side on their own ports.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import yaml
from pymavlink import mavutil
from support.ports import api_port, autopilot_arguments
from support.sitl_process import FIRST_INSTANCE, ROOT, Sitl, child_env, run_example

from bridge.flight import fly
from missions import load_mission
from missions.catalog import resolve_mission

pytestmark = pytest.mark.slow
T_S = 0.012


def companion_summary(sitl: Sitl) -> dict:
    """The JSON the companion prints when it stops (forwarded by `tiltrotor sitl`)."""
    for line in reversed(sitl.stderr):
        if line.startswith("[companion] {"):
            return json.loads(line[len("[companion] ") :])
    raise AssertionError(f"no companion summary:\n{sitl.log()}")


def wait_for_line(sitl: Sitl, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(text in line for line in sitl.stderr):
            return
        assert sitl.proc.poll() is None, sitl.log()
        time.sleep(0.2)
    raise AssertionError(f"never saw {text!r}:\n{sitl.log()}")


@pytest.fixture(scope="module")
def noisy_square(tmp_path_factory):
    """Thesis chapter 3 trajectory 1 (ch3_square) with the measurement noise of section 3.3.1 on, its
    duration the reference's (48.8 s) so the SITL mission (MISSION until the reference ends) and
    `fly` cover the same periods."""
    data = yaml.safe_load(resolve_mission("ch3_square").read_text())
    data["noise"] = {"enabled": True}
    data.pop("duration", None)
    data["name"] = "ch3_square_noisy"
    path = tmp_path_factory.mktemp("missions") / "ch3_square_noisy.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_mavsdk_mission_is_flown_by_the_companion_mpc_and_finished():
    with Sitl(FIRST_INSTANCE, "--lockstep", "--controller", "ltv-mpc") as sitl:
        result = run_example("mission_square", "--url", sitl.api_url, "--side", "1.5", "--altitude", "2.0", timeout=900)
        assert result.returncode == 0, f"{result.stdout}\n{result.stderr}\n{sitl.log()}"
        assert "mission finished" in result.stdout and "landed" in result.stdout
        assert sitl.stop() == 0
    summary = companion_summary(sitl)
    assert summary["downloads"] == 1 and summary["download_failures"] == 0
    assert summary["controller_errors"] == 0 and summary["bad_frames"] == 0
    assert summary["mission_frames"] > 1000  # the MISSION periods were flown by the companion's ltv-mpc
    assert summary["controller_steps"] >= summary["mission_frames"]
    assert max(summary["mse"][a] for a in ("x", "y", "z")) < 0.05  # [m^2] it tracked the square


def test_sitl_lockstep_and_fly_give_the_same_mse(noisy_square):
    seed = 11
    with Sitl(
        FIRST_INSTANCE + 1,
        "--lockstep",
        "--autostart",
        "--mission",
        str(noisy_square),
        "--controller",
        "lti-mpc",
        "--seed",
        str(seed),
    ) as sitl:
        wait_for_line(sitl, "MISSION ended", timeout=900)
        assert sitl.stop() == 0
    sitl_mse = companion_summary(sitl)["mse"]
    fly_mse = fly(load_mission(noisy_square), "lti-mpc", seed=seed).summary["mse"]
    print("sitl", sitl_mse, "fly", fly_mse)
    for axis in ("x", "y", "z", "psi"):
        assert sitl_mse[axis] == pytest.approx(fly_mse[axis], rel=0.10), axis


class Listener:
    """The API link's telemetry (where MAVSDK listens), recorded with wall arrival times."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, dialect="common")
        self.attitude: list[tuple[float, float]] = []  # (wall s, simulated s)
        self.events: list[tuple[float, str]] = []  # (simulated s of the latest ATTITUDE, text)
        self.modes: list[tuple[float, int]] = []
        self.vz_down: list[tuple[float, float, float]] = []  # (simulated s, height [m], downward speed [m/s])
        self.landed_state = None

    def close(self) -> None:
        """Release the port now: a socket left to the garbage collector keeps the port bound (pymavlink
        sets SO_REUSEADDR), and the next module's MAVSDK on that instance got none of the datagrams."""
        self.conn.close()

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            t = self.attitude[-1][1] if self.attitude else 0.0
            if kind == "ATTITUDE":
                self.attitude.append((time.monotonic(), msg.time_boot_ms * 1e-3))
            elif kind == "STATUSTEXT":
                self.events.append((t, msg.text))
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                if not self.modes or self.modes[-1][1] != msg.custom_mode:
                    self.modes.append((t, msg.custom_mode))
            elif kind == "LOCAL_POSITION_NED":
                self.vz_down.append((msg.time_boot_ms * 1e-3, -msg.z, msg.vz))
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_state = msg.landed_state

    def sim_time(self) -> float:
        return self.attitude[-1][1] if self.attitude else 0.0

    def event_time(self, text: str) -> float:
        return next(t for t, e in self.events if text in e)


def test_killing_the_companion_holds_then_lands_softly():
    instance = FIRST_INSTANCE + 2
    mission = str(resolve_mission("ch3_square"))
    base = [sys.executable, "-m", "bridge.cli"]
    listener = Listener(api_port(instance))
    companion = subprocess.Popen(
        base + ["companion", "--instance", str(instance), "--mission", mission, "--controller", "lti-mpc"],
        cwd=ROOT,
        env=child_env(),
        stderr=subprocess.PIPE,
        text=True,
    )
    assert "companion ready" in companion.stderr.readline() + companion.stderr.readline()
    autopilot = subprocess.Popen(
        base
        + ["autopilot", "--instance", str(instance), *autopilot_arguments(instance)]
        + ["--mission", mission, "--lockstep", "--autostart"],
        cwd=ROOT,
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        while listener.sim_time() < 8.0:  # well into the square, flown by the companion
            listener.pump(0.1)
            assert autopilot.poll() is None and companion.poll() is None
        companion.send_signal(signal.SIGKILL)
        companion.wait()
        killed_wall = time.monotonic()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and listener.landed_state != mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND:
            listener.pump(0.2)
        listener.pump(1.0)
        assert autopilot.poll() is None, "the autopilot died"
    finally:
        listener.close()
        for proc in (companion, autopilot):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                proc.wait(20)
    # the last setpoint: the simulated time at which the lockstep stalled (0.5 s wall without an answer)
    after = [(w, t) for w, t in listener.attitude if w >= killed_wall - 0.05]
    gaps = [(after[k][1], after[k + 1][0] - after[k][0]) for k in range(len(after) - 1)]
    t_stall = next(t for t, gap in gaps if gap > 0.3)
    t_hold = listener.event_time("setpoints lost")
    com_of_loss_t = 1.0  # PX4's default, the autopilot's
    telemetry_step = 0.012  # ATTITUDE is sampled once per period at most
    print(f"stall at {t_stall:.3f} s, hold at {t_hold:.3f} s, events {listener.events}")
    assert com_of_loss_t - telemetry_step - T_S <= t_hold - t_stall <= com_of_loss_t + T_S + telemetry_step
    t_land = listener.event_time("Failsafe: landing")
    assert t_land > t_hold
    assert listener.landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
    descent = [(t, h, vz) for t, h, vz in listener.vz_down if t > t_land]
    near_ground = [vz for t, h, vz in descent if h < 0.6]
    assert near_ground, descent[-20:]
    assert max(near_ground) < 1.0  # [m/s] downward speed in the last half metre: a soft touchdown
    assert not any("impact" in e.lower() or "crash" in e.lower() for _, e in listener.events), listener.events


def test_two_instances_side_by_side():
    a, b = FIRST_INSTANCE + 3, FIRST_INSTANCE + 4
    with (
        Sitl(a, "--lockstep", "--controller", "stabiliser") as first,
        Sitl(b, "--lockstep", "--controller", "stabiliser") as second,
    ):
        for sitl, value in ((first, "3.1"), (second, "4.2")):
            result = run_example("parameters", "--url", sitl.api_url, "--value", value)
            assert result.returncode == 0, result.stdout + result.stderr
        for sitl, value in ((first, "3.1"), (second, "4.2")):  # each kept its own value
            result = run_example("parameters", "--url", sitl.api_url, "--value", value)
            assert f"MIS_TAKEOFF_ALT = {value}" in result.stdout, result.stdout
        assert first.proc.poll() is None and second.proc.poll() is None
    assert first.proc.returncode == 0 and second.proc.returncode == 0
