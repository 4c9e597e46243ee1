"""MountainCarContinuous-v0 with discretised actions: the environment of section 4.3 (appendix A.4.2).

The car's force ``a`` lies in [-1, 1]; each step costs ``0.1 a^2`` and reaching the flag pays +100;
an episode times out after 999 steps. CNAP plays it through :class:`DiscretiseActions`: N bins
whose centres are the forces it may apply. This module registers that combination as

    ``cnaplib/DiscretisedMountainCarContinuous-v0``  (``gym.make(..., n_bins=10)``)

so that the PPO code, which takes an environment id, trains and evaluates on it like on any other;
and gives it a batched numpy implementation (its vector entry point), used for the 100-episode
evaluations: one ``(N, 2)`` array step instead of 100 Python environments.

gymnasium computes the physics in float32 except on an episode's first step, where the state is
still the float64 of ``reset``. The batched version does all arithmetic in float64 and rounds to
float32 exactly where gymnasium's arithmetic does, so its trajectories are gymnasium's, bit for
bit (``tests/test_continuous.py`` checks this step by step).
"""

from __future__ import annotations

import sys

import gymnasium as gym
from gymnasium.vector import AutoresetMode
import numpy as np

from cnaplib.envs.classic import BATCHED_ENVS, _BatchedClassicEnv
from cnaplib.envs.discretise import DiscretiseActions, bin_centres

DISCRETISED_MCC_ID = "cnaplib/DiscretisedMountainCarContinuous-v0"
"""MountainCarContinuous-v0 behind ``DiscretiseActions(n_bins)``; 999-step time limit"""
DEFAULT_BINS = 10
"""the dissertation's main setting (Table 4.3.1)"""

_F32 = np.float32


def make_discretised_mountain_car(n_bins: int = DEFAULT_BINS, render_mode: str | None = None) -> gym.Env:
    """gymnasium's continuous MountainCar (no time limit: ``gym.make`` adds it) with N force bins."""
    from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv

    return DiscretiseActions(Continuous_MountainCarEnv(render_mode=render_mode), n_bins)


class DiscretisedMountainCarContinuousVectorEnv(_BatchedClassicEnv):
    """``num_envs`` copies of the discretised MountainCarContinuous-v0 in arrays (either autoreset mode)."""

    default_max_episode_steps = 999
    single_observation_space = gym.spaces.Box(
        np.array([-1.2, -0.07], dtype=_F32), np.array([0.6, 0.07], dtype=_F32)
    )

    def __init__(self, num_envs: int = 1, n_bins: int = DEFAULT_BINS, max_episode_steps: int | None = None, render_mode=None,
                 autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported by the batched version: use None")
        if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 2:
            raise ValueError(f"n_bins must be an integer >= 2, got {n_bins!r}")
        self.single_action_space = gym.spaces.Discrete(int(n_bins))
        # Bin centres as the wrapper hands them to gymnasium: float32 forces.
        self.forces = bin_centres(-1.0, 1.0, int(n_bins))[0].astype(_F32).astype(np.float64)  # (N,)
        super().__init__(num_envs, max_episode_steps, autoreset_mode)

    def _initial_state(self, rng):
        return np.array([rng.uniform(low=-0.6, high=-0.4), 0.0])  # float64, as gymnasium's reset

    def _dynamics(self, state, actions):
        fresh = self.steps == 0  # first step of an episode: gymnasium's state is still float64

        def f32(x):  # round where gymnasium's arithmetic is float32 (every step but the first)
            return np.where(fresh, x, x.astype(_F32).astype(np.float64))

        def f32_all(x):  # round where it is float32 on every step (a float32 operand)
            return np.asarray(x).astype(_F32).astype(np.float64)

        def limit(x: float):  # a constant compared in float32, except on the first step
            return np.where(fresh, x, float(_F32(x)))

        position, velocity = state.T.astype(np.float64)
        force = self.forces[actions]
        # velocity += force * power - 0.0025 * cos(3 * position): the force is float32, so is the
        # difference; 3 * position is float32 unless position is still float64.
        accel = f32_all(f32_all(force * f32_all(0.0015)) - f32_all(0.0025 * np.cos(f32(3 * position))))
        velocity = f32(velocity + accel)
        max_speed = limit(0.07)
        velocity = np.clip(velocity, -max_speed, max_speed)
        position = f32(position + velocity)
        low = limit(-1.2)
        position = np.clip(position, low, limit(0.6))
        velocity[(position == low) & (velocity < 0)] = 0.0
        terminated = (position >= limit(0.45)) & (velocity >= 0)
        reward = np.where(terminated, 100.0, 0.0) - force**2 * 0.1
        new_state = np.stack([position, velocity], axis=1).astype(_F32).astype(np.float64)
        return new_state, reward, terminated

    def _obs(self):
        return self.state.astype(_F32)


def quiet_mujoco() -> None:
    """Route MuJoCo's warnings to ``sys.stderr``, write no ``MUJOCO_LOG.TXT``, and drop one warning.

    MuJoCo, the physics of gymnasium's ``*-v5`` environments, prints each warning from C (past
    Python's ``warnings``) and appends it to ``MUJOCO_LOG.TXT`` in the working folder. The one dropped
    is MuJoCo 4's deprecation of the compiler attribute ``settotalmass``: gymnasium's own
    ``half_cheetah.xml`` sets it, so every HalfCheetah-v5 prints it; the model compiles as before.
    Call this before making a MuJoCo environment. It imports ``mujoco`` (about 0.4 s), which is why
    importing this module does not.
    """
    import mujoco

    config = mujoco.MjLogConfig.get()
    config.logto_file = False  # errors too: they still raise, without the file
    config.set()

    # Called from C, where an exception aborts the process (warnings.warn would under -W error).
    def warn(message: str) -> None:
        if "'settotalmass' is deprecated" not in message:
            print(f"MuJoCo warning: {message}", file=sys.stderr)

    mujoco.set_mju_user_warning(warn)


if DISCRETISED_MCC_ID not in gym.registry:
    gym.register(
        DISCRETISED_MCC_ID,
        entry_point=make_discretised_mountain_car,
        vector_entry_point=DiscretisedMountainCarContinuousVectorEnv,
        max_episode_steps=999,
        reward_threshold=90.0,
        kwargs={"n_bins": DEFAULT_BINS},
    )
BATCHED_ENVS[DISCRETISED_MCC_ID] = DiscretisedMountainCarContinuousVectorEnv
