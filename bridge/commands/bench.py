"""`tiltrotor bench`: timing of the real-time parts, medians and p99 with the machine noted.

- `tiltrotor bench plant`: the simulator alone, hovering, one 12 ms period of 12 RK4 sub-steps per step.
- `tiltrotor bench telemetry [--sink zenoh|mcap|both] [--controller NAME]`: a flight of the mission
  (default ch3_square, 1500 steps) publishing every topic of the telemetry table each control step;
  the wall time of the publishing per step (median, p99) against the 12 ms budget.
- `tiltrotor bench campaign [--campaign SPEC] [--limit N]`: flights per minute of the first N flights
  of a campaign (default campaigns/obstacles.yaml, 12 flights) with 1 and then 2 embedded Dask
  workers, the speed-up and the engine's overhead per flight (`bridge.campaign.bench`).
- `tiltrotor bench autopilot`: one period of the SITL autopilot without a companion (built-in
  stabiliser holding the hover, plant, telemetry packed and sent on the three UDP links, PX4 rates).
- `tiltrotor bench --controller NAME ...`: controller steps on recorded states. The states are
  recorded once by flying the mission (default: the thesis's ch3_square) with the first
  controller; every controller is then reset on the first state and stepped along the recording,
  open loop, and each `update` is timed (the first 20 steps are warm-up and not counted).
  The inner loop alone: `tiltrotor bench --controller inner-loop --mission hover`.
BLAS runs on one thread (set by the command line for every command).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from controllers.metrics import timing
from controllers.registry import controller_names, make_controller
from plant.simulator import Simulator
from plant.vehicle import load_vehicle

WARM_UP = 20
NO_QP = frozenset({"inner-loop"})  # controllers without a QP back-end (no --backend override)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="measure step times and real-time factors",
        description="Benchmarks; report medians and p99 with the machine noted.",
    )
    p.add_argument(
        "target",
        nargs="?",
        choices=["plant", "telemetry", "autopilot", "versus", "campaign"],
        help="plant: the simulator alone (RK4 at 1 kHz, 12 ms steps); telemetry: publishing cost per "
        "control step; autopilot: one SITL autopilot period; versus: the chapter 3 MPC step against "
        "do-mpc, cvxpy (OSQP, Clarabel), CasADi Opti (bundled QP solvers) and our QP on OSQP; "
        "campaign: flights per minute with 1 and 2 workers",
    )
    p.add_argument(
        "--sink",
        choices=["zenoh", "mcap", "both", "foxglove"],
        default="zenoh",
        help="telemetry benchmark: where the messages go (default zenoh: the default loopback peer; foxglove: "
        "a Foxglove WebSocket server on a free loopback port, no client)",
    )
    p.add_argument(
        "--controller",
        nargs="+",
        metavar="NAME",
        choices=controller_names(),
        help=f"controllers to time on recorded states: {', '.join(controller_names())}",
    )
    p.add_argument(
        "--mission",
        nargs="+",
        default=["ch3_square"],
        help="mission(s) to record the states from (default ch3_square; versus times every one given)",
    )
    p.add_argument("--peer-steps", type=int, default=10, help="versus: recorded steps handed to each peer (default 10)")
    p.add_argument("--peers", nargs="+", metavar="PEER", help="versus: only these peers (default: every one)")
    p.add_argument(
        "--peer-budget",
        type=float,
        default=600.0,
        metavar="S",
        help="versus: wall time each peer gets per controller and mission, in its own process [s] (default 600)",
    )
    p.add_argument("--steps", type=int, default=1500, help="controller steps to time (default 1500)")
    p.add_argument("--backend", choices=["daqp", "osqp"], help="QP back-end of the MPCs (default: each one's own)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle YAML for the plant benchmark (default: the shipped one)")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time of the plant benchmark [s] (default 20)")
    p.add_argument(
        "--campaign", metavar="SPEC", help="campaign benchmark: the campaign file (default campaigns/obstacles.yaml)"
    )
    p.add_argument(
        "--limit", type=int, default=12, metavar="N", help="campaign benchmark: the first N flights (default 12)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--profile",
        action="store_true",
        help="controllers: also profile the steps and report the share of each phase (linearisation, "
        "prediction and condensing, QP set-up, solve, reference, feedback products, Python overhead)",
    )
    p.set_defaults(handler=run)


def machine() -> str:
    """CPU model, core count and Python version of this machine."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def bench_plant(seconds: float, vehicle_file: str | None = None) -> dict:
    """Hover the plant at its trim for `seconds` and time every 12 ms step."""
    sim = Simulator(load_vehicle(vehicle_file))
    state = sim.reset_hover((0.0, 0.0, 2.0))
    u = state.u
    for _ in range(WARM_UP):
        sim.step(u)
    n = max(1, int(round(seconds / sim.period_s)))
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        sim.step(u)
        times[k] = time.perf_counter() - t0
    median = float(np.median(times))
    return {
        "target": "plant",
        "machine": machine(),
        "period_s": sim.period_s,
        "integration_step_s": sim.dt,
        "steps": n,
        "step_time_ms": timing(times),
        "real_time_factor_median": sim.period_s / median,
        "real_time_factor_overall": n * sim.period_s / float(np.sum(times)),
    }


def bench_autopilot(seconds: float) -> dict:
    """Time `Autopilot.step` hovering in HOLD with the built-in stabiliser, no companion, its links bound
    to ephemeral local ports and sending to the discard port (nothing listens), not paced."""
    from bridge.mission_files import load_mission_file
    from bridge.sitl.autopilot import Autopilot, AutopilotConfig
    from bridge.sitl.protocol import Endpoint

    nowhere, any_port = Endpoint("127.0.0.1", 9), Endpoint("127.0.0.1", 0)
    autopilot = Autopilot(
        AutopilotConfig(
            mission=load_mission_file("hover"),
            lockstep=False,
            gcs_remote=nowhere,
            gcs_local=any_port,
            api_remote=nowhere,
            api_local=any_port,
            companion=any_port,
        )
    )
    autopilot.open_links()
    try:
        for _ in range(WARM_UP):
            autopilot.step()
        n = max(1, int(round(seconds / 0.012)))
        times = np.empty(n)
        for k in range(n):
            t0 = time.perf_counter()
            autopilot.step()
            times[k] = time.perf_counter() - t0
        sent = sum(link.sent for link in autopilot.links)
    finally:
        autopilot.close()
    median = float(np.median(times))
    return {
        "target": "autopilot",
        "machine": machine(),
        "period_s": 0.012,
        "steps": n,
        "step_time_ms": timing(times),
        "messages_per_step": sent / (n + WARM_UP),
        "real_time_factor_median": 0.012 / median,
        "real_time_factor_overall": n * 0.012 / float(np.sum(times)),
        "mode": autopilot.logic.mode.name,
        "outcome": None if autopilot.state.outcome is None else autopilot.state.outcome.value,
    }


PHASES = {  # `--profile`: functions whose cumulative time makes up each phase of a step
    "linearisation": ("step_model",),
    "prediction_and_condensing": ("slide", "rebuild"),
    "qp_setup": ("update_matrices", "setup"),
    "solve": ("solve",),
    "reference_and_feedforward": ("_prepare_reference",),
    "feedback_products": ("free_response", "linear_term", "_predicted", "_x_bar"),
}
PHASE_FILES = {"solve": "qp.py", "setup": "qp.py", "update_matrices": "qp.py"}


CHAPTER3 = ("lti-mpc", "lti-mpc-short", "ltv-mpc")  # one tuning (controllers.tracking.tuning.Chapter3Tuning)
HORIZON_KEYS = ("N_p", "N_c")  # what makes lti-mpc-short short: never carried over to another controller


def mission_overrides(mission, name: str) -> dict:
    """The mission's `controller_overrides` as they apply to controller `name`: all of them for the
    mission's own controller; for another chapter 3 MPC, when the mission's controller is one too,
    all but the horizons (so `bench` and `bench versus` time every chapter 3 MPC under the mission's
    bounds, e.g. the tightened position-error bound of ch3_fast_square); none otherwise."""
    overrides = dict(mission.controller_overrides or {})
    if name == mission.controller:
        return overrides
    if name in CHAPTER3 and mission.controller in CHAPTER3:
        return {k: v for k, v in overrides.items() if k not in HORIZON_KEYS}
    return {}


def _recorded(mission_name: str, steps: int, controller: str):
    """The mission and the measurements of one flight of it with `controller` (steps + warm-up),
    flown with `mission_overrides` of that controller."""
    import dataclasses

    from bridge.flight import fly
    from bridge.mission_files import load_mission_file
    from plant.sensors import Measurement

    mission = load_mission_file(mission_name)
    period_s = 0.012
    duration = min(mission.duration, (steps + WARM_UP + 1) * period_s)
    flown = dataclasses.replace(
        mission, duration=duration, controller=controller, controller_overrides=mission_overrides(mission, controller)
    )
    recorded = fly(flown, controller)
    log = recorded.log
    measurements = [
        Measurement(t=t, x_uav=xu, x_load=xl, rope_length=l)
        for t, xu, xl, l in zip(log.t, log.x_uav, log.x_load, log.rope_length, strict=False)
    ]
    return mission, recorded.vehicle, measurements


def _profile_phases(controller, measurements, reference) -> dict:
    """Share of each phase (PHASES) in the profiled steps (cProfile: relative, not absolute, times)."""
    import cProfile
    import pstats

    profile = cProfile.Profile()
    profile.enable()
    for meas in measurements:
        controller.update(meas.t, meas, reference)
        controller.prepare()
    profile.disable()
    stats = pstats.Stats(profile).stats
    total = sum(v[2] for v in stats.values())  # total internal time = the profiled wall time
    phases = {}
    for phase, names in PHASES.items():
        # per function name the outermost entry (an override calling its base has the same name)
        phases[phase] = sum(
            max(
                (
                    v[3]
                    for (file, _, func), v in stats.items()
                    if func == name and (func not in PHASE_FILES or file.endswith(PHASE_FILES[func]))
                ),
                default=0.0,
            )
            for name in names
        )
    phases["python_overhead"] = max(0.0, total - sum(phases.values()))
    return {k: v / total for k, v in phases.items()} if total > 0 else phases


def _ratio(outside: np.ndarray, inside: np.ndarray) -> float | None:
    """sum(outside) / sum(inside) (None without time inside)."""
    return float(outside.sum() / inside.sum()) if inside.size and inside.sum() > 0 else None


def bench_controllers(
    names: list[str], mission_name: str, steps: int, backend: str | None = None, profile: bool = False
) -> dict:
    """Time `update` (feedback: measurement -> command) and `prepare` (the next step's preparation,
    after the command) of each controller along states recorded from one flight of the mission."""
    mission, vehicle, measurements = _recorded(mission_name, steps, names[0])
    results = {}
    for name in names:
        overrides = mission_overrides(mission, name)
        if backend and name not in NO_QP:
            overrides["backend"] = backend
        controller = make_controller(name, vehicle, overrides, obstacles=mission.obstacles)
        controller.reset(measurements[0], mission.reference)
        feedback, preparation, solve, cpu_times, active, failures = [], [], [], [], [], 0
        solved, solved_step = [], []  # steps with a solver call; their step (or outer-loop) time [s]
        solve_cpu, solved_cpu = [], []  # the same in thread CPU time (steps whose solver CPU time is known)
        loops = {"inner": [], "outer": [], "outer_cpu": []}  # cascade controllers: the loops' own step times
        has_split = False
        for k, meas in enumerate(measurements):
            t0, c0 = time.perf_counter(), time.thread_time()
            command = controller.update(meas.t, meas, mission.reference)
            t1 = time.perf_counter()
            prepared = controller.prepare()
            t2, c2 = time.perf_counter(), time.thread_time()
            d = command.diagnostics
            failures = d.solver_failures
            if k < WARM_UP:
                continue
            has_split = has_split or prepared is not None
            feedback.append(t1 - t0)
            preparation.append(t2 - t1)
            cpu_times.append(c2 - c0)
            solve.append((d.solve_time_s or 0.0) + (prepared.solve_time_s if prepared is not None else 0.0))
            solved.append(d.solve_time_s is not None)
            # the step time the solve belongs to: a cascade's outer loop at its outer steps, else the step
            outer_s = d.loops.outer_s if d.loops is not None else None
            solved_step.append(outer_s if outer_s is not None else (t2 - t0))
            prepared_cpu = 0.0 if prepared is None else prepared.solve_cpu_s
            if d.solve_cpu_s is not None and prepared_cpu is not None:
                outer_cpu = d.loops.outer_cpu_s if d.loops is not None else None
                solve_cpu.append(d.solve_cpu_s + prepared_cpu)
                solved_cpu.append(outer_cpu if outer_cpu is not None else (c2 - c0))
            active.append(d.active_constraints)
            if d.loops is not None:  # LoopTimes of a cascade, None otherwise
                for loop, value in (
                    ("inner", d.loops.inner_s),
                    ("outer", d.loops.outer_s),
                    ("outer_cpu", d.loops.outer_cpu_s),
                ):
                    if value is not None:
                        loops[loop].append(value)
        step = np.array(feedback) + np.array(preparation)
        solve_s = np.array(solve)
        outside = step - solve_s
        mask = np.array(solved, dtype=bool)
        # the ratio over the steps that called a solver (all of a chapter 3 MPC's; a cascade's outer
        # steps, with the outer loop's own time): time outside the solver / time inside it
        s_in = solve_s[mask]
        s_out = np.array(solved_step)[mask] - s_in
        known = [a for a in active if a is not None]
        # wall-clock times, and the thread's CPU time (without the time other processes ran)
        results[name] = {
            **timing(step),
            "steps": len(step),
            "solver_failures": failures,
            "budget_ms": controller.period_s * 1e3,
            "cpu_ms": timing(np.array(cpu_times)),
            "solve_ms": timing(solve_s),
            "outside_solver_ms": timing(outside),
            # time outside the solver / time inside it, summed over the solver's steps (and of the medians)
            "outside_solver_ratio": float(s_out.sum() / s_in.sum()) if s_in.sum() > 0 else None,
            "outside_solver_ratio_p50": (
                float(np.median(s_out) / np.median(s_in)) if s_in.size and np.median(s_in) > 0 else None
            ),
            # the same ratio in this thread's CPU time (time.thread_time, the steps whose solver
            # reports it): another process's time slice does not count as "outside" here
            "outside_solver_ratio_cpu": _ratio(np.array(solved_cpu) - np.array(solve_cpu), np.array(solve_cpu)),
            "solve_cpu_ms": timing(np.array(solve_cpu)) if solve_cpu else None,
            "solver_steps": int(mask.sum()),
            "active_share": float(np.mean(np.array(known) > 0)) if known else None,
        }
        if has_split:
            results[name]["feedback_ms"] = timing(np.array(feedback))
            results[name]["preparation_ms"] = timing(np.array(preparation))
        outer = getattr(controller, "outer", None)
        for loop, values in loops.items():
            if values:
                budget = outer.period_s if loop.startswith("outer") and outer is not None else controller.period_s
                results[name][loop] = {**timing(np.array(values)), "steps": len(values), "budget_ms": budget * 1e3}
        if profile:
            controller.reset(measurements[0], mission.reference)
            results[name]["phases"] = _profile_phases(controller, measurements, mission.reference)
    return {
        "target": "controllers",
        "machine": machine(),
        "load": load_average(),
        "mission": mission.name,
        "backend": backend or "default",
        "controllers": results,
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the OS does not say)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def bench_telemetry(mission_name: str, steps: int, sink_kind: str, controller: str = "lti-mpc") -> dict:
    """Fly `steps` control steps of the mission publishing the telemetry; time the publishing per step."""
    import dataclasses
    import tempfile

    from bridge.flight import fly
    from bridge.mission_files import load_mission_file
    from bridge.telemetry.fly_telemetry import FlightTelemetry
    from bridge.telemetry.mcap_io import McapSink
    from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
    from bridge.telemetry.zenoh_pub import ZenohSink, open_session

    mission = load_mission_file(mission_name)
    period_s = 0.012
    mission = dataclasses.replace(mission, duration=min(mission.duration, (steps + WARM_UP) * period_s))
    with tempfile.TemporaryDirectory() as tmp:
        sinks = []
        if sink_kind in ("zenoh", "both"):
            sinks.append(ZenohSink(open_session(), owns_session=True))
        if sink_kind in ("mcap", "both"):
            sinks.append(McapSink(f"{tmp}/bench.mcap"))
        if sink_kind == "foxglove":
            from bridge.telemetry.foxglove_ws import FoxgloveSink

            sinks.append(FoxgloveSink(port=0))
        sink = sinks[0] if len(sinks) == 1 else TeeSink(sinks)
        publisher = TelemetryPublisher(f"bench{os.getpid()}", sink, controller=controller)
        observer = FlightTelemetry(publisher)
        result = fly(mission, controller, observer=observer)
    times = np.array(observer.publish_time_s[WARM_UP:])
    cpu = np.array(observer.publish_cpu_s[WARM_UP:])
    step = timing(np.array(result.log.step_time_s[WARM_UP:]))
    counts = dict(publisher.counts)
    return {
        "target": "telemetry",
        "machine": machine(),
        "mission": mission.name,
        "controller": controller,
        "sink": sink_kind,
        "steps": len(times),
        "publish_time_ms": timing(times),
        "publish_cpu_ms": timing(cpu),
        "budget_ms": period_s * 1e3,
        "p50_fraction_of_budget": float(np.median(times)) / period_s,
        "p99_fraction_of_budget": float(np.percentile(times, 99)) / period_s,
        "controller_step_time_ms": step,
        "messages": int(sum(counts.values())),
        "messages_per_step": sum(counts.values()) / max(1, len(result.log.t)),
        "errors": publisher.errors,
    }


def default_campaign() -> str:
    """campaigns/obstacles.yaml of the working directory, else of the source tree."""
    from pathlib import Path

    here = Path("campaigns") / "obstacles.yaml"
    if here.is_file():
        return str(here)
    return str(Path(__file__).resolve().parents[2] / "campaigns" / "obstacles.yaml")


def run_campaign_bench(args: argparse.Namespace) -> int:
    from bridge.campaign.bench import bench_campaign
    from bridge.campaign.spec import load_campaign
    from bridge.commands.campaign import quiet_engine_logs
    from bridge.errors import UserError

    if args.limit < 2:
        raise UserError(f"--limit: at least 2 flights (two workers), got {args.limit}")
    if not getattr(args, "verbose", False):
        quiet_engine_logs()
    campaign = load_campaign(args.campaign or default_campaign())
    result = bench_campaign(campaign, args.limit)
    result["machine"] = machine()
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"campaign {result['campaign']}: the first {result['flights']} flights with 1 and 2 embedded workers "
        f"on {result['machine']}; load average {result['load_before'][0]:.2f} before, {result['load_after'][0]:.2f} after"
    )
    for r in result["runs"]:
        print(
            f"  {r['workers']} worker(s): {r['flights_per_min']:.2f} flights/min (makespan {r['makespan_s']:.1f} s, "
            f"cluster start {r['cluster_start_s']:.1f} s); per flight: task {r['task_time_s_mean']:.2f} s = flight loop "
            f"{r['flight_loop_s_mean']:.2f} s + building {r['build_s_mean']:.2f} s; engine overhead "
            f"{1e3 * r['engine_overhead_s_per_flight']:.0f} ms = {100 * r['engine_overhead_fraction']:.2f} % of a task; "
            f"idle tail {r['idle_tail_s']:.1f} s; outcomes {r['outcomes']}"
        )
    print(f"  speed-up 2 vs 1 worker: {result['speed_up']:.2f}x (goal >= 1.8x on 2 free cores)")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.target == "campaign":
        return run_campaign_bench(args)
    if args.target == "versus":
        from bridge.commands.versus import PEER_NAMES, bench_versus, print_versus
        from bridge.errors import UserError

        unknown = [p for p in args.peers or () if p not in PEER_NAMES]
        if unknown:
            raise UserError(f"--peers: unknown peer {unknown[0]!r}; choose from {', '.join(PEER_NAMES)}")
        result = bench_versus(
            args.controller or ["lti-mpc", "ltv-mpc"],
            args.mission,
            args.steps,
            args.peer_steps,
            args.peers,
            budget_s=args.peer_budget,
        )
        if args.json:
            print(json.dumps(result))
        else:
            print_versus(result)
        return 0
    if args.target == "telemetry":
        result = bench_telemetry(args.mission[0], args.steps, args.sink, (args.controller or ["lti-mpc"])[0])
        if args.json:
            print(json.dumps(result))
            return 0
        s = result["publish_time_ms"]
        print(
            f"telemetry publishing ({result['sink']}) per control step, {result['steps']} steps of {result['mission']} "
            f"with {result['controller']}, {result['messages_per_step']:.1f} messages per step, on {result['machine']}"
        )
        print(
            f"  mean {s['mean']:.3f}  p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f} ms  = "
            f"{100 * result['p50_fraction_of_budget']:.1f} % (p50), {100 * result['p99_fraction_of_budget']:.1f} % (p99) "
            f"of the {result['budget_ms']:.0f} ms budget; {result['errors']} errors"
        )
        c = result["publish_cpu_ms"]
        print(
            f"  thread CPU time: mean {c['mean']:.3f}  p50 {c['p50']:.3f}  p99 {c['p99']:.3f}  max {c['max']:.3f} ms"
            f"  (wall time above includes time descheduled on a busy machine); "
            f"controller step p50 {result['controller_step_time_ms']['p50']:.3f} ms"
        )
        return 0
    if args.controller:
        result = bench_controllers(args.controller, args.mission[0], args.steps, args.backend, args.profile)
    elif args.target == "plant":
        result = bench_plant(args.seconds, args.vehicle)
    elif args.target == "autopilot":
        result = bench_autopilot(args.seconds)
    else:
        from bridge.errors import UserError

        raise UserError("bench: name a target (plant) or --controller NAME ...")
    if args.json:
        print(json.dumps(result))
        return 0
    if result["target"] == "autopilot":
        s = result["step_time_ms"]
        print(
            f"autopilot: {result['steps']} periods of 12 ms in {result['mode']} (stabiliser, plant, telemetry "
            f"{result['messages_per_step']:.1f} messages per period) on {result['machine']}"
        )
        print(f"  step time mean {s['mean']:.3f}  p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f} ms")
        print(
            f"  real-time factor {result['real_time_factor_median']:.0f}x (median step), "
            f"{result['real_time_factor_overall']:.0f}x overall"
        )
        return 0
    if result["target"] == "plant":
        s = result["step_time_ms"]
        print(
            f"plant: {result['steps']} steps of {result['period_s'] * 1e3:.0f} ms "
            f"(RK4 at {1 / result['integration_step_s']:.0f} Hz) on {result['machine']}"
        )
        print(f"  step time mean {s['mean']:.3f}  p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f} ms")
        print(
            f"  real-time factor {result['real_time_factor_median']:.0f}x (median step), "
            f"{result['real_time_factor_overall']:.0f}x overall"
        )
        return 0
    print(
        f"controller steps on states recorded from {result['mission']} (QP back-end: {result['backend']}), "
        f"on {result['machine']}, load {result['load']}"
    )
    for name, s in result["controllers"].items():
        print(
            f"  {name:<14} mean {s['mean']:.3f}  p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f} ms"
            f"  (budget {s['budget_ms']:.0f} ms, {s['steps']} steps, {s['solver_failures']} solver failures)"
        )
        c = s["cpu_ms"]
        print(f"  {'':<14} CPU  p50 {c['p50']:.3f}  p99 {c['p99']:.3f}  max {c['max']:.3f} ms (this thread only)")
        v = s["solve_ms"]
        ratio, ratio_cpu = s["outside_solver_ratio"], s.get("outside_solver_ratio_cpu")
        active = s["active_share"]
        print(
            f"  {'':<14} solver p50 {v['p50']:.3f}  p99 {v['p99']:.3f} ms; outside/solver "
            f"{'-' if ratio is None else f'{ratio:.2f}'} (CPU time {'-' if ratio_cpu is None else f'{ratio_cpu:.2f}'})"
            f"; steps with active constraints "
            f"{'-' if active is None else f'{100 * active:.1f} %'}"
        )
        if "feedback_ms" in s:
            f, p = s["feedback_ms"], s["preparation_ms"]
            print(
                f"  {'':<14} feedback (measurement -> command) p50 {f['p50']:.3f}  p99 {f['p99']:.3f} ms; "
                f"preparation p50 {p['p50']:.3f}  p99 {p['p99']:.3f} ms"
            )
        if "phases" in s:
            print(f"  {'':<14} phases: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in s["phases"].items()))
        for loop in ("inner", "outer", "outer_cpu"):
            if loop in s:
                q = s[loop]
                print(
                    f"    {loop:<12} mean {q['mean']:.3f}  p50 {q['p50']:.3f}  p99 {q['p99']:.3f}  max {q['max']:.3f} ms"
                    f"  (budget {q['budget_ms']:.0f} ms, {q['steps']} steps)"
                )
    return 0
