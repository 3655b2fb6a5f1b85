"""Exceptions that speak the user's language.

Every problem a user can fix (a bad config value, a missing URDF, an unknown
robot name) is a :class:`ConfigError`.  It collects *all* problems found, each
with the path of the field or file it concerns, so that one run shows
everything that needs fixing.  The CLI prints it and exits with code 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True)
class Problem:
    """One thing wrong with the user's input.

    Parameters
    ----------
    where:
        Field path (``controller.alpha``), file name or joint name.
    message:
        What is wrong, in plain words.
    """

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


class ConfigError(ValueError):
    """One or more user-fixable problems, each naming its field or file."""

    def __init__(self, problems: Iterable[Problem | str] | Problem | str, *, source: str | None = None):
        if isinstance(problems, (Problem, str)):
            problems = [problems]
        self.problems: list[Problem] = [p if isinstance(p, Problem) else Problem("", p) for p in problems]
        self.source = source
        super().__init__(self._render())

    def _render(self) -> str:
        head = f"{self.source}: " if self.source else ""
        if len(self.problems) == 1:
            return head + str(self.problems[0])
        lines = [f"{head}{len(self.problems)} problems:"]
        lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)

    def with_source(self, source: str) -> "ConfigError":
        """Return the same problems attributed to ``source`` (a file name)."""
        return ConfigError(self.problems, source=source)


class DivergenceError(RuntimeError):
    """A simulated state became NaN or infinite.

    The message names the agent, the joint and the simulated time.  The
    simulator attaches ``events``: the numerical warnings of the run before
    it diverged (:class:`noisesel.sim.diagnostics.NumericalEvent`), earliest first.
    """

    events: tuple = ()


class SelectionWarning(UserWarning):
    """The selection left followers of a joint without a path from the leader (Assumption 2 broken).

    ``joint`` is 1-based, ``t`` the first time (s), ``agents`` the followers cut off then and
    ``count`` how often, over the run, the cut-off set changed to a non-empty one.
    """

    def __init__(self, message: str, *, joint: int, t: float, agents: tuple[int, ...], count: int = 1) -> None:
        super().__init__(message)
        self.joint, self.t, self.agents, self.count = joint, t, tuple(agents), int(count)


class EffortWarning(UserWarning):
    """A run's torque exceeded the URDF's effort limit: ``variant``, and ``over`` as
    ``(agent, joint name, largest |τ|, limit)`` tuples (agents 1-based)."""

    def __init__(self, message: str, *, variant: str = "", over: tuple = ()) -> None:
        super().__init__(message)
        self.variant, self.over = variant, tuple(over)


class NumericalWarning(UserWarning):
    """A numerical fallback was taken (e.g. a covariance was repaired).

    ``agent`` (1-based), ``event`` (what happened, in a few words) and ``t``
    (s) let the simulator group many warnings into one line per agent and
    kind of event (:mod:`noisesel.sim.diagnostics`).
    """

    def __init__(self, message: str, *, agent: int | None = None, event: str | None = None,
                 t: float | None = None, count: int = 1) -> None:
        super().__init__(message)
        self.agent, self.event, self.t = agent, event or message, t
        #: how many occurrences this warning stands for (the simulator's grouped warnings: more than one)
        self.count = int(count)
