"""Argument checks shared by the modules: a clear error naming the parameter and the value."""

from __future__ import annotations

import numpy as np


def check_positive_int(name: str, value) -> int:
    """``value`` as an int if it is a positive integer (not a bool), else ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
