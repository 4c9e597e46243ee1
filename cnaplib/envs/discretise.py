"""Continuous actions by binning (section 3.4.1.1, eq. 3.4.1-3.4.2, generalised).

Each dimension of a bounded Box ``[low, high]`` is cut into N equal intervals; bin i stands for
the centre of the i-th, ``low + (2i + 1) / (2N) * (high - low)``. One dimension becomes
``Discrete(N)``, D dimensions ``MultiDiscrete([N] * D)``: the factorised joint policy of
section 3.4.2.1 (:func:`cnaplib.distributions.factorised_categorical`) picks one bin per dimension.

That layout, ``bins="centres"``, is the text's and the default. ``bins="linspace"`` is what the
dissertation author's released code does, ``numpy.linspace(low, high, N)``: the end bins are the
bounds themselves, and for odd N the middle one is 0 (the MuJoCo environments of section 4.4 use it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

BIN_LAYOUTS = ("centres", "linspace")
"""The allowed values of ``bins``: interval centres (the text) or ``numpy.linspace`` (the author's code)."""


def bin_centres(low, high, n_bins: int) -> np.ndarray:
    """The N bin centres of every dimension: (D, N), row d spanning ``[low[d], high[d]]``."""
    low = np.asarray(low, dtype=np.float64).reshape(-1, 1)
    high = np.asarray(high, dtype=np.float64).reshape(-1, 1)
    i = np.arange(n_bins)
    return low + (2 * i + 1) / (2 * n_bins) * (high - low)


def check_n_bins(n_bins: int) -> int:
    """``n_bins`` as an int if it is an integer >= 2, else ValueError."""
    if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 2:
        raise ValueError(f"n_bins must be an integer >= 2, got {n_bins!r}")
    return int(n_bins)


def check_bins(bins: str) -> str:
    """``bins`` if it is one of ``BIN_LAYOUTS``, else ValueError."""
    if not isinstance(bins, str) or bins not in BIN_LAYOUTS:
        raise ValueError(f"bins={bins!r} is invalid: must be one of {BIN_LAYOUTS}")
    return bins


def bin_values(low, high, n_bins: int, bins: str = "centres") -> np.ndarray:
    """The continuous action of each of the N bins of every dimension: (D, N).

    ``"centres"``: :func:`bin_centres`. ``"linspace"``: ``numpy.linspace(low[d], high[d], N)``,
    whose first and last bins are the bounds.
    """
    n_bins = check_n_bins(n_bins)
    if check_bins(bins) == "centres":
        return bin_centres(low, high, n_bins)
    low = np.asarray(low, dtype=np.float64).reshape(-1)
    high = np.asarray(high, dtype=np.float64).reshape(-1)
    return np.linspace(low, high, n_bins, axis=1)


class DiscretiseActions(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """A Box action space of D dimensions as ``Discrete(N)`` (D = 1) or ``MultiDiscrete([N] * D)``.

    ``bins`` picks the continuous action of each bin (:func:`bin_values`): ``"centres"`` (default)
    or ``"linspace"``. ``self.values`` holds them, (D, N); ``self.centres`` is the same array, by
    its older name.
    """

    def __init__(self, env: gym.Env, n_bins: int, bins: str = "centres"):
        # lets gymnasium re-make the wrapped env
        gym.utils.RecordConstructorArgs.__init__(self, n_bins=n_bins, bins=bins)
        gym.ActionWrapper.__init__(self, env)
        box = env.action_space
        if not isinstance(box, spaces.Box):
            raise ValueError(f"DiscretiseActions needs a Box action space, got {type(box).__name__}: {box}")
        self.n_bins = check_n_bins(n_bins)
        if not (np.isfinite(box.low).all() and np.isfinite(box.high).all()):
            raise ValueError(f"DiscretiseActions needs a bounded Box action space (finite low and high), "
                             f"got low={box.low}, high={box.high}")
        self.bins = check_bins(bins)
        self.values = bin_values(box.low, box.high, self.n_bins, self.bins)  # (D, N)
        self.centres = self.values  # the name from before bins existed
        n_dims = self.values.shape[0]
        self.action_space = spaces.Discrete(self.n_bins) if n_dims == 1 else spaces.MultiDiscrete([self.n_bins] * n_dims)
        # what action() needs on every step, computed once: row of each bin, the box's shape and dtype
        self._lookup = (np.arange(n_dims), box.shape, box.dtype)

    def action(self, action):
        """Bins (a scalar, or one per dimension) -> the continuous action of each (``self.values``).

        A bin is an integer in ``[0, n_bins)``: a Python or numpy integer, an integer array, or a
        whole float (2.0). Anything else (2.7, NaN, True, a string) is a ValueError, not truncated.
        """
        a = np.asarray(action)
        if a.dtype.kind == "f":  # whole floats are bins; 2.7, NaN and inf are not
            ok = bool(np.isfinite(a).all() and (a == np.floor(a)).all())
        else:  # integer types; bools (dtype kind "b"), strings and objects are refused
            ok = a.dtype.kind in "iu" and not (
                isinstance(action, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in action)
            )
        ok = ok and a.size == self.values.shape[0] and bool(((a >= 0) & (a < self.n_bins)).all())
        if not ok:
            raise ValueError(
                f"action must be {self.values.shape[0]} bin(s) in [0, {self.n_bins}): integer bin "
                f"indices (one per action dimension), got {action!r}"
            )
        rows, shape, dtype = self._lookup
        return self.values[rows, a.astype(np.int64).reshape(-1)].reshape(shape).astype(dtype)
