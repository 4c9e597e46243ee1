"""Argument checks shared by the modules: a clear error naming the parameter and the value."""

from __future__ import annotations

import numpy as np


def check_positive_int(name: str, value) -> int:
    """``value`` as an int if it is a positive integer (not a bool), else ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def is_real(value) -> bool:
    """Whether ``value`` is one real number: an int, a float, a numpy integer or float scalar, or a
    0-d numpy array of one; not a bool, a string or anything else ``float()`` happens to accept."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, (int, float, np.integer, np.floating)):
        return True
    return isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf"


def check_positive_number(name: str, value) -> float:
    """``value`` as a float if it is a real number > 0 (not a bool, not NaN), else ValueError."""
    if not is_real(value) or not value > 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def check_discount(name: str, value) -> float:
    """``value`` as a float if it is a real number with 0 <= value < 1 (a discount), else ValueError."""
    if not is_real(value) or not 0.0 <= value < 1.0:  # the comparison also rejects NaN
        raise ValueError(f"{name} must be a number with 0 <= {name} < 1, got {value!r}")
    return float(value)


def check_indices(name: str, values, n: int, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``values`` as an integer array if every entry is an integer in ``range(n)`` (and the array
    has ``shape``, where given), else ValueError naming ``name``.

    One vectorised pass, cheap enough for every environment step: a dtype test and one max over
    the entries read as unsigned (a negative one reads as a huge number, so ``max >= n`` catches
    both ends). The message is only built when the check fails.
    """
    a = np.asarray(values)
    kind = a.dtype.kind
    if (
        kind not in "iu"
        or (shape is not None and a.shape != shape)
        or (a.size and (a.view(a.dtype.str.replace("i", "u")) if kind == "i" else a).max() >= n)
    ):
        raise ValueError(_indices_message(name, values, a, n, shape))
    return a


def _indices_message(name, values, a, n, shape) -> str:
    allowed = f"integers in range({n})" if shape is None else (
        f"an integer array of shape {shape} with every entry in range({n})"
    )
    if a.dtype.kind not in "iu":
        why = f"dtype {a.dtype}, not an integer type"
    elif shape is not None and a.shape != shape:
        why = f"shape {a.shape}"
    else:
        i = tuple(int(j) for j in np.argwhere((a < 0) | (a >= n))[0])
        why = f"{name}[{', '.join(map(str, i))}] = {a[i]}" if i else f"{name} = {a[()]}"
    return f"{name} must be {allowed}, got {values!r} ({why})"
