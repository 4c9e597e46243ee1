"""PPO on gymnasium vector environments (sections 2.1.4 and 3.5; appendices A.1 and A.5.3).

CleanRL's PPO taken apart into small functions, in the order one reads it: the configuration, a
rollout, generalised advantage estimation, the clipped loss, the update, evaluation, training.

An agent is any ``nn.Module`` with

    policy_and_value(obs) -> (torch.distributions.Distribution over actions, value (B,))
    auxiliary_loss(obs, actions, next_obs) -> Tensor | None   # optional: XLVIN's TransE loss
    on_rollout(obs, actions, next_obs) -> None                  # optional: e.g. a replay buffer

The distribution gives ``sample``, ``mode``, ``log_prob`` (B,) and ``entropy`` (B,): a Categorical
for Discrete actions, a factorised one (log-probabilities already summed) for MultiDiscrete.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import Tensor, nn
from tqdm import tqdm

from cnaplib import checkpoints
from cnaplib.threads import torch_threads  # noqa: F401  (also cnaplib.ppo.torch_threads)
from cnaplib.envs import BATCHED_ENVS, has_vector_entry_point, make_env, make_vector_env, max_episode_steps

# ---------------------------------------------------------------------------------- configuration


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass
class PPOConfig:
    """PPO hyperparameters (Table A.5.3) and the training budget (section 4.2.1)."""

    lr: float = 3e-4
    """learning rate of the Adam optimiser"""
    gamma: float = 0.99
    """discount factor gamma"""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation"""
    clip: float = 0.2
    """clipping parameter epsilon of the surrogate objective"""
    value_coef: float = 0.5
    """coefficient c_vf of the value loss"""
    entropy_coef: float = 0.01
    """coefficient c_s of the entropy bonus"""
    aux_coef: float = 0.001
    """coefficient lambda of the agent's auxiliary (TransE) loss, equation 3.5.1"""
    max_grad_norm: float = 0.5
    """largest global gradient norm; larger gradients are scaled down to it"""
    norm_adv: bool = True
    """normalise the advantages over each batch before an update"""
    lr_decay: bool = False
    """decay the learning rate linearly towards 0 over all PPO updates"""
    n_envs: int = 5
    """number of parallel training environments"""
    n_rollouts: int = 20
    """number of rollouts (policy-evaluation phases)"""
    episodes_per_rollout: int | None = 5
    """a rollout ends once this many episodes have finished, counted over all environments"""
    steps_per_rollout: int | None = None
    """or: a rollout is this many steps of every environment (set episodes_per_rollout=None)"""
    updates_per_rollout: int = 1
    """PPO updates on each rollout's batch; the evaluation protocol runs after each"""
    ppo_epochs: int = 5
    """passes over the batch in one PPO update"""
    minibatch_size: int = 128
    """transitions per gradient step (the last minibatch of an epoch may be smaller)"""
    clip_value_loss: bool = False
    """clip the value loss as PPO2 and the original MuJoCo code do: the larger of the squared errors
    of V and of ``V_old + clip(V - V_old, -clip, clip)``"""
    bootstrap_truncated: bool = True
    """a time-limit truncation bootstraps from V(final obs); False treats it as terminal, as the
    dissertation's code did"""
    normalise: bool = False
    """normalise observations and scale rewards by running statistics (``cnaplib.envs.Normaliser``,
    Stable-Baselines3's VecNormalize), as the original MuJoCo code did; frozen at evaluation"""
    drop_last: bool = False
    """drop an epoch's last minibatch when it is smaller than ``minibatch_size``, as the
    dissertation's code did (``BatchSampler(..., drop_last=True)``)"""

    def __post_init__(self):
        def check(name, ok, allowed):
            if not ok:
                value = getattr(self, name)
                raise ValueError(f"PPOConfig.{name}={value!r} is invalid: must be {allowed}")

        check("lr", self.lr > 0, "> 0")
        check("gamma", 0 <= self.gamma <= 1, "in [0, 1]")
        check("gae_lambda", 0 <= self.gae_lambda <= 1, "in [0, 1]")
        check("clip", self.clip > 0, "> 0")
        for name in ("value_coef", "entropy_coef", "aux_coef"):
            check(name, getattr(self, name) >= 0, ">= 0")
        check("max_grad_norm", self.max_grad_norm > 0, "> 0")
        for name in ("n_envs", "n_rollouts", "updates_per_rollout", "ppo_epochs", "minibatch_size"):
            check(name, _is_int(getattr(self, name)) and getattr(self, name) >= 1, "an int >= 1")
        for name in ("episodes_per_rollout", "steps_per_rollout"):
            v = getattr(self, name)
            check(name, v is None or (_is_int(v) and v >= 1), "None or an int >= 1")
        if (self.episodes_per_rollout is None) == (self.steps_per_rollout is None):
            raise ValueError(
                f"PPOConfig.episodes_per_rollout={self.episodes_per_rollout!r} with "
                f"PPOConfig.steps_per_rollout={self.steps_per_rollout!r} is invalid: set exactly "
                "one of them, the other to None"
            )

    EXTENSIONS = ("clip_value_loss", "bootstrap_truncated", "normalise", "drop_last")
    """fields added for the MuJoCo protocol: :meth:`params` records them only where they differ
    from their defaults, so the runs declared before them keep their spec"""

    def params(self) -> dict:
        """The configuration as a run's parameters (``PPOConfig(**params)`` rebuilds it)."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in self.EXTENSIONS or v != defaults[k]}

    @classmethod
    def mujoco(cls, total_steps: int = 1_000_000, **overrides) -> PPOConfig:
        """PPO as the dissertation's code ran it on MuJoCo (its ``training/mujoco.py``, section 4.4).

        One environment, rollouts of 2048 steps, 10 epochs of 32 minibatches (64 transitions), Adam
        at 3e-4, clip 0.2, gradient norm 0.5; no entropy bonus (its coefficient is hard-coded to 0);
        discounted Monte-Carlo returns bootstrapped at the rollout's end (``use_gae=False``: GAE
        with lambda = 1 is the same estimate) with time-limit truncations treated as terminal; a
        clipped value loss; observations and rewards normalised. Its value loss is
        ``0.5 * 0.5 * MSE``; ours is ``value_coef * MSE``, so ``value_coef = 0.25``. The TransE
        loss keeps its coefficient 0.001. ``total_steps``: the budget, rounded up to whole
        rollouts (the original's default is 10 million).
        """
        if not _is_int(total_steps) or total_steps < 1:
            raise ValueError(f"total_steps={total_steps!r} is invalid: must be an int >= 1")
        steps = overrides.pop("steps_per_rollout", 2048)
        base = dict(n_envs=1, steps_per_rollout=steps, episodes_per_rollout=None,
                    n_rollouts=math.ceil(total_steps / steps), ppo_epochs=10, minibatch_size=64,
                    lr=3e-4, clip=0.2, gamma=0.99, gae_lambda=1.0, value_coef=0.25,
                    entropy_coef=0.0, max_grad_norm=0.5, clip_value_loss=True,
                    bootstrap_truncated=False, normalise=True)
        return cls(**{**base, **overrides})

    @classmethod
    def dissertation(cls, env_id: str, **overrides) -> PPOConfig:
        """The low-data budget of section 4.2.1 as the dissertation's code ran it.

        CartPole: one rollout of 10 episodes over 15 envs, then 100 one-epoch updates on it.
        Acrobot and MountainCar: 20 rollouts of 5 episodes over 5 envs, one update after each.
        """
        if env_id.startswith("CartPole"):
            budget = dict(n_envs=15, n_rollouts=1, episodes_per_rollout=10,
                          updates_per_rollout=100, ppo_epochs=1)
        else:
            budget = dict(n_envs=5, n_rollouts=20, episodes_per_rollout=5,
                          updates_per_rollout=1, ppo_epochs=5)
        return cls(**{**budget, **overrides})


# ---------------------------------------------------------------------------------- rollouts


@dataclass
class Rollout:
    """One rollout; every tensor is (T, N, ...): step t of environment n."""

    obs: Tensor  # (T, N, *obs_shape)
    actions: Tensor  # (T, N, *action_shape)
    logprobs: Tensor  # (T, N) log pi_old(a | s)
    rewards: Tensor  # (T, N)
    values: Tensor  # (T, N) V(s)
    next_obs: Tensor  # (T, N, *obs_shape) the true s' (the final observation at an episode's end)
    next_values: Tensor  # (T, N) V(s'), to bootstrap truncated steps and the rollout's end
    terminated: Tensor  # (T, N) bool: s' is terminal, V(s') = 0
    truncated: Tensor  # (T, N) bool: the episode was cut (time limit), s' is not terminal

    def __len__(self):
        return self.rewards.shape[0]

    def flat(self) -> dict[str, Tensor]:
        """Every field with (T, N) merged into one batch dimension T * N."""
        return {f.name: getattr(self, f.name).flatten(0, 1) for f in dataclasses.fields(self)}


@dataclass
class EpisodeLog:
    """Returns of finished training episodes; the running sums carry over between rollouts."""

    n_envs: int
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    end_steps: list[int] = field(default_factory=list)  # env steps (all envs) at each episode's end
    steps: int = 0

    def __post_init__(self):
        self._return = np.zeros(self.n_envs)
        self._length = np.zeros(self.n_envs, dtype=np.int64)

    def record(self, rewards: np.ndarray, done: np.ndarray) -> int:
        """Add one vector step; return how many episodes it finished."""
        self._return += rewards
        self._length += 1
        self.steps += self.n_envs
        if not done.any():  # most steps: nothing to write down
            return 0
        for i in np.flatnonzero(done):
            self.returns.append(float(self._return[i]))
            self.lengths.append(int(self._length[i]))
            self.end_steps.append(self.steps)
        self._return[done], self._length[done] = 0.0, 0
        return int(done.sum())


@contextlib.contextmanager
def _restore(agent: nn.Module, training: bool):
    try:
        yield
    finally:
        agent.train(training)


def _device(agent: nn.Module) -> torch.device:
    return next(agent.parameters()).device


def _numpy_dtype(space) -> np.dtype:
    return np.dtype(np.int64) if np.issubdtype(space.dtype, np.integer) else np.dtype(np.float32)


@torch.no_grad()
def collect_rollout(agent, envs, obs, log: EpisodeLog, *, steps=None, episodes=None):
    """Run the current policy on ``envs`` for ``steps`` steps, or until ``episodes`` episodes end.

    ``envs`` must autoreset in SAME_STEP mode (``make_vector_env``'s default): the step that ends
    an episode returns the next episode's first observation and puts the last one in
    ``infos["final_obs"]``, which is stored as that step's ``next_obs``. Episodes still running
    when the rollout ends stay in the batch, bootstrapped from V(next_obs). Returns the rollout
    and the observation to continue from.

    The steps are stored in preallocated numpy arrays (a numpy row copy costs a tenth of a torch
    index assignment) and become tensors once, at the end.
    """
    if (steps is None) == (episodes is None):
        raise ValueError(f"steps={steps!r}, episodes={episodes!r}: give exactly one of them")
    if envs.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
        raise ValueError(f"envs autoreset in {envs.metadata.get('autoreset_mode')}: need SAME_STEP")
    n, device = envs.num_envs, _device(agent)
    if steps is None:  # every copy ends an episode at least every `limit` steps
        limit = max_episode_steps(envs)
        if limit is None:
            raise ValueError("an episode budget needs environments with a time limit")
        steps = limit * math.ceil(episodes / n)
    obs_shape, act_space = envs.single_observation_space.shape, envs.single_action_space
    buf = {
        "obs": np.zeros((steps, n, *obs_shape), np.float32),
        "actions": np.zeros((steps, n, *act_space.shape), _numpy_dtype(act_space)),
        "logprobs": np.zeros((steps, n), np.float32),
        "rewards": np.zeros((steps, n), np.float32),
        "values": np.zeros((steps, n), np.float32),
        "next_obs": np.zeros((steps, n, *obs_shape), np.float32),
        "terminated": np.zeros((steps, n), bool),
        "truncated": np.zeros((steps, n), bool),
    }
    finished, length = 0, steps
    for t in range(steps):
        buf["obs"][t] = obs
        with torch.inference_mode():  # a quarter cheaper than no_grad; only numpy leaves this block
            dist, value = agent.policy_and_value(torch.from_numpy(buf["obs"][t]).to(device))
            if value.shape != (n,):
                shape = tuple(value.shape)
                raise ValueError(f"policy_and_value gave values of shape {shape}: need ({n},)")
            action = dist.sample()
            buf["logprobs"][t], buf["values"][t] = dist.log_prob(action).cpu().numpy(), value.cpu().numpy()
            buf["actions"][t] = action = action.cpu().numpy()
        obs, reward, terminated, truncated, infos = envs.step(action)
        done = terminated | truncated
        buf["next_obs"][t] = obs
        if done.any():
            buf["next_obs"][t][done] = np.stack(infos["final_obs"][done])
        buf["rewards"][t], buf["terminated"][t], buf["truncated"][t] = reward, terminated, truncated
        # Episode returns in the environment's own units, also where the rewards are scaled
        finished += log.record(infos["raw_reward"] if "raw_reward" in infos else reward, done)
        if episodes is not None and finished >= episodes:
            length = t + 1
            break
    b = Rollout(**{k: torch.from_numpy(v[:length]).to(device) for k, v in buf.items()},
                next_values=torch.zeros((length, n), device=device))
    # V(s') is the next step's V(s) within an episode; at an episode's end (the final observation)
    # and at the rollout's last step it needs one more (batched) evaluation.
    b.next_values[:-1] = b.values[1:]
    fresh = b.terminated | b.truncated
    fresh[-1] = True
    b.next_values[fresh] = agent.policy_and_value(b.next_obs[fresh])[1]
    return b, obs


# ---------------------------------------------------------------------------------- GAE


def compute_gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    """Generalised advantage estimation (equations A.1.4-A.1.5); all inputs (T, N) or (T,).

    delta_t = r_t + gamma V(s'_t) [not terminated_t] - V(s_t)
    A_t     = delta_t + gamma lam [not (terminated_t or truncated_t)] A_{t+1},   A_T = 0

    A terminated step does not bootstrap; a truncated one bootstraps from V(final obs) but stops the
    recursion (the next step belongs to another episode); the rollout's last step bootstraps from
    V(next obs). Returns (advantages, returns = advantages + values).
    """
    not_terminal = 1.0 - terminated.float()
    not_done = 1.0 - (terminated | truncated).float()
    deltas = rewards + gamma * next_values * not_terminal - values
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(len(rewards))):
        last = deltas[t] + gamma * lam * not_done[t] * last
        advantages[t] = last
    return advantages, advantages + values


def make_batch(rollout: Rollout, config: PPOConfig) -> dict[str, Tensor]:
    """The flat (T * N) training batch of a rollout, with advantages and returns.

    Without ``config.bootstrap_truncated`` a truncated step counts as terminal (V(s') = 0).
    """
    terminated, truncated = rollout.terminated, rollout.truncated
    if not config.bootstrap_truncated:
        terminated, truncated = terminated | truncated, torch.zeros_like(truncated)
    advantages, returns = compute_gae(
        rollout.rewards, rollout.values, rollout.next_values, terminated, truncated,
        config.gamma, config.gae_lambda,
    )
    batch = rollout.flat()
    batch["advantages"], batch["returns"] = advantages.flatten(), returns.flatten()
    return batch


# ---------------------------------------------------------------------------------- the update


LOSS_PARTS = ("policy", "value", "entropy", "clip_fraction", "approx_kl")
"""the loss parts :func:`ppo_loss` reports, in this order"""


def ppo_loss(logprobs, old_logprobs, advantages, values, returns, entropy, *,
             clip=0.2, value_coef=0.5, entropy_coef=0.01, old_values=None):
    """The PPO objective L^{CLIP+VF+S} (equation A.1.1) as a loss to minimise; inputs (B,).

    Returns the total ``-L^CLIP + c_vf L^VF - c_s S`` and its parts (floats): ``policy``
    (= -L^CLIP), ``value`` (mean squared error, A.1.6), ``entropy``, ``clip_fraction`` and
    ``approx_kl``. With ``old_values`` (the rollout's V), the value error is clipped as PPO2's:
    the larger of ``(V - R)^2`` and ``(V_old + clip(V - V_old, -clip, clip) - R)^2``.
    """
    total, parts = _loss_and_parts(logprobs, old_logprobs, advantages, values, returns, entropy,
                                   clip, value_coef, entropy_coef, old_values)
    return total, dict(zip(LOSS_PARTS, parts.tolist()))


def _loss_and_parts(logprobs, old_logprobs, advantages, values, returns, entropy, clip, value_coef,
                    entropy_coef, old_values=None):
    """:func:`ppo_loss` with the parts as one detached tensor (LOSS_PARTS order): an update reads
    them out once, not five ``.item()`` calls per minibatch."""
    log_ratio = logprobs - old_logprobs
    ratio = log_ratio.exp()
    surrogate = torch.min(ratio * advantages, ratio.clamp(1 - clip, 1 + clip) * advantages)
    policy_loss = -surrogate.mean()
    if old_values is None:
        value_loss = (values - returns).pow(2).mean()
    else:
        clipped = old_values + (values - old_values).clamp(-clip, clip)
        value_loss = torch.max((values - returns).pow(2), (clipped - returns).pow(2)).mean()
    entropy = entropy.mean()
    total = policy_loss + value_coef * value_loss - entropy_coef * entropy
    with torch.no_grad():
        parts = torch.stack([
            policy_loss, value_loss, entropy,
            ((ratio - 1).abs() > clip).float().mean(),
            ((ratio - 1) - log_ratio).mean(),  # k3 of J. Schulman's note
        ])
    return total, parts


def make_optimizer(agent: nn.Module, lr: float) -> torch.optim.Optimizer:
    """Adam over the trainable parameters, fused into one kernel per step (``fused=True``): on
    a small network a step costs a tenth of the per-tensor loop of the default implementation."""
    return torch.optim.Adam(agent.parameters(), lr=lr, fused=True)


def ppo_update(agent, optimizer, batch, config: PPOConfig, *, generator=None) -> dict[str, float]:
    """One PPO update: ``ppo_epochs`` shuffled passes over ``batch`` in minibatches.

    Adds ``aux_coef * agent.auxiliary_loss(obs, actions, next_obs)`` when the agent has one.
    Returns the loss parts averaged over the minibatches.
    """
    advantages = batch["advantages"]
    if config.norm_adv and len(advantages) > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    auxiliary_loss = getattr(agent, "auxiliary_loss", None)
    parameters = [p for p in agent.parameters() if p.requires_grad]
    n, totals, aux_total, count = len(advantages), 0.0, 0.0, 0
    for _ in range(config.ppo_epochs):
        order = torch.randperm(n, generator=generator).to(advantages.device)
        stop = n - n % config.minibatch_size if config.drop_last else n  # drop_last: full minibatches only
        for start in range(0, stop, config.minibatch_size):
            i = order[start : start + config.minibatch_size]
            dist, values = agent.policy_and_value(batch["obs"][i])
            loss, parts = _loss_and_parts(
                dist.log_prob(batch["actions"][i]), batch["logprobs"][i], advantages[i], values,
                batch["returns"][i], dist.entropy(), config.clip, config.value_coef,
                config.entropy_coef, batch["values"][i] if config.clip_value_loss else None,
            )
            aux = None if auxiliary_loss is None else auxiliary_loss(
                batch["obs"][i], batch["actions"][i], batch["next_obs"][i])
            if aux is not None:
                loss = loss + config.aux_coef * aux
                aux_total = aux_total + aux.detach()
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(parameters, config.max_grad_norm, foreach=True)
            optimizer.step()
            totals = totals + parts
            count += 1
    if count == 0:  # drop_last with fewer transitions than one minibatch: no gradient step
        return dict.fromkeys(LOSS_PARTS, math.nan)
    means = dict(zip(LOSS_PARTS, (totals / count).tolist()))
    if auxiliary_loss is not None and torch.is_tensor(aux_total):
        means["auxiliary"] = float(aux_total) / count
    return means


# ---------------------------------------------------------------------------------- seeds


SEED_BLOCK = 1_000_000
"""Run ``seed`` resets its environments with seeds from three disjoint blocks: training
``3 s B + i``, per-update evaluation ``(3 s + 1) B + j``, final test ``(3 s + 2) B + j``."""


def run_seeds(seed: int) -> tuple[int, int, int]:
    """The base reset seeds (training, per-update evaluation, final test) of run ``seed``."""
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed={seed!r} is invalid: must be an int >= 0")
    base = 3 * seed * SEED_BLOCK
    return base, base + SEED_BLOCK, base + 2 * SEED_BLOCK


# ---------------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate_episodes(agent, env_id, n_episodes=100, *, seed, greedy=True, env_kwargs=None,
                      batched_env=None, threads=1, normalise=None) -> np.ndarray:
    """The returns of ``n_episodes`` test episodes, one per copy of the environment.

    All copies run together so the policy sees one batch per step (only the unfinished copies);
    each copy stops after its first episode. ``greedy`` acts with the distribution's mode, else it
    samples (from a torch RNG seeded with ``seed``, leaving the global one untouched).
    ``batched_env``: use a batched numpy implementation (``make_vector_env``'s
    "vector_entry_point": CartPole, Acrobot, MountainCar); default: where one exists.
    ``threads``: torch threads meanwhile (see ``torch_threads``). ``normalise``: a function the
    observations pass through before the agent sees them (a trained ``Normaliser``'s frozen
    ``normalise_frozen``); the returns stay in the environment's units.
    """
    if not _is_int(n_episodes) or not 1 <= n_episodes < SEED_BLOCK:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: must be an int in "
                         f"[1, {SEED_BLOCK})")
    env_kwargs = env_kwargs or {}
    device, was_training = _device(agent), agent.training
    if batched_env is None:
        batched_env = has_vector_entry_point(env_id)

    @torch.inference_mode()
    def act(obs):
        if normalise is not None:
            obs = normalise(obs)
        dist, _ = agent.policy_and_value(torch.as_tensor(obs, dtype=torch.float32, device=device))
        return (dist.mode if greedy else dist.sample()).cpu().numpy()

    returns = np.zeros(n_episodes)
    agent.eval()
    with torch.random.fork_rng(devices=[]), torch_threads(threads), _restore(agent, was_training):
        torch.manual_seed(seed)
        if batched_env:  # NEXT_STEP autoreset, harmless: a copy's outputs after its end are ignored
            envs = make_vector_env(env_id, n_episodes, vectorization_mode="vector_entry_point",
                                   autoreset_mode=None, **env_kwargs)
            obs, _ = envs.reset(seed=seed)
            running = np.ones(n_episodes, dtype=bool)
            while running.any():
                actions = np.zeros(envs.action_space.shape, envs.action_space.dtype)
                actions[running] = act(obs[running])
                obs, reward, terminated, truncated, _ = envs.step(actions)
                returns[running] += reward[running]
                running &= ~(terminated | truncated)
            envs.close()
        else:  # a list of plain environments: finished ones are not stepped at all
            envs = [make_env(env_id, **env_kwargs) for _ in range(n_episodes)]
            obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
            running = list(range(n_episodes))
            while running:
                still = []
                for i, action in zip(running, act(obs[running])):
                    obs[i], reward, terminated, truncated, _ = envs[i].step(action)
                    returns[i] += reward
                    if not (terminated or truncated):
                        still.append(i)
                running = still
    return returns


def evaluate(agent, env_id, n_episodes=100, *, seed, greedy=True, env_kwargs=None,
             threads=1, normalise=None) -> float:
    """Mean episodic reward over ``n_episodes`` test episodes (section 3.5.2)."""
    return float(evaluate_episodes(agent, env_id, n_episodes, seed=seed, greedy=greedy,
                                   env_kwargs=env_kwargs, threads=threads, normalise=normalise).mean())


# ---------------------------------------------------------------------------------- training


@dataclass
class TrainResult:
    """What one training run measured; plain Python values, ready for JSON (``to_dict``)."""

    episode_returns: list[float]
    """return of each finished training episode, in the order they finished"""
    episode_lengths: list[int]
    """length of each finished training episode"""
    episode_end_steps: list[int]
    """training env steps (all envs together) taken when each episode finished"""
    eval_means: list[float]
    """mean test return after each PPO update (empty unless eval_every_update)"""
    eval_steps: list[int]
    """training env steps taken at each of those evaluations"""
    final: float
    """mean return of the final policy on fresh test episodes"""
    losses: list[dict[str, float]]
    """loss parts of each PPO update"""
    total_steps: int
    """training env steps (all envs together)"""
    wall_time_s: float
    """seconds the whole run took"""
    eval_time_s: float
    """of which in evaluation"""

    @property
    def best(self) -> float | None:
        """The dissertation's "best during training": the largest per-update evaluation mean."""
        return max(self.eval_means) if self.eval_means else None

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "best": self.best}


@dataclass
class TrainingRun:
    """What :func:`train` and its variants (:func:`cnaplib.as_coded.train_as_coded`) share: one run's
    environments, seeds, optimiser and logs, set up in one fixed order (torch's seed, then the
    minibatch generator, the environments and their reset: the run's random numbers depend on it),
    the evaluations timed, and the run closed into a :class:`TrainResult`."""

    env_id: str
    env_kwargs: dict
    envs: object
    obs: object
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    log: EpisodeLog
    train_seed: int
    eval_seed: int
    test_seed: int
    normaliser: object
    start_time: float
    losses: list = field(default_factory=list)
    eval_means: list = field(default_factory=list)
    eval_steps: list = field(default_factory=list)
    eval_time: float = 0.0

    @classmethod
    def start(cls, agent, env_id, config: PPOConfig, *, seed, env_kwargs=None, normaliser=None) -> "TrainingRun":
        start_time = time.perf_counter()
        train_seed, eval_seed, test_seed = run_seeds(seed)
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        env_kwargs = env_kwargs or {}
        # SAME_STEP autoreset; batched numpy copies where we have them (the same episodes, bit for bit)
        mode = "vector_entry_point" if env_id in BATCHED_ENVS else "sync"
        envs = make_vector_env(env_id, config.n_envs, vectorization_mode=mode, **env_kwargs)
        if config.normalise:
            from cnaplib.envs import NormaliseVector, Normaliser

            if normaliser is None:
                normaliser = Normaliser(envs.single_observation_space.shape, config.n_envs, config.gamma)
            envs = NormaliseVector(envs, normaliser)
        elif normaliser is not None:
            raise ValueError("normaliser was given, but config.normalise is False: set it, or pass none")
        obs, _ = envs.reset(seed=train_seed)
        return cls(env_id, env_kwargs, envs, obs, make_optimizer(agent, config.lr), generator,
                   EpisodeLog(config.n_envs), train_seed, eval_seed, test_seed, normaliser, start_time)

    @property
    def normalise(self):
        """Observations as the evaluations see them: through the normaliser, frozen (None: raw)."""
        return None if self.normaliser is None else self.normaliser.normalise_frozen

    def timed_evaluation(self, agent, episodes, *, seed, greedy) -> float:
        t = time.perf_counter()
        mean = evaluate(agent, self.env_id, episodes, seed=seed, greedy=greedy, env_kwargs=self.env_kwargs,
                        threads=None, normalise=self.normalise)
        self.eval_time += time.perf_counter() - t
        return mean

    def evaluate_now(self, agent, episodes, *, greedy) -> None:
        """One evaluation during training, on the run's evaluation seed, logged against the steps so far."""
        self.eval_means.append(self.timed_evaluation(agent, episodes, seed=self.eval_seed, greedy=greedy))
        self.eval_steps.append(self.log.steps)

    def checkpoint(self, agent, rollouts_done: int, identity: dict) -> dict:
        """Everything the rest of the run depends on, after ``rollouts_done`` rollouts and their updates."""
        return {"identity": identity, "rollouts_done": rollouts_done, "agent": checkpoints.agent_state(agent),
                "optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state(),
                "rng": checkpoints.global_rng_state(), "envs": self.envs.get_state(), "obs": self.obs,
                "log": self.log, "losses": self.losses, "eval_means": self.eval_means, "eval_steps": self.eval_steps,
                "eval_time": self.eval_time, "elapsed": time.perf_counter() - self.start_time}

    def resume(self, agent, payload: dict) -> int:
        """Continue from :meth:`checkpoint`'s payload; returns the rollouts already done."""
        checkpoints.load_agent_state(agent, payload["agent"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.generator.set_state(payload["generator"])
        self.envs.set_state(payload["envs"])
        self.obs, self.log = payload["obs"], payload["log"]
        self.losses, self.eval_means, self.eval_steps = payload["losses"], payload["eval_means"], payload["eval_steps"]
        self.eval_time, self.start_time = payload["eval_time"], time.perf_counter() - payload["elapsed"]
        checkpoints.set_global_rng_state(payload["rng"])  # last: nothing above draws from it
        return int(payload["rollouts_done"])

    def finish(self, agent, episodes, *, greedy) -> TrainResult:
        """Evaluate the final policy on fresh test episodes and return everything measured."""
        final = self.timed_evaluation(agent, episodes, seed=self.test_seed, greedy=greedy)
        log = self.log
        return TrainResult(
            episode_returns=log.returns, episode_lengths=log.lengths, episode_end_steps=log.end_steps,
            eval_means=self.eval_means, eval_steps=self.eval_steps, final=final, losses=self.losses,
            total_steps=log.steps, wall_time_s=time.perf_counter() - self.start_time, eval_time_s=self.eval_time,
        )


def train(agent, env_id, config: PPOConfig, *, seed, eval_every_update=False, eval_episodes=100,
          eval_greedy=True, progress=True, env_kwargs=None, threads=1, normaliser=None,
          checkpoint: str | Path | None = None, checkpoint_every_s: float = checkpoints.DEFAULT_EVERY_S) -> TrainResult:
    """Train ``agent`` with PPO on ``env_id`` within ``config``'s budget.

    Evaluations (after each update with ``eval_every_update``, and of the final policy) act with
    the policy's mode if ``eval_greedy``, else they sample from it (seeded, see ``evaluate_episodes``).

    Seeds torch (initialise the agent after ``torch.manual_seed`` yourself for identical weights),
    the environments and the minibatch order from ``seed``: one seed, one result.
    ``threads``: torch threads meanwhile (see ``torch_threads``; None leaves torch's setting).
    ``normaliser``: with ``config.normalise``, the ``cnaplib.envs.Normaliser`` the training
    environments update (pass one to keep its statistics with the agent; default: a fresh one);
    evaluations see observations through it, frozen.
    ``checkpoint``: a file to write the run's state to between rollouts, at most every
    ``checkpoint_every_s`` seconds, and to continue from if it holds this run's state
    (:mod:`cnaplib.checkpoints`: the same result bit for bit); removed when the run finishes.
    Needs environments that can save their state (the discretised MuJoCo tasks).
    """
    run = TrainingRun.start(agent, env_id, config, seed=seed, env_kwargs=env_kwargs, normaliser=normaliser)
    first = 0
    if checkpoint is not None:
        checkpoint, every = Path(checkpoint), checkpoints.Every(checkpoint_every_s)
        if not hasattr(run.envs, "get_state"):
            run.envs.close()
            raise ValueError(f"checkpoint={str(checkpoint)!r}: the environments of {env_id!r} cannot save their state; "
                             "train without a checkpoint (it needs environments with get_state and set_state, as the "
                             "discretised MuJoCo tasks have)")
        identity = checkpoints.identity(agent, env_id, run.env_kwargs, config.params(), seed)
        payload = checkpoints.load(checkpoint, identity)
        if payload is not None:
            first = run.resume(agent, payload)
    log, losses, eval_means = run.log, run.losses, run.eval_means
    on_rollout = getattr(agent, "on_rollout", None)
    n_updates = config.n_rollouts * config.updates_per_rollout
    bar = tqdm(total=n_updates, initial=first * config.updates_per_rollout, desc=f"PPO {env_id} seed {seed}",
               disable=not progress)
    with torch_threads(threads):
        for i in range(first, config.n_rollouts):
            rollout, run.obs = collect_rollout(agent, run.envs, run.obs, log, steps=config.steps_per_rollout,
                                               episodes=config.episodes_per_rollout)
            batch = make_batch(rollout, config)
            if on_rollout is not None:
                on_rollout(batch["obs"], batch["actions"], batch["next_obs"])
            for _ in range(config.updates_per_rollout):
                if config.lr_decay:
                    run.optimizer.param_groups[0]["lr"] = config.lr * (1 - len(losses) / n_updates)
                losses.append(ppo_update(agent, run.optimizer, batch, config, generator=run.generator))
                if eval_every_update:
                    run.evaluate_now(agent, eval_episodes, greedy=eval_greedy)
                recent = np.mean(log.returns[-10:]) if log.returns else float("nan")
                bar.set_postfix(train=f"{recent:.1f}",
                                eval=f"{eval_means[-1]:.1f}" if eval_means else "-")
                bar.update()
            if checkpoint is not None and i + 1 < config.n_rollouts and every.due():
                checkpoints.save(checkpoint, run.checkpoint(agent, i + 1, identity))
        bar.close()
        run.envs.close()
        result = run.finish(agent, eval_episodes, greedy=eval_greedy)
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    return result
