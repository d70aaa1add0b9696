"""Writing mission YAML files (for `tiltrotor missions import`): the data plus a comment with the
unit of every field, so a written file reads like the hand-written ones."""

from __future__ import annotations

import re
from collections.abc import Iterable
from types import MappingProxyType
from typing import Any

import yaml

#: Comment written after each field, by key.
UNITS = MappingProxyType(
    {
        "version": "mission file format version [-]",
        "name": "[-]",
        "description": "one line [-]",
        "tracks": "which point the reference is for: load or uav [-]",
        "origin": "geodetic origin of the local ENU frame (x east, y north, z up)",
        "lat": "[deg]",
        "lon": "[deg]",
        "alt": "AMSL [m]",
        "initial": "where the flight starts",
        "ground": "on the gear (B at the gear clearance), load on the ground",
        "hover": "in hover (trim computed by the plant)",
        "position": "[m]",
        "x": "[m]",
        "y": "[m]",
        "psi": "yaw [rad]",
        "duration": "[s]",
        "reference": "the reference trajectory",
        "yaw": "yaw profile [rad]",
        "turn_rate": "peak yaw rate of inserted turns in place [rad/s]",
        "segments": "consecutive segments",
        "kind": "[-]",
        "altitude": "of the tracked point [m]",
        "speed": "peak speed [m/s]",
        "to": "[m]",
        "by": "[m]",
        "target": "[rad]",
        "shortest": "turn the shorter way [-]",
        "obstacles": "no-fly zones",
        "centre": "[m]",
        "radius": "[m]",
        "vertices": "[m]",
        "z_min": "[m]",
        "z_max": "[m]",
        "d_star": "safe distance d* [m]",
        "disturbance": "external forces [N]",
        "noise": "measurement noise (thesis 3-sigma defaults)",
        "enabled": "[-]",
        "controller": "controller name [-]",
        "controller_overrides": "[plain values]",
        "seed": "[-]",
    }
)

_KEY = re.compile(r"^(?P<indent>\s*(?:- )?)(?P<key>[A-Za-z_][A-Za-z0-9_]*):(?P<rest>.*)$")


class _Dumper(yaml.SafeDumper):
    """Block style for mappings (one field per line, room for its comment), flow style for lists
    of numbers such as positions; empty lists and mappings as [] and {}."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flat = all(isinstance(v, (int, float, str, bool)) or v is None for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat or not data)


def _represent_dict(dumper: yaml.SafeDumper, data: dict) -> yaml.Node:
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=not data)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(dict, _represent_dict)


def dump_mission_yaml(data: dict[str, Any], header: Iterable[str] = ()) -> str:
    """YAML text of a mission dict with `# unit` comments, preceded by `header` comment lines."""
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=100_000, allow_unicode=True)
    lines = [f"# {line}".rstrip() for line in header]
    for line in body.splitlines():
        match = _KEY.match(line)
        comment = UNITS.get(match.group("key")) if match else None
        if comment:
            line = f"{line.ljust(44)} # {comment}" if len(line) < 44 else f"{line}  # {comment}"
        lines.append(line)
    return "\n".join(lines) + "\n"
