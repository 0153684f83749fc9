"""Errors raised by the planners."""

from __future__ import annotations

__all__ = ["NoPathError", "LabelLimitError", "PlanningTimeout"]


class NoPathError(Exception):
    """The goal cannot be reached from the start through viable cells."""


class LabelLimitError(RuntimeError):
    """The exact (label-setting) search created more labels than its ``max_labels`` cap."""


class PlanningTimeout(RuntimeError):
    """A planner ran longer than its ``time_limit``.

    A resource limit of the search, like :class:`LabelLimitError` (and, like it, a
    ``RuntimeError``, deliberately not the builtin ``TimeoutError``, an ``OSError`` that
    I/O error handlers would catch).

    Attributes
    ----------
    planner : str
        Name of the planner and mode that timed out, e.g. ``"RiskAwarePlanner(lookback=3)"``.
    time_limit : float
        The limit [s].
    elapsed : float
        Wall time [s] from the start of ``plan()`` to the check that stopped it.
    expansions : int
        Search states expanded until then.
    """

    def __init__(self, planner: str, time_limit: float, elapsed: float, expansions: int):
        self.planner, self.time_limit = planner, float(time_limit)
        self.elapsed, self.expansions = float(elapsed), int(expansions)
        super().__init__(
            f"{planner} exceeded its time_limit={self.time_limit:g} s ({self.elapsed:.3f} s elapsed, "
            f"{self.expansions} states expanded); raise time_limit or plan a smaller query"
        )

    def __reduce__(self):  # picklable across worker processes despite the custom __init__
        return type(self), (self.planner, self.time_limit, self.elapsed, self.expansions)
