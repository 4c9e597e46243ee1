"""Bad input gets a clear ValueError naming the parameter, the value and what is allowed.

Each group below was a silent misbehaviour or an obscure error before (noted in its comment);
each also checks that the valid inputs around it (numpy integer and float types, whole floats,
integer-valued arrays) still work, and give what they gave before.
"""

import hashlib
import os
import shutil

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv

from cnaplib.agents import PPOBaseline, make_agent
from cnaplib.envs import DiscretiseActions, bin_centres, generate_mazes, load_vin_mazes
from cnaplib.envs.classic import AcrobotVectorEnv, MountainCarVectorEnv, make_vector_env
from cnaplib.envs.continuous import DiscretisedMountainCarContinuousVectorEnv
from cnaplib.mdp import (
    TabularMDP,
    policy_values,
    random_mdp,
    random_mdps,
    stack_mdps,
    value_iteration,
    value_iteration_batch,
)
from cnaplib.weights import WEIGHTS_DIR, load_or_train, load_pretrained
from envs_helpers import BoxEcho

os.environ.setdefault("MUJOCO_GL", "egl")


def _rollout(env, actions, seed=0):
    """Observations and rewards of ``env`` stepped through ``actions`` (a list of batches)."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out += [obs, reward, terminated, truncated]
    return out


def _assert_same(xs, ys):
    assert len(xs) == len(ys)
    for x, y in zip(xs, ys):
        np.testing.assert_array_equal(x, y)


# ------------------------------------------------------------- 1, 2: batched environment actions
# Before: MountainCar's step([5, -1]) pushed with 4x and -2x the force, and fractions scaled it;
# Acrobot's and the discretised MountainCarContinuous's step(-1) wrapped to the last action (3
# was an IndexError); gymnasium's batched CartPole only asserted (an AssertionError).

BATCHED = [
    (lambda n: MountainCarVectorEnv(n), 3),
    (lambda n: AcrobotVectorEnv(n), 3),
    (lambda n: DiscretisedMountainCarContinuousVectorEnv(n), 10),
    (lambda n: make_vector_env("CartPole-v1", n, vectorization_mode="vector_entry_point", autoreset_mode=None), 2),
]


@pytest.mark.parametrize("make, n_actions", BATCHED)
@pytest.mark.parametrize("bad", ["out of range", "negative", "float", "bool", "shape", "scalar"])
def test_batched_env_refuses_bad_actions(make, n_actions, bad):
    env = make(2)
    env.reset(seed=0)
    actions = {
        "out of range": [n_actions, 0],
        "negative": np.array([0, -1]),
        "float": np.array([0.0, 1.0]),
        "bool": np.array([True, False]),
        "shape": np.array([0, 1, 0]),
        "scalar": -1,
    }[bad]
    pattern = rf"actions must be an integer array of shape \(2,\) with every entry in range\({n_actions}\), got"
    with pytest.raises(ValueError, match=pattern):
        env.step(actions)


def test_mountain_car_step_5_minus_1_is_refused():
    env = MountainCarVectorEnv(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be .*range\(3\), got \[5, -1\] \(actions\[0\] = 5\)"):
        env.step([5, -1])


@pytest.mark.parametrize("make, n_actions", BATCHED)
def test_batched_env_takes_any_integer_type_alike(make, n_actions):
    rng = np.random.default_rng(0)
    actions = [rng.integers(0, n_actions, 3) for _ in range(30)]
    reference = _rollout(make(3), actions)
    for dtype in (np.int32, np.uint8, np.int16):
        _assert_same(_rollout(make(3), [a.astype(dtype) for a in actions]), reference)
    _assert_same(_rollout(make(3), [a.tolist() for a in actions]), reference)  # plain lists


# ------------------------------------------------------------------ 3: DiscretiseActions
# Before: step(2.7) was bin 2, step(True) bin 1, step("3") bin 3 (NaN: "cannot convert float NaN").


@pytest.mark.parametrize("bad", [2.7, np.float64(2.5), np.float32(0.5), float("nan"), float("inf"), True, np.True_, "3", None, 10, -1, [3.5], np.array([1, 2])])
def test_discretise_refuses_non_integer_and_out_of_range_bins(bad):
    env = DiscretiseActions(Continuous_MountainCarEnv(), 10)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 1 bin\(s\) in \[0, 10\): integer bin indices.*got"):
        env.step(bad)


@pytest.mark.parametrize("bad", [[1, 2.5], np.array([0.0, np.nan]), [True, 1], np.array([True, False]), [0, 3], [-1, 0], [0, 1, 2], ["0", "1"]])
def test_discretise_refuses_bad_multidiscrete_bins(bad):
    env = DiscretiseActions(BoxEcho([-1.0, 0.0], [1.0, 1.0]), 3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 2 bin\(s\) in \[0, 3\)"):
        env.step(bad)


def test_discretise_takes_integer_types_and_whole_values():
    env = DiscretiseActions(BoxEcho([-1.0], [1.0]), 10)
    env.reset(seed=0)
    expected = env.step(3)[0]
    for good in (np.int32(3), np.int64(3), np.uint8(3), np.array(3), np.array([3]), 3.0, np.float32(3.0)):
        np.testing.assert_array_equal(env.step(good)[0], expected)
    env = DiscretiseActions(BoxEcho([-1.0, 0.0], [1.0, 1.0]), 3)
    env.reset(seed=0)
    centres = bin_centres([-1.0, 0.0], [1.0, 1.0], 3)
    for good in ([2, 0], (2, 0), np.array([2, 0], dtype=np.int32), np.array([2.0, 0.0])):
        np.testing.assert_allclose(env.step(good)[0], centres[[0, 1], [2, 0]], rtol=1e-6)


# ---------------------------------------------------------------------- 4: TabularMDP gamma
# Before: gamma="0.9" and b"0.9" were read as 0.9; None was a TypeError from float().


def _mdp_arrays():
    return np.full((2, 3, 3), 1 / 3), np.zeros((3, 2))


@pytest.mark.parametrize("bad", ["0.9", b"0.9", True, np.True_, None, [0.9], 1.0, -0.1, float("nan")])
def test_tabular_mdp_refuses_a_gamma_that_is_no_discount(bad):
    with pytest.raises(ValueError, match=r"gamma must be a number with 0 <= gamma < 1, got"):
        TabularMDP(*_mdp_arrays(), bad)


@pytest.mark.parametrize("good", [0.9, np.float32(0.9), np.float64(0.9), np.array(0.9), 0, np.int64(0)])
def test_tabular_mdp_takes_numpy_and_python_numbers(good):
    mdp = TabularMDP(*_mdp_arrays(), good)
    assert type(mdp.gamma) is float and mdp.gamma == float(good)


# ------------------------------------------------------------------------ 5: value iteration eps
# Before: eps=True ran (as eps=1), while np.float32(1e-3) was refused.


@pytest.mark.parametrize("bad", [True, np.True_, "1e-3", None, 0, -1e-3, float("nan"), [1e-3]])
def test_value_iteration_refuses_bad_eps(bad):
    mdp = random_mdp("erdos-renyi", 10, 3)
    with pytest.raises(ValueError, match=r"eps must be a positive number, got"):
        value_iteration(mdp, eps=bad)
    with pytest.raises(ValueError, match=r"eps must be a positive number, got"):
        value_iteration_batch(*stack_mdps([mdp]), eps=bad)


def test_value_iteration_takes_numpy_floats_for_eps():
    mdp = random_mdp("erdos-renyi", 10, 3)
    reference = value_iteration(mdp, eps=float(np.float32(1e-3)))
    for eps in (np.float32(1e-3), np.array(np.float32(1e-3))):
        res = value_iteration(mdp, eps=eps)
        np.testing.assert_array_equal(res.values, reference.values)
        np.testing.assert_array_equal(res.policy, reference.policy)
    batch = value_iteration_batch(*stack_mdps([mdp]), eps=np.float32(1e-3))
    np.testing.assert_array_equal(batch[0].values, reference.values)


# ------------------------------------------------------- 6: value_iteration_batch's P and gamma
# Before: rows summing to 1.5, negative probabilities and NaN ran; gamma=-0.5 ran, gamma=1 ran
# until max_iters and said "did not converge".


def _batch(n=3):
    return stack_mdps(random_mdps("erdos-renyi", n, 6, 2, seed=0))


def test_value_iteration_batch_refuses_rows_that_do_not_sum_to_one():
    p, r, gamma = _batch()
    p[1, 0, 2] *= 1.5
    with pytest.raises(ValueError, match=r"each row p\[b, a, s, :\] must sum to 1 \(within 1e-06\), got p\[1, 0, 2, :\]\.sum\(\) = 1\.5"):
        value_iteration_batch(p, r, gamma)


def test_value_iteration_batch_refuses_negative_or_nan_probabilities():
    p, r, gamma = _batch()
    p[2, 1, 3] = 0.0
    p[2, 1, 3, :2] = [2.0, -1.0]  # sums to 1, but is no distribution
    with pytest.raises(ValueError, match=r"p must hold probabilities \(non-negative\), got p\[2, 1, 3, 1\] = -1\.0"):
        value_iteration_batch(p, r, gamma)
    p, r, gamma = _batch()
    p[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"p must hold probabilities .* = nan"):
        value_iteration_batch(p, r, gamma)


def test_value_iteration_batch_refuses_bad_shapes_and_rewards():
    p, r, gamma = _batch()
    with pytest.raises(ValueError, match=r"p must have shape \(B, A, S, S\)"):
        value_iteration_batch(p[0], r, gamma)
    with pytest.raises(ValueError, match=r"r must have shape \(B, S, A\)"):
        value_iteration_batch(p, r.transpose(0, 2, 1), gamma)
    r[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match=r"r must be finite, got r\[0, 0, 0\] = inf"):
        value_iteration_batch(p, r, gamma)
    with pytest.raises(ValueError, match=r"p must be an array of real numbers"):
        value_iteration_batch(p.astype(str), r, gamma)


@pytest.mark.parametrize("bad", [1.0, 1.5, -0.5, float("nan"), "0.9", True])
def test_value_iteration_batch_refuses_a_bad_scalar_gamma(bad):
    p, r, _ = _batch()
    with pytest.raises(ValueError, match=r"gamma must be a number with 0 <= gamma < 1, got"):
        value_iteration_batch(p, r, bad, max_iters=50)


def test_value_iteration_batch_refuses_a_bad_gamma_array():
    p, r, gamma = _batch()
    gamma[1] = 1.0
    with pytest.raises(ValueError, match=r"gamma must be numbers with 0 <= gamma < 1, got gamma\[1\] = "):
        value_iteration_batch(p, r, gamma, max_iters=50)
    with pytest.raises(ValueError, match=r"gamma must be a number or an array of shape \(B,\) = \(3,\)"):
        value_iteration_batch(p, r, gamma[:2])


def test_value_iteration_batch_takes_valid_batches_as_before():
    p, r, gamma = _batch()
    a = value_iteration_batch(p, r, gamma)
    noisy = value_iteration_batch(p * (1.0 + 1e-9), r, gamma)  # rows within the tolerance
    np.testing.assert_allclose(noisy[0].optimal_values, a[0].optimal_values, atol=1e-6)
    b = value_iteration_batch(p, r, np.float32(0.9))  # one discount for all, a numpy float
    c = value_iteration_batch(p, r, np.full(3, np.float32(0.9)))
    np.testing.assert_array_equal(b.values, c.values)
    for i in range(3):  # value_iteration of each MDP gives the same
        np.testing.assert_array_equal(a[i].values, value_iteration(TabularMDP(p[i], r[i], gamma[i])).values)


# ------------------------------------------------------------------------- 7: policy_values
# Before: action -1 was read as the last action; action A and a short policy were IndexErrors.


@pytest.mark.parametrize(
    "policy, why",
    [
        ([0, 1, 2, 0, 1], r"policy\[2\] = 2"),
        ([0, 1, -1, 0, 1], r"policy\[2\] = -1"),
        ([0, 1], r"shape \(2,\)"),
        ([[0, 1, 1, 0, 1]], r"shape \(1, 5\)"),
        ([0.0, 1.0, 1.0, 0.0, 1.0], r"dtype float64"),
        ([True, False, True, False, True], r"dtype bool"),
    ],
)
def test_policy_values_refuses_bad_policies(policy, why):
    mdp = random_mdp("erdos-renyi", 5, 2)
    with pytest.raises(ValueError, match=r"policy must be an integer array of shape \(5,\) with every entry in range\(2\), got .*" + why):
        policy_values(mdp, np.array(policy))


def test_policy_values_takes_any_integer_type():
    mdp = random_mdp("erdos-renyi", 5, 2)
    policy = value_iteration(mdp).policy
    reference = policy_values(mdp, policy)
    for p in (policy.astype(np.int32), policy.astype(np.uint8), policy.tolist()):
        np.testing.assert_array_equal(policy_values(mdp, p), reference)


# --------------------------------------------------------------------- 8: agents' observations
# Before: a NaN or inf observation reached the network; torch's Categorical then complained
# about "invalid values" in the logits, without naming the observation.


@pytest.mark.parametrize("name", ["ppo", "xlvin-r"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e39])  # 1e39 overflows float32
def test_agents_refuse_non_finite_observations(name, bad):
    agent = make_agent(name, 4, 2, depth=1, seed=0)
    obs = np.zeros((3, 4))
    obs[1, 2] = bad
    with pytest.raises(ValueError, match=r"obs must be finite \(no NaN or inf, as float32\), got 1 non-finite value\(s\) in a tensor of shape \(3, 4\), first obs\[1, 2\] = "):
        agent.policy_and_value(obs)
    with pytest.raises(ValueError, match=r"obs must be finite"):
        agent.policy_and_value(torch.as_tensor(obs, dtype=torch.float32))
    if name != "ppo":  # XLVIN reads observations in its TransE loss and replay buffer too
        actions = torch.zeros(3, dtype=torch.long)
        with pytest.raises(ValueError, match=r"obs must be finite"):
            agent.auxiliary_loss(obs, actions, np.zeros((3, 4)))
        with pytest.raises(ValueError, match=r"obs must be finite"):
            agent.on_rollout(np.zeros((3, 4)), actions, obs)


def test_baseline_output_on_valid_observations_is_unchanged():
    agent = PPOBaseline(4, 3, seed=0)
    obs = np.random.default_rng(0).normal(size=(5, 4))
    dist, value = agent.policy_and_value(obs)
    with torch.no_grad():  # the forward pass by hand: encoder, then the two linear heads
        z = agent.encoder(torch.as_tensor(obs, dtype=torch.float32))
        logits, v = agent.policy(z), agent.value(z).squeeze(-1)
    assert torch.equal(dist.logits, torch.distributions.Categorical(logits=logits).logits)
    assert torch.equal(value.detach(), v)
    dist2, value2 = agent.policy_and_value(torch.as_tensor(obs, dtype=torch.float32))
    assert torch.equal(dist2.logits, dist.logits) and torch.equal(value2, value)


# ------------------------------------------------------------------------ 9: load_vin_mazes
# Before: a file where no sample makes a valid maze gave ([], []) and two warnings; an empty split
# failed with "cannot reshape array of size 0 into shape (0,newaxis)".


def _vin_split(mazes, start=None):
    n = len(mazes)
    images = np.zeros((n, 2, *mazes[0].shape))
    images[:, 0] = [m.walls for m in mazes]
    for i, m in enumerate(mazes):
        images[i, 1][m.goal] = 10.0
    rows = np.array([[m.start[0] if start is None else start[0]] for m in mazes], dtype=float)
    cols = np.array([[m.start[1] if start is None else start[1]] for m in mazes], dtype=float)
    return images, rows, cols, np.zeros((n, 1))


def test_load_vin_mazes_refuses_a_file_without_a_valid_maze(tmp_path):
    mazes = generate_mazes(3)
    on_wall = _vin_split(mazes, start=(0, 0))  # (0, 0) is on the border: a wall
    path = tmp_path / "walls.npz"
    np.savez(path, *on_wall, *on_wall)
    with pytest.raises(ValueError, match=r"path='.*walls\.npz' holds no valid train maze: none of its 3 samples makes a valid maze \(skipped, by reason: \{'start on a wall': 3\}\)"):
        load_vin_mazes(path)
    path = tmp_path / "test_split.npz"
    np.savez(path, *_vin_split(mazes), *on_wall)
    with pytest.raises(ValueError, match=r"holds no valid test maze"):
        load_vin_mazes(path)
    empty = (np.zeros((0, 2, 8, 8)), np.zeros((0, 1)), np.zeros((0, 1)), np.zeros((0, 1)))
    path = tmp_path / "empty.npz"
    np.savez(path, *empty, *empty)
    with pytest.raises(ValueError, match=r"path='.*empty\.npz' holds no valid train maze: it has no samples \(arr_0 is empty\)"):
        load_vin_mazes(path)


def test_load_vin_mazes_still_skips_some_invalid_samples(tmp_path):
    mazes = generate_mazes(3)
    x, s1, s2, y = _vin_split(mazes)
    s1[0], s2[0] = 0, 0  # one start on a wall
    path = tmp_path / "some.npz"
    np.savez(path, x, s1, s2, y, *_vin_split(mazes))
    with pytest.warns(UserWarning, match=r"skipped 1 train samples"):
        train, test = load_vin_mazes(path)
    assert train == mazes[1:] and test == mazes


# ---------------------------------------------------------------- 10, 11: pretrained weights
# Before: a corrupt .pt gave torch's UnpicklingError (advising weights_only=False) or an OSError;
# a valid .pt whose bytes differ from the sha256 its JSON records loaded without a word.

NAME = "binary-tree"


@pytest.fixture
def weights_dir(tmp_path):
    for ext in ("pt", "json"):
        shutil.copy(WEIGHTS_DIR / f"{NAME}.{ext}", tmp_path / f"{NAME}.{ext}")
    return tmp_path


def _restore(path):
    return rf"restore it from git \(git checkout -- {path}\) or remake it with: python -m cnaplib train-executor {NAME}"


@pytest.mark.parametrize("content", [b"not a torch file", "truncated", "other dict"])
def test_load_pretrained_refuses_a_corrupt_file(weights_dir, content):
    path = weights_dir / f"{NAME}.pt"
    if content == "truncated":
        data = (WEIGHTS_DIR / f"{NAME}.pt").read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif content == "other dict":
        torch.save({"weight": torch.zeros(3)}, path)
    else:
        path.write_bytes(content)
    (weights_dir / f"{NAME}.json").unlink()  # no record to check against: the load itself fails
    with pytest.raises(ValueError, match=rf"weights file {path} is corrupt: it is not a state dict of the '{NAME}' executor .*; " + _restore(path)):
        load_pretrained(NAME, weights_dir)


def test_load_pretrained_checks_the_recorded_sha256(weights_dir):
    path = weights_dir / f"{NAME}.pt"
    state = {k: v + 1.0 for k, v in torch.load(path, weights_only=True).items()}
    torch.save(state, path)  # a valid state dict, but not the one the JSON records
    actual = hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(ValueError, match=rf"weights file {path} has sha256 {actual}, but {weights_dir / NAME}\.json records sha256 [0-9a-f]{{64}}: the file is corrupt or was changed; " + _restore(path)):
        load_pretrained(NAME, weights_dir)
    path.write_bytes(b"garbage")  # corrupt, with a record: the hash says so first
    with pytest.raises(ValueError, match=rf"weights file {path} has sha256 .*train-executor {NAME}"):
        load_pretrained(NAME, weights_dir)
    with pytest.raises(ValueError, match=r"has sha256"):  # load_or_train loads through the same check
        load_or_train(NAME, weights_dir, progress=False)


def test_load_pretrained_loads_intact_weights(weights_dir):
    shipped = load_pretrained(NAME).state_dict()
    for executor in (load_pretrained(NAME, weights_dir), load_or_train(NAME, weights_dir, progress=False)):
        for k, v in executor.state_dict().items():
            assert torch.equal(v, shipped[k])
    info = weights_dir / f"{NAME}.json"
    info.write_text('{"name": "binary-tree"}')  # a record without a sha256: nothing to check
    torch.save({k: v + 1.0 for k, v in shipped.items()}, weights_dir / f"{NAME}.pt")
    load_pretrained(NAME, weights_dir)
