"""Regenerate the results pages of the documentation by running the commands they quote.

Run from the repository root, with the project installed in the environment that runs it:

    python docs/results/generate.py            # everything (about 10 minutes on 2 cores)
    python docs/results/generate.py --quick    # shorter benchmarks, no SITL-side benches (about 5 minutes)

It runs each command of the pages (`tiltrotor fly MISSION --controller NAME --summary ...`, `tiltrotor
bench ... --json`) one after the other, never in parallel (timings would disturb each other), and
writes `docs/results/chapter3.md`, `chapter4.md` and `timing.md`: every table carries the command
that produced it, the commit (`git rev-parse --short HEAD`, `+dirty` when the tree has uncommitted
changes), the machine (CPU model, cores, architecture, Python) with the load average before and after
the command, and the date. The raw JSON of every command goes to `docs/results/raw/` (committed,
excluded from the site). The thesis's own numbers (Tables 3.1-3.3, the text of chapter 4) stand
beside ours; they are constants below, typed once from the thesis.

Not shipped in the package; not a test. A command that fails is reported in its table (exit code,
last line of its error output) and the generator goes on.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "results"
RAW = OUT / "raw"
AXES = ("x", "y", "z", "psi")
INPUTS = ("f_R", "f_L", "tau_alpha_R", "tau_alpha_L")

# ----------------------------------------------------------------------------- the thesis's numbers
#: Table 3.1 (scenario 1, no noise): MSE [m^2, rad^2] and IADU (the thesis's (3.67)).
THESIS_3_1 = {
    "lti-mpc": {
        "mse": {"x": 0.00242810, "y": 0.01144221, "z": 0.00003113, "psi": 0.00000264},
        "iadu": {"f_R": 24.2534, "f_L": 23.7565, "tau_alpha_R": 2.6999, "tau_alpha_L": 3.5426},
    },
    "ltv-mpc": {
        "mse": {"x": 0.00335758, "y": 0.01768196, "z": 0.00017094, "psi": 0.00000076},
        "iadu": {"f_R": 9.16095, "f_L": 9.4805, "tau_alpha_R": 1.3370, "tau_alpha_L": 2.0421},
    },
}
#: Table 3.2 (scenario 3, measurement noise): N_p = 100 / N_c = 10 against N_p = 2 / N_c = 1.
THESIS_3_2 = {
    "lti-mpc": {
        "mse": {"x": 0.00495174, "y": 0.01455406, "z": 0.00270609, "psi": 0.00000552},
        "iadu": {"f_R": 2419.9, "f_L": 2422.9, "tau_alpha_R": 561.5, "tau_alpha_L": 801.7},
    },
    "lti-mpc-short": {
        "mse": {"x": 0.00428795, "y": 0.01312305, "z": 0.00257808, "psi": 0.00000542},
        "iadu": {"f_R": 1557.6, "f_L": 1586.5, "tau_alpha_R": 176.8, "tau_alpha_L": 207.0},
    },
}
#: Table 3.3: average and worst wall-clock time of one step [ms] (MATLAB, 3000 steps).
THESIS_3_3 = {"lti-mpc-short": (3.2, 11.6), "lti-mpc": (55.0, 129.8), "ltv-mpc": (202.2, 436.2)}


# ------------------------------------------------------------------------------------- the machine
def git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def commit() -> str:
    head = git("rev-parse", "--short", "HEAD")
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs/results")
    return head + ("+dirty" if dirty and dirty != "unknown" else "")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> str:
    try:
        return "/".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def machine() -> str:
    return (
        f"{cpu_model()}, {os.cpu_count()} cores, {platform.machine()}, "
        f"Python {platform.python_version()}, {platform.system()} {platform.release()}"
    )


# ------------------------------------------------------------------------------------ the commands
@dataclass
class Run:
    """One command, its JSON result and where it ran."""

    key: str
    argv: list[str]
    json_out: bool = False  # the command prints JSON (bench --json); else it writes --summary
    result: dict | None = None
    returncode: int | None = None
    error: str = ""
    load_before: str = ""
    load_after: str = ""
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def command(self) -> str:
        """The command as a reader types it (from the repository root)."""
        shown = self.argv if self.json_out else [*self.argv, "--summary", "out.json"]
        return "tiltrotor " + shlex.join(shown)

    def provenance(self) -> str:
        return f"load average {self.load_before} before, {self.load_after} after; {self.wall_s:.0f} s wall"


def tiltrotor() -> list[str]:
    beside = Path(sys.executable).with_name("tiltrotor")
    if beside.exists():
        return [str(beside)]
    found = shutil.which("tiltrotor")
    return [found] if found else [sys.executable, "-m", "bridge.cli"]


def execute(run: Run) -> Run:
    RAW.mkdir(parents=True, exist_ok=True)
    raw = RAW / f"{run.key}.json"
    argv = list(run.argv) if run.json_out else [*run.argv, "--summary", str(raw), "--quiet"]
    raw.unlink(missing_ok=True)
    print(f"[{time.strftime('%H:%M:%S')}] {run.command}", flush=True)
    run.load_before = load()
    t0 = time.perf_counter()
    proc = subprocess.run(tiltrotor() + argv, cwd=ROOT, capture_output=True, text=True)
    run.wall_s = time.perf_counter() - t0
    run.load_after = load()
    run.returncode = proc.returncode
    if run.json_out and proc.returncode == 0:
        raw.write_text(proc.stdout)
    try:
        run.result = json.loads(raw.read_text()) if raw.exists() else None
    except json.JSONDecodeError:
        run.result = None
    if run.result is None:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        run.error = lines[-1] if lines else f"exit code {proc.returncode}"
    print(f"    exit {proc.returncode} in {run.wall_s:.1f} s", flush=True)
    return run


def scenario3_mission() -> Path:
    """ch3_square with the measurement noise of section 3.3.1 on (scenario 3), beside the raw results."""
    text = (ROOT / "missions" / "thesis" / "ch3_square.yaml").read_text()
    old = "  enabled: false"
    if old not in text:
        raise SystemExit("missions/thesis/ch3_square.yaml: cannot find `noise.enabled: false` to switch on")
    text = text.replace(old, "  enabled: true ", 1)
    text = text.replace("name: ch3_square ", "name: ch3_square_noise ", 1)
    path = RAW / "ch3_square_noise.yaml"
    RAW.mkdir(parents=True, exist_ok=True)
    path.write_text("# Written by docs/results/generate.py: ch3_square with noise.enabled: true (scenario 3).\n" + text)
    return path


def plan(quick: bool) -> list[Run]:
    steps = "300" if quick else "1500"
    noise = str(scenario3_mission().relative_to(ROOT))
    runs = [
        Run("s1_lti", ["fly", "ch3_square", "--controller", "lti-mpc"]),
        Run("s1_ltv", ["fly", "ch3_square", "--controller", "ltv-mpc"]),
        Run("s3_lti", ["fly", noise, "--controller", "lti-mpc"]),
        Run("s3_short", ["fly", noise, "--controller", "lti-mpc-short"]),
        Run("s2_ltv", ["fly", "ch3_takeoff_yaw_landing", "--controller", "ltv-mpc"]),
        Run("s2_lti", ["fly", "ch3_takeoff_yaw_landing", "--controller", "lti-mpc"]),
        Run("c4_empc", ["fly", "ch4_obstacles", "--controller", "empc"]),
        Run("c4_rempc", ["fly", "ch4_obstacles", "--controller", "rempc"]),
        Run("c4_rmpc", ["fly", "ch4_square_yaw", "--controller", "rmpc"]),
        Run("c4_inner", ["fly", "ch4_square_yaw", "--controller", "inner-loop"]),
        Run(
            "b_ch3", ["bench", "--controller", "lti-mpc-short", "lti-mpc", "ltv-mpc", "--steps", steps, "--json"], True
        ),
        Run(
            "b_empc", ["bench", "--controller", "empc", "--mission", "ch4_obstacles", "--steps", steps, "--json"], True
        ),
        Run(
            "b_rmpc", ["bench", "--controller", "rmpc", "--mission", "ch4_square_yaw", "--steps", steps, "--json"], True
        ),
        Run(
            "b_rempc",
            ["bench", "--controller", "rempc", "--mission", "ch4_obstacles", "--steps", steps, "--json"],
            True,
        ),
        Run(
            "b_inner",
            ["bench", "--controller", "inner-loop", "stabiliser", "--mission", "hover", "--steps", steps, "--json"],
            True,
        ),
        Run("b_plant", ["bench", "plant", "--seconds", "10" if quick else "20", "--json"], True),
    ]
    if not quick:
        runs += [
            Run("b_autopilot", ["bench", "autopilot", "--seconds", "20", "--json"], True),
            Run("b_telemetry", ["bench", "telemetry", "--json"], True),
        ]
    return runs


# ------------------------------------------------------------------------------------------ tables
def sci(value) -> str:
    """A number for a table: integers whole, others to three significant digits."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    return f"{value:.3g}" if 1e-2 <= abs(value) < 1e4 or value == 0 else f"{value:.2e}"


def exp(value) -> str:
    """An MSE: always in e-notation, so a column compares at a glance."""
    return "–" if value is None else f"{value:.2e}"


def ms(value) -> str:
    return "–" if value is None else f"{value:.2f}"


def header(title: str, intro: str, stamp: dict) -> list[str]:
    return [
        f"# {title}",
        "",
        "<!-- Written by docs/results/generate.py; do not edit by hand: run it again. -->",
        "",
        intro,
        "",
        '!!! info "Provenance"',
        f"    Generated by `python docs/results/generate.py{' --quick' if stamp['quick'] else ''}` on "
        f"{stamp['date']} at commit `{stamp['commit']}`, on {stamp['machine']}; one BLAS thread "
        "(the command line sets it). Each table names its command and the load average around it "
        "(1/5/15 min); timings on a shared machine vary by up to 1.7x between runs.",
        "",
    ]


def failed(run: Run) -> list[str]:
    return [f"**`{run.command}` failed** (exit {run.returncode}): `{run.error}`", ""]


def flight_row(run: Run) -> str:
    s = run.result or {}
    return (
        f"| `{run.command}` | {s.get('outcome', 'failed')} | {s.get('input_limit_violations', '–')} | "
        f"{s.get('solver_failures', '–')} | {run.provenance()} |"
    )


def flights_table(runs: list[Run]) -> list[str]:
    rows = [
        "| command | outcome | input-limit violations | solver failures | machine load, time |",
        "|---|---|---|---|---|",
    ]
    return rows + [flight_row(r) for r in runs] + [""]


def mse_table(columns: list[tuple[str, dict | None]], what: str = "mse", unit_rows=None) -> list[str]:
    names = AXES if what == "mse" else INPUTS
    units = unit_rows or {"x": "m²", "y": "m²", "z": "m²", "psi": "rad²"}
    rows = ["| " + what.upper() + " | " + " | ".join(c for c, _ in columns) + " |"]
    rows.append("|---" * (len(columns) + 1) + "|")
    fmt = exp if what == "mse" else sci
    for name in names:
        cells = [fmt((values or {}).get(what, {}).get(name)) for _, values in columns]
        label = f"{'ψ' if name == 'psi' else name} [{units.get(name, '')}]" if units.get(name) else name
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return rows + [""]


def chapter3(runs: dict[str, Run], stamp: dict) -> str:
    lines = header(
        "Results: chapter 3 (Tables 3.1, 3.2)",
        "The thesis's scenarios of section 3.3 flown in-process (`tiltrotor fly`, lockstep, the seed of the "
        "mission file) beside the thesis's Tables 3.1 and 3.2. Our IADU is Σ|Δu|, the thesis's is its "
        "printed (3.67), which telescopes (see [Decisions](../decisions.md#iadu)): compare the MSE, not the "
        "IADU. The missions are our reconstructions of Figures 3.1-3.3 (the thesis gives them as figures "
        "only), so the same order of magnitude, not the same digits, is what agreement means here.",
        stamp,
    )
    s1 = [runs["s1_lti"], runs["s1_ltv"]]
    lines += ["## Scenario 1: ch3_square without noise (Table 3.1)", ""]
    lines += flights_table(s1)
    cols = [
        ("thesis LTI-MPC", THESIS_3_1["lti-mpc"]),
        ("ours `lti-mpc`", runs["s1_lti"].result),
        ("thesis LTV-MPC", THESIS_3_1["ltv-mpc"]),
        ("ours `ltv-mpc`", runs["s1_ltv"].result),
    ]
    lines += mse_table(cols)
    lines += mse_table(cols, "iadu", {"f_R": "N", "f_L": "N", "tau_alpha_R": "N·m", "tau_alpha_L": "N·m"})
    s3 = [runs["s3_lti"], runs["s3_short"]]
    lines += [
        "## Scenario 3: ch3_square with measurement noise (Table 3.2)",
        "",
        "The mission is `ch3_square` with `noise.enabled: true` (the thesis's 3σ values); the generator "
        "writes it to `docs/results/raw/ch3_square_noise.yaml`. With the closed-loop parametrisation and "
        "the Riccati terminal cost both horizons are the LQR while no constraint binds "
        "([Decisions](../decisions.md#increments-after-n_c-chapter-3-mpcs)), so equal columns mean that no "
        "constraint became active.",
        "",
    ]
    lines += flights_table(s3)
    cols = [
        ("thesis N_p = 100", THESIS_3_2["lti-mpc"]),
        ("ours `lti-mpc`", runs["s3_lti"].result),
        ("thesis N_p = 2", THESIS_3_2["lti-mpc-short"]),
        ("ours `lti-mpc-short`", runs["s3_short"].result),
    ]
    lines += mse_table(cols)
    lines += mse_table(cols, "iadu", {"f_R": "N", "f_L": "N", "tau_alpha_R": "N·m", "tau_alpha_L": "N·m"})
    s2 = [runs["s2_ltv"], runs["s2_lti"]]
    lines += [
        "## Scenario 2: take-off with the load on the ground, yaw turns, landing",
        "",
        'The thesis flies it with the LTV-MPC (Figures 3.9-3.14) and reports that the LTI-MPC "became '
        'unstable"; it gives no table.',
        "",
    ]
    lines += flights_table(s2)
    ltv, lti = runs["s2_ltv"].result or {}, runs["s2_lti"].result or {}
    lines += [
        "| | thesis | ours `ltv-mpc` | ours `lti-mpc` |",
        "|---|---|---|---|",
        f"| outcome | LTV-MPC completes; LTI-MPC unstable | {ltv.get('outcome', '–')} after "
        f"{sci(ltv.get('duration_s'))} s | {lti.get('outcome', '–')} after {sci(lti.get('duration_s'))} s |",
    ]
    for name in AXES:
        unit = "rad²" if name == "psi" else "m²"
        label = "ψ" if name == "psi" else name
        cells = [exp(r.get("mse", {}).get(name)) if r.get("outcome") == "completed" else "–" for r in (ltv, lti)]
        lines.append(f"| MSE {label} [{unit}] | not given | {cells[0]} | {cells[1]} |")
    lines += ["", f"`lti-mpc`: {lti.get('outcome_detail', '–')}.", ""]
    for run in (*s1, *s3, *s2):
        if run.result is None:
            lines += failed(run)
    return "\n".join(lines)


def chapter4(runs: dict[str, Run], stamp: dict) -> str:
    lines = header(
        "Results: chapter 4 (Figures 4.7-4.25)",
        "The thesis gives chapter 4's results as figures and sentences, not tables; its words stand beside "
        "our measured numbers. Missions: `ch4_obstacles` (Figure 4.4) and `ch4_square_yaw` (Figures 4.5, "
        "4.6), both with the thesis's measurement noise, `ch4_square_yaw` with the gusts of Figure 4.6. "
        "Clearance is the least signed distance d - r, over the control steps, of the vehicle's body balls "
        "(about B and the rotors) and the load's ball to every obstacle surface (negative inside: a "
        "collision ends the flight).",
        stamp,
    )
    empc, rempc = runs["c4_empc"], runs["c4_rempc"]
    lines += ["## Obstacle avoidance: ch4_obstacles, EMPC (4.1) and REMPC (4.3)", ""]
    lines += flights_table([empc, rempc])
    e, r = empc.result or {}, rempc.result or {}

    def mse(summary: dict, name: str) -> str:
        return exp(summary.get("mse", {}).get(name))

    lines += [
        "| | thesis EMPC (Fig. 4.7-4.13) | ours `empc` | thesis REMPC (Fig. 4.19-4.25) | ours `rempc` |",
        "|---|---|---|---|---|",
        f"| outcome | obstacles avoided, back on the path | {e.get('outcome', '–')} | avoided in the plane, "
        f"back on the path | {r.get('outcome', '–')} |",
        f'| clearance [m] | not given ("collision-free") | {sci(e.get("min_obstacle_clearance_m"))} | not given | '
        f"{sci(r.get('min_obstacle_clearance_m'))} |",
        f"| no-fly violations (steps) | – | {e.get('no_fly_violations', '–')} | – | {r.get('no_fly_violations', '–')} |",
        f"| MSE x, y [m²] | not given | {mse(e, 'x')}, {mse(e, 'y')} | not given | {mse(r, 'x')}, {mse(r, 'y')} |",
        f"| MSE z [m²], ψ [rad²] | not given | {mse(e, 'z')}, {mse(e, 'psi')} | not given | "
        f"{mse(r, 'z')}, {mse(r, 'psi')} |",
        f"| input limits | not reached | {e.get('input_limit_violations', '–')} violations | not exceeded | "
        f"{r.get('input_limit_violations', '–')} violations |",
        f"| tube containment | – | – | – | {sci(r.get('tube_containment'))} |",
        "",
        "The y MSE of both is the detour itself: the obstacles are solid and the body's balls and the load "
        "keep out of them, so both go round the spheres sideways and come back to the path (the EMPC by "
        "its detour halfspaces, [Obstacles](../obstacles.md#how-the-controllers-avoid-them)). Where the "
        "thesis passes the third sphere over the top, ours keeps the load out too "
        "([Decisions](../decisions.md#whole-body-the-load-is-kept-out-too)). Clearance is over the body "
        "balls and the load. Tube containment is the share of outer steps whose mismatch lies in the "
        "bounded reachable set of the flight's tube ([Tube MPCs](../controllers/tube.md)).",
        "",
    ]
    rmpc, inner = runs["c4_rmpc"], runs["c4_inner"]
    m, i = rmpc.result or {}, inner.result or {}
    lines += ["## Tube MPC: ch4_square_yaw, RMPC (4.2) in the cascade, and the inner loop alone", ""]
    lines += flights_table([rmpc, inner])
    lines += [
        "| | thesis RMPC (Fig. 4.14-4.18) | ours `rmpc` | ours `inner-loop` alone |",
        "|---|---|---|---|",
        f"| outcome | tracks x, y; z and ψ by the inner loop, head-on | {m.get('outcome', '–')} | "
        f"{i.get('outcome', '–')} (x, y not controlled) |",
        f"| MSE x, y [m²] | not given | {mse(m, 'x')}, {mse(m, 'y')} | {mse(i, 'x')}, {mse(i, 'y')} (drift) |",
        f"| MSE z [m²], ψ [rad²] | not given | {mse(m, 'z')}, {mse(m, 'psi')} | {mse(i, 'z')}, {mse(i, 'psi')} |",
        f"| tube containment | – | {sci(m.get('tube_containment'))} | – |",
        f"| input limits | not saturated | {m.get('input_limit_violations', '–')} violations | "
        f"{i.get('input_limit_violations', '–')} violations |",
        "",
    ]
    for run in (empc, rempc, rmpc, inner):
        if run.result is None:
            lines += failed(run)
    return "\n".join(lines)


def bench_rows(run: Run, thesis: dict | None = None) -> list[str]:
    if run.result is None:
        return []
    rows = []
    for name, r in run.result.get("controllers", {}).items():
        t = (thesis or {}).get(name)
        thesis_cell = f"{t[0]:g} / {t[1]:g}" if t else "–"
        cpu = r.get("cpu_ms", {})
        rows.append(
            f"| `{name}` | {ms(r.get('budget_ms'))} | {thesis_cell} | {ms(r.get('mean'))} | {ms(r.get('p50'))} | "
            f"{ms(r.get('p99'))} | {ms(r.get('max'))} | {ms(cpu.get('p99'))} | {r.get('solver_failures', '–')} |"
        )
        for loop in ("outer", "inner"):
            if loop in r:
                lr = r[loop]
                rows.append(
                    f"| `{name}` {loop} loop | {ms(lr.get('budget_ms'))} | – | {ms(lr.get('mean'))} | "
                    f"{ms(lr.get('p50'))} | {ms(lr.get('p99'))} | {ms(lr.get('max'))} | "
                    f"{ms(r.get('outer_cpu', {}).get('p99')) if loop == 'outer' else '–'} | |"
                )
    return rows


def timing_page(runs: dict[str, Run], stamp: dict) -> str:
    lines = header(
        "Results: step times (Table 3.3 and chapter 4)",
        "`tiltrotor bench --controller NAME ...` records the states of one flight of the mission with the first "
        "controller, then steps every controller along them open loop and times each `update` (the first 20 "
        "steps are warm-up). Wall-clock times on a shared machine have a tail that is the wait for a core; the "
        "thread's CPU time (column CPU p99) is what the step costs. The budget is the controller's period. For "
        "the cascades the first row is every 12 ms step (the inner loop, and at every tenth step the outer "
        "policy too); the outer and inner rows are each loop's own time. The thesis's times are MATLAB on its "
        'desktop (Table 3.3: 3000 steps); chapter 4 gives none ("computationally costly").',
        stamp,
    )
    table_head = [
        "| controller | budget [ms] | thesis mean / worst [ms] | mean | p50 | p99 | max | CPU p99 | solver failures |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, title in (
        ("b_ch3", "Chapter 3 MPCs on ch3_square (Table 3.3)"),
        ("b_empc", "EMPC on ch4_obstacles"),
        ("b_rmpc", "RMPC cascade on ch4_square_yaw (outer loop every 120 ms)"),
        ("b_rempc", "REMPC cascade on ch4_obstacles (outer loop every 120 ms)"),
        ("b_inner", "Inner loop alone and the autopilot's stabiliser, hover"),
    ):
        run = runs[key]
        lines += [f"## {title}", "", f"`{run.command}` — {run.provenance()}.", ""]
        if run.result is None:
            lines += failed(run)
            continue
        lines += table_head + bench_rows(run, THESIS_3_3 if key == "b_ch3" else None) + [""]
    for key, title in (
        ("b_plant", "The plant alone"),
        ("b_autopilot", "One SITL autopilot period"),
        ("b_telemetry", "Telemetry publishing"),
    ):
        run = runs.get(key)
        if run is None:
            continue
        lines += [f"## {title}", "", f"`{run.command}` — {run.provenance()}.", ""]
        if run.result is None:
            lines += failed(run)
            continue
        lines += ["| quantity | value |", "|---|---|"]
        for k, v in run.result.items():
            if isinstance(v, dict):
                v = ", ".join(f"{kk} {sci(vv)}" for kk, vv in v.items())
            lines.append(f"| {k} | {sci(v)} |")
        lines.append("")
    return "\n".join(lines)


def from_raw() -> tuple[dict, dict[str, Run]]:
    """The stamp and the runs of the last generation, from raw/provenance.json and raw/<key>.json."""
    record = json.loads((RAW / "provenance.json").read_text())
    runs = {}
    for key, c in record["commands"].items():
        raw = RAW / f"{key}.json"
        runs[key] = Run(
            key,
            c["argv"],
            c["json_out"],
            result=json.loads(raw.read_text()) if raw.exists() and c["returncode"] in (0, 1) else None,
            returncode=c["returncode"],
            error=c.get("error", ""),
            load_before=c["load_before"],
            load_after=c["load_after"],
            wall_s=c["wall_s"],
        )
    stamp = {k: record[k] for k in ("commit", "machine", "date", "quick")}
    return stamp, runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="300 bench steps, no autopilot/telemetry benches")
    parser.add_argument(
        "--from-raw",
        action="store_true",
        help="run nothing: rewrite the pages from docs/results/raw/ (after a change of the page layout)",
    )
    args = parser.parse_args(argv)
    os.chdir(ROOT)
    started = time.perf_counter()
    if args.from_raw:
        stamp, runs = from_raw()
    else:
        stamp = {
            "commit": commit(),
            "machine": machine(),
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "quick": args.quick,
        }
        runs = {run.key: execute(run) for run in plan(args.quick)}
    (OUT / "chapter3.md").write_text(chapter3(runs, stamp) + "\n")
    (OUT / "chapter4.md").write_text(chapter4(runs, stamp) + "\n")
    (OUT / "timing.md").write_text(timing_page(runs, stamp) + "\n")
    if not args.from_raw:
        record = {
            **stamp,
            "total_wall_s": round(time.perf_counter() - started, 1),
            "commands": {
                k: {
                    "argv": r.argv,
                    "json_out": r.json_out,
                    "returncode": r.returncode,
                    "error": r.error,
                    "wall_s": round(r.wall_s, 1),
                    "load_before": r.load_before,
                    "load_after": r.load_after,
                }
                for k, r in runs.items()
            },
        }
        (RAW / "provenance.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote docs/results/chapter3.md, chapter4.md, timing.md in {time.perf_counter() - started:.0f} s")
    return 0 if all(r.result is not None for r in runs.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
