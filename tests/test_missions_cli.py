"""`tiltrotor missions ...` through `bridge.cli.main`: return codes, output, one-line errors, plots."""

from __future__ import annotations

import importlib.util
import json

import pytest
import yaml

import bridge.cli
from missions import load_mission, shipped_missions
from missions.catalog import _package_dir

try:  # the bad-input cases are shared with the loader tests
    from tests.test_missions_loader import BAD_CASES, _materialise
except ImportError:  # tests/ itself on sys.path (pytest's prepend import mode without the repo root)
    from test_missions_loader import BAD_CASES, _materialise


@pytest.fixture
def tiltrotor(monkeypatch):
    """bridge.cli.main with the command modules that exist on this branch (all of them once merged)."""
    assert "bridge.commands.missions" in bridge.cli.COMMAND_MODULES
    present = tuple(name for name in bridge.cli.COMMAND_MODULES if importlib.util.find_spec(name) is not None)
    monkeypatch.setattr(bridge.cli, "COMMAND_MODULES", present)
    return bridge.cli.main


def test_list_shows_every_shipped_mission_with_its_description(tiltrotor, capsys):
    assert tiltrotor(["missions", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(shipped_missions())
    for path, line in zip(shipped_missions(), out, strict=False):
        assert line.split()[0] == path.stem
        assert load_mission(path).description in line


def test_validate_good_files_and_names(tiltrotor, capsys):
    assert tiltrotor(["missions", "validate", "hover", str(_package_dir() / "thesis" / "ch4_obstacles.yaml")]) == 0
    out = capsys.readouterr().out
    assert out.count("ok ") == 2 and "ch4_obstacles" in out


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_validate_refuses_each_bad_file_with_exit_code_2_and_one_line(tiltrotor, capsys, tmp_path, name):
    case, field, words = BAD_CASES[name]
    path = _materialise(tmp_path, case)
    assert tiltrotor(["missions", "validate", str(path)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"tiltrotor: error: {path}: {field}: ") and words in lines[0]
    assert "Traceback" not in captured.err + captured.out


def test_validate_reports_every_bad_file_and_the_good_ones(tiltrotor, capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [\n")
    assert tiltrotor(["missions", "validate", str(bad), "hover", str(tmp_path / "missing.yaml")]) == 2
    captured = capsys.readouterr()
    assert captured.out.count("ok ") == 1
    assert len(captured.err.strip().splitlines()) == 2


def test_show_prints_a_summary_and_renders_a_plot(tiltrotor, capsys, tmp_path):
    out = tmp_path / "obstacles.png"
    assert tiltrotor(["missions", "show", "ch4_obstacles", "--plot", str(out)]) == 0
    text = capsys.readouterr().out
    assert "timeline" in text and "goes through it" in text and "picture written" in text
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000


@pytest.mark.parametrize("path", shipped_missions(), ids=lambda p: p.stem)
def test_every_shipped_mission_renders(tiltrotor, capsys, tmp_path, path):
    out = tmp_path / f"{path.stem}.png"
    assert tiltrotor(["missions", "show", str(path), "--plot", str(out)]) == 0
    assert out.stat().st_size > 30_000


def test_show_refuses_a_bad_file_and_a_bad_picture_format(tiltrotor, capsys, tmp_path):
    assert tiltrotor(["missions", "show", str(tmp_path / "nothere.yaml")]) == 2
    assert capsys.readouterr().err.strip() == f"tiltrotor: error: {tmp_path / 'nothere.yaml'}: file not found"
    assert tiltrotor(["missions", "show", "hover", "--plot", str(tmp_path / "x.nosuchformat")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tiltrotor: error: ") and len(err.strip().splitlines()) == 1


def test_import_writes_a_valid_mission_and_refuses_to_overwrite(tiltrotor, capsys, tmp_path):
    out = tmp_path / "sample.yaml"
    sample = str(_package_dir() / "examples" / "sample.plan")
    assert tiltrotor(["missions", "import", sample, "-o", str(out), "--cruise-speed", "0.5"]) == 0
    mission = load_mission(out)
    assert mission.controller == "empc" and len(mission.obstacles) == 1 and mission.origin is not None
    data = yaml.safe_load(out.read_text())
    assert data["reference"]["segments"][0]["kind"] == "takeoff"
    assert tiltrotor(["missions", "import", sample, "-o", str(out)]) == 2
    assert "exists; use --force" in capsys.readouterr().err
    assert (
        tiltrotor(
            ["missions", "import", sample, "-o", str(out), "--force", "--tracks", "load", "--controller", "rempc"]
        )
        == 0
    )
    assert load_mission(out).tracks == "load"
    assert tiltrotor(["missions", "validate", str(out)]) == 0


@pytest.mark.parametrize(
    "args, words",
    [
        (["--cruise-speed", "0"], "--cruise-speed: must be a positive number"),
        (["--vehicle", "/nowhere/v.yaml"], "/nowhere/v.yaml"),
    ],
)
def test_import_refuses_bad_options(tiltrotor, capsys, tmp_path, args, words):
    sample = str(_package_dir() / "examples" / "sample.plan")
    assert tiltrotor(["missions", "import", sample, "-o", str(tmp_path / "o.yaml"), *args]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.yaml").exists()


def test_import_refuses_a_malformed_plan_without_writing(tiltrotor, capsys, tmp_path):
    bad = tmp_path / "bad.plan"
    bad.write_text(
        json.dumps(
            {
                "fileType": "Plan",
                "mission": {
                    "items": [{"type": "SimpleItem", "command": 31, "frame": 3, "params": [0] * 7}],
                    "plannedHomePosition": [0, 0, 0],
                },
            }
        )
    )
    assert tiltrotor(["missions", "import", str(bad), "-o", str(tmp_path / "o.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"tiltrotor: error: {bad}: mission.items[0].command: unsupported command 31")
    assert not (tmp_path / "o.yaml").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.plan"]  # no temporary file left behind


def test_missions_without_an_action_prints_help_and_exits_2(tiltrotor, capsys):
    assert tiltrotor(["missions"]) == 2
    assert "validate" in capsys.readouterr().err
