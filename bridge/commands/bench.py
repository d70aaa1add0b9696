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
        choices=["plant", "telemetry", "autopilot", "campaign"],
        help="plant: the simulator alone (RK4 at 1 kHz, 12 ms steps); telemetry: publishing cost per "
        "control step; autopilot: one SITL autopilot period; campaign: flights per minute with 1 and 2 workers",
    )
    p.add_argument(
        "--sink",
        choices=["zenoh", "mcap", "both"],
        default="zenoh",
        help="telemetry benchmark: where the messages go (default zenoh: the default loopback peer)",
    )
    p.add_argument(
        "--controller",
        nargs="+",
        metavar="NAME",
        choices=controller_names(),
        help=f"controllers to time on recorded states: {', '.join(controller_names())}",
    )
    p.add_argument("--mission", default="ch3_square", help="mission to record the states from (default ch3_square)")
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
    n = max(1, int(round(seconds / sim.period)))
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        sim.step(u)
        times[k] = time.perf_counter() - t0
    median = float(np.median(times))
    return {
        "target": "plant",
        "machine": machine(),
        "period_s": sim.period,
        "integration_step_s": sim.dt,
        "steps": n,
        "step_time_ms": timing(times),
        "real_time_factor_median": sim.period / median,
        "real_time_factor_overall": n * sim.period / float(np.sum(times)),
    }


def bench_autopilot(seconds: float) -> dict:
    """Time `Autopilot.step` hovering in HOLD with the built-in stabiliser, no companion, its links bound
    to ephemeral local ports and sending to the discard port (nothing listens), not paced."""
    from bridge.sitl.autopilot import Autopilot, AutopilotConfig
    from bridge.sitl.protocol import Endpoint
    from missions import load_mission, resolve_mission

    nowhere, any_port = Endpoint("127.0.0.1", 9), Endpoint("127.0.0.1", 0)
    autopilot = Autopilot(
        AutopilotConfig(
            mission=load_mission(resolve_mission("hover")),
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


def bench_controllers(names: list[str], mission_name: str, steps: int, backend: str | None = None) -> dict:
    """Time `update` of each controller along states recorded from one flight of the mission."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission
    from plant.sensors import Measurement

    mission = load_mission(resolve_mission(mission_name))
    period = 0.012
    duration = min(mission.duration, (steps + WARM_UP + 1) * period)
    import dataclasses

    recorded = fly(dataclasses.replace(mission, duration=duration), names[0])
    log = recorded.log
    measurements = [
        Measurement(t=t, x_uav=xu, x_load=xl, rope_length=l)
        for t, xu, xl, l in zip(log.t, log.x_uav, log.x_load, log.rope_length, strict=False)
    ]
    results = {}
    for name in names:
        overrides = {"backend": backend} if backend and name not in NO_QP else None
        controller = make_controller(name, recorded.vehicle, overrides, obstacles=mission.obstacles)
        controller.reset(measurements[0], mission.reference)
        times, cpu_times, failures = [], [], 0
        loops = {"inner": [], "outer": [], "outer_cpu": []}  # cascade controllers: the loops' own step times
        for k, meas in enumerate(measurements):
            t0, c0 = time.perf_counter(), time.thread_time()
            command = controller.update(meas.t, meas, mission.reference)
            elapsed, cpu = time.perf_counter() - t0, time.thread_time() - c0
            failures = command.diagnostics.solver_failures
            if k >= WARM_UP:
                times.append(elapsed)
                cpu_times.append(cpu)
                for loop in loops:
                    key = "cpu_time_outer_s" if loop == "outer_cpu" else f"step_time_{loop}_s"
                    value = command.diagnostics.extra.get(key)
                    if value is not None:
                        loops[loop].append(value)
        # wall-clock times, and the thread's CPU time (without the time other processes ran)
        results[name] = {
            **timing(np.array(times)),
            "steps": len(times),
            "solver_failures": failures,
            "budget_ms": controller.period_s * 1e3,
            "cpu_ms": timing(np.array(cpu_times)),
        }
        outer = getattr(controller, "outer", None)
        for loop, values in loops.items():
            if values:
                budget = outer.period_s if loop.startswith("outer") and outer is not None else controller.period_s
                results[name][loop] = {**timing(np.array(values)), "steps": len(values), "budget_ms": budget * 1e3}
    return {
        "target": "controllers",
        "machine": machine(),
        "mission": mission.name,
        "backend": backend or "default",
        "controllers": results,
    }


def bench_telemetry(mission_name: str, steps: int, sink_kind: str, controller: str = "lti-mpc") -> dict:
    """Fly `steps` control steps of the mission publishing the telemetry; time the publishing per step."""
    import dataclasses
    import tempfile

    from bridge.flight import fly
    from bridge.telemetry.fly_telemetry import FlightTelemetry
    from bridge.telemetry.mcap_io import McapSink
    from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
    from bridge.telemetry.zenoh_pub import ZenohSink, open_session
    from missions import load_mission, resolve_mission

    mission = load_mission(resolve_mission(mission_name))
    period = 0.012
    mission = dataclasses.replace(mission, duration=min(mission.duration, (steps + WARM_UP) * period))
    with tempfile.TemporaryDirectory() as tmp:
        sinks = []
        if sink_kind in ("zenoh", "both"):
            sinks.append(ZenohSink(open_session(), owns_session=True))
        if sink_kind in ("mcap", "both"):
            sinks.append(McapSink(f"{tmp}/bench.mcap"))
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
        "budget_ms": period * 1e3,
        "p50_fraction_of_budget": float(np.median(times)) / period,
        "p99_fraction_of_budget": float(np.percentile(times, 99)) / period,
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
    if args.target == "telemetry":
        result = bench_telemetry(args.mission, args.steps, args.sink, (args.controller or ["lti-mpc"])[0])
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
        result = bench_controllers(args.controller, args.mission, args.steps, args.backend)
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
        f"on {result['machine']}"
    )
    for name, s in result["controllers"].items():
        print(
            f"  {name:<14} mean {s['mean']:.3f}  p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f} ms"
            f"  (budget {s['budget_ms']:.0f} ms, {s['steps']} steps, {s['solver_failures']} solver failures)"
        )
        c = s["cpu_ms"]
        print(f"  {'':<14} CPU  p50 {c['p50']:.3f}  p99 {c['p99']:.3f}  max {c['max']:.3f} ms (this thread only)")
        for loop in ("inner", "outer", "outer_cpu"):
            if loop in s:
                q = s[loop]
                print(
                    f"    {loop:<12} mean {q['mean']:.3f}  p50 {q['p50']:.3f}  p99 {q['p99']:.3f}  max {q['max']:.3f} ms"
                    f"  (budget {q['budget_ms']:.0f} ms, {q['steps']} steps)"
                )
    return 0
