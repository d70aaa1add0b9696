"""How a run ended, as an enum with readable messages."""

from __future__ import annotations

import enum


class RunOutcome(enum.Enum):
    """Outcome of a flight; `message` is a sentence for people, `value` a stable key for files."""

    COMPLETED = "completed"
    GROUND_IMPACT = "ground_impact"
    COLLISION = "collision"
    NAN = "nan"
    STATE_BOUND = "state_bound"
    TIMEOUT = "timeout"

    @property
    def message(self) -> str:
        """A readable sentence describing the outcome."""
        return {
            RunOutcome.COMPLETED: "the flight ran to the end of the mission",
            RunOutcome.GROUND_IMPACT: "the aircraft hit the ground",
            RunOutcome.COLLISION: "the aircraft or its load hit an obstacle",
            RunOutcome.NAN: "the state became NaN or infinite",
            RunOutcome.STATE_BOUND: "the state left its physical bounds (attitude, rope angle, speed or distance)",
            RunOutcome.TIMEOUT: "the run exceeded its wall-clock time limit",
        }[self]

    @property
    def ok(self) -> bool:
        """True only for a completed run."""
        return self is RunOutcome.COMPLETED
