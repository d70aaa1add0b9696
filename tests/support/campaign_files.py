"""Small campaign files for the tests: a short windy, gusty mission and 2 controllers x 8 seeds x 2 draws."""

from __future__ import annotations

from pathlib import Path

MISSION = """version: 1
name: short_gusty
description: one second of hover with a gust, turbulence and an obstacle nearby
tracks: uav
initial: {hover: {position: [0.0, 0.0, 1.5]}}
duration: 1.0
reference:
  segments:
    - {kind: hold, duration: 0.3}
    - {kind: line, by: [0.2, 0.0, 0.0], duration: 0.7}
obstacles:
  - {kind: sphere, centre: [1.5, 0.5, 1.5], radius: 0.3, d_star: 0.3}
disturbance:
  - {kind: gust, body: uav, force: [0.3, 0.0, 0.0], start: 0.2, rise: 0.3}
  - {kind: turbulence, mean_wind: [1.0, 0.0, 0.0], intensity: light}
noise: {enabled: true}
controller: lti-mpc
seed: 0
"""

CAMPAIGN = """version: 1
name: {name}
description: the acceptance campaign of the tests (2 controllers x {seeds} seeds x {draws} draws)
seed: 11
missions: [short_gusty.yaml]
controllers: [stabiliser, lti-mpc]
seeds: {{start: 3, count: {seeds}}}
draws: {draws}
perturbations:
  rope_length: {{kind: uniform, low: 0.85, high: 1.15}}
  load_mass: {{kind: normal, mean: 0.09, std: 0.02, low: 0.05}}
  aircraft_mass_scale: {{kind: choice, values: [0.95, 1.0, 1.05]}}
  noise_scale: {{kind: uniform, low: 0.5, high: 1.5}}
  turbulence_intensity: {{kind: choice, values: [0.0, 7.7]}}
  mean_wind_speed: {{kind: uniform, low: 0.0, high: 2.0}}
  gust_scale: 1.5
  obstacle_jitter: {{kind: normal, mean: 0.0, std: 0.1}}
"""


def write_campaign(directory: Path, name: str = "acceptance", seeds: int = 8, draws: int = 2) -> Path:
    """Write the mission and a campaign over it into `directory`; the campaign file's path."""
    (directory / "short_gusty.yaml").write_text(MISSION)
    path = directory / f"{name}.yaml"
    path.write_text(CAMPAIGN.format(name=name, seeds=seeds, draws=draws))
    return path
