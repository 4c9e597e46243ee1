"""The discretised MuJoCo tasks of section 4.4 and the VecNormalize-style normalisation."""

import io
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from cnaplib.envs import (
    DISCRETISED_MUJOCO_IDS,
    MUJOCO_BINS,
    MUJOCO_ENV_IDS,
    DiscretiseActions,
    Normaliser,
    NormaliseVector,
    RunningMeanStd,
    bin_centres,
    bin_values,
    check_env_id,
    make_env,
    make_vector_env,
    quiet_mujoco,
)
from envs_helpers import BoxEcho

quiet_mujoco()  # no MUJOCO_LOG.TXT where pytest runs, no settotalmass notice
os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering, should anything render

SWIMMER = DISCRETISED_MUJOCO_IDS["Swimmer-v5"]
EPS = 1e-4  # RunningMeanStd's prior pseudo-count


# --------------------------------------------------------------------------- environments


def test_ids_are_registered():
    assert SWIMMER == "cnaplib/DiscretisedSwimmer-v5"
    assert set(DISCRETISED_MUJOCO_IDS) == set(MUJOCO_ENV_IDS)
    for env_id in DISCRETISED_MUJOCO_IDS.values():
        check_env_id(env_id)
        assert gym.spec(env_id).max_episode_steps == 1000


@pytest.mark.parametrize("base_id", ["Swimmer-v5", "HalfCheetah-v5"])
def test_discretised_envs_pass_the_env_checker(base_id):
    env = gym.make(DISCRETISED_MUJOCO_IDS[base_id])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker recommends unwrapped envs; the wrapper is the point
        check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("base_id, n_dims, bound", [
    ("Swimmer-v5", 2, 1.0), ("HalfCheetah-v5", 6, 1.0), ("Humanoid-v5", 17, 0.4), ("HumanoidStandup-v5", 17, 0.4)])
def test_action_space_and_linspace_bins(base_id, n_dims, bound):
    env = make_env(DISCRETISED_MUJOCO_IDS[base_id])
    assert env.action_space == spaces.MultiDiscrete([MUJOCO_BINS] * n_dims)
    values, bins = env.get_wrapper_attr("values"), env.get_wrapper_attr("bins")
    raw = gym.make(base_id)
    box = raw.action_space  # the raw task's Box
    assert bins == "linspace" and values.shape == (n_dims, MUJOCO_BINS)
    # In float32, as the task receives them: bin 0 is low, bin 10 high, bin 5 exactly 0.
    as_f32 = values.astype(np.float32)
    np.testing.assert_array_equal(as_f32[:, 0], box.low)
    np.testing.assert_array_equal(as_f32[:, 10], box.high)
    np.testing.assert_array_equal(as_f32[:, 5], np.zeros(n_dims, np.float32))
    np.testing.assert_allclose(box.high, bound, rtol=1e-6)
    np.testing.assert_allclose(values, np.linspace(box.low.astype(np.float64), box.high, 11, axis=1))
    env.close(), raw.close()


def test_bin_layouts():
    low, high = [-1.0, 0.0], [1.0, 4.0]
    np.testing.assert_array_equal(bin_values(low, high, 7, "centres"), bin_centres(low, high, 7))
    np.testing.assert_array_equal(bin_values(low, high, 7), bin_centres(low, high, 7))  # the default
    np.testing.assert_allclose(bin_values(low, high, 5, "linspace"),
                               [[-1.0, -0.5, 0.0, 0.5, 1.0], [0.0, 1.0, 2.0, 3.0, 4.0]])
    env = DiscretiseActions(BoxEcho(low, high), 5, bins="linspace")
    env.reset(seed=0)
    np.testing.assert_array_equal(env.step([0, 4])[0], np.float32([-1.0, 4.0]))  # the bounds
    # The default is unchanged: centres, bit for bit.
    env = DiscretiseActions(BoxEcho(low, high), 5)
    assert env.bins == "centres"
    np.testing.assert_array_equal(env.values, bin_centres(low, high, 5))
    assert gym.make(SWIMMER, bins="centres").get_wrapper_attr("bins") == "centres"


def test_stepping_the_bins_is_stepping_the_mapped_actions():
    disc, raw = gym.make(SWIMMER), gym.make("Swimmer-v5")
    values = bin_values(raw.action_space.low, raw.action_space.high, 11, "linspace")
    a, _ = disc.reset(seed=3)
    b, _ = raw.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    for _ in range(5):
        bins = rng.integers(0, 11, size=2)
        a, ra, *_ = disc.step(bins)
        b, rb, *_ = raw.step(values[[0, 1], bins].astype(np.float32))
        np.testing.assert_array_equal(a, b)
        assert ra == rb
    disc.close(), raw.close()


# ------------------------------------------------------------------------- RunningMeanStd


def test_running_mean_std_matches_the_pooled_moments():
    rng = np.random.default_rng(0)
    batches = [rng.normal(5.0, 3.0, size=(n, 3)) for n in (1, 4, 7, 2)]
    rms = RunningMeanStd((3,))
    for batch in batches:
        rms.update(batch)
    x = np.concatenate(batches)
    # The pooled moments of the prior (EPS samples of mean 0, variance 1) and the 14 rows.
    total = EPS + len(x)
    mean = x.sum(0) / total
    var = (EPS * 1.0 + (x**2).sum(0)) / total - mean**2
    np.testing.assert_allclose(rms.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(rms.var, var, rtol=1e-10)
    assert rms.count == pytest.approx(total, rel=1e-15)
    # ... which is numpy's mean and variance to within what the prior explains (about 1e-5 here).
    np.testing.assert_allclose(rms.mean, x.mean(0), rtol=1e-4)
    np.testing.assert_allclose(rms.var, x.var(0), rtol=1e-4)
    assert not np.allclose(rms.var, x.var(0, ddof=1), rtol=1e-3)  # population variance, not sample


# ----------------------------------------------------------------------------- Normaliser


def test_reward_scaling_by_hand():
    # One copy, gamma 0.5, rewards 1, 2, 3, 4, the episode ending after the 2nd step:
    # R = 1, 2.5, then (reset) 3, 0.5 * 3 + 4 = 5.5.
    norm = Normaliser((1,), 1, gamma=0.5)
    rewards, dones = [1.0, 2.0, 3.0, 4.0], [False, True, False, False]
    got = [norm.scale_reward([r], [d])[0] for r, d in zip(rewards, dones)]
    returns = np.array([1.0, 2.5, 3.0, 5.5])
    expected = []
    for k in range(1, 5):  # the variance of the first k returns, with the prior
        R = returns[:k]
        mean = R.sum() / (EPS + k)
        var = (EPS + (R**2).sum()) / (EPS + k) - mean**2
        expected.append(np.clip(rewards[k - 1] / np.sqrt(var + 1e-8), -10, 10))
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    # Without the prior: step 1 clipped (its variance is ~2e-4), then 2 / 0.75, 3 / sqrt(0.7222),
    # 4 / sqrt(2.625); the prior moves them by under 2e-4 (relative).
    np.testing.assert_allclose(got, [10.0, 2.6667, 3.5301, 2.4689], rtol=3e-4)
    assert norm.returns[0] == 5.5


def test_observation_normalisation_and_frozen():
    rng = np.random.default_rng(1)
    norm = Normaliser((2,), 3)
    batch = rng.normal([10.0, -3.0], [2.0, 0.1], size=(3, 2))
    out = norm.normalise_obs(batch)
    m, v = norm.obs_rms.mean, norm.obs_rms.var
    np.testing.assert_array_equal(out, np.clip((batch - m) / np.sqrt(v + 1e-8), -10, 10))
    assert out.dtype == np.float64
    norm.frozen = True
    before = (norm.obs_rms.mean.copy(), norm.obs_rms.var.copy(), norm.obs_rms.count,
              norm.ret_rms.var.copy(), norm.returns.copy())
    norm.normalise_obs(batch * 7)
    norm.scale_reward([1.0, 2.0, 3.0], [False, True, False])
    after = (norm.obs_rms.mean, norm.obs_rms.var, norm.obs_rms.count, norm.ret_rms.var, norm.returns)
    for x, y in zip(before, after):
        np.testing.assert_array_equal(x, y)
    single = norm.normalise_frozen(batch[0].astype(np.float32))  # one observation, its dtype kept
    assert single.dtype == np.float32 and single.shape == (2,)


def test_state_dict_round_trips_through_torch_save():
    rng = np.random.default_rng(2)
    norm = Normaliser((4,), 2, gamma=0.9)
    for _ in range(5):
        norm.normalise_obs(rng.normal(size=(2, 4)))
        norm.scale_reward(rng.normal(size=2), rng.random(2) < 0.3)
    buffer = io.BytesIO()
    torch.save(norm.state_dict(), buffer)
    buffer.seek(0)
    fresh = Normaliser((4,), 2)
    state = torch.load(buffer, weights_only=True)
    assert all(torch.is_tensor(v) or isinstance(v, (float, bool)) for v in state.values())  # flat
    assert state["obs_mean"].dtype == torch.float64 and state["obs_mean"].shape == (4,)
    fresh.load_state_dict(state)
    assert fresh.gamma == 0.9 and fresh.clip == 10.0
    x = rng.normal(size=(2, 4))
    np.testing.assert_array_equal(fresh.normalise_frozen(x), norm.normalise_frozen(x))
    norm.frozen = fresh.frozen = True
    r, d = rng.normal(size=2), np.array([False, False])
    np.testing.assert_array_equal(fresh.scale_reward(r, d), norm.scale_reward(r, d))
    norm.frozen = fresh.frozen = False  # and they go on updating alike
    np.testing.assert_array_equal(fresh.normalise_obs(x), norm.normalise_obs(x))
    np.testing.assert_array_equal(fresh.obs_rms.var, norm.obs_rms.var)


# ------------------------------------------------------------------------ NormaliseVector


def test_normalise_vector_against_the_raw_env():
    kwargs = dict(max_episode_steps=4)  # short episodes: final_obs on step 4 and 8
    raw = make_vector_env(SWIMMER, 2, **kwargs)
    env = NormaliseVector(make_vector_env(SWIMMER, 2, **kwargs), gamma=0.9)
    assert env.normaliser.gamma == 0.9
    ref = Normaliser((8,), 2, gamma=0.9)
    o_raw, _ = raw.reset(seed=5)
    o, _ = env.reset(seed=5)
    np.testing.assert_array_equal(o, ref.normalise_obs(o_raw))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(9):
        actions = rng.integers(0, 11, size=(2, 2))
        o_raw, r_raw, term_raw, trunc_raw, i_raw = raw.step(actions)
        o, r, term, trunc, info = env.step(actions)
        np.testing.assert_array_equal(info["raw_reward"], r_raw)
        np.testing.assert_array_equal(r, ref.scale_reward(r_raw, term_raw | trunc_raw))
        np.testing.assert_array_equal(o, ref.normalise_obs(o_raw))
        np.testing.assert_array_equal(term, term_raw), np.testing.assert_array_equal(trunc, trunc_raw)
        if "final_obs" in i_raw:
            for i in np.flatnonzero(i_raw["_final_obs"]):
                np.testing.assert_array_equal(info["final_obs"][i], ref.normalise_frozen(i_raw["final_obs"][i]))
                assert not np.array_equal(info["final_obs"][i], i_raw["final_obs"][i])
                ended += 1
    assert ended == 4
    np.testing.assert_array_equal(env.normaliser.obs_rms.var, ref.obs_rms.var)  # final_obs not merged
    assert abs(r).max() <= 10 and abs(o).max() <= 10
    raw.close(), env.close()


def test_normalise_vector_uses_the_normaliser_it_is_given():
    shared = Normaliser((8,), 2, gamma=0.95)
    env = NormaliseVector(make_vector_env(SWIMMER, 2), shared)  # as PPO passes its own
    env.reset(seed=0)
    env.step(np.zeros((2, 2), np.int64))
    assert env.normaliser is shared and shared.obs_rms.count == pytest.approx(EPS + 4)
    shared.frozen = True  # e.g. for evaluation: nothing moves any more
    env.step(np.zeros((2, 2), np.int64))
    assert shared.obs_rms.count == pytest.approx(EPS + 4)
    env.close()


# ----------------------------------------------------------------------------- bad input


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2, got 1"):
        gym.make(SWIMMER, n_bins=1)
    with pytest.raises(ValueError, match=r"bins='middle' is invalid: must be one of \('centres', 'linspace'\)"):
        gym.make(SWIMMER, bins="middle")
    with pytest.raises(ValueError, match="bins='middle' is invalid"):
        DiscretiseActions(BoxEcho([-1.0], [1.0]), 5, bins="middle")
    with pytest.raises(ValueError, match="bins=None is invalid"):
        bin_values(-1.0, 1.0, 5, None)
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2, got 1"):
        bin_values(-1.0, 1.0, 1, "linspace")
    with pytest.raises(ValueError, match="bounded Box"):
        DiscretiseActions(BoxEcho([-np.inf], [1.0]), 5, bins="linspace")
    for gamma in (0.0, -0.5, 1.5, float("nan"), "0.9", True):
        with pytest.raises(ValueError, match=r"gamma=.* is invalid: must be a real number in \(0.0, 1.0\]"):
            Normaliser((3,), 2, gamma=gamma)
    with pytest.raises(ValueError, match="clip=0 is invalid"):
        Normaliser((3,), 2, clip=0)
    with pytest.raises(ValueError, match="obs_shape=3 is invalid: must be a tuple of integers"):
        Normaliser(3, 2)
    with pytest.raises(ValueError, match="n_envs=0 is invalid"):
        Normaliser((3,), 0)
    with pytest.raises(ValueError, match=r"batch has shape \(2, 4\): must be \(B, \*\(3,\)\)"):
        RunningMeanStd((3,)).update(np.zeros((2, 4)))
    norm = Normaliser((3,), 2)
    with pytest.raises(ValueError, match=r"obs has shape \(2, 4\)"):
        norm.normalise_obs(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"reward \(3,\) and done \(3,\)"):
        norm.scale_reward(np.zeros(3), np.zeros(3, bool))
    with pytest.raises(ValueError, match="state must be a dict with keys"):
        norm.load_state_dict({"obs_mean": torch.zeros(3)})
    with pytest.raises(ValueError, match=r"state has mean \(4,\)"):
        RunningMeanStd((3,)).load_state_dict(RunningMeanStd((4,)).state_dict())
    with pytest.raises(ValueError, match="env.single_observation_space must be a Box, got Discrete"):
        NormaliseVector(gym.make_vec("FrozenLake-v1", 1, "sync"))
    envs = make_vector_env(SWIMMER, 2)
    with pytest.raises(ValueError, match=r"normaliser is for obs_shape \(3,\) and 2 envs: must be \(8,\)"):
        NormaliseVector(envs, norm)
    envs.close()


def test_a_batch_of_one_updates_the_statistics_exactly_as_numpy_would():
    """RunningMeanStd's fast path for one environment gives numpy's mean and var bit for bit."""
    from cnaplib.envs.mujoco import RunningMeanStd

    fast, plain = RunningMeanStd((5,)), RunningMeanStd((5,))
    rng = np.random.default_rng(0)
    for _ in range(50):
        x = rng.normal(size=(1, 5)) * 3
        fast.update(x)
        plain._merge(x.mean(axis=0), x.var(axis=0), 1)
    assert np.array_equal(fast.mean, plain.mean) and np.array_equal(fast.var, plain.var) and fast.count == plain.count


@pytest.mark.parametrize("shape", [(), (5,)])
def test_the_one_row_merge_is_the_general_merge_bit_for_bit(shape):
    """``_merge_one`` drops a multiplication by 1 and an addition of 0: exact, so the same bits."""
    fast, plain = RunningMeanStd(shape), RunningMeanStd(shape)
    rng = np.random.default_rng(1)
    for scale in (1e-3, 1.0, 1e4):
        for _ in range(40):
            x = rng.normal(size=shape) * scale
            fast._merge_one(x)
            plain._merge(x, np.zeros(shape), 1)
            assert fast.mean.tobytes() == plain.mean.tobytes() and fast.var.tobytes() == plain.var.tobytes()
            assert isinstance(fast.mean, np.ndarray) and fast.mean.shape == shape and fast.count == plain.count


def test_the_in_place_clip_is_np_clip_bit_for_bit():
    from cnaplib.envs.mujoco import _clip

    x = np.array([-np.inf, -10.5, -10.0, -0.0, 0.0, 3.25, 10.0, 1e300, np.inf, np.nan])
    for values in (x, x.reshape(2, 5), x[x != 1e300].astype(np.float32), np.float64(-11.0), np.array(12.0)):
        expected = np.clip(values, -10.0, 10.0)
        got = _clip(np.array(values, copy=True) if isinstance(values, np.ndarray) else values, 10.0)
        assert np.asarray(got).tobytes() == np.asarray(expected).tobytes()
        assert np.asarray(got).dtype == np.asarray(expected).dtype
