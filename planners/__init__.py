"""Risk-aware planners (paper Sec. IV) on ``risk``'s occupancy grid and risk elements.

* :class:`RiskAwarePlanner`: Dijkstra over directional components, exact for locale and
  action elements (Sec. IV.B), n-step look-back (Sec. IV.D), traverse elements as in the
  paper or exactly (``traverse="exact"``).
* :class:`ExactTetherPlanner`: the exact tether-aware label search (beyond the paper).
* :class:`AdditivePlanner`, :class:`ShortestPathPlanner`: baselines (Sec. IV.C).
* :class:`Algorithm1Planner`: Alg. 1 written literally, the reference.

Every planner takes ``start`` / ``goal`` as integer cells (checked by one shared function:
Python or numpy ints, not bool or float, inside the grid and free; ValueError otherwise)
and an optional ``time_limit`` [s] per :meth:`plan` call (:class:`PlanningTimeout`).
"""

from .algorithm1 import Algorithm1Planner
from .baselines import AdditivePlanner, ShortestPathPlanner
from .errors import LabelLimitError, NoPathError, PlanningTimeout
from .exact_tether import ExactTetherPlanner
from .plan import Plan
from .risk_aware import RiskAwarePlanner

__all__ = [
    "Plan",
    "RiskAwarePlanner",
    "ExactTetherPlanner",
    "AdditivePlanner",
    "ShortestPathPlanner",
    "Algorithm1Planner",
    "NoPathError",
    "LabelLimitError",
    "PlanningTimeout",
]
