"""The PPO baseline (cnaplib.agents.baseline): seeded initial weights."""

import torch

from cnaplib.agents import make_agent


def test_initial_weights_do_not_depend_on_the_thread_count():
    # Orthogonal initialisation goes through a QR decomposition whose rounding depends on the
    # number of threads; RL turns that last bit into a different run.
    before = torch.get_num_threads()
    weights = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            agent = make_agent("xlvin-r", 6, 3, depth=1, seed=0)
            weights.append([p.detach().clone() for p in agent.state_dict().values()])
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(a, b) for a, b in zip(*weights))
