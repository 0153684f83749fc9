"""Formal robot motion risk (Xiao, Dufek, Murphy: "Robot Risk-Awareness by Formal Risk
Reasoning and Planning", Sec. III).

risk(P) = 1 - prod_i prod_k (1 - r_k(s_0..s_i))   (Eq. 3)

This package depends on no other package of the project.
"""

from .core import additive_risk, check_table, log_survival, path_risk, state_risk
from .curves import DEFAULT_CURVES, LogisticCurve, load_curves
from .elements import (
    CATEGORIES,
    ActionFeatureElement,
    FeatureElement,
    JointFeatureElement,
    LocaleFeatureElement,
    RiskElement,
    StopElement,
    TraverseFeatureElement,
    check_element,
    check_history,
    paper_elements,
)
from .features import (
    EXTRA_FEATURES,
    FEATURE_NAMES,
    FEATURE_UNITS,
    FeatureContext,
    FeatureTracker,
    action_length,
    distance_field,
    feature_rows,
    path_features,
    state_features,
    turn_angle,
    visibility_field,
)
from .grid import OccupancyGrid, as_grid, neighbour_moves
from .report import RiskReport, risk_report, risk_table
from .shares import element_shares, elements_of_feature, one_feature_share
from .tether import TautTether, TetherState


def __getattr__(name: str):
    # torch is heavy: import risk.learned only when LearnedRisk is asked for.
    if name == "LearnedRisk":
        from .learned import LearnedRisk

        return LearnedRisk
    raise AttributeError(f"module 'risk' has no attribute {name!r}")

__all__ = [
    "state_risk",
    "path_risk",
    "additive_risk",
    "check_table",
    "log_survival",
    "RiskElement",
    "CATEGORIES",
    "FeatureElement",
    "LocaleFeatureElement",
    "ActionFeatureElement",
    "TraverseFeatureElement",
    "paper_elements",
    "check_element",
    "check_history",
    "JointFeatureElement",
    "StopElement",
    "LogisticCurve",
    "DEFAULT_CURVES",
    "load_curves",
    "FEATURE_NAMES",
    "FEATURE_UNITS",
    "EXTRA_FEATURES",
    "feature_rows",
    "FeatureContext",
    "FeatureTracker",
    "path_features",
    "state_features",
    "distance_field",
    "visibility_field",
    "action_length",
    "turn_angle",
    "OccupancyGrid",
    "as_grid",
    "neighbour_moves",
    "RiskReport",
    "risk_report",
    "risk_table",
    "TautTether",
    "TetherState",
    "LearnedRisk",
    "element_shares",
    "elements_of_feature",
    "one_feature_share",
]
