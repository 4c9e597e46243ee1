"""A shared check for the batched numpy environments: step them beside gymnasium's own."""

import numpy as np


def assert_batched_matches_gymnasium(batched, envs, policy, *, seed, steps, rng, n_actions, explore):
    """Reset ``batched`` and the list ``envs`` alike, then step them together for ``steps`` steps.

    Actions follow ``policy(obs)``, or with probability ``explore`` a uniform one of ``n_actions``.
    Every observation, reward and flag must agree exactly, NEXT_STEP autoresets included (the step
    after an episode ends only starts the next one). Returns (episodes terminated, truncated).
    """
    n = len(envs)
    obs, _ = batched.reset(seed=seed)
    assert np.array_equal(obs, np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]))
    prev_done, terminations, truncations = np.zeros(n, dtype=bool), 0, 0
    for _ in range(steps):
        actions = np.where(rng.random(n) < explore, rng.integers(0, n_actions, n), policy(obs))
        obs, reward, terminated, truncated, _ = batched.step(actions)
        for i, env in enumerate(envs):
            if prev_done[i]:  # NEXT_STEP: this step only starts the next episode
                expected = (env.reset()[0], 0.0, False, False)
            else:
                expected = env.step(int(actions[i]))[:4]
            assert np.array_equal(obs[i], expected[0])  # bit for bit
            assert (reward[i], terminated[i], truncated[i]) == expected[1:]
        prev_done = terminated | truncated
        terminations, truncations = terminations + terminated.sum(), truncations + truncated.sum()
    return terminations, truncations
