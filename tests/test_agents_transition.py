"""TransE and the replay buffer of its negatives (cnaplib.agents.transition)."""

import pytest
import torch

from agents_helpers import K
from cnaplib.agents import ReplayBuffer, transe_loss


def test_transe_loss_zero_for_a_perfect_model_with_far_negatives():
    z_next = torch.zeros(4, K)
    negatives = torch.full((4, K), 1.0)  # squared distance 6 > hinge 1
    assert transe_loss(z_next.clone(), z_next, negatives, hinge=1.0).item() == 0.0


def test_transe_loss_positive_for_a_wrong_model():
    z_next = torch.zeros(4, K)
    negatives = torch.full((4, K), 1.0)
    z_pred = z_next.clone()
    z_pred[:, 0] = 0.5  # squared error 0.25 on every row
    assert transe_loss(z_pred, z_next, negatives).item() == pytest.approx(0.25)


def test_transe_hinge_pushes_close_negatives_away():
    z_next = torch.zeros(4, K)
    close = torch.zeros(4, K)
    close[:, 0] = 0.5  # squared distance 0.25 < hinge 1: pays 0.75
    assert transe_loss(z_next.clone(), z_next, close, hinge=1.0).item() == pytest.approx(0.75)
    assert transe_loss(z_next.clone(), z_next, z_next.clone(), hinge=2.0).item() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="hinge"):
        transe_loss(z_next, z_next, close, hinge=0.0)


def test_replay_buffer_ring_and_seeded_sampling():
    buf = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    buf.add(torch.arange(3.0)[:, None])
    buf.add(torch.arange(3.0, 8.0)[:, None])  # 0..7 into 5 slots: 3..7 remain
    assert len(buf) == 5
    assert sorted(buf.data[:, 0].tolist()) == [3, 4, 5, 6, 7]
    draws = buf.sample(200)[:, 0]
    assert set(draws.tolist()) == {3, 4, 5, 6, 7}
    same = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    same.add(torch.arange(3.0)[:, None])
    same.add(torch.arange(3.0, 8.0)[:, None])
    torch.testing.assert_close(same.sample(200)[:, 0], draws)  # one seed, one sequence of negatives
    at_once = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    at_once.add(torch.arange(8.0)[:, None])  # more than capacity in one go: the last 5 stay
    assert sorted(at_once.data[:, 0].tolist()) == [3, 4, 5, 6, 7] and len(at_once) == 5
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(1, capacity=0)
