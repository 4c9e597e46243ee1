"""The two budgets every experiment has, and the one switch that selects one.

``quick``: minutes on two CPU cores (CI, the notebooks); ``full``: the dissertation's protocol.
The environment variable ``CNAP_BUDGET`` selects one for notebooks and the command line alike;
``quick`` is the default. This module imports nothing heavy, so the command line can check a
budget before it loads torch.
"""

from __future__ import annotations

import os

BUDGETS = ("quick", "full")
BUDGET_ENV = "CNAP_BUDGET"


def check_budget(budget: str) -> str:
    """Return ``budget`` if it is one of :data:`BUDGETS`, else raise ValueError."""
    if budget not in BUDGETS:
        raise ValueError(f"budget must be one of {list(BUDGETS)}, got {budget!r}")
    return budget


def current_budget() -> str:
    """The budget the environment variable ``CNAP_BUDGET`` selects (``quick`` when it is unset)."""
    value = os.environ.get(BUDGET_ENV, "quick")
    if value not in BUDGETS:
        raise ValueError(f"environment variable {BUDGET_ENV} must be one of {list(BUDGETS)}, got {value!r}")
    return value


def resolve_budget(budget: str | None) -> str:
    """``budget`` checked, or :func:`current_budget` when it is None."""
    return current_budget() if budget is None else check_budget(budget)
