"""After a crash: what the autopilot says, how it waits, and the reboot that lets a session go on.

When the plant run ends (`plant.simulator.State.outcome`: ground impact, state bound, NaN, or a
collision) the simulated vehicle is lost, as a real one would be. The autopilot then behaves like
PX4 after a crash:

- it says so: STATUSTEXT at EMERGENCY ("Plant: ground_impact at t = 12.34 s (...)"), then at
  CRITICAL how to go on (`REBOOT_HINT`); the vehicle is disarmed (forced); the HEARTBEAT's
  system_status is MAV_STATE_EMERGENCY; EXTENDED_SYS_STATE's landed state is ON_GROUND when the
  aircraft is on the ground (a ground impact) and UNDEFINED otherwise (its state estimate is no
  longer a vehicle's: left its bounds, NaN);
- it stops advancing, without a busy loop: no more plant steps and no state frames (the companion
  idles too); the loop sleeps in select() on its links (`IDLE_POLL_S` at most), answers every
  message, and sends HEARTBEAT, SYS_STATUS and EXTENDED_SYS_STATE once per wall second;
- commands that would fly (arm, take-off, land, RTL, mode changes, mission start) are DENIED with
  the reason (`flight_refusal`);
- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1 = 1 (reboot the autopilot), accepted when disarmed
  (always after a crash), restarts the simulation as PX4's SITL reboot does: the plant back at its
  initial state at t = 0 (the mission file's initial state, else on the ground at home), the
  flight logic at its start (disarmed in READY; armed in HOLD for a hover start; armed in MISSION
  with --autostart), while parameters and the mission, fence and rally lists are kept (PX4 keeps
  them across reboots). The companion sees the state frames' time go back and starts over too
  (`bridge.sitl.companion`), so a scripted session flies again from the same start.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from plant.outcome import RunOutcome

M = mavlink2
IDLE_POLL_S = 0.25  # longest sleep of the idle loop after a crash [wall s]
REBOOT_HINT = "Crashed: send MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 1) to restart the simulation"
REBOOT_AUTOPILOT = 1  # param1 of MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN


def announce(logic, state) -> None:
    """The crash messages (module docstring) and the forced disarm."""
    logic.say(f"Plant: {state.outcome.value} at t = {state.t:.2f} s ({state.detail})", M.MAV_SEVERITY_EMERGENCY)
    if logic.armed:
        logic.force_disarm("Disarmed: the plant run ended")
    logic.say(REBOOT_HINT, M.MAV_SEVERITY_CRITICAL)


def landed_state(state) -> int:
    """EXTENDED_SYS_STATE landed state after a crash (module docstring)."""
    if state.outcome is RunOutcome.GROUND_IMPACT or state.uav_on_ground:
        return M.MAV_LANDED_STATE_ON_GROUND
    return M.MAV_LANDED_STATE_UNDEFINED


def flight_refusal(state) -> tuple[int, str]:
    """(DENIED, reason) for a command that would fly after the crash."""
    return M.MAV_RESULT_DENIED, f"the plant run ended ({state.outcome.value}); reboot to fly again"


def reboot_problem(params: list[float], armed: bool, crashed: bool) -> tuple[int, str] | None:
    """Why MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with `params` is not carried out (None: reboot)."""
    action = int(params[0]) if params[0] == params[0] else 0
    if action == 0:
        return M.MAV_RESULT_ACCEPTED, "nothing to do"
    if action != REBOOT_AUTOPILOT:
        return M.MAV_RESULT_UNSUPPORTED, f"param1 {action}: only 1 (reboot the autopilot) is supported"
    if armed and not crashed:
        return M.MAV_RESULT_DENIED, "disarm first"
    return None
