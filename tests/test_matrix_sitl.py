"""The combination matrix of issue 12, SITL columns (docs/sitl/matrix.md lists it and its last result).

Every registered controller (`controllers.registry.controller_names()`) x four ways a user flies the
two-process SITL (`tiltrotor sitl --lockstep`, real processes, a real MAVSDK 4 script):

- file:              `--mission short_line --autostart`: the file's mission flown from t = 0;
- upload:            no file; examples/mission_while_climbing.py takes off to 3 m, uploads a 1 m
                     4-waypoint MissionRaw square (head-on yaw) while climbing and starts it above
                     2.5 m, still climbing;
- upload+file:       the same with `--mission short_line` given (the upload replaces the file's
                     mission in both processes; the file's gust and noise stay: the world);
- upload+file+fence: the same plus an exclusion circle (r 0.2 m) 0.65 m beside the first leg (the
                     rotors reach 0.4 m from B): a solid, a geofence the autopilot enforces, and an
                     obstacle the avoiding controllers keep away from.

Each cell either completes (mission finished, then holding, no crash) or is refused before flying
with a one-line reason where the combination makes no sense (`REFUSED`, decided per controller
below). And: after a crash the vehicle reports it and a reboot lets the same script fly again.

The default suite runs a representative subset (`DEFAULT_CELLS`); the full grid is slow. With
TILTROTOR_MATRIX_OUT=FILE.md the results are written as the Markdown table of docs/sitl/matrix.md.
Cells run one after another on instances 100..109 (+ TILTROTOR_TEST_INSTANCE_OFFSET), a block whose
ports meet no other SITL test module's.
"""

from __future__ import annotations

import json
import os
import re
import time

import pytest
from support.mavlink_client import Client
from support.ports import instance_offset
from support.sitl_process import ROOT, Sitl, child_env, run_example

from controllers.registry import controller_names

MATRIX_INSTANCE = 100 + instance_offset()
LANES = 10
FILE = "short_line"
SCRIPT = ["--side", "1", "--altitude", "3", "--start-above", "2.5", "--timeout", "900"]
FENCE = ["--fence", "--fence-centre", "0.5", "-0.85", "--fence-radius", "0.2"]
COLUMNS = ("file", "upload", "upload+file", "upload+file+fence")
CELL_TIMEOUT_S = 1200.0
MIN_CLIMB_M_S = 0.2  # an upload column's mission starts while climbing at least this fast [m/s]

# The combinations that make no sense, decided per controller, with the reason the vehicle gives:
# - inner-loop (Appendix B inner loop alone) holds z and psi only; x, y drift: any mission that moves
#   sideways (the file's 1 m line, the uploaded square) is refused (bridge.sitl.feasibility).
# - lti-mpc, lti-mpc-short are linearised at one hover with psi = 0 (section 3.1): the file's line
#   at constant yaw is theirs, the head-on turns of the uploaded square (to 270 degrees) are not.
_NO_XY = "does not control x, y"
_YAW = "linearised at yaw 0"
REFUSED = {
    **{("inner-loop", column): _NO_XY for column in COLUMNS},
    **{(c, column): _YAW for c in ("lti-mpc", "lti-mpc-short") for column in COLUMNS[1:]},
}
# `tiltrotor sitl` refuses a --mission its --controller cannot fly before it starts anything
REFUSED_AT_START = {("inner-loop", column) for column in COLUMNS if column != "upload"}
DEFAULT_CELLS = {("rmpc", "upload+file")}
# Open findings of the matrix (docs/sitl/matrix.md, "Open findings"): cells that fail in some runs,
# marked xfail (not strict) until fixed. None open.
KNOWN_FAILURES: dict[tuple[str, str], str] = {}
CELLS = [(c, column) for c in controller_names() for column in COLUMNS]
RESULTS: list[dict] = []


def _params():
    for k, (controller, column) in enumerate(CELLS):
        marks = () if (controller, column) in DEFAULT_CELLS else (pytest.mark.slow,)
        if (controller, column) in KNOWN_FAILURES:
            marks = (*marks, pytest.mark.xfail(reason=KNOWN_FAILURES[controller, column], strict=False))
        yield pytest.param(controller, column, k % LANES, id=f"{controller}-{column}", marks=marks)


@pytest.fixture(scope="module", autouse=True)
def write_results():
    yield
    out = os.environ.get("TILTROTOR_MATRIX_OUT")
    if out and RESULTS:
        with open(out, "w") as f:
            f.write(markdown_table(RESULTS))
        with open(out + ".json", "w") as f:
            json.dump(RESULTS, f, indent=1)


def markdown_table(results: list[dict]) -> str:
    by = {(r["controller"], r["column"]): r for r in results}
    lines = ["| controller | " + " | ".join(COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for c in controller_names():
        cells = []
        for column in COLUMNS:
            r = by.get((c, column))
            cells.append("not run" if r is None else f"{r['result']} ({r['wall_s']:.0f} s)")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _sitl_args(controller: str, column: str) -> list[str]:
    args = ["--lockstep", "--controller", controller]
    if column == "file":
        args += ["--mission", FILE, "--autostart"]
    elif column != "upload":
        args += ["--mission", FILE]
    return args


def _refused_at_start(instance: int, args: list[str]) -> str:
    """`tiltrotor sitl ARGS` refused before starting: its one error line (exit code 2)."""
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "sitl", "--instance", str(instance), *args],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("tiltrotor: error:"), result.stderr
    return lines[0]


def _fly_file(sitl: Sitl, api: Client) -> tuple[str, str]:
    """The file column: the autostarted mission to its end (STATUSTEXT on the API link)."""
    deadline = time.monotonic() + CELL_TIMEOUT_S
    while time.monotonic() < deadline:
        msg = api.recv("STATUSTEXT", 5.0)
        assert sitl.proc.poll() is None, sitl.log()
        if msg is None:
            continue
        if msg.text.startswith("Plant:"):
            return "crashed", msg.text
        if msg.text.startswith("Mission complete"):
            return "completes", msg.text
    return "timeout", ""


def _fly_upload(sitl: Sitl, column: str) -> tuple[str, str]:
    args = ["--url", sitl.api_url, *SCRIPT, *(FENCE if column.endswith("fence") else [])]
    result = run_example("mission_while_climbing", *args, timeout=CELL_TIMEOUT_S)
    last = {line.split(":", 1)[0]: line for line in result.stdout.splitlines() if ":" in line}
    if result.returncode == 0:
        finished = [line for line in result.stdout.splitlines() if line.startswith("mission finished")]
        assert finished and ("HOLD" in finished[-1] or "LAND" in finished[-1]), result.stdout  # holding at the end
        started = re.search(r"mission started at ([-\d.]+) m, climbing at ([-\d.]+) m/s", result.stdout)
        assert started is not None, result.stdout
        climb = float(started.group(2))
        assert climb > MIN_CLIMB_M_S, f"the mission started at {climb} m/s: not while climbing\n{result.stdout}"
        return "completes", f"{finished[-1]}; started at {started.group(1)} m climbing at {climb:.2f} m/s"
    if result.returncode == 3:
        return "refused", last["refused"]
    if result.returncode == 4:
        return "crashed", last["crashed"]
    return "failed", f"exit {result.returncode}: {result.stdout[-400:]} {result.stderr[-400:]}"


@pytest.mark.parametrize("controller, column, lane", list(_params()))
def test_matrix_cell(controller, column, lane):
    instance = MATRIX_INSTANCE + lane
    start = time.monotonic()
    expected = REFUSED.get((controller, column))
    args = _sitl_args(controller, column)
    if (controller, column) in REFUSED_AT_START:  # refused by `tiltrotor sitl` itself, before anything starts
        line = _refused_at_start(instance, args)
        outcome, detail = "refused", line
    else:
        api = Client("udpin", 14540 + instance) if column == "file" else None
        try:
            with Sitl(instance, *args) as sitl:
                outcome, detail = _fly_file(sitl, api) if column == "file" else _fly_upload(sitl, column)
                assert sitl.proc.poll() is None, f"tiltrotor sitl died:\n{sitl.log()}"
            assert sitl.proc.returncode == 0, sitl.log()
            log = sitl.log()
        finally:
            if api is not None:
                api.close()
        assert "Traceback" not in "".join(sitl.stderr), log
    RESULTS.append(
        {
            "controller": controller,
            "column": column,
            "result": outcome,
            "detail": detail,
            "wall_s": time.monotonic() - start,
        }
    )
    if expected is None:
        assert outcome == "completes", f"{controller} x {column}: {outcome}: {detail}"
    else:
        assert outcome == "refused" and expected in detail, f"{controller} x {column}: {outcome}: {detail}"


@pytest.mark.slow
def test_after_a_crash_the_vehicle_reports_it_and_a_reboot_lets_the_script_fly_again():
    instance = MATRIX_INSTANCE + LANES - 1
    with Sitl(instance, "--lockstep", "--controller", "stabiliser") as sitl:
        crash = run_example("crash_and_reboot", "--url", sitl.api_url, "--altitude", "2", timeout=600)
        assert crash.returncode == 0, f"{crash.stdout}\n{crash.stderr}\n{sitl.log()}"
        assert "crash reported: Plant: ground_impact" in crash.stdout
        assert "arming refused after the crash" in crash.stdout
        assert "the vehicle is back and armable" in crash.stdout
        again = run_example("mission_while_climbing", "--url", sitl.api_url, *SCRIPT, timeout=CELL_TIMEOUT_S)
        assert again.returncode == 0, f"{again.stdout}\n{again.stderr}\n{sitl.log()}"
        assert "mission finished" in again.stdout
    assert sitl.proc.returncode == 0
    stderr = "".join(sitl.stderr)
    assert "the autopilot restarted" in stderr  # the companion noticed the reboot and started over
    assert "rebooted at t =" in stderr
