"""The missions shipped with the package: `missions/hover.yaml` (the default of `tiltrotor fly`),
the thesis scenarios in `missions/thesis/` and the examples in `missions/examples/`."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DEFAULT_MISSION = "hover"


def _package_dir() -> Path:
    return Path(str(resources.files("missions")))


def default_mission_path() -> Path:
    """Path of the default mission, missions/hover.yaml (hover holding position with the load)."""
    return _package_dir() / f"{DEFAULT_MISSION}.yaml"


def shipped_missions() -> list[Path]:
    """Paths of every shipped mission file: the default, the thesis scenarios, the examples."""
    base = _package_dir()
    found = [default_mission_path()]
    for folder in ("thesis", "examples"):
        found += sorted((base / folder).glob("*.yaml"))
    return [path for path in found if path.is_file()]


def resolve_mission(name_or_path: str | Path) -> Path:
    """A mission file path from a path, or from the name (file stem) of a shipped mission.

    An existing path wins; otherwise a shipped mission whose stem equals the text is returned;
    otherwise the text is returned as a path (so that loading it reports "file not found").
    """
    path = Path(name_or_path)
    if path.exists():
        return path
    for shipped in shipped_missions():
        if shipped.stem == str(name_or_path):
            return shipped
    return path
