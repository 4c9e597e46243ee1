"""Action codes: one-hot per action dimension and every joint action (cnaplib.agents.actions)."""

import numpy as np
import pytest
import torch

from cnaplib.agents import all_actions, encode_actions


def test_encode_actions_discrete_and_multidiscrete():
    np.testing.assert_array_equal(encode_actions(torch.tensor([2, 0]), [3]), [[0, 0, 1], [1, 0, 0]])
    got = encode_actions(torch.tensor([[1, 0], [0, 3]]), [2, 4])  # (B, D) -> (B, 2 + 4)
    np.testing.assert_array_equal(got, [[0, 1, 1, 0, 0, 0], [1, 0, 0, 0, 0, 1]])
    assert encode_actions(torch.tensor([[1.0, 0.0]]), [2, 4]).shape == (1, 6)  # float actions of a rollout buffer
    assert encode_actions(torch.zeros(5, 7, dtype=torch.long), [2]).shape == (5, 7, 2)
    with pytest.raises(ValueError, match="nvec"):
        encode_actions(torch.tensor([3]), [3])
    with pytest.raises(ValueError, match="last dimension"):
        encode_actions(torch.tensor([1, 0, 1]), [2, 2])
    with pytest.raises(ValueError, match="nvec"):
        encode_actions(torch.tensor([0]), [0])


def test_all_actions():
    np.testing.assert_array_equal(all_actions([3]), [0, 1, 2])
    np.testing.assert_array_equal(all_actions([2, 3]), [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]])
