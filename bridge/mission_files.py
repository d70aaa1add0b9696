"""Mission files as the command line loads them: by path or shipped name, validated completely.

The controller a mission names is checked against `controllers.registry.controller_names()`, the
one list of controller names: `missions` stands below `controllers` and keeps none of its own, so
the bridge, which sees both, hands the registry's names to `missions.load_mission`. A bad file is
a `UserError` of one line `<file>: <field.path>: <problem>` (exit code 2), e.g.
`flight.yaml: controller: unknown controller 'pid' (known: lti-mpc, ...)`.
"""

from __future__ import annotations

from pathlib import Path

from bridge.errors import UserError
from controllers.registry import controller_names
from missions import Mission, MissionError, load_mission, resolve_mission


def load_mission_file(name_or_path: str | Path) -> Mission:
    """The mission at a path or of a shipped mission's name; `UserError` naming file and field."""
    try:
        return load_mission(resolve_mission(name_or_path), known_controllers=controller_names())
    except MissionError as exc:
        raise UserError(str(exc)) from None
