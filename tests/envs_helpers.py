"""Environments for tests of the wrappers, imported by name (like fixtures_table_4_1)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class BoxEcho(gym.Env):
    """An environment whose observation is the last continuous action it received."""

    def __init__(self, low, high):
        self.action_space = spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32))
        self.observation_space = spaces.Box(-np.inf, np.inf, self.action_space.shape, np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.asarray(action, np.float32), 0.0, False, False, {}
