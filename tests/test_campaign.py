"""Campaigns: files, seeded draws, perturbations, the Dask run, results.parquet, the report, resume."""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from support.campaign_files import write_campaign

from bridge.campaign.draw import Choice, Normal, Uniform, draw_values, generator
from bridge.campaign.perturb import apply
from bridge.campaign.results import RowLog, flatten, is_timing, table
from bridge.campaign.spec import CampaignError, load_campaign
from bridge.campaign.task import CRASHED, run_flight
from bridge.cli import main
from bridge.flight import PlantBuilds, fly, mission_simulator
from missions import load_mission, resolve_mission

REPO = Path(__file__).resolve().parents[1]


def _same_metrics(a: list[dict], b: list[dict]) -> list[tuple]:
    """(index, column) where two result tables differ, timings aside."""
    assert [r["index"] for r in a] == [r["index"] for r in b]
    diff = []
    for r, s in zip(a, b, strict=True):
        for k in set(r) | set(s):
            if not is_timing(k) and r.get(k) != s.get(k):
                diff.append((r["index"], k, r.get(k), s.get(k)))
    return diff


# ---------------------------------------------------------------------------------------- files
def _campaign(tmp_path, text: str) -> Path:
    (tmp_path / "m.yaml").write_text((REPO / "missions" / "hover.yaml").read_text())
    path = tmp_path / "c.yaml"
    path.write_text(
        "version: 1\nname: c\ndescription: d\nmissions: [m.yaml]\ncontrollers: [lti-mpc]\nseeds: {count: 2}\n" + text
    )
    return path


BAD = {
    "unknown perturbation": ("perturbations: {wind_shear: 1.0}", "perturbations.wind_shear: unknown perturbation"),
    "unknown kind": ("perturbations: {rope_length: {kind: beta, a: 1}}", "perturbations.rope_length: unknown kind"),
    "uniform order": (
        "perturbations: {rope_length: {kind: uniform, low: 1.2, high: 0.8}}",
        "perturbations.rope_length: high (0.8) must be above low (1.2)",
    ),
    "negative rope": (
        "perturbations: {rope_length: {kind: uniform, low: -0.1, high: 0.8}}",
        "perturbations.rope_length: rope_length [m] must be positive",
    ),
    "normal unbounded": (
        "perturbations: {load_mass: {kind: normal, mean: 0.09, std: 0.01}}",
        "perturbations.load_mass: load_mass [kg] must be bounded below",
    ),
    "normal empty": (
        "perturbations: {load_mass: {kind: normal, mean: 0.09, std: 0.001, low: 0.5}}",
        "holds almost none",
    ),
    "choice weights": (
        "perturbations: {gust_scale: {kind: choice, values: [1.0, 2.0], weights: [1.0]}}",
        "perturbations.gust_scale: weights has 1 entries for 2 values",
    ),
    "no such obstacle": (
        "perturbations: {obstacle.0.dx: 0.1}",
        "perturbations.obstacle.0.dx: mission hover has no obstacle 0",
    ),
    "missing field": (
        "perturbations: {rope_length: {kind: uniform, low: 0.8}}",
        "perturbations.rope_length.high: missing",
    ),
    "unknown field": ("draw: 3", "draw: unknown field"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_campaign_files_are_refused_in_one_line_naming_file_and_field(tmp_path, case, capsys):
    text, expected = BAD[case]
    path = _campaign(tmp_path, text)
    with pytest.raises(CampaignError) as err:
        load_campaign(path)
    assert str(err.value).startswith(f"{path}: ") and expected in str(err.value) and "\n" not in str(err.value)
    assert main(["campaign", str(path), "--out", str(tmp_path / "o")]) == 2
    assert expected in capsys.readouterr().err


def test_bad_missions_and_controllers_are_refused(tmp_path):
    path = _campaign(tmp_path, "")
    path.write_text(path.read_text().replace("[lti-mpc]", "[lti-mpc, warp-drive]"))
    with pytest.raises(CampaignError, match=r"controllers\[1\]: unknown controller 'warp-drive'"):
        load_campaign(path)
    path.write_text(
        path.read_text().replace("[lti-mpc, warp-drive]", "[lti-mpc]").replace("[m.yaml]", "[m.yaml, nowhere.yaml]")
    )
    with pytest.raises(CampaignError, match=r"missions\[1\]: no mission file .*nowhere.yaml"):
        load_campaign(path)


def test_the_shipped_campaigns_are_valid():
    for name in ("ch4_tube_robustness", "obstacles"):
        campaign = load_campaign(REPO / "campaigns" / f"{name}.yaml")
        assert campaign.size == len(campaign.flights()) >= 32
        assert {"rmpc", "rempc"} & set(campaign.controllers)


# ---------------------------------------------------------------------------------------- draws
def test_draws_are_pure_functions_of_campaign_seed_seed_draw_and_name():
    spread = (("rope_length", Uniform(0.8, 1.2)), ("load_mass", Normal(0.09, 0.02, 0.05, 0.2)))
    a = draw_values(spread, 11, 3, 1, 0)
    assert a == draw_values(spread, 11, 3, 1, 0)
    assert a["rope_length"] == draw_values(spread[:1], 11, 3, 1, 0)["rope_length"]  # other perturbations do not matter
    assert a != draw_values(spread, 11, 3, 0, 0) and a != draw_values(spread, 11, 4, 1, 0)
    assert a != draw_values(spread, 12, 3, 1, 0)
    jitter = draw_values((("obstacle_jitter", Normal(0.0, 0.1)),), 11, 3, 1, 2)
    assert list(jitter) == ["obstacle.0.dx", "obstacle.0.dy", "obstacle.1.dx", "obstacle.1.dy"]


def test_distributions_draw_what_they_say():
    rng = generator(1, 0, 0, "x")
    u = [Uniform(2.0, 3.0).draw(rng) for _ in range(4000)]
    assert 2.0 <= min(u) and max(u) < 3.0 and np.mean(u) == pytest.approx(2.5, abs=0.02)
    n = [Normal(1.0, 0.5, 0.8, 10.0).draw(rng) for _ in range(4000)]
    assert min(n) >= 0.8 and np.mean(n) > 1.0  # truncated below the mean: the mean moves up
    c = [Choice((1.0, 5.0), (3.0, 1.0)).draw(rng) for _ in range(4000)]
    assert set(c) == {1.0, 5.0} and np.mean(np.array(c) == 5.0) == pytest.approx(0.25, abs=0.03)


# ---------------------------------------------------------------------------------------- perturbations
def test_perturbations_change_the_plant_or_the_mission(tmp_path):
    write_campaign(tmp_path)
    mission = load_mission(tmp_path / "short_gusty.yaml")
    values = {
        "rope_length": 0.9,
        "load_mass": 0.18,
        "aircraft_inertia_scale": 1.2,
        "noise_scale": 2.0,
        "gust_scale": 0.5,
        "turbulence_intensity": 15.4,
        "mean_wind_speed": 2.0,
        "mean_wind_direction_deg": 90.0,
        "obstacle.0.dy": -0.25,
    }
    perturbed, plant = apply(mission, values)
    assert plant.rope_length == 0.9 and plant.mass_scales.load_mass == pytest.approx(2.0)
    assert plant.mass_scales.aircraft_inertia == 1.2 and plant.mass_scales.aircraft_mass == 1.0
    assert perturbed.noise.position_3sigma == pytest.approx(0.3) and perturbed.noise.enabled
    assert np.allclose(perturbed.disturbance.pieces[0].force, [0.15, 0.0, 0.0])
    assert np.allclose(perturbed.wind.mean_wind, [0.0, 2.0, 0.0], atol=1e-15)
    assert perturbed.wind.sigma[2] == pytest.approx(1.54)  # sigma_w = 0.1 W_20
    assert np.allclose(perturbed.obstacles[0].centre, [1.5, 0.25, 1.5])
    assert np.allclose(mission.obstacles[0].centre, [1.5, 0.5, 1.5])  # the mission itself is unchanged
    sim = mission_simulator(perturbed, _vehicle(mission), 0.012, plant=plant)
    assert sim.vehicle.l == 0.9 and sim.vehicle.load.mass == pytest.approx(0.18)
    assert sim.vehicle.main_body.inertia[0, 0] == pytest.approx(1.2 * _vehicle(mission).main_body.inertia[0, 0])
    for bad, expected in [
        ({"rope_length": -1.0}, "rope_length: must be positive"),
        ({"obstacle.3.dx": 1.0}, "1 obstacle"),
    ]:
        with pytest.raises(ValueError, match=expected):
            apply(mission, bad)


def _vehicle(mission):
    from bridge.flight import mission_vehicle

    return mission_vehicle(mission)


def test_the_controller_keeps_the_missions_model_while_the_plant_is_perturbed():
    """A longer rope in the plant only: the controller (designed for 1 m) meets a model mismatch."""
    mission = load_mission(resolve_mission("hover"))
    short = dataclasses.replace(mission, duration=0.6)
    nominal = fly(short, "lti-mpc")
    perturbed, plant = apply(short, {"rope_length": 1.3})
    mismatch = fly(perturbed, "lti-mpc", plant=plant)
    assert mismatch.vehicle.l == nominal.vehicle.l == 1.0  # the controller's vehicle
    rope = np.array(mismatch.log.rope_length)
    assert np.allclose(rope, 1.3)
    assert mismatch.summary["mse"]["z"] > 100 * nominal.summary["mse"]["z"]  # the load hangs 0.3 m lower than modelled


def test_fly_set_refuses_bad_names_and_values(capsys):
    assert main(["fly", "hover", "--quiet", "--set", "rope=1"]) == 2
    assert "--set rope: unknown perturbation" in capsys.readouterr().err
    assert main(["fly", "hover", "--quiet", "--set", "rope_length=long"]) == 2
    assert "is not a number" in capsys.readouterr().err
    assert main(["fly", "hover", "--quiet", "--set", "obstacle.0.dx=0.1"]) == 2
    assert "the mission has 0 obstacle(s)" in capsys.readouterr().err


def test_a_reused_plant_flies_the_same(tmp_path):
    write_campaign(tmp_path)
    mission = dataclasses.replace(load_mission(tmp_path / "short_gusty.yaml"), duration=0.5)
    builds = PlantBuilds()
    perturbed, plant = apply(mission, {"rope_length": 0.9, "load_mass": 0.12})
    first = fly(perturbed, "stabiliser", 1, plant=plant, builds=builds)
    again = fly(perturbed, "stabiliser", 1, plant=plant, builds=builds)
    alone = fly(perturbed, "stabiliser", 1, plant=plant)
    assert len(builds) == 1
    assert np.array_equal(np.array(first.log.x_uav), np.array(again.log.x_uav))
    assert np.array_equal(np.array(first.log.x_uav), np.array(alone.log.x_uav))


def test_a_crashed_flight_is_a_row_with_its_outcome(tmp_path):
    write_campaign(tmp_path)
    text = (tmp_path / "short_gusty.yaml").read_text().replace("seed: 0", "seed: 0\ncontroller_overrides: {N_q: 3}")
    task = {
        "campaign": "c",
        "index": 7,
        "mission": {"label": "m", "path": str(tmp_path / "m.yaml"), "text": text, "name": "short_gusty"},
        "controller": "lti-mpc",
        "seed": 1,
        "draw": 0,
        "perturbation": {"rope_length": 1.1},
        "wall_limit_s": None,
    }
    row = run_flight(task)
    assert row["outcome"] == CRASHED and "unknown controller override 'N_q'" in row["outcome_detail"]
    assert row["index"] == 7 and row["perturbation.rope_length"] == 1.1 and row["controller"] == "lti-mpc"


# ---------------------------------------------------------------------------------------- results
def test_rows_flatten_with_dots_and_type_per_column():
    summary = {"mission": "m", "mse": {"x": 1e-3, "y": 2e-3}, "step_time_ms": {"outer": {"p99": 4.5}}, "tags": [1, 2]}
    flat = flatten(summary)
    assert flat == {"mission": "m", "mse.x": 1e-3, "mse.y": 2e-3, "step_time_ms.outer.p99": 4.5, "tags": "[1, 2]"}
    rows = [
        {"index": 1, "seed": 3, "outcome": "completed", "a": 1, "b": None, "flag": True, "mixed": 1},
        {"index": 0, "seed": 2, "outcome": "crashed", "a": None, "b": None, "flag": False, "mixed": 2.5},
    ]
    t = table(rows)
    assert t.column("index").to_pylist() == [0, 1]  # sorted by index
    assert t.schema.field("seed").type == pa.int64() and t.schema.field("outcome").type == pa.string()
    assert t.schema.field("a").type == pa.int64() and t.schema.field("flag").type == pa.bool_()
    assert t.schema.field("mixed").type == pa.float64() and t.schema.field("b").type == pa.float64()
    assert t.column_names[:3] == ["index", "seed", "outcome"]


def test_the_row_log_drops_a_torn_last_line(tmp_path):
    log = RowLog(tmp_path / "flights.jsonl")
    log.append({"index": 0, "x": 1.5})
    log.append({"index": 1, "x": math.nan})
    with open(log.path, "a") as f:
        f.write('{"index": 2, "x"')  # the process died while writing
    rows = log.load()
    assert sorted(rows) == [0, 1] and math.isnan(rows[1]["x"])
    assert log.path.read_text().count("\n") == 2 and log.path.read_text().endswith("\n")


def test_the_engine_overhead_is_the_waiting_between_tasks():
    from bridge.campaign.bench import timeline

    rows = [
        {"task.worker": "a", "task.start": 101.0, "task.end": 103.0},
        {"task.worker": "b", "task.start": 102.0, "task.end": 106.0},
        {"task.worker": "a", "task.start": 103.5, "task.end": 105.0},
    ]
    engine_s, tail_s, used = timeline(rows, 100.0, 107.0)
    assert engine_s == pytest.approx(1.0 + 0.5 + 2.0) and tail_s == pytest.approx(2.0 + 1.0) and used == 2


# ---------------------------------------------------------------------------------------- a campaign
def test_acceptance_campaign_on_the_embedded_cluster(tmp_path):
    """2 controllers x 8 seeds x 2 perturbation draws of a short mission, on 2 worker processes."""
    spec = write_campaign(tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    campaign = load_campaign(spec)
    tasks = campaign.flights()
    result = pq.read_table(out / "results.parquet")
    assert result.num_rows == 32 == len(tasks)
    schema = result.schema
    for column, kind in [
        ("campaign", pa.string()),
        ("index", pa.int64()),
        ("seed", pa.int64()),
        ("draw", pa.int64()),
        ("outcome", pa.string()),
        ("mse.x", pa.float64()),
        ("step_time_ms.lti-mpc.p99", pa.float64()),
        ("step_time_ms.plant.p50", pa.float64()),
        ("min_obstacle_clearance_m", pa.float64()),
        ("no_fly_violations", pa.int64()),
        ("perturbation.rope_length", pa.float64()),
        ("perturbation.obstacle.0.dx", pa.float64()),
        ("wall_time_s", pa.float64()),
        ("load_swing.rms_rad", pa.float64()),  # issue 14: the load's swing in every row
        ("load_swing.max_rate_rad_s", pa.float64()),
        ("rope_tension.slack_events", pa.int64()),
        ("saturated_steps", pa.int64()),
        ("collisions", pa.int64()),
    ]:
        assert schema.field(column).type == kind, column
    rows = result.to_pylist()
    for row, task in zip(rows, tasks, strict=True):
        assert (row["index"], row["controller"], row["seed"], row["draw"]) == (
            task.index,
            task.controller,
            task.seed,
            task.draw,
        )
        assert {
            k[len("perturbation.") :]: v for k, v in row.items() if k.startswith("perturbation.")
        } == task.perturbation
        assert row["campaign"] == "acceptance" and row["mission"] == "short_gusty"
    assert all(r["outcome"] == "completed" for r in rows), [(r["index"], r["outcome_detail"]) for r in rows]
    # every controller sees the same 16 draws (paired), and the 16 draws differ
    by_sample = {}
    for r in rows:
        by_sample.setdefault((r["seed"], r["draw"]), set()).add(r["perturbation.rope_length"])
    assert len(by_sample) == 16 and all(len(v) == 1 for v in by_sample.values())
    assert len({v for vs in by_sample.values() for v in vs}) == 16
    # the report
    report = out / "report"
    for figure in ("success.png", "mse.png", "clearance.png", "step_time_p99.png"):
        data = (report / figure).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, figure
    assert not (report / "containment.png").exists()  # no tube controller in this campaign
    text = (report / "report.md").read_text()
    assert "| stabiliser | 100 % (16/16) |" in text and "| lti-mpc | 100 % (16/16) |" in text
    commands = [line.split("`")[1] for line in text.splitlines() if "`tiltrotor fly" in line]
    assert len(commands) == 10  # five per controller
    worst = shlex.split(commands[0])
    assert worst[:3] == ["tiltrotor", "fly", str((tmp_path / "short_gusty.yaml").resolve())]
    assert "--set" in worst and any(a.startswith("obstacle.0.dx=") for a in worst)
    # the worst flight of a controller has the largest position MSE of its flights
    stab = [r for r in rows if r["controller"] == "stabiliser"]
    mse = [r["mse.x"] + r["mse.y"] + r["mse.z"] for r in stab]
    assert f"--seed {stab[int(np.argmax(mse))]['seed']}" in commands[0]


def test_an_interrupted_campaign_resumes_to_the_same_parquet(tmp_path):
    spec = write_campaign(tmp_path, name="resumable", seeds=1, draws=2)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert main(["campaign", str(spec), "--out", str(whole), "--workers", "1", "--quiet"]) == 0
    assert main(["campaign", str(spec), "--out", str(parts), "--workers", "1", "--quiet", "--limit", "2"]) == 0
    assert pq.read_table(parts / "results.parquet").num_rows == 2
    assert main(["campaign", str(spec), "--out", str(parts), "--workers", "1", "--quiet"]) == 2  # no silent overwrite
    assert main(["campaign", str(spec), "--out", str(parts), "--workers", "2", "--quiet", "--resume"]) == 0
    a, b = pq.read_table(whole / "results.parquet"), pq.read_table(parts / "results.parquet")
    assert a.schema == b.schema
    assert _same_metrics(a.to_pylist(), b.to_pylist()) == []
    manifest = json.loads((parts / "campaign.json").read_text())
    assert manifest["flights"] == 4 and manifest["campaign"] == "resumable"
    spec.write_text(spec.read_text().replace("seed: 11", "seed: 12"))
    assert main(["campaign", str(spec), "--out", str(parts), "--quiet", "--resume"]) == 2  # another campaign now
