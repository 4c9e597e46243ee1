"""Action discretisation (section 3.4.1.1) and the factorised joint policy (section 3.4.2.1)."""

import itertools
import math
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from cnaplib.distributions import factorised_categorical
from cnaplib.envs import DiscretiseActions, bin_centres, quiet_mujoco
from envs_helpers import BoxEcho

quiet_mujoco()  # HalfCheetah-v5 below: no MUJOCO_LOG.TXT where pytest runs, no settotalmass notice

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering, should anything render


@pytest.mark.parametrize(
    "low, high, n, expected",
    [
        (0.0, 1.0, 2, [0.25, 0.75]),  # eq. 3.4.2: a_i = (2i + 1) / 2N on [0, 1]
        (0.0, 1.0, 4, [0.125, 0.375, 0.625, 0.875]),
        (-1.0, 1.0, 5, [-0.8, -0.4, 0.0, 0.4, 0.8]),
        (-2.0, 6.0, 2, [0.0, 4.0]),
    ],
)
def test_bin_centres(low, high, n, expected):
    np.testing.assert_allclose(bin_centres(low, high, n)[0], expected)


def test_every_bin_round_trips_to_its_centre():
    low, high = [-1.0, 0.0, 2.0], [1.0, 10.0, 3.0]
    env = DiscretiseActions(BoxEcho(low, high), 4)
    assert env.action_space == spaces.MultiDiscrete([4, 4, 4])
    centres = bin_centres(low, high, 4)
    env.reset(seed=0)
    for bins in itertools.product(range(4), repeat=3):
        obs, *_ = env.step(np.array(bins))
        np.testing.assert_allclose(obs, centres[np.arange(3), bins], rtol=1e-6)
        # The continuous action lies inside its bin's interval.
        width = (np.array(high) - np.array(low)) / 4
        lower = np.array(low) + np.array(bins) * width
        assert ((obs >= lower) & (obs <= lower + width)).all()


def test_one_dimension_becomes_discrete():
    env = DiscretiseActions(BoxEcho([-1.0], [1.0]), 10)
    assert env.action_space == spaces.Discrete(10)
    env.reset(seed=0)
    assert env.step(0)[0][0] == pytest.approx(-0.9)
    assert env.step(9)[0][0] == pytest.approx(0.9)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2, got 1"):
        DiscretiseActions(BoxEcho([-1.0], [1.0]), 1)
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2"):
        DiscretiseActions(BoxEcho([-1.0], [1.0]), 2.5)
    with pytest.raises(ValueError, match="bounded Box"):
        DiscretiseActions(BoxEcho([-np.inf], [1.0]), 5)
    with pytest.raises(ValueError, match="needs a Box action space, got Discrete"):
        DiscretiseActions(gym.make("CartPole-v1"), 5)
    env = DiscretiseActions(BoxEcho([-1.0, -1.0], [1.0, 1.0]), 3)
    with pytest.raises(ValueError, match=r"action must be 2 bin\(s\) in \[0, 3\)"):
        env.action(np.array([0, 3]))


@pytest.mark.parametrize("env_id", ["MountainCarContinuous-v0", "HalfCheetah-v5"])
def test_wrapped_environments_pass_the_env_checker(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker recommends unwrapped envs; the wrapper is the point
        env = DiscretiseActions(gym.make(env_id), 5)
        check_env(env, skip_render_check=True)
    assert isinstance(env.action_space, (spaces.Discrete, spaces.MultiDiscrete))


@pytest.mark.parametrize("nvec", [[4], [3, 3], [2, 2, 2], [2, 4], [3, 1, 2]])
def test_factorised_policy_matches_the_brute_force_joint(nvec):
    torch.manual_seed(0)
    n_dims = len(nvec)
    logits = torch.randn(5, sum(nvec))
    dist = factorised_categorical(logits, nvec)
    # The joint distribution over all prod(nvec) actions, built by hand.
    per_dim = [torch.softmax(part, dim=-1) for part in logits.split(nvec, dim=-1)]
    joint = {a: torch.stack([per_dim[d][:, a[d]] for d in range(n_dims)]).prod(0)
             for a in itertools.product(*(range(n) for n in nvec))}
    total = sum(joint.values())
    torch.testing.assert_close(total, torch.ones(5))
    for a, p in joint.items():
        action = torch.tensor(a).expand(5, n_dims) if n_dims > 1 else torch.full((5,), a[0])
        torch.testing.assert_close(dist.log_prob(action), torch.log(p))
        # ... and equals the sum of the per-dimension log-probabilities.
        per = sum(torch.log(per_dim[d][:, a[d]]) for d in range(n_dims))
        torch.testing.assert_close(dist.log_prob(action), per)
    entropy = -sum(p * torch.log(p) for p in joint.values())
    torch.testing.assert_close(dist.entropy(), entropy)
    sample = dist.sample((200,))  # (200, 5[, D]): every bin drawn lies inside its dimension
    assert sample.shape == ((200, 5, n_dims) if n_dims > 1 else (200, 5))
    bins = sample.reshape(-1, n_dims)
    assert ((bins >= 0) & (bins < torch.tensor(nvec))).all()
    mode = dist.mode
    best = max(joint, key=lambda a: joint[a][0].item())
    assert tuple(np.atleast_1d(mode[0].numpy())) == best


def test_factorised_policy_refuses_bad_shapes():
    with pytest.raises(ValueError, match="logits must end in sum\\(nvec\\) = 6"):
        factorised_categorical(torch.zeros(2, 5), [3, 3])
    with pytest.raises(ValueError, match="nvec must be"):
        factorised_categorical(torch.zeros(2, 5), [0, 5])


@pytest.mark.parametrize("nvec", [[4], [3, 3], [2, 4, 3]])
def test_factorised_policy_equals_torch_distributions_bit_for_bit(nvec):
    """The light FactorisedCategorical does torch.distributions' arithmetic op for op: the same
    values and samples, bit for bit, and the same gradients to float rounding (the backward pass
    may sum the same terms in another order)."""
    from torch.distributions import Categorical, Independent

    torch.manual_seed(1)
    logits = torch.randn(6, sum(nvec), requires_grad=True)
    ours = factorised_categorical(logits, nvec)
    if len(nvec) == 1:
        ref = Categorical(logits=logits)
    else:
        pad = torch.full((6, len(nvec), max(nvec)), -math.inf)
        parts = [torch.nn.functional.pad(p, (0, max(nvec) - n), value=-math.inf)
                 for p, n in zip(logits.split(nvec, dim=-1), nvec)]
        pad = torch.stack(parts, dim=1)
        ref = Independent(Categorical(logits=pad), 1)
    assert torch.equal(ours.logits, (ref.base_dist if len(nvec) > 1 else ref).logits)
    assert torch.equal(ours.mode, ref.mode)
    with torch.random.fork_rng():
        a = ours.sample((3,))
    b = ref.sample((3,))
    assert torch.equal(a, b) and a.shape == b.shape
    action = b[0]
    assert torch.equal(ours.log_prob(action), ref.log_prob(action))
    assert torch.equal(ours.entropy(), ref.entropy())
    g_ours = torch.autograd.grad((ours.log_prob(action) + ours.entropy()).sum(), logits)[0]
    g_ref = torch.autograd.grad((ref.log_prob(action) + ref.entropy()).sum(), logits)[0]
    torch.testing.assert_close(g_ours, g_ref, rtol=1e-6, atol=1e-7)
