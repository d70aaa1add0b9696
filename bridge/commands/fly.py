"""`tiltrotor fly`: the in-process lockstep flight of a mission, with its metrics table.

Without a MISSION, `tiltrotor fly` is the quick start: it flies the thesis's obstacle scenario
(`DEFAULT_MISSION`, Figure 4.4, with the mission's own controller, the EMPC of section 4.1) and
writes the report figures to `report-<mission>-<controller>/` in the current directory (or to
`--report DIR`; `--no-report` skips them), then prints where they are. With a MISSION nothing is
written unless asked (`--report`, `--plot`, `--summary`, `--record`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bridge.errors import UserError
from bridge.telemetry import zenoh_pub
from controllers.registry import controller_names

#: The mission of `tiltrotor fly` without arguments (the quick start): obstacle avoidance, chapter 4.
DEFAULT_MISSION = "ch4_obstacles"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fly",
        help="fly a mission in-process (plant + controller, lockstep)",
        description="Fly a mission file in lockstep and print MSE, IADU, step times and the outcome.",
    )
    p.add_argument(
        "mission",
        nargs="?",
        default=None,
        help=f"mission file or shipped mission name (default: {DEFAULT_MISSION}, the thesis's obstacle scenario, "
        "with its report figures written to report-<mission>-<controller>/)",
    )
    p.add_argument("--controller", help=f"controller name (default: the mission's): {', '.join(controller_names())}")
    p.add_argument("--seed", type=int, help="seed of the run's random generator (default: the mission's)")
    p.add_argument("--summary", metavar="OUT.json", help="write the summary as one JSON object")
    p.add_argument(
        "--plot", metavar="OUT.png", help="write a figure of the flight (the overview of `tiltrotor report`)"
    )
    p.add_argument("--report", metavar="DIR", help="write the figures and metrics.md of `tiltrotor report` to DIR")
    p.add_argument(
        "--no-report",
        action="store_true",
        help="without MISSION: do not write the default report directory",
    )
    p.add_argument(
        "--record", metavar="OUT.mcap", help="write the telemetry (every topic of the table) to an MCAP file"
    )
    p.add_argument("--zenoh", action="store_true", help="publish the telemetry on Zenoh while flying")
    p.add_argument(
        "--zenoh-wait",
        type=float,
        default=1.0,
        metavar="S",
        help="with --zenoh: wait up to S seconds for subscribers (a recorder) before flying (default 1)",
    )
    p.add_argument(
        "--vehicle-name",
        metavar="NAME",
        help="the {vehicle} chunk of the telemetry keys (default: the vehicle file's name)",
    )
    from bridge.telemetry import foxglove_ws

    foxglove_ws.add_arguments(p)
    p.add_argument(
        "--foxglove-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="with --foxglove: wait up to S seconds for a Foxglove client to subscribe before flying (default 0)",
    )
    p.add_argument("--timeout", type=float, metavar="S", help="wall-clock limit [s]; the run ends as timeout")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a perturbation of the campaigns (repeatable): rope_length, load_mass, aircraft_mass_scale, "
        "aircraft_inertia_scale, noise_scale, turbulence_intensity, mean_wind_speed, mean_wind_direction_deg, "
        "gust_scale, obstacle.K.dx, obstacle.K.dy (see docs/campaigns.md)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    zenoh_pub.add_arguments(p)
    p.set_defaults(handler=run)


def _progress_bar(stream):
    last = [-1]

    def show(t: float, duration: float) -> None:
        percent = int(100 * min(t / duration, 1.0)) if duration > 0 else 100
        if percent != last[0]:
            last[0] = percent
            bar = "#" * (percent // 4)
            stream.write(f"\r[{bar:<25}] {percent:3d}%  t = {t:6.2f} / {duration:.2f} s")
            stream.flush()
            if percent == 100:
                stream.write("\n")

    return show


def print_table(summary: dict, out=None) -> None:
    """The metrics table of a flight (to `out`, default the current sys.stdout)."""
    out = sys.stdout if out is None else out
    print(f"mission {summary['mission']}  controller {summary['controller']}  seed {summary['seed']}", file=out)
    print(f"outcome: {summary['outcome']} ({summary['outcome_detail']}) after {summary['duration_s']:.2f} s", file=out)
    if summary.get("perturbation"):
        print("  perturbed: " + ", ".join(f"{k} = {v:.6g}" for k, v in summary["perturbation"].items()), file=out)
    print("  MSE   " + "  ".join(f"{k} {v:.3e}" for k, v in summary["mse"].items()), file=out)
    print("  IADU  " + "  ".join(f"{k} {v:.4g}" for k, v in summary["iadu"].items()), file=out)
    for loop, stats in summary["step_time_ms"].items():
        print(
            f"  step time {loop:<14} mean {stats['mean']:.3f}  p50 {stats['p50']:.3f}  p99 {stats['p99']:.3f}"
            f"  max {stats['max']:.3f} ms",
            file=out,
        )
    print(
        f"  input limit violations {summary['input_limit_violations']} (requests outside the limits), "
        f"saturated steps {summary.get('saturated_steps', 0)}, solver failures "
        f"{summary['solver_failures']}, controller errors {summary['controller_errors']}, "
        f"real-time factor {summary['real_time_factor']:.1f}x",
        file=out,
    )
    swing, rope = summary.get("load_swing"), summary.get("rope_tension")
    if swing is not None and swing.get("steps"):
        error = summary["load_position_error_m"]
        print(
            f"  load swing (rope from vertical) rms {swing['rms_rad']:.4f}  max {swing['max_rad']:.4f} rad, "
            f"max rate {swing['max_rate_rad_s']:.3f} rad/s; load position error rms {error['rms']:.3f}  "
            f"max {error['max']:.3f} m",
            file=out,
        )
    if rope is not None:
        print(
            f"  rope tension {rope['min_n']:.3f} .. {rope['max_n']:.3f} N, slack events {rope['slack_events']} "
            f"({rope['slack_time_s']:.2f} s slack)",
            file=out,
        )
    if summary.get("tube_containment") is not None:
        print(
            f"  tube containment {summary['tube_containment']:.3f} (outer steps with the mismatch in its reachable set), "
            f"in W {summary.get('tube_first_section_containment', float('nan')):.3f}, "
            f"one-step disturbance in W {summary.get('tube_disturbance_in_W', float('nan')):.3f}",
            file=out,
        )
    if summary.get("telemetry_errors"):
        print(
            f"  telemetry errors {summary['telemetry_errors']} (the flight went on; the first is on stderr with its traceback)",
            file=out,
        )
    if summary.get("min_obstacle_clearance_m") is not None:
        print(
            f"  obstacle clearance (body and load) {summary['min_obstacle_clearance_m']:.3f} m, "
            f"no-fly violations {summary['no_fly_violations']}, collisions {summary['collisions']}",
            file=out,
        )


def run(args: argparse.Namespace) -> int:
    from bridge.flight import fly, ignored_obstacles_warning
    from bridge.mission_files import load_mission_file

    if args.controller and args.controller not in controller_names():
        raise UserError(
            f"--controller: unknown controller {args.controller!r}; available: {', '.join(controller_names())}"
        )
    mission = load_mission_file(args.mission or DEFAULT_MISSION)
    report_dir = _report_dir(args, mission)
    warning = ignored_obstacles_warning(args.controller or mission.controller, mission.obstacles)
    if warning is not None:
        print(warning, file=sys.stderr)
    perturbation = parse_sets(args.set, mission)
    progress = None if args.quiet or not sys.stderr.isatty() else _progress_bar(sys.stderr)
    observer = _telemetry(args, mission)
    try:
        if perturbation:
            from bridge.campaign.task import fly_perturbed

            seed = mission.seed if args.seed is None else args.seed
            name = args.controller or mission.controller
            result = fly_perturbed(
                mission, name, seed, perturbation, args.timeout, progress=progress, observer=observer
            )
        else:
            result = fly(
                mission, args.controller, args.seed, progress=progress, wall_limit_s=args.timeout, observer=observer
            )
    except ValueError as exc:  # e.g. an unknown controller override in the mission
        raise UserError(f"{mission.source}: {exc}") from None
    finally:
        if observer is not None:
            observer.publisher.close()  # idempotent: the observer closes it when the flight ends
    print_table(result.summary)
    if args.summary:
        with open(args.summary, "w") as f:
            json.dump(result.summary, f, indent=2)
    if args.plot or report_dir:
        from bridge.reports import FlightData, overview_figure, write_report

        data = FlightData.from_result(result)
        if args.plot:
            overview_figure(data, args.plot)
        if report_dir:
            try:
                paths = write_report(data, report_dir)
            except OSError as exc:
                raise UserError(f"--report {report_dir}: cannot write the report ({exc.strerror or exc})") from None
            print(f"report: {Path(report_dir).resolve()}/ ({', '.join(paths)}; start with overview.png)")
    return 0 if result.outcome.ok else 1


def parse_sets(items: list[str], mission) -> dict[str, float]:
    """--set NAME=VALUE items as {name: value}; UserError naming the bad item."""
    from bridge.campaign.perturb import check_values

    values: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UserError(f"--set {item!r}: expected NAME=VALUE")
        try:
            values[name] = float(text)
        except ValueError:
            raise UserError(f"--set {item!r}: {text!r} is not a number") from None
    problem = check_values(values, len(mission.obstacles))
    if problem:
        raise UserError(f"--set {problem}")
    return values


def _report_dir(args: argparse.Namespace, mission) -> str | None:
    """--report DIR; without MISSION (the quick start) report-<mission>-<controller>, unless --no-report."""
    if args.report:
        return args.report
    if args.mission or args.no_report:
        return None
    return f"report-{mission.name}-{args.controller or mission.controller}"


def vehicle_name(mission, override: str | None) -> str:
    """The {vehicle} key chunk: --vehicle-name, else the vehicle file's stem (e.g. provant2_load)."""
    name = override or Path(str(mission.vehicle)).stem
    bad = set("/*?#$ ") & set(name)
    if not name or bad:
        raise UserError(
            f"--vehicle-name {name!r}: must be one non-empty Zenoh key chunk (no {' '.join(sorted(bad)) or '/'})"
        )
    return name


def _telemetry(args, mission):
    """The FlightTelemetry observer for --record / --zenoh / --foxglove, or None."""
    foxglove_port = getattr(args, "foxglove", None)
    if not (args.record or args.zenoh or foxglove_port is not None):
        return None
    from bridge.telemetry.fly_telemetry import FlightTelemetry
    from bridge.telemetry.mcap_io import McapSink
    from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
    from bridge.telemetry.zenoh_pub import ZenohSink

    sinks = []
    if args.zenoh:
        sinks.append(ZenohSink(zenoh_pub.session_from_args(args), owns_session=True))
    if args.record:
        sinks.append(McapSink(args.record))
    if foxglove_port is not None:
        sinks.append(_foxglove_sink(args, foxglove_port))
    sink = sinks[0] if len(sinks) == 1 else TeeSink(sinks)
    name = args.controller or mission.controller
    publisher = TelemetryPublisher(vehicle_name(mission, args.vehicle_name), sink, controller=name)
    if args.zenoh and args.zenoh_wait > 0 and not sinks[0].wait_for_subscribers(args.zenoh_wait):
        print(f"no Zenoh subscriber for every topic after {args.zenoh_wait:g} s; flying anyway", file=sys.stderr)
    foxglove = sinks[-1] if foxglove_port is not None else None
    if foxglove is not None and foxglove.server is not None and args.foxglove_wait > 0:
        if not foxglove.wait_for_client(args.foxglove_wait):
            print(f"no Foxglove client after {args.foxglove_wait:g} s; flying anyway", file=sys.stderr)
    return FlightTelemetry(publisher)


def _foxglove_sink(args, port: int):
    """The Foxglove WebSocket sink of --foxglove (one line on stderr: where to connect)."""
    from bridge.telemetry.foxglove_ws import FoxgloveSink

    sink = FoxgloveSink(port, args.foxglove_host)  # a server that cannot start logs one warning
    if sink.server is not None:
        print(f"Foxglove: open a connection to {sink.url} (Foxglove WebSocket)", file=sys.stderr, flush=True)
    return sink
