"""The lockstep flight loop and `tiltrotor fly`."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import bridge.flight as flight_module
from bridge.cli import main
from bridge.flight import fly
from controllers.base import Command, Controller, Status
from missions import load_mission, resolve_mission

SUMMARY_KEYS = {
    "mission",
    "controller",
    "seed",
    "outcome",
    "duration_s",
    "mse",
    "iadu",
    "step_time_ms",
    "input_limit_violations",
    "saturated_steps",
    "saturated_steps_by_input",
    "solver_failures",
}


def test_fly_hover_mission_writes_summary(tmp_path, capsys):
    out = tmp_path / "s.json"
    plot = tmp_path / "f.png"
    assert main(["fly", "hover", "--quiet", "--summary", str(out), "--plot", str(plot)]) == 0
    summary = json.loads(out.read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["outcome"] == "completed" and summary["mission"] == "hover"
    assert summary["duration_s"] == pytest.approx(20.0)
    assert set(summary["mse"]) == {"x", "y", "z", "psi"} and max(summary["mse"].values()) < 1e-8
    assert set(summary["iadu"]) == {"f_R", "f_L", "tau_alpha_R", "tau_alpha_L"}
    assert set(summary["step_time_ms"]["lti-mpc"]) == {"mean", "p50", "p99", "max"}
    assert summary["input_limit_violations"] == 0 and summary["saturated_steps"] == 0  # hover: far from the limits
    assert plot.stat().st_size > 10_000
    table = capsys.readouterr().out
    assert "MSE" in table and "IADU" in table and "completed" in table
    assert "report:" not in table and not list(tmp_path.glob("report-*"))  # a named mission writes no report


def test_only_the_quick_start_writes_a_default_report():
    from bridge.cli import build_parser
    from bridge.commands.fly import DEFAULT_MISSION, _report_dir

    mission = load_mission(resolve_mission(DEFAULT_MISSION))
    parse = build_parser().parse_args
    assert _report_dir(parse(["fly"]), mission) == f"report-{DEFAULT_MISSION}-{mission.controller}"
    assert _report_dir(parse(["fly", "--controller", "rempc"]), mission) == f"report-{DEFAULT_MISSION}-rempc"
    assert _report_dir(parse(["fly", "--no-report"]), mission) is None
    assert _report_dir(parse(["fly", DEFAULT_MISSION]), mission) is None
    assert _report_dir(parse(["fly", DEFAULT_MISSION, "--report", "r"]), mission) == "r"


@pytest.mark.slow
def test_quick_start_flies_the_obstacle_scenario_and_writes_its_figures(tmp_path, monkeypatch, capsys):
    """`tiltrotor fly` without arguments: ch4_obstacles with the EMPC, figures in report-.../ (the README)."""
    monkeypatch.chdir(tmp_path)
    assert main(["fly", "--quiet", "--summary", "s.json"]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["mission"] == "ch4_obstacles" and summary["controller"] == "empc"
    assert summary["outcome"] == "completed" and summary["no_fly_violations"] == 0
    assert summary["min_obstacle_clearance_m"] > 0.0
    # the EMPC touches the 15 N thrust limit near t = 14 s; it clips nothing it asked for beyond it
    assert summary["saturated_steps"] > 0 and summary["saturated_steps_by_input"]["f_R"] > 0
    report = tmp_path / "report-ch4_obstacles-empc"
    for name in ("trajectory_3d.png", "regulated.png", "errors.png", "remaining_dof.png", "inputs.png", "overview.png"):
        assert (report / name).stat().st_size > 10_000, name
    assert "ch4_obstacles" in (report / "metrics.md").read_text()
    out = capsys.readouterr().out
    assert f"report: {report.resolve()}/" in out


def test_square_start_tracks_with_both_chapter3_mpcs():
    mission = load_mission(resolve_mission("ch3_square"))
    short = dataclasses.replace(mission, duration=8.0)
    for name in ("lti-mpc", "ltv-mpc"):
        result = fly(short, name)
        assert result.outcome.ok, result.detail
        assert result.summary["solver_failures"] == 0
        assert result.summary["input_limit_violations"] == 0
        assert result.summary["mse"]["x"] < 0.01 and result.summary["mse"]["z"] < 1e-3


def test_seed_makes_noisy_flights_reproducible():
    mission = load_mission(resolve_mission("ch3_square"))
    noisy = dataclasses.replace(mission, duration=1.0, noise=dataclasses.replace(mission.noise, enabled=True))
    a, b = fly(noisy, "lti-mpc", seed=3), fly(noisy, "lti-mpc", seed=3)
    c = fly(noisy, "lti-mpc", seed=4)
    assert np.array_equal(np.array(a.log.u), np.array(b.log.u))
    assert not np.array_equal(np.array(a.log.u), np.array(c.log.u))


class _Flaky(Controller):
    """Raises on every third step; otherwise commands the trim."""

    period_s = 0.012
    name = "flaky"

    def __init__(self, u):
        self.u, self.k = u, 0

    def reset(self, measurement, reference):
        self.k = 0

    def update(self, t, measurement, reference):
        self.k += 1
        if self.k % 3 == 0:
            raise RuntimeError("solver exploded")
        return Command(u=self.u)


def test_a_failing_controller_does_not_end_the_flight(monkeypatch):
    from plant.model import Model
    from plant.trim import hover_trim
    from plant.vehicle import load_vehicle

    u_trim = hover_trim(Model(load_vehicle())).u
    monkeypatch.setattr(flight_module, "make_controller", lambda name, vehicle, overrides, obstacles=(): _Flaky(u_trim))
    mission = dataclasses.replace(load_mission(resolve_mission("hover")), duration=0.6)
    result = fly(mission, "lti-mpc")
    assert result.outcome.ok
    assert result.summary["controller_errors"] == 16
    assert result.log.status[2] is Status.ERROR and result.log.detail[2] == "solver exploded"
    assert result.log.status[:2] == [Status.OPTIMAL] * 2


def test_fly_refuses_bad_input_with_exit_2(tmp_path, capsys):
    assert main(["fly", "no-such-mission.yaml", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-mission.yaml" in err[0]
    assert main(["fly", "--controller", "pid", "--quiet"]) == 2
    assert "unknown controller" in capsys.readouterr().err


def test_a_mission_naming_an_unknown_controller_is_one_line_naming_file_and_field(tmp_path, capsys):
    """The loader gets the registry's names from the bridge (its one list): an unknown name is one
    line `<file>: controller: ...` listing them, exit 2; a registered one (stabiliser) flies."""
    text = resolve_mission("hover").read_text()
    assert "controller: lti-mpc" in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("controller: lti-mpc", "controller: pid", 1))
    for argv in (["fly", str(bad), "--quiet"], ["missions", "validate", str(bad)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"tiltrotor: error: {bad}: controller: unknown controller 'pid'")
        assert "stabiliser" in err[0]
    good = tmp_path / "stabiliser.yaml"
    good.write_text(text.replace("controller: lti-mpc", "controller: stabiliser", 1))
    from bridge.mission_files import load_mission_file

    assert load_mission_file(good).controller == "stabiliser"
