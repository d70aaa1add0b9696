"""Distributions of the perturbations and the seeded draw of each flight.

A distribution is one of (campaign files, `perturbations:`):

  fixed    {value}                       always `value`
  uniform  {low, high}                   uniform on [low, high)
  normal   {mean, std, low?, high?}      Gaussian, truncated to [low, high] by redrawing
  choice   {values, weights?}            one of `values` (weights: relative, default equal)

The draw of a flight is a pure function of (campaign seed, flight seed, draw number, perturbation
name): each perturbation draws from its own `numpy.random.Generator` seeded with
`SeedSequence(campaign_seed, spawn_key=(seed, draw, crc32(name)))`. So a flight's perturbations do not
depend on which other flights, controllers or missions the campaign has (every controller and mission
sees the same draws: paired comparisons), nor on which other perturbations it lists, and a row of the
results re-flies alone from its printed values.
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np

from bridge.campaign.perturb import OBSTACLE_JITTER

MAX_REDRAWS = 10_000  # truncated normal: redraws before giving up (the spec check keeps this unreachable)


@dataclasses.dataclass(frozen=True)
class Fixed:
    value: float

    def draw(self, rng: np.random.Generator) -> float:
        return self.value

    def support(self) -> tuple[float, float]:
        return self.value, self.value


@dataclasses.dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def support(self) -> tuple[float, float]:
        return self.low, self.high


@dataclasses.dataclass(frozen=True)
class Normal:
    mean: float
    std: float
    low: float = -math.inf
    high: float = math.inf

    def draw(self, rng: np.random.Generator) -> float:
        for _ in range(MAX_REDRAWS):
            value = float(rng.normal(self.mean, self.std))
            if self.low <= value <= self.high:
                return value
        raise ValueError(f"no draw of N({self.mean}, {self.std}^2) fell in [{self.low}, {self.high}]")

    def support(self) -> tuple[float, float]:
        return self.low, self.high

    def mass(self) -> float:
        """The probability of [low, high] under the untruncated Gaussian."""
        cdf = lambda x: 0.5 * (1.0 + math.erf((x - self.mean) / (self.std * math.sqrt(2.0))))  # noqa: E731
        return cdf(self.high) - cdf(self.low)


@dataclasses.dataclass(frozen=True)
class Choice:
    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None

    def draw(self, rng: np.random.Generator) -> float:
        p = None if self.weights is None else np.asarray(self.weights) / np.sum(self.weights)
        return float(self.values[int(rng.choice(len(self.values), p=p))])

    def support(self) -> tuple[float, float]:
        return min(self.values), max(self.values)


Distribution = Fixed | Uniform | Normal | Choice


def generator(campaign_seed: int, seed: int, draw: int, name: str) -> np.random.Generator:
    """The generator of perturbation `name` for the flights of (seed, draw) of a campaign."""
    key = zlib.crc32(name.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence(campaign_seed, spawn_key=(seed, draw, key)))


def draw_values(
    perturbations: tuple[tuple[str, Distribution], ...], campaign_seed: int, seed: int, draw: int, n_obstacles: int
) -> dict[str, float]:
    """The flight-level perturbation values of (seed, draw): name -> number, in the spec's order;
    `obstacle_jitter` becomes obstacle.K.dx, obstacle.K.dy for K < n_obstacles (drawn in that order)."""
    values: dict[str, float] = {}
    for name, distribution in perturbations:
        rng = generator(campaign_seed, seed, draw, name)
        if name == OBSTACLE_JITTER:
            for k in range(n_obstacles):
                values[f"obstacle.{k}.dx"] = distribution.draw(rng)
                values[f"obstacle.{k}.dy"] = distribution.draw(rng)
        else:
            values[name] = distribution.draw(rng)
    return values
