"""Campaign files (`campaigns/*.yaml`): validated like missions, one-line errors `file: field: problem`.

    version: 1
    name: ch4_tube_robustness              # one line
    description: ...                       # one line
    seed: 2026                             # campaign seed: the perturbation draws (bridge.campaign.draw)
    missions: [ch4_square_yaw]             # shipped mission names or files (relative to this file)
    controllers: [rmpc, rempc, lti-mpc, ltv-mpc]
    seeds: {start: 0, count: 8}            # flight seeds: measurement noise and turbulence
    draws: 2                               # perturbation draws per seed
    wall_limit_s: 900                      # optional wall-clock limit of one flight [s] (outcome timeout)
    perturbations:                         # name: distribution (bridge.campaign.perturb names)
      rope_length: {kind: uniform, low: 0.85, high: 1.15}
      load_mass: {kind: normal, mean: 0.09, std: 0.015, low: 0.04}
      turbulence_intensity: {kind: choice, values: [0.0, 3.86, 7.72]}
      gust_scale: 1.5                      # a bare number is `fixed`

The flights are missions x controllers x seeds x draws; their index runs seed-major (seed, draw,
mission, controller), so the first flights (`--limit N`) cover every controller and mission.
Each flight is a `FlightTask`: plain data (the mission file's text, names, numbers) that a worker
anywhere turns into a flight (`bridge.campaign.task.run_flight`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, Strict, field_validator, model_validator

from bridge.campaign.draw import Choice, Distribution, Fixed, Normal, Uniform, draw_values
from bridge.campaign.perturb import OBSTACLE_JITTER, PERTURBATIONS, domain_problem, kind_of
from bridge.errors import UserError
from missions.errors import MissionError
from missions.loader import mission_from_data, validate
from missions.schema import Model, Num, Positive
from missions.yamlio import parse_yaml, read_yaml

MIN_TRUNCATED_MASS = 1e-6  # a truncated normal must keep at least this probability


class CampaignError(UserError):
    """A campaign file that cannot be used: one line `file: field: problem`."""


# ------------------------------------------------------------------------------------ file format
class FixedSpec(Model):
    kind: Literal["fixed"]
    value: Num


class UniformSpec(Model):
    kind: Literal["uniform"]
    low: Num
    high: Num

    @model_validator(mode="after")
    def _order(self):
        if self.high <= self.low:
            raise ValueError(f"high ({self.high:g}) must be above low ({self.low:g})")
        return self


class NormalSpec(Model):
    kind: Literal["normal"]
    mean: Num
    std: Positive
    low: Num | None = None  # truncation (redrawn outside)
    high: Num | None = None

    @model_validator(mode="after")
    def _order(self):
        if self.low is not None and self.high is not None and self.high <= self.low:
            raise ValueError(f"high ({self.high:g}) must be above low ({self.low:g})")
        return self


class ChoiceSpec(Model):
    kind: Literal["choice"]
    values: list[Num] = Field(min_length=1)
    weights: list[Annotated[float, Strict(), Field(ge=0)]] | None = None

    @model_validator(mode="after")
    def _weights(self):
        if self.weights is not None:
            if len(self.weights) != len(self.values):
                raise ValueError(f"weights has {len(self.weights)} entries for {len(self.values)} values")
            if sum(self.weights) <= 0:
                raise ValueError("weights must not all be zero")
        return self


def _distribution_shorthand(value: Any) -> Any:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return {"kind": "fixed", "value": float(value)}
    return value


DistributionSpec = Annotated[
    Annotated[FixedSpec | UniformSpec | NormalSpec | ChoiceSpec, Field(discriminator="kind")],
    BeforeValidator(_distribution_shorthand),
]
DISTRIBUTION_KINDS = ("fixed", "uniform", "normal", "choice")


class SeedsSpec(Model):
    start: Annotated[int, Strict(), Field(ge=0)] = 0
    count: Annotated[int, Strict(), Field(ge=1)]


def _one_line(value: str) -> str:
    if "\n" in value.strip() or not value.strip():
        raise ValueError("must be one non-empty line")
    return value.strip()


class CampaignFile(Model):
    """The top level of a campaign YAML file."""

    version: Literal[1] = 1
    name: Annotated[str, Strict()]
    description: Annotated[str, Strict()]
    seed: Annotated[int, Strict(), Field(ge=0)] = 0
    missions: list[Annotated[str, Strict(), Field(min_length=1)]] = Field(min_length=1)
    controllers: list[Annotated[str, Strict(), Field(min_length=1)]] = Field(min_length=1)
    seeds: SeedsSpec
    draws: Annotated[int, Strict(), Field(ge=1)] = 1
    wall_limit_s: Positive | None = None
    perturbations: dict[str, DistributionSpec] = {}

    @field_validator("name", "description")
    @classmethod
    def _texts(cls, value: str) -> str:
        return _one_line(value)


# ----------------------------------------------------------------------------------- the campaign
@dataclasses.dataclass(frozen=True)
class CampaignMission:
    """A mission of the campaign: `label` (what `tiltrotor fly` takes: a shipped name or a path), the
    file's `path` and `text` (what travels to the workers), its name and obstacle count."""

    label: str
    path: Path
    text: str
    name: str
    n_obstacles: int


@dataclasses.dataclass(frozen=True)
class FlightTask:
    """One flight of a campaign, as plain data (see `as_dict`)."""

    campaign: str
    index: int
    mission: CampaignMission
    controller: str
    seed: int
    draw: int
    perturbation: dict[str, float]
    wall_limit_s: float | None

    def as_dict(self) -> dict:
        """Plain data for a worker: texts, names and numbers only."""
        m = self.mission
        return {
            "campaign": self.campaign,
            "index": self.index,
            "mission": {"label": m.label, "path": str(m.path), "text": m.text, "name": m.name},
            "controller": self.controller,
            "seed": self.seed,
            "draw": self.draw,
            "perturbation": dict(self.perturbation),
            "wall_limit_s": self.wall_limit_s,
        }


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A validated campaign file."""

    name: str
    description: str
    source: Path
    text: str
    seed: int
    missions: tuple[CampaignMission, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    draws: int
    wall_limit_s: float | None
    perturbations: tuple[tuple[str, Distribution], ...]

    @property
    def size(self) -> int:
        """Number of flights."""
        return len(self.missions) * len(self.controllers) * len(self.seeds) * self.draws

    def flights(self) -> list[FlightTask]:
        """Every flight, in index order (seed, draw, mission, controller)."""
        tasks = []
        for seed in self.seeds:
            for draw in range(self.draws):
                for mission in self.missions:
                    values = draw_values(self.perturbations, self.seed, seed, draw, mission.n_obstacles)
                    for controller in self.controllers:
                        tasks.append(
                            FlightTask(
                                self.name, len(tasks), mission, controller, seed, draw, values, self.wall_limit_s
                            )
                        )
        return tasks

    def fingerprint(self) -> str:
        """SHA-256 of every flight's plain data: equal exactly when the campaign would fly the same flights."""
        payload = json.dumps([task.as_dict() for task in self.flights()], sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()


def load_campaign(path: str | Path, known_controllers: tuple[str, ...] | None = None) -> Campaign:
    """Read and validate a campaign file; CampaignError (one line, `file: field: problem`) when it cannot be used."""
    path = Path(path)
    source = str(path)
    try:
        data = read_yaml(path)
        if not isinstance(data, dict):
            raise MissionError(source, "(top level)", "expected a mapping of fields")
        spec = validate(CampaignFile, data, source)
    except MissionError as exc:
        raise CampaignError(_without_tags(exc)) from None
    if known_controllers is None:
        from controllers.registry import controller_names

        known_controllers = controller_names()

    def fail(field: str, problem: str):
        raise CampaignError(f"{source}: {field}: {problem}")

    for k, name in enumerate(spec.controllers):
        if name not in known_controllers:
            fail(f"controllers[{k}]", f"unknown controller {name!r} (known: {', '.join(known_controllers)})")
        if name in spec.controllers[:k]:
            fail(f"controllers[{k}]", f"{name!r} is listed twice")
    missions = tuple(_mission(path, k, label, known_controllers, fail) for k, label in enumerate(spec.missions))
    perturbations = tuple((name, _distribution(name, d, missions, fail)) for name, d in spec.perturbations.items())
    text = path.read_text(encoding="utf-8")
    return Campaign(
        name=spec.name,
        description=spec.description,
        source=path,
        text=text,
        seed=spec.seed,
        missions=missions,
        controllers=tuple(spec.controllers),
        seeds=tuple(range(spec.seeds.start, spec.seeds.start + spec.seeds.count)),
        draws=spec.draws,
        wall_limit_s=None if spec.wall_limit_s is None else float(spec.wall_limit_s),
        perturbations=perturbations,
    )


def _without_tags(exc: MissionError) -> str:
    parts = [p for p in exc.field.split(".") if p not in DISTRIBUTION_KINDS]
    field = ".".join(parts)
    return f"{exc.file}: {field}: {exc.problem}" if field else f"{exc.file}: {exc.problem}"


def _mission(campaign_path: Path, k: int, label: str, known, fail) -> CampaignMission:
    """A campaign's mission entry: a file relative to the campaign file, else a shipped mission name."""
    from missions import resolve_mission

    candidate = Path(label).expanduser()
    if not candidate.is_absolute():
        candidate = campaign_path.parent / candidate
    if candidate.is_file():
        path, fly_label = candidate.resolve(), str(candidate.resolve())
    else:
        path = resolve_mission(label)
        if not path.is_file():
            fail(f"missions[{k}]", f"no mission file {candidate} and no shipped mission named {label!r}")
        fly_label = label
    text = path.read_text(encoding="utf-8")
    try:
        mission = mission_from_data(parse_yaml(text, path), path, known)
    except MissionError as exc:
        fail(f"missions[{k}]", f"invalid mission ({exc})")
    return CampaignMission(fly_label, path, text, mission.name, len(mission.obstacles))


def _distribution(name: str, spec, missions: tuple[CampaignMission, ...], fail) -> Distribution:
    field = f"perturbations.{name}"
    kind = PERTURBATIONS.get(name) or kind_of(name)
    if kind is None:
        fail(field, f"unknown perturbation (known: {', '.join(PERTURBATIONS)}, obstacle.K.dx, obstacle.K.dy)")
    if name != OBSTACLE_JITTER and name.startswith("obstacle."):
        k = int(name.split(".")[1])
        short = [m.name for m in missions if m.n_obstacles <= k]
        if short:
            fail(field, f"mission {short[0]} has no obstacle {k}")
    if isinstance(spec, FixedSpec):
        distribution = Fixed(float(spec.value))
    elif isinstance(spec, UniformSpec):
        distribution = Uniform(float(spec.low), float(spec.high))
    elif isinstance(spec, NormalSpec):
        low = -float("inf") if spec.low is None else float(spec.low)
        high = float("inf") if spec.high is None else float(spec.high)
        distribution = Normal(float(spec.mean), float(spec.std), low, high)
        if distribution.mass() < MIN_TRUNCATED_MASS:
            fail(field, f"[{low:g}, {high:g}] holds almost none of N({spec.mean:g}, {spec.std:g}^2)")
    else:
        weights = None if spec.weights is None else tuple(float(w) for w in spec.weights)
        distribution = Choice(tuple(float(v) for v in spec.values), weights)
    low, high = distribution.support()
    if kind.domain != "real":
        for bound, edge in ((low, "lower"), (high, "upper")):
            if bound == float("inf"):
                continue
            problem = "must be bounded below" if bound == -float("inf") else domain_problem(kind.domain, bound)
            if problem:
                hint = " (give `low`)" if isinstance(distribution, Normal) and edge == "lower" else ""
                fail(field, f"{name} [{kind.unit}] {problem}; the distribution's {edge} end is {bound:g}{hint}")
    return distribution
