"""The README's promises: its size, its two quick-start commands (CI runs the second verbatim) and its
Python example, which must run as printed."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def _blocks(section: str, language: str = "") -> list[str]:
    text = README.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{language}\n(.*?)```", text, re.S)


def test_readme_is_at_most_15_kb():
    assert len(README.encode()) <= 15 * 1024


def test_quick_start_has_two_commands_and_ci_runs_the_test_command_verbatim():
    install_and_fly, install_and_test = (b.strip() for b in _blocks("Quick start"))
    assert install_and_fly.endswith(".venv/bin/tiltrotor fly")
    assert install_and_test.endswith("-m pytest")
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert install_and_test in ci, "the README's test command is not a line of .ci/run"


def test_the_python_example_runs(capsys):
    (code,) = _blocks("In Python", "python")
    exec(compile(code, "README.md", "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[:2] for line in lines] == [["empc", "completed"], ["rempc", "completed"]]
    for line in lines:
        clearance = float(line.split("clearance ")[1].split(" m")[0])
        assert clearance > 0.0, line  # the first sphere passed without touching it
