"""The discretised MuJoCo tasks as one vector environment without gymnasium's per-step layers.

MuJoCo's physics cannot be batched, so copies are stepped in a Python loop either way. What this
saves is everything around the physics: for one HalfCheetah copy, gymnasium's ``SyncVectorEnv``
over ``gym.make``'s stack (TimeLimit, OrderEnforcing, the passive checker, ``DiscretiseActions``)
and its merging of each step's info dicts cost about as much again as ``mj_step`` itself
(``benchmarks/mujoco_env_stack.py`` measures it). Here the bins of all copies are
checked and looked up in one array operation, the time limit is a counter, and the infos carry only
what the training loop reads: ``final_obs`` and its mask ``_final_obs`` when an episode ends
(SAME_STEP autoreset), as ``SyncVectorEnv`` gives them.

The trajectories are those of ``make_vector_env(id, n)`` over ``gym.make`` bit for bit: the same
environment objects underneath, reset with the same seeds, stepped with the same float32 torques
(``tests/test_mujoco_vector.py`` checks it step by step, resets included). It is the ids' entry in
``BATCHED_ENVS``, so ``make_vector_env(..., vectorization_mode="vector_entry_point")`` builds it
and PPO trains and evaluates through it.
"""

from __future__ import annotations

import functools
import pickle

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from cnaplib.checks import check_indices
from cnaplib.envs.classic import BATCHED_ENVS
from cnaplib.envs.mujoco import DISCRETISED_MUJOCO_IDS, MUJOCO_BIN_LAYOUT, MUJOCO_BINS, make_discretised_mujoco


class DiscretisedMujocoVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of ``base_id`` behind N bins per action dimension, either autoreset mode.

    ``max_episode_steps``: the time limit (default: the base task's, 1000 steps). ``kwargs`` go to
    every copy's base environment, as ``make_discretised_mujoco``'s do.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, base_id: str, num_envs: int = 1, n_bins: int = MUJOCO_BINS, bins: str = MUJOCO_BIN_LAYOUT, *,
                 max_episode_steps: int | None = None, autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, **kwargs):
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is invalid: must be "
                             "AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP")
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported by the vector version: use None")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: must be an integer >= 1")
        limit = gym.spec(base_id).max_episode_steps if max_episode_steps is None else max_episode_steps
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(f"max_episode_steps={max_episode_steps!r} is invalid: must be an integer >= 1")
        self.metadata = {**type(self).metadata, "autoreset_mode": autoreset_mode}
        self.num_envs, self.max_episode_steps = int(num_envs), int(limit)
        wrapped = [make_discretised_mujoco(base_id, n_bins, bins, **kwargs) for _ in range(self.num_envs)]
        self._envs = [env.unwrapped for env in wrapped]  # the physics; the bins are looked up here
        self.values = wrapped[0].values  # (D, N): the continuous action of each bin
        self._torque = (np.arange(self.values.shape[0]), wrapped[0].env.action_space.dtype)
        self.single_action_space, self.single_observation_space = wrapped[0].action_space, wrapped[0].observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._steps = np.zeros(self.num_envs, np.int64)
        self._ended = np.zeros(self.num_envs, bool)  # NEXT_STEP: these copies start again on the next step

    def reset(self, *, seed: int | None = None, options=None):
        if options:
            raise ValueError(f"options={options!r} are not supported: reset every copy, without options")
        seeds = [None] * self.num_envs if seed is None else [seed + i for i in range(self.num_envs)]
        obs = np.stack([env.reset(seed=s)[0] for env, s in zip(self._envs, seeds)])
        self._steps[:], self._ended[:] = 0, False
        return obs, {}

    def step(self, actions):
        """One step of every copy; ``actions`` (num_envs, D) bins in ``range(N)`` (else ValueError)."""
        n_bins = self.values.shape[1]
        actions = check_indices("actions", actions, n_bins, (self.num_envs, self.values.shape[0]))
        rows, dtype = self._torque
        torques = self.values[rows, actions.astype(np.int64, copy=False)].astype(dtype)  # (num_envs, D)
        same_step = self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        n = self.num_envs
        obs, reward, final = [None] * n, np.zeros(n), None
        terminated, truncated = np.zeros(n, bool), np.zeros(n, bool)
        for i, env in enumerate(self._envs):
            if self._ended[i]:  # NEXT_STEP: this step only starts the next episode (reward 0, no flags)
                obs[i], self._steps[i], self._ended[i] = env.reset()[0], 0, False
                continue
            obs[i], reward[i], terminated[i], _, _ = env.step(torques[i])
            self._steps[i] += 1
            truncated[i] = self._steps[i] >= self.max_episode_steps  # also when terminated, as TimeLimit
            if terminated[i] or truncated[i]:
                if not same_step:
                    self._ended[i] = True
                    continue
                if final is None:
                    final = np.full(n, None, dtype=object)
                final[i], obs[i], self._steps[i] = obs[i], env.reset()[0], 0
        infos = {} if final is None else {"final_obs": final, "_final_obs": terminated | truncated}
        return np.stack(obs), reward, terminated, truncated, infos

    def get_state(self) -> dict:
        """Everything the next steps depend on, to continue a run elsewhere (:meth:`set_state`):
        each copy's whole ``MjData`` (the solver's warm start included: positions and velocities
        alone would not give the same next step), its reset generator and its step counter."""
        return {"data": [pickle.dumps(env.data) for env in self._envs],
                "np_random": [env.np_random.bit_generator.state for env in self._envs],
                "steps": self._steps.copy(), "ended": self._ended.copy()}

    def set_state(self, state: dict) -> None:
        """Continue from :meth:`get_state` of a vector env of the same task and size."""
        if len(state["data"]) != self.num_envs:
            raise ValueError(f"state is of {len(state['data'])} copies: this env has num_envs={self.num_envs}")
        for env, data, rng in zip(self._envs, state["data"], state["np_random"]):
            mujoco.mj_copyData(env.data, env.model, pickle.loads(data))
            env.np_random.bit_generator.state = rng
        self._steps[:], self._ended[:] = state["steps"], state["ended"]

    def close(self, **kwargs):
        for env in self._envs:
            env.close()


for _base_id, _env_id in DISCRETISED_MUJOCO_IDS.items():
    BATCHED_ENVS[_env_id] = functools.partial(DiscretisedMujocoVectorEnv, _base_id)
