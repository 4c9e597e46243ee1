"""The discrete classic-control environments of appendix A.4.1, built for PPO (section 4.2.1).

CartPole-v1, Acrobot-v1 and MountainCar-v0 come from gymnasium unchanged, except one detail: the
dissertation's CartPole "ends on timeout at 200 timesteps" (appendix A.4.1), gymnasium's CartPole-v1
at 500. ``DISSERTATION_ENV_KWARGS[env_id]`` holds what to pass to get the dissertation's version;
without it you get gymnasium's standard one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from cnaplib.checks import check_indices

CLASSIC_ENV_IDS = ("CartPole-v1", "Acrobot-v1", "MountainCar-v0")
"""The environments of appendix A.4.1; each has a batched numpy version for fast evaluation."""

DISSERTATION_ENV_KWARGS: dict[str, dict] = {
    "CartPole-v1": {"max_episode_steps": 200},  # appendix A.4.1: timeout at 200, not 500
    "Acrobot-v1": {},  # timeout at 500, as in gymnasium
    "MountainCar-v0": {},  # timeout at 200, as in gymnasium
}


def check_env_id(env_id: str) -> None:
    """Raise ValueError unless ``env_id`` is a registered gymnasium environment."""
    if not isinstance(env_id, str) or env_id not in gym.registry:
        raise ValueError(
            f"env_id={env_id!r} is not a registered gymnasium environment; the classic-control "
            f"ones of appendix A.4.1 are {CLASSIC_ENV_IDS} (register others with "
            "gymnasium.register first)"
        )


# ------------------------------------------------------------- batched numpy environments
# gymnasium 1.4 ships a batched numpy CartPole (its "vector_entry_point"); these two do the same for
# Acrobot and MountainCar, as a few array operations per step instead of a Python loop over copies.
# Copy i is reset from its own generator seeded with seed + i, exactly like the i-th gymnasium env
# of a list reset with seeds seed, seed + 1, ...; the arithmetic is gymnasium's, in gymnasium's
# order, so the trajectories agree (tests/test_ppo.py checks them step by step).


class _BatchedClassicEnv(gym.vector.VectorEnv):
    """``num_envs`` copies in arrays.

    NEXT_STEP autoreset (the default, like gymnasium's CartPoleVectorEnv): the step after an
    episode's end only starts the next one. SAME_STEP, as gymnasium's SyncVectorEnv does it: the
    step that ends an episode resets that copy, returns the next episode's first observation and
    the last one in ``infos["final_obs"]`` (an object array, None where no episode ended, with the
    mask ``infos["_final_obs"]``), so PPO's rollouts need no dummy reset steps.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}
    default_max_episode_steps = 200

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP):
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is invalid: must be "
                             "AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP")
        self.metadata = {**type(self).metadata, "autoreset_mode": autoreset_mode}
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps or self.default_max_episode_steps
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:
            self._rngs = [seeding.np_random(seed + i)[0] for i in range(self.num_envs)]
        self.state = np.stack([self._initial_state(rng) for rng in self._rngs])  # (N, k)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.prev_done = np.zeros(self.num_envs, dtype=bool)
        return self._obs(), {}

    def step(self, actions):
        """One step of every copy; ``actions`` (num_envs,) integers in ``range(n)`` (else ValueError)."""
        actions = check_indices("actions", actions, self.single_action_space.n, (self.num_envs,))
        actions = actions.astype(np.int64, copy=False)  # uint8 - 1 would wrap in MountainCar's force
        self.state, reward, terminated = self._dynamics(self.state, actions)
        self.steps += 1
        truncated = self.steps >= self.max_episode_steps
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            return self._same_step_reset(reward, terminated, truncated)
        for i in np.flatnonzero(self.prev_done):  # copies that ended last step start again now
            self.state[i], self.steps[i] = self._initial_state(self._rngs[i]), 0
        ended = self.prev_done
        reward[ended], terminated[ended], truncated[ended] = 0.0, False, False
        self.prev_done = terminated | truncated
        return self._obs(), reward, terminated, truncated, {}

    def _same_step_reset(self, reward, terminated, truncated):
        done = terminated | truncated
        obs, infos = self._obs(), {}
        if done.any():
            final = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(done):  # copy i draws its next start from its own generator
                final[i] = obs[i]
                self.state[i], self.steps[i] = self._initial_state(self._rngs[i]), 0
            obs, infos = self._obs(), {"final_obs": final, "_final_obs": done}
        return obs, reward, terminated, truncated, infos


class AcrobotVectorEnv(_BatchedClassicEnv):
    """gymnasium's Acrobot-v1 (``book`` dynamics, no torque noise), batched."""

    default_max_episode_steps = 500
    single_action_space = gym.spaces.Discrete(3)
    _high = np.array([1.0, 1.0, 1.0, 1.0, 4 * math.pi, 9 * math.pi], dtype=np.float32)
    single_observation_space = gym.spaces.Box(-_high, _high, dtype=np.float32)
    _torque = np.array([-1.0, 0.0, 1.0])

    def _initial_state(self, rng):
        return rng.uniform(low=-0.1, high=0.1, size=(4,)).astype(np.float32)

    @staticmethod
    def _dsdt(y):  # y: (5, N) rows theta1, theta2, dtheta1, dtheta2, torque
        # gymnasium's expression with m1 = m2 = l1 = I1 = I2 = 1, lc1 = lc2 = 0.5, g = 9.8, in its
        # order of operations. Only products with an exact 1.0 are left out, and sin/cos(theta2)
        # are computed once, so every value is bit for bit gymnasium's (a test checks it) with a
        # third fewer array operations.
        theta1, theta2, dtheta1, dtheta2, a = y
        cos2, sin2 = np.cos(theta2), np.sin(theta2)
        d1 = 0.25 + (1.25 + cos2) + 1.0 + 1.0
        d2 = (0.25 + 0.5 * cos2) + 1.0
        phi2 = 4.9 * np.cos(theta1 + theta2 - math.pi / 2.0)
        phi1 = (
            -0.5 * dtheta2**2 * sin2
            - dtheta2 * dtheta1 * sin2
            + 14.700000000000001 * np.cos(theta1 - math.pi / 2)  # (m1 lc1 + m2 l1) g in floats
            + phi2
        )
        ddtheta2 = (a + d2 / d1 * phi1 - 0.5 * dtheta1**2 * sin2 - phi2) / (1.25 - d2**2 / d1)
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return np.stack([dtheta1, dtheta2, ddtheta1, ddtheta2, np.zeros_like(a)])

    def _dynamics(self, state, actions):
        y = np.concatenate([state.T.astype(np.float64), self._torque[actions][None]])  # (5, N)
        k1 = self._dsdt(y)  # one Runge-Kutta 4 step of dt = 0.2, as gymnasium's rk4
        k2 = self._dsdt(y + 0.1 * k1)
        k3 = self._dsdt(y + 0.1 * k2)
        k4 = self._dsdt(y + 0.2 * k3)
        ns = (y + 0.2 / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))[:4]
        for j in (0, 1):  # wrap the angles into [-pi, pi]
            while (ns[j] > math.pi).any():
                ns[j] = np.where(ns[j] > math.pi, ns[j] - 2 * math.pi, ns[j])
            while (ns[j] < -math.pi).any():
                ns[j] = np.where(ns[j] < -math.pi, ns[j] + 2 * math.pi, ns[j])
        ns[2] = np.minimum(np.maximum(ns[2], -4 * math.pi), 4 * math.pi)
        ns[3] = np.minimum(np.maximum(ns[3], -9 * math.pi), 9 * math.pi)
        terminated = -np.cos(ns[0]) - np.cos(ns[1] + ns[0]) > 1.0
        return ns.T, np.where(terminated, 0.0, -1.0), terminated

    def _obs(self):
        s = self.state.T
        return np.stack([np.cos(s[0]), np.sin(s[0]), np.cos(s[1]), np.sin(s[1]), s[2], s[3]],
                        axis=1).astype(np.float32)


class MountainCarVectorEnv(_BatchedClassicEnv):
    """gymnasium's MountainCar-v0, batched."""

    single_action_space = gym.spaces.Discrete(3)
    single_observation_space = gym.spaces.Box(
        np.array([-1.2, -0.07], dtype=np.float32), np.array([0.6, 0.07], dtype=np.float32)
    )

    def _initial_state(self, rng):
        return np.array([rng.uniform(low=-0.6, high=-0.4), 0])

    def _dynamics(self, state, actions):
        position, velocity = state.T.copy()
        velocity += (actions - 1) * 0.001 + np.cos(3 * position) * (-0.0025)
        velocity = np.clip(velocity, -0.07, 0.07)
        position += velocity
        position = np.clip(position, -1.2, 0.6)
        velocity[(position == -1.2) & (velocity < 0)] = 0
        terminated = (position >= 0.5) & (velocity >= 0)
        return np.stack([position, velocity], axis=1), np.full(len(position), -1.0), terminated

    def _obs(self):
        return self.state.astype(np.float32)


class CartPoleVectorEnv(_BatchedClassicEnv):
    """gymnasium's CartPole-v1, batched, each copy with its own generator.

    gymnasium ships a numpy CartPole of its own, but it draws every copy's start from one shared
    generator, so its episodes differ from those of a list of CartPoles seeded ``seed + i``; this
    one agrees with the list bit for bit (tests check it), in both autoreset modes.
    """

    default_max_episode_steps = 500
    single_action_space = gym.spaces.Discrete(2)
    _high = np.array([4.8, np.inf, 24 * math.pi / 360, np.inf], dtype=np.float32)
    single_observation_space = gym.spaces.Box(-_high, _high, dtype=np.float32)
    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    x_threshold, theta_threshold = 2.4, 12 * 2 * math.pi / 360

    def _initial_state(self, rng):
        return rng.uniform(low=-0.05, high=0.05, size=(4,))  # float64, as gymnasium's reset

    def _dynamics(self, state, actions):
        x, x_dot, theta, theta_dot = state.T
        total_mass = self.masspole + self.masscart
        polemass_length = self.masspole * self.length
        force = np.where(actions == 1, self.force_mag, -self.force_mag)
        costheta, sintheta = np.cos(theta), np.sin(theta)
        temp = (force + polemass_length * np.square(theta_dot) * sintheta) / total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * np.square(costheta) / total_mass))
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        x, x_dot = x + self.tau * x_dot, x_dot + self.tau * xacc  # Euler, gymnasium's default
        theta, theta_dot = theta + self.tau * theta_dot, theta_dot + self.tau * thetaacc
        terminated = (x < -self.x_threshold) | (x > self.x_threshold) | (
            theta < -self.theta_threshold) | (theta > self.theta_threshold)
        return np.stack([x, x_dot, theta, theta_dot], axis=1), np.ones(len(x)), terminated

    def _obs(self):
        return self.state.astype(np.float32)


class CheckedDiscreteActions(gym.vector.VectorActionWrapper):
    """A batched environment of Discrete copies that refuses bad actions with a ValueError.

    gymnasium's numpy CartPole only asserts its actions (an AssertionError, gone under
    ``python -O``, where -1 or 5 then push the cart like 0 or 1); this checks them as our own
    batched environments do: ``(num_envs,)`` integers in ``range(n)``, one vectorised check.
    """

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        space = env.single_action_space
        if not isinstance(space, gym.spaces.Discrete) or space.start != 0:
            raise ValueError(f"env must have a Discrete(n) single_action_space starting at 0, got {space}")
        self._n = int(space.n)

    def actions(self, actions):
        return check_indices("actions", actions, self._n, (self.num_envs,)).astype(np.int64, copy=False)


BATCHED_ENVS: dict[str, Callable[..., gym.vector.VectorEnv]] = {
    "CartPole-v1": CartPoleVectorEnv,
    "Acrobot-v1": AcrobotVectorEnv,
    "MountainCar-v0": MountainCarVectorEnv,
}
"""Our batched versions of the classic-control environments (more register themselves here)."""


def make_env(env_id: str, **kwargs) -> gym.Env:
    """One environment, ``gym.make(env_id, **kwargs)`` (e.g. ``max_episode_steps=200``)."""
    check_env_id(env_id)
    return gym.make(env_id, **kwargs)


def make_vector_env(
    env_id: str,
    n_envs: int,
    seed: int | None = None,
    *,
    autoreset_mode: AutoresetMode | None = AutoresetMode.SAME_STEP,
    vectorization_mode: str = "sync",
    wrappers: Sequence[Callable[[gym.Env], gym.Env]] | None = None,
    **kwargs,
) -> gym.vector.VectorEnv:
    """``n_envs`` copies of ``env_id`` as one gymnasium vector environment.

    autoreset_mode: SAME_STEP (default) resets a finished copy inside the step that finished it and
        hands its last observation over in ``infos["final_obs"]``, so no step of the batch is a
        dummy reset step (NEXT_STEP, gymnasium's default, inserts one). ``None`` accepts whatever
        the vector implementation does (NEXT_STEP for ours, the only mode of gymnasium's own
        numpy ones).
    vectorization_mode: "sync" (a Python loop over gymnasium envs) or "vector_entry_point" (a
        batched numpy implementation: ``BATCHED_ENVS``, or a gymnasium spec's own).
    seed: if given, the copies are reset with seeds ``seed, seed + 1, ...`` (one seed for a
        vector entry point), so that every later unseeded ``reset()`` is reproducible.
    kwargs: passed to each environment, e.g. ``max_episode_steps=200``.
    """
    check_env_id(env_id)
    if not isinstance(n_envs, int) or isinstance(n_envs, bool) or n_envs < 1:
        raise ValueError(f"n_envs={n_envs!r} is invalid: must be an integer >= 1")
    if vectorization_mode == "sync":
        vector_kwargs = {} if autoreset_mode is None else {"autoreset_mode": autoreset_mode}
        envs = gym.make_vec(env_id, n_envs, "sync", vector_kwargs, wrappers, **kwargs)
    elif vectorization_mode == "vector_entry_point":
        if not has_vector_entry_point(env_id):
            raise ValueError(
                f"vectorization_mode='vector_entry_point' is invalid for env_id={env_id!r}: it "
                "has no batched implementation; use vectorization_mode='sync'"
            )
        if env_id in BATCHED_ENVS and not wrappers:
            mode = AutoresetMode.NEXT_STEP if autoreset_mode is None else autoreset_mode
            envs = BATCHED_ENVS[env_id](n_envs, autoreset_mode=mode, **kwargs)
        else:
            envs = gym.make_vec(env_id, n_envs, "vector_entry_point", wrappers=wrappers, **kwargs)
            space = envs.single_action_space
            if isinstance(space, gym.spaces.Discrete) and space.start == 0 and not isinstance(
                envs.unwrapped, _BatchedClassicEnv
            ):  # gymnasium's numpy CartPole: bad actions get a ValueError, as in ours
                envs = CheckedDiscreteActions(envs)
        actual = envs.metadata.get("autoreset_mode")
        if autoreset_mode is not None and actual != autoreset_mode:
            raise ValueError(
                f"autoreset_mode={autoreset_mode} is invalid for the batched {env_id}: it only "
                f"does {actual}; pass autoreset_mode=None or use vectorization_mode='sync'"
            )
    else:
        raise ValueError(
            f"vectorization_mode={vectorization_mode!r} is invalid: must be 'sync' or "
            "'vector_entry_point'"
        )
    if seed is not None:
        envs.reset(seed=seed)
        envs.action_space.seed(seed)
    return envs


def has_vector_entry_point(env_id: str) -> bool:
    """Whether ``env_id`` has a batched numpy implementation (gymnasium's or ``BATCHED_ENVS``)."""
    check_env_id(env_id)
    return env_id in BATCHED_ENVS or gym.spec(env_id).vector_entry_point is not None


def max_episode_steps(envs: gym.vector.VectorEnv) -> int | None:
    """The time limit of each copy of a vector environment, None if it has none."""
    if hasattr(envs, "envs"):  # sync/async: the sub-environments' own TimeLimit
        spec = envs.envs[0].spec
        return None if spec is None else spec.max_episode_steps
    limit = getattr(envs.unwrapped, "max_episode_steps", None)  # the numpy CartPole keeps it here
    if limit is None and envs.spec is not None:  # otherwise: what make_vec was asked for
        limit = envs.spec.kwargs.get("max_episode_steps", envs.spec.max_episode_steps)
    return limit
