"""The paper's worked examples: Tables I and II (Sec. V.B), as data and as printed reports.

Run ``python -m risk.paper`` to print both tables with the State column and the path
risk of Eq. 3 recomputed from the element columns, next to the conventional additive
risk the paper argues against.
"""

from __future__ import annotations

import numpy as np

from .core import additive_risk
from .report import RiskReport

__all__ = ["PAPER_COLUMNS", "RED_PATH", "GREEN_PATH", "RED_STATE", "GREEN_STATE", "paper_reports", "main"]

PAPER_COLUMNS = ("Dist.", "Vis.", "A. L.", "Turn", "T. L.", "Cont. #")

# Table I: red path, per-element risk r_k at states 0..10 (paper's values).
RED_PATH = np.array(
    [
        [0.01, 0.02, 0.00, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.01, 0.01, 0.04, 0.00, 0.02, 0],
        [0.01, 0.01, 0.04, 0.00, 0.02, 0],
        [0.01, 0.01, 0.06, 0.05, 0.02, 0],
        [0.01, 0.01, 0.05, 0.05, 0.03, 0],
        [0.01, 0.01, 0.05, 0.00, 0.04, 0],
        [0.02, 0.02, 0.04, 0.05, 0.04, 0],
        [0.03, 0.04, 0.05, 0.05, 0.04, 0],
    ]
)
RED_STATE = np.array([0.04, 0.08, 0.08, 0.08, 0.08, 0.08, 0.14, 0.14, 0.11, 0.16, 0.19])

# Table II: green path, states 0..7.
GREEN_PATH = np.array(
    [
        [0.01, 0.02, 0.00, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.01, 0.02, 0.04, 0.00, 0.01, 0],
        [0.03, 0.01, 0.06, 0.05, 0.02, 0],
        [0.04, 0.01, 0.06, 0.00, 0.02, 0],
        [0.02, 0.01, 0.06, 0.00, 0.03, 0],
        [0.01, 0.00, 0.05, 0.05, 0.03, 0],
    ]
)
GREEN_STATE = np.array([0.04, 0.08, 0.08, 0.08, 0.16, 0.12, 0.12, 0.13])


def paper_reports() -> dict[str, RiskReport]:
    """The two tables as :class:`~risk.report.RiskReport` objects."""
    return {
        "red (Table I)": RiskReport.from_table(RED_PATH, PAPER_COLUMNS),
        "green (Table II)": RiskReport.from_table(GREEN_PATH, PAPER_COLUMNS),
    }


def main() -> None:
    for name, rep in paper_reports().items():
        print(f"\n{name} path")
        print(rep.to_text())
        print(f"additive risk (Sec. IV.A, not a probability) = {additive_risk(rep.table):.3f}")


if __name__ == "__main__":
    main()
