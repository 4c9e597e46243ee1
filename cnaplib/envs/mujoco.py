"""MuJoCo environments with discretised actions, and observation/reward normalisation (section 4.4).

Section 4.4 runs CNAP on gymnasium's MuJoCo locomotion tasks: Swimmer (D = 2 action dimensions),
HalfCheetah (6), Humanoid and HumanoidStandup (17). Each dimension of the torque Box is cut into
N = 11 bins, so the action space is ``MultiDiscrete([11] * D)`` and the factorised policy of
section 3.4.2.1 picks one bin per dimension. This module registers each as

    ``cnaplib/Discretised<Name>``, e.g. ``cnaplib/DiscretisedHalfCheetah-v5``
    (``gym.make(..., n_bins=11, bins="linspace")``, 1000-step time limit, as the base task)

Which continuous action a bin stands for: the text describes interval centres (``bins="centres"``
of :mod:`cnaplib.envs.discretise`), but the dissertation author's released code runs
``numpy.linspace(low, high, N)``, the protocol as it ran (whether the published curves came from
exactly that code cannot be checked); so these ids default to ``bins="linspace"``
(``MUJOCO_BIN_LAYOUT``). Its actions include the bounds themselves
(full torque: -1 and +1 for Swimmer, -0.4 and +0.4 for Humanoid), which centres never reach (their
extremes are 1 - 1/N of the bounds), and, for odd N, exactly 0 (as the centres do).

The normalisation is Stable-Baselines3's ``VecNormalize``, which PPO on MuJoCo conventionally uses:
observations standardised by their running mean and variance, rewards divided by the running
standard deviation of the discounted return, both clipped to +-10. :class:`RunningMeanStd` keeps
the statistics, :class:`Normaliser` applies them, :class:`NormaliseVector` wraps a vector env.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from cnaplib.envs.classic import check_env_id
from cnaplib.envs.continuous import quiet_mujoco
from cnaplib.envs.discretise import DiscretiseActions, check_bins, check_n_bins

MUJOCO_ENV_IDS = ("Swimmer-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5")
"""The MuJoCo tasks of section 4.4 (gymnasium's v5 versions)."""
MUJOCO_BINS = 11
"""Bins per action dimension in section 4.4."""
MUJOCO_BIN_LAYOUT = "linspace"
"""The bin layout of the author's code (see the module docstring)."""
DISCRETISED_MUJOCO_IDS: dict[str, str] = {base: f"cnaplib/Discretised{base}" for base in MUJOCO_ENV_IDS}
"""base gymnasium id -> our discretised id"""

VAR_EPSILON = 1e-8
"""Added to variances before the square root, as VecNormalize does."""


def make_discretised_mujoco(base_id: str, n_bins: int = MUJOCO_BINS, bins: str = MUJOCO_BIN_LAYOUT,
                            render_mode: str | None = None, **kwargs) -> gym.Env:
    """``base_id``'s environment without its time limit (``gym.make`` adds it), with N bins per dimension.

    kwargs go to the base environment (e.g. ``ctrl_cost_weight``).
    """
    check_env_id(base_id)
    n_bins, bins = check_n_bins(n_bins), check_bins(bins)  # before building any physics
    quiet_mujoco()
    spec = gym.spec(base_id)
    env = load_env_creator(spec.entry_point)(**{**spec.kwargs, **kwargs, "render_mode": render_mode})
    return DiscretiseActions(env, n_bins, bins)


def _register(base_id: str) -> None:
    """Register ``DISCRETISED_MUJOCO_IDS[base_id]`` with the base task's time limit and threshold."""
    env_id, base = DISCRETISED_MUJOCO_IDS[base_id], gym.spec(base_id)
    if env_id not in gym.registry:
        gym.register(
            env_id,
            entry_point=make_discretised_mujoco,
            max_episode_steps=base.max_episode_steps,
            reward_threshold=base.reward_threshold,
            kwargs={"base_id": base_id, "n_bins": MUJOCO_BINS, "bins": MUJOCO_BIN_LAYOUT},
        )


for _base_id in MUJOCO_ENV_IDS:
    _register(_base_id)


# ------------------------------------------------------------------------- normalisation


def _check_shape(name: str, shape) -> tuple[int, ...]:
    """``shape`` as a tuple of integers >= 1, else ValueError."""
    ok = isinstance(shape, Sequence) and not isinstance(shape, str) and all(
        isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in shape)
    if not ok:
        raise ValueError(f"{name}={shape!r} is invalid: must be a tuple of integers >= 1, e.g. (8,)")
    return tuple(int(n) for n in shape)


def _check_real(name: str, value, low: float, high: float) -> float:
    """``value`` as a float if it is a real number in ``(low, high]``, else ValueError."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not (ok and np.isfinite(value) and low < value <= high):
        raise ValueError(f"{name}={value!r} is invalid: must be a real number in ({low}, {high}]")
    return float(value)


def _as_float64(value) -> np.ndarray:
    """A tensor, array or number as a float64 numpy array (a copy)."""
    if hasattr(value, "detach"):  # a torch tensor, without importing torch for the check
        value = value.detach().cpu().numpy()
    return np.array(value, dtype=np.float64)


def _clip(x: np.ndarray, bound: float) -> np.ndarray:
    """``np.clip(x, -bound, bound)`` bit for bit (NaN and -0.0 included), in place where ``x`` is an
    array: two ufuncs at half np.clip's cost, paid on every environment step."""
    if not isinstance(x, np.ndarray) or x.ndim == 0:
        return np.clip(x, -bound, bound)
    return np.minimum(np.maximum(x, -bound, out=x), bound, out=x)


class RunningMeanStd:
    """Running mean and (population) variance of arrays of shape ``shape``, as Stable-Baselines3's.

    It starts as ``count = epsilon`` pseudo-samples of mean 0 and variance 1, so that the first
    normalisations divide by nothing tiny; each batch is merged with Chan et al.'s parallel formula.
    """

    def __init__(self, shape: Sequence[int] = (), epsilon: float = 1e-4):
        self.shape = _check_shape("shape", shape)
        self.mean = np.zeros(self.shape, np.float64)
        self.var = np.ones(self.shape, np.float64)
        self.count = _check_real("epsilon", epsilon, 0.0, np.inf)

    def update(self, batch) -> None:
        """Merge a batch ``(B, *shape)``, B >= 1, into the statistics."""
        batch = np.asarray(batch, dtype=np.float64)
        if batch.ndim != len(self.shape) + 1 or batch.shape[1:] != self.shape or batch.shape[0] == 0:
            raise ValueError(f"batch has shape {batch.shape}: must be (B, *{self.shape}) with B >= 1")
        if batch.shape[0] == 1:  # one environment: its mean is the row and its variance 0, exactly
            self._merge_one(batch[0])
        else:
            self._merge(batch.mean(axis=0), batch.var(axis=0), batch.shape[0])

    def _merge(self, mean: np.ndarray, var: np.ndarray, count: int) -> None:
        total = self.count + count
        delta = mean - self.mean
        m2 = self.var * self.count + var * count + delta**2 * self.count * count / total
        self.mean = np.asarray(self.mean + delta * count / total)  # shape (): an array, not a scalar
        self.var = np.asarray(m2 / total)
        self.count = total

    def _merge_one(self, x: np.ndarray) -> None:
        """``_merge(x, 0, 1)`` bit for bit (multiplying by 1 and adding 0 are exact), at half the
        cost: a PPO rollout on MuJoCo merges one observation and one return per step."""
        total = self.count + 1
        delta = x - self.mean
        mean = self.mean + delta / total
        var = (self.var * self.count + delta**2 * self.count / total) / total
        if not self.shape:  # shape (): arithmetic gave numpy scalars; keep 0-d arrays
            mean, var = np.asarray(mean), np.asarray(var)
        self.mean, self.var, self.count = mean, var, total

    def state_dict(self) -> dict:
        """``{"mean", "var", "count"}`` as float64 tensors (loadable with ``weights_only=True``)."""
        import torch  # only here: importing cnaplib.envs stays light

        return {"mean": torch.tensor(self.mean, dtype=torch.float64),
                "var": torch.tensor(self.var, dtype=torch.float64),
                "count": torch.tensor(self.count, dtype=torch.float64)}

    def load_state_dict(self, state: dict) -> None:
        """Take over the statistics of ``state_dict()`` (tensors or arrays of this shape)."""
        if not isinstance(state, dict) or set(state) != {"mean", "var", "count"}:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"state must be a dict with keys ['count', 'mean', 'var'], got {got}")
        mean, var, count = (_as_float64(state[k]) for k in ("mean", "var", "count"))
        if mean.shape != self.shape or var.shape != self.shape or count.shape != ():
            raise ValueError(f"state has mean {mean.shape}, var {var.shape}, count {count.shape}: must be "
                             f"{self.shape}, {self.shape}, ()")
        if not (var >= 0).all() or not count > 0:
            raise ValueError(f"state has var min {var.min()} and count {count}: must be >= 0 and > 0")
        self.mean, self.var, self.count = mean, var, float(count)


class Normaliser:
    """Observation and reward normalisation of ``n_envs`` parallel copies, as SB3's ``VecNormalize``.

    Observations: ``clip((obs - mean) / sqrt(var + 1e-8), -clip, clip)``, with the running
    statistics of every observation seen. Rewards: ``clip(r / sqrt(var_R + 1e-8), -clip, clip)``,
    where ``R = gamma * R + r`` is each copy's running discounted return (0 after its episode ends)
    and ``var_R`` the running variance of all R. ``obs=False`` / ``reward=False`` pass that part
    through unchanged. While ``frozen`` is True no statistic (nor R) is updated: for evaluation.
    """

    def __init__(self, obs_shape: Sequence[int], n_envs: int, gamma: float = 0.99, *,
                 obs: bool = True, reward: bool = True, clip: float = 10.0):
        self.obs_shape = _check_shape("obs_shape", obs_shape)
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r} is invalid: must be an integer >= 1")
        self.n_envs = int(n_envs)
        self.gamma = _check_real("gamma", gamma, 0.0, 1.0)
        self.clip = _check_real("clip", clip, 0.0, np.inf)
        self.norm_obs, self.norm_reward = bool(obs), bool(reward)
        self.obs_rms = RunningMeanStd(self.obs_shape)
        self.ret_rms = RunningMeanStd(())
        self.returns = np.zeros(self.n_envs, np.float64)
        self.frozen: bool = False

    def reset_returns(self, mask=None) -> None:
        """Set the running returns R of every copy (or those where ``mask``) to 0: new episodes."""
        if mask is None:
            self.returns[:] = 0.0
        else:
            self.returns[np.asarray(mask, dtype=bool)] = 0.0

    def normalise_obs(self, obs, update: bool = True) -> np.ndarray:
        """A batch ``(B, *obs_shape)`` normalised, after merging it into the statistics if ``update``
        (and not ``frozen``)."""
        obs = self._check_obs(obs)
        if update and self.norm_obs and not self.frozen:
            self.obs_rms.update(obs)
        return self._normalise(obs)

    def normalise_frozen(self, obs) -> np.ndarray:
        """``obs`` (one, ``obs_shape``, or a batch) normalised with the current statistics, never
        updating them: for evaluation."""
        return self._normalise(self._check_obs(obs))

    def scale_reward(self, reward, done) -> np.ndarray:
        """Rewards ``(n_envs,)`` scaled (float64); ``done`` ``(n_envs,)`` ends the copies' returns."""
        reward = _as_float64(reward)
        done = np.asarray(done)
        if reward.shape != (self.n_envs,) or done.shape != (self.n_envs,) or done.dtype != bool:
            raise ValueError(f"reward {reward.shape} and done {done.shape} ({done.dtype}) must be "
                             f"({self.n_envs},), done of bools")
        if not self.frozen:  # the return's statistics include this step's R, as VecNormalize's
            self.returns = self.returns * self.gamma + reward
            self.ret_rms.update(self.returns)
        if self.norm_reward:
            reward = _clip(reward / np.sqrt(self.ret_rms.var + VAR_EPSILON), self.clip)
        self.returns[done] = 0.0
        return reward

    def _check_obs(self, obs) -> np.ndarray:
        obs = np.asarray(obs)
        k = len(self.obs_shape)
        if obs.shape[obs.ndim - k:] != self.obs_shape or obs.ndim > k + 1 or obs.dtype.kind not in "iuf":
            raise ValueError(f"obs has shape {obs.shape} ({obs.dtype}): must be numbers of shape "
                             f"{self.obs_shape} or (B, *{self.obs_shape})")
        return obs

    def _normalise(self, obs: np.ndarray) -> np.ndarray:
        if not self.norm_obs:
            return obs.copy()
        out = _clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + VAR_EPSILON), self.clip)
        return out.astype(obs.dtype if obs.dtype.kind == "f" else np.float64, copy=False)  # the space's dtype

    def state_dict(self) -> dict:
        """Statistics and settings, flat: ``obs_mean``, ``obs_var``, ``obs_count``, ``ret_mean``,
        ``ret_var``, ``ret_count`` (float64 tensors), ``gamma``, ``clip``, ``norm_obs``,
        ``norm_reward`` (Python values); ``torch.load(weights_only=True)`` reads it back.

        The running returns R are left out: a loaded normaliser starts new episodes (as SB3's).
        """
        stats = {f"{prefix}_{key}": value for prefix, rms in (("obs", self.obs_rms), ("ret", self.ret_rms))
                 for key, value in rms.state_dict().items()}
        return {**stats, "gamma": self.gamma, "clip": self.clip, "norm_obs": self.norm_obs,
                "norm_reward": self.norm_reward}

    def load_state_dict(self, state: dict) -> None:
        """Take over ``state_dict()``'s statistics and settings (same ``obs_shape``)."""
        keys = set(self.state_dict())
        if not isinstance(state, dict) or set(state) != keys:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"state must be a dict with keys {sorted(keys)}, got {got}")
        gamma = _check_real("gamma", state["gamma"], 0.0, 1.0)
        clip = _check_real("clip", state["clip"], 0.0, np.inf)
        for prefix, rms in (("obs", self.obs_rms), ("ret", self.ret_rms)):
            rms.load_state_dict({key: state[f"{prefix}_{key}"] for key in ("mean", "var", "count")})
        self.gamma, self.clip = gamma, clip
        self.norm_obs, self.norm_reward = bool(state["norm_obs"]), bool(state["norm_reward"])
        self.reset_returns()


class NormaliseVector(gym.vector.VectorWrapper):
    """A vector env whose observations and rewards go through a :class:`Normaliser`.

    ``normaliser``: the one to use (and update), e.g. to keep its statistics after training;
    without it a new one is made from ``gamma``, ``obs``, ``reward`` and ``clip``.

    ``step`` merges the new observations into the statistics and returns them normalised;
    ``infos["final_obs"]`` (SAME_STEP autoreset) is normalised too but not merged, as those
    observations are never acted on. Rewards are scaled; the raw ones are in ``infos["raw_reward"]``
    (float64 ``(n_envs,)``), for episode returns in the task's own units (or put
    ``RecordEpisodeStatistics`` inside this wrapper). The observation space is left as it is:
    for MuJoCo it is unbounded anyway; normalised values lie in ``[-clip, clip]``.
    With NEXT_STEP autoreset the reset steps' zero rewards enter the return's statistics.
    """

    def __init__(self, env: gym.vector.VectorEnv, normaliser: Normaliser | None = None, *,
                 gamma: float = 0.99, obs: bool = True, reward: bool = True, clip: float = 10.0):
        super().__init__(env)
        space = env.single_observation_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"env.single_observation_space must be a Box, got {space}")
        if normaliser is None:
            normaliser = Normaliser(space.shape, env.num_envs, gamma, obs=obs, reward=reward, clip=clip)
        elif normaliser.obs_shape != space.shape or normaliser.n_envs != env.num_envs:
            raise ValueError(f"normaliser is for obs_shape {normaliser.obs_shape} and {normaliser.n_envs} "
                             f"envs: must be {space.shape} and {env.num_envs}, as env")
        self.normaliser = normaliser

    def reset(self, *, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.normaliser.reset_returns((options or {}).get("reset_mask"))  # partial reset: those copies
        return self.normaliser.normalise_obs(obs), infos

    def get_state(self) -> dict:
        """The wrapped env's state (its ``get_state``), the normaliser's statistics and its running
        returns: what a run continued elsewhere needs (:meth:`set_state`)."""
        return {"env": self.env.get_state(), "normaliser": self.normaliser.state_dict(),
                "returns": self.normaliser.returns.copy()}

    def set_state(self, state: dict) -> None:
        self.env.set_state(state["env"])
        self.normaliser.load_state_dict(state["normaliser"])
        self.normaliser.returns = state["returns"].copy()

    def step(self, actions):
        obs, reward, terminated, truncated, infos = self.env.step(actions)
        infos = dict(infos)
        raw = _as_float64(reward)
        infos["raw_reward"], infos["_raw_reward"] = raw, np.ones(self.num_envs, bool)
        scaled = self.normaliser.scale_reward(raw, terminated | truncated)
        obs = self.normaliser.normalise_obs(obs)
        if "final_obs" in infos:  # copies that ended this step: their last observation, unmerged
            final = infos["final_obs"].copy()  # an object array, None where no episode ended
            for i in np.flatnonzero(infos["_final_obs"]):
                final[i] = self.normaliser.normalise_frozen(final[i])
            infos["final_obs"] = final
        return obs, scaled, terminated, truncated, infos
