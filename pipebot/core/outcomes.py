"""The one vocabulary of a run's outcome: the ``failure`` values of a summary (DESIGN section 8).

Every runner (the closed loop, the perfect-knowledge drive, a campaign's aggregate) reports its
failures with these values; ``docs/simulation.md`` defines each one.
"""

from __future__ import annotations

from enum import Enum


class Failure(str, Enum):
    """Why a run did not succeed (``summary["failure"]``; ``None`` when it did)."""

    JAM = "jam"  # the body met the pipe wall
    WRONG_TURN = "wrong_turn"  # a jam after a turn begun away from its fitting
    HIT_END = "hit_end"  # the robot's front reached the end of the pipe
    DIVERGED = "diverged"  # the simulated state became non-finite
    BATTERY_EMPTY = "battery_empty"
    LOST = "lost"  # the position estimate far from the truth for long
    TIME_LIMIT = "time_limit"
    STUCK = "stuck"  # commanded to move, no true progress for long
    OFF_AXIS = "off_axis"  # the body left far off the pipe's axis after a fitting
    MISSED_GOAL = "missed_goal"  # stopped at the end, but farther from the stand-off than it could know
    MAP_MISMATCH = "map_mismatch"  # the robot found its readings contradicting the map and stopped
    UNCERTAIN = "uncertain"  # the robot stopped: too unsure where a turn it cannot feel begins
    INTERRUPTED = "interrupted"  # stopped by the user (Ctrl-C, SIGTERM)

    def __str__(self) -> str:
        return self.value


#: the failures that are safe stops: the robot stopped where it was and said why
SAFE_STOPS = frozenset({Failure.MAP_MISMATCH.value, Failure.UNCERTAIN.value})

#: the failure a compiled loop's event stands for (:class:`pipebot.core.loop.ticks.Event` values:
#: 3 jam, 4 the front past the end, 5 non-finite); a jam after a wrong turn is reported as such by
#: the closed loop's evaluation
FAILURE_OF_EVENT = {3: Failure.JAM, 4: Failure.HIT_END, 5: Failure.DIVERGED}
