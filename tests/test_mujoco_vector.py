"""The lean MuJoCo vector env against gymnasium's SyncVectorEnv over gym.make: bit for bit."""

import os

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from cnaplib.agents import make_agent
from cnaplib.envs import (
    BATCHED_ENVS,
    DISCRETISED_MUJOCO_IDS,
    DiscretisedMujocoVectorEnv,
    has_vector_entry_point,
    make_env,
    make_vector_env,
    max_episode_steps,
    quiet_mujoco,
)
from cnaplib.ppo import evaluate_episodes

quiet_mujoco()
os.environ.setdefault("MUJOCO_GL", "egl")

HUMANOID, SWIMMER = DISCRETISED_MUJOCO_IDS["Humanoid-v5"], DISCRETISED_MUJOCO_IDS["Swimmer-v5"]


def _step_both(env_id, n, steps, seed, **kwargs):
    """Step ours and SyncVectorEnv (SAME_STEP) with the same random bins; count the episode ends."""
    lean = make_vector_env(env_id, n, vectorization_mode="vector_entry_point", **kwargs)
    sync = make_vector_env(env_id, n, **kwargs)
    assert isinstance(lean, DiscretisedMujocoVectorEnv)
    assert lean.single_action_space == sync.single_action_space
    assert lean.single_observation_space == sync.single_observation_space
    o1, _ = lean.reset(seed=seed)
    o2, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(o1, o2)
    assert o1.dtype == o2.dtype
    rng, ends = np.random.default_rng(seed), [0, 0]
    for _ in range(steps):
        actions = rng.integers(0, 11, size=sync.action_space.shape)
        a, b = lean.step(actions), sync.step(actions)
        for x, y in zip(a[:4], b[:4]):  # obs, reward, terminated, truncated
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype
        assert ("final_obs" in a[4]) == ("final_obs" in b[4])
        if "final_obs" in b[4]:
            np.testing.assert_array_equal(a[4]["_final_obs"], b[4]["_final_obs"])
            for i in np.flatnonzero(b[4]["_final_obs"]):
                np.testing.assert_array_equal(a[4]["final_obs"][i], b[4]["final_obs"][i])
            assert all(a[4]["final_obs"][i] is None for i in np.flatnonzero(~b[4]["_final_obs"]))
        ends[0], ends[1] = ends[0] + a[2].sum(), ends[1] + a[3].sum()
    lean.close(), sync.close()
    return ends


def test_humanoid_terminations_match_sync_vector_env():
    terminated, truncated = _step_both(HUMANOID, 3, 120, seed=7)
    assert terminated >= 3 and truncated == 0  # random torques topple it: autoresets are exercised


def test_time_limits_match_sync_vector_env():
    terminated, truncated = _step_both(SWIMMER, 2, 25, seed=3, max_episode_steps=10)
    assert terminated == 0 and truncated == 4


def test_it_is_the_batched_entry_and_keeps_the_time_limit():
    assert has_vector_entry_point(HUMANOID) and isinstance(BATCHED_ENVS[HUMANOID](2), DiscretisedMujocoVectorEnv)
    envs = make_vector_env(SWIMMER, 2, vectorization_mode="vector_entry_point")
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP and max_episode_steps(envs) == 1000


def test_next_step_autoreset_matches_single_envs():
    """NEXT_STEP (what the batched evaluation uses): after an end, one step that only resets."""
    lean = make_vector_env(SWIMMER, 2, vectorization_mode="vector_entry_point", autoreset_mode=None,
                           max_episode_steps=5)
    assert lean.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    singles = [make_env(SWIMMER, max_episode_steps=5) for _ in range(2)]
    obs, _ = lean.reset(seed=11)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]))
    rng, prev_done = np.random.default_rng(0), np.zeros(2, bool)
    for _ in range(13):
        actions = rng.integers(0, 11, size=(2, 2))
        obs, reward, terminated, truncated, _ = lean.step(actions)
        for i, env in enumerate(singles):
            expected = (env.reset()[0], 0.0, False, False) if prev_done[i] else env.step(actions[i])[:4]
            np.testing.assert_array_equal(obs[i], expected[0])
            assert (reward[i], terminated[i], truncated[i]) == tuple(expected[1:])
        prev_done = terminated | truncated
    lean.close()


def test_batched_evaluation_gives_the_list_paths_returns():
    torch.manual_seed(0)
    agent = make_agent("ppo", 348, [11] * 17, embedding_dim=16, hidden_dim=16, seed=0)
    kwargs = dict(seed=5, env_kwargs={"max_episode_steps": 40})
    for greedy in (True, False):
        batched = evaluate_episodes(agent, HUMANOID, 4, greedy=greedy, batched_env=True, **kwargs)
        listed = evaluate_episodes(agent, HUMANOID, 4, greedy=greedy, batched_env=False, **kwargs)
        np.testing.assert_array_equal(batched, listed)


@pytest.mark.parametrize("bad, message", [
    (dict(autoreset_mode=AutoresetMode.DISABLED), "autoreset_mode"),
    (dict(render_mode="rgb_array"), "render_mode"),
    (dict(num_envs=0), "num_envs"),
    (dict(max_episode_steps=0), "max_episode_steps"),
    (dict(n_bins=1), "n_bins"),
])
def test_bad_arguments_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        DiscretisedMujocoVectorEnv("Swimmer-v5", **bad)


def test_bad_actions_are_refused():
    envs = DiscretisedMujocoVectorEnv("Swimmer-v5", 2)
    envs.reset(seed=0)
    for actions in (np.full((2, 2), 11), np.zeros((2, 3), int), np.full((2, 2), 1.5), -np.ones((2, 2), int)):
        with pytest.raises(ValueError, match="actions"):
            envs.step(actions)
    with pytest.raises(ValueError, match="options"):
        envs.reset(options={"reset_mask": np.array([True, False])})
