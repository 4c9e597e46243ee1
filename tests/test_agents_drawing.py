"""One observation's latent tree as flat arrays (cnaplib.agents.drawing)."""

import numpy as np
import pytest
import torch

from cnaplib.agents import latent_tree, make_agent


def test_tree_of_one_observation_matches_the_batched_agent():
    agent = make_agent("xlvin-b", 4, 2, depth=2, seed=0)
    obs = np.array([0.01, -0.2, 0.03, 0.1], dtype=np.float32)
    t = latent_tree(agent, obs)
    with torch.no_grad():
        z = agent.encoder(torch.as_tensor(obs)[None])
        np.testing.assert_allclose(t.z[0], z[0].numpy(), rtol=1e-6)
        np.testing.assert_allclose(t.output, agent.plan(z)[0].numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="XLVIN"):
        latent_tree(make_agent("ppo", 4, 2), obs)
