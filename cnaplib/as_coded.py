"""The protocol as the dissertation's released code ran it (``as-coded``), one switch at a time.

The author's classic-control code (repository ``dransyhe/CNAP``, ``cnap/training/classic_control.py``
with ``cnap/arguments.py``, ``cnap/models/ppo/`` and ``cnap/environment/env.py``) trains with
settings that differ from the dissertation's text and from our default protocol
(:meth:`cnaplib.ppo.PPOConfig.dissertation`). This module builds each difference as a switch:

* the PPO ones are :class:`cnaplib.ppo.PPOConfig` fields (:data:`PPO_SWITCHES`): Adam at 1e-3,
  one epoch, minibatches of 128 with ``drop_last``, Monte-Carlo returns (GAE with lambda = 1)
  with truncation as terminal, the clipped value loss with coefficient 0.25;
* the others are :class:`Protocol` fields: envs reset at every rollout, the original per-update
  evaluation (:class:`RunningEvaluator`), the TransE loss on the baseline, TransE's data,
  the encoder's widths, the executor's max aggregation, ``num_mini_batch`` read as a count.

:func:`train_as_coded` is :func:`cnaplib.ppo.train` with those switches; with every switch off it
is the same run, bit for bit (a test checks it). :func:`build_agent` builds our agents with the
original's architecture differences by composition.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

AS_CODED_PPO = dict(lr=1e-3, ppo_epochs=1, minibatch_size=128, drop_last=True, gae_lambda=1.0,
                    bootstrap_truncated=False, clip_value_loss=True, value_coef=0.25)
"""PPOConfig fields as the original ran them on classic control: ``optim.Adam(params)`` without a
learning rate (classic_control.py:125), ``ppo_epoch = 1`` and ``mini_batch_size = 128``
(arguments.py:108-116), ``drop_last=True`` (rollout.py:124), ``use_gae=False`` with returns
masked at every done (rollout.py:100-103, 210), ``use_clipped_value_loss=True`` (arguments.py:42)
and ``0.5 * max(...) * value_loss_coef 0.5`` (ppo.py:72, 78)"""

TRANSE_HIDDEN = {"CartPole": 64, "Acrobot": 32, "MountainCar": 16, "cnaplib/DiscretisedMountainCarContinuous": 16}
"""``transe_hidden_dim`` per environment (arguments.py:106, 130, 154, 178): the TransE encoder is
obs -> 2h -> h -> 50 (transe_classic.py:10-16), its transition model has width h"""

EVAL_PROTOCOLS = ("fresh", "running")
"""per-update evaluation: ours (100 fresh copies, one episode each, the same seeds every time) or
the original's (:class:`RunningEvaluator`)"""
TRANSE_DATA = ("ours", "batch")
"""TransE's data: ours (negatives from a replay buffer, s' the true final observation) or the
original's (negatives from the minibatch's own s', s' the next episode's first observation at an
episode's end: ppo.py:85, transe_classic.py:92-94, rollout.py:174)"""
ENCODERS = ("ours", "as-coded")
"""encoder widths: ours obs -> 64 -> 64 -> 50, or the original's obs -> 2h -> h -> 50"""
AGGREGATIONS = ("per-action", "joint-max")
"""how the tree's root hears its children: our per-action graphs (the max over actions taken
after the processor, as in pretraining), or one graph aggregated with max
(``--neighbour_aggregation max``, arguments.py:15, into an executor pretrained with sum,
executor/arguments.py:12)"""


@dataclass(frozen=True)
class Protocol:
    """The as-coded differences that are not PPOConfig fields; the defaults are our protocol."""

    reset_each_rollout: bool = False
    """reset the training envs (not reseeded) before every rollout, dropping running episodes
    (rollout.py:159); ours continues them"""
    minibatch_count: int | None = None
    """read Table A.5.3's ``num_mini_batch`` as a count: minibatches of ``n // count`` transitions
    (rollout.py:112-119); None: ``PPOConfig.minibatch_size`` is a size"""
    eval_protocol: str = "fresh"
    """one of EVAL_PROTOCOLS"""
    baseline_transe: bool = False
    """the PPO baseline also trains a transition model with the TransE loss (ppo.py:79: for every
    agent with ``transe_loss_coef > 0``, 0.001 by default)"""
    transe_data: str = "ours"
    """one of TRANSE_DATA"""
    encoder: str = "ours"
    """one of ENCODERS"""
    aggregation: str = "per-action"
    """one of AGGREGATIONS (XLVIN agents only)"""

    def __post_init__(self):
        for name, allowed in (("eval_protocol", EVAL_PROTOCOLS), ("transe_data", TRANSE_DATA),
                              ("encoder", ENCODERS), ("aggregation", AGGREGATIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"Protocol.{name}={getattr(self, name)!r} is invalid: must be one of {allowed}")
        for name in ("reset_each_rollout", "baseline_transe"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Protocol.{name}={getattr(self, name)!r} is invalid: must be a bool")
        count = self.minibatch_count
        if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
            raise ValueError(f"Protocol.minibatch_count={count!r} is invalid: must be None or an int >= 1")

    def params(self) -> dict:
        """The protocol as a run's parameters (``Protocol(**params)`` rebuilds it)."""
        return dataclasses.asdict(self)


AS_CODED = Protocol(reset_each_rollout=True, eval_protocol="running", baseline_transe=True,
                    transe_data="batch", encoder="as-coded", aggregation="joint-max")
"""every non-PPO difference switched to the original's setting (``num_mini_batch`` stays a size,
as the code uses ``mini_batch_size``)"""


def transe_hidden(env_id: str) -> int:
    """The original's ``transe_hidden_dim`` for ``env_id`` (see TRANSE_HIDDEN)."""
    for prefix, width in TRANSE_HIDDEN.items():
        if env_id.startswith(prefix):
            return width
    raise ValueError(f"env_id={env_id!r} has no as-coded encoder width: must start with one of {list(TRANSE_HIDDEN)}")


# ---------------------------------------------------------------------------------- agents


@contextlib.contextmanager
def _seeded(seed: int, stream: int):
    """Torch's global generator seeded from (seed, stream) inside, restored outside."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(np.random.SeedSequence([seed, stream]).generate_state(1)[0]))
        yield


def as_coded_encoder_net(obs_dim: int, hidden: int, embedding_dim: int, seed: int) -> nn.Sequential:
    """The original's TransE encoder, obs -> 2h -> h -> k with ReLUs (transe_classic.py:10-16),
    initialised as ours are (orthogonal, ``layer_init``)."""
    from .agents import layer_init

    with _seeded(seed, 100):
        return nn.Sequential(layer_init(nn.Linear(obs_dim, 2 * hidden)), nn.ReLU(),
                             layer_init(nn.Linear(2 * hidden, hidden)), nn.ReLU(),
                             layer_init(nn.Linear(hidden, embedding_dim)))


def _transe_baseline_class():
    """PPOBaseline with XLVIN's transition model and TransE loss, no tree (built on first use)."""
    from .agents import PPOBaseline, ReplayBuffer, Transition, XLVIN

    class TransEBaseline(PPOBaseline):
        """The baseline as the original built it: the heads read z alone, but the encoder and a
        transition model also learn the TransE loss (the same methods as XLVIN's)."""

        def __init__(self, obs_dim, n_actions, *, hidden_dim, seed=0, **kwargs):
            super().__init__(obs_dim, n_actions, hidden_dim=hidden_dim, seed=seed, **kwargs)
            self.hinge = 1.0  # transe_classic.py:88 (hinge_loss=1.0)
            with _seeded(seed, 1):
                self.transition = Transition(self.encoder.net[-1].out_features, self.nvec, hidden_dim)
            self.replay = ReplayBuffer(obs_dim, 50_000, seed=seed)

        auxiliary_loss = XLVIN.auxiliary_loss
        _transe_and_z = XLVIN._transe_and_z
        on_rollout = XLVIN.on_rollout

    return TransEBaseline


def build_agent(name: str, env_id: str, env_kwargs: dict, protocol: Protocol, *, depth: int, seed: int):
    """Agent ``name`` ("ppo", "xlvin-r", "xlvin-b") for ``env_id``, with ``protocol``'s
    architecture switches: the encoder's widths, TransE on the baseline, max aggregation."""
    from .agents import make_agent
    from .experiments.table_4_2_1 import env_spaces

    obs_dim, nvec = env_spaces(env_id, env_kwargs)
    kwargs = {"hidden_dim": transe_hidden(env_id)} if protocol.encoder == "as-coded" else {}
    if name == "ppo" and protocol.baseline_transe:
        from .agents import HIDDEN_DIM

        agent = _transe_baseline_class()(obs_dim, nvec, hidden_dim=kwargs.get("hidden_dim", HIDDEN_DIM), seed=seed)
    else:
        agent = make_agent(name, obs_dim, nvec, depth=depth, seed=seed, **kwargs)
    if protocol.encoder == "as-coded":
        agent.encoder.net = as_coded_encoder_net(obs_dim, kwargs["hidden_dim"], agent.encoder.net[-1].out_features, seed)
    if protocol.aggregation == "joint-max":
        if not hasattr(agent, "executor"):
            raise ValueError(f"aggregation='joint-max' needs an XLVIN agent, got {name!r}")
        agent.executor.graphs = "joint"  # one graph of all children ...
        agent.executor.processor.aggregation = "max"  # ... aggregated with max, weights pretrained with sum
    return agent


# ---------------------------------------------------------------------------------- evaluation


class RunningEvaluator:
    """The original's per-update evaluation (classic_control.py:17-39, 153-160, 183-188).

    One vector env of ``n_envs`` copies, seeded once at creation like the training envs (seed +
    rank); each evaluation resets it without reseeding (so every evaluation sees new initial
    states) and steps all copies until at least ``n_episodes`` episodes have finished: the
    mean is over those, 100 to 100 + n_envs - 1 of them, the short ones first.
    """

    def __init__(self, env_id: str, n_envs: int, seed: int, n_episodes: int, *, greedy: bool,
                 env_kwargs: dict | None = None, normalise=None):
        from .envs import BATCHED_ENVS, make_vector_env

        if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
            raise ValueError(f"n_episodes={n_episodes!r} is invalid: must be an int >= 1")
        mode = "vector_entry_point" if env_id in BATCHED_ENVS else "sync"
        self.envs = make_vector_env(env_id, n_envs, vectorization_mode=mode, **(env_kwargs or {}))
        self._seed = seed  # the first reset seeds the copies (as ``env.seed`` before it did), later ones do not
        self.n_episodes, self.greedy, self.normalise = n_episodes, greedy, normalise

    @torch.no_grad()
    def __call__(self, agent) -> float:
        device = next(agent.parameters()).device
        obs, _ = self.envs.reset(seed=self._seed)
        self._seed = None
        running = np.zeros(self.envs.num_envs)
        returns: list[float] = []
        while len(returns) < self.n_episodes:
            x = obs if self.normalise is None else self.normalise(obs)
            with torch.inference_mode():
                dist, _ = agent.policy_and_value(torch.as_tensor(x, dtype=torch.float32, device=device))
                action = (dist.mode if self.greedy else dist.sample()).cpu().numpy()
            obs, reward, terminated, truncated, _ = self.envs.step(action)
            running += reward
            done = terminated | truncated
            returns.extend(running[done].tolist())
            running[done] = 0.0
        return float(np.mean(returns))

    def close(self):
        self.envs.close()


# ---------------------------------------------------------------------------------- training


def _next_obs_after_reset(rollout, last_obs) -> torch.Tensor:
    """(T, N, ...) the observation after each step as the original stored it: at an episode's end
    the next episode's first observation, not the final one."""
    following = torch.cat([rollout.obs[1:], torch.as_tensor(np.asarray(last_obs), dtype=rollout.obs.dtype)[None]])
    done = (rollout.terminated | rollout.truncated).view(*rollout.terminated.shape, *[1] * (rollout.obs.dim() - 2))
    return torch.where(done, following, rollout.next_obs)


def train_as_coded(agent, env_id, config, protocol: Protocol, *, seed, eval_episodes=100, eval_greedy=True,
                   env_kwargs=None, threads=1):
    """:func:`cnaplib.ppo.train` with ``protocol``'s switches, evaluating after every update.

    With ``Protocol()`` this is ``train(..., eval_every_update=True)``, the same numbers bit for
    bit. The final metric is ours in every case: ``eval_episodes`` fresh test episodes.
    """
    from .ppo import TrainingRun, collect_rollout, make_batch, ppo_update
    from .threads import torch_threads

    run = TrainingRun.start(agent, env_id, config, seed=seed, env_kwargs=env_kwargs)
    log, losses = run.log, run.losses
    # The original draws TransE's negatives from the minibatch: no replay buffer to fill
    on_rollout = getattr(agent, "on_rollout", None) if protocol.transe_data == "ours" else None
    running = None
    if protocol.eval_protocol == "running":  # seeded like the training envs (seed + rank)
        running = RunningEvaluator(env_id, config.n_envs, run.train_seed, eval_episodes, greedy=eval_greedy,
                                   env_kwargs=run.env_kwargs, normalise=run.normalise)
    n_updates = config.n_rollouts * config.updates_per_rollout
    with torch_threads(threads):
        for r in range(config.n_rollouts):
            if protocol.reset_each_rollout and r > 0:
                run.obs, _ = run.envs.reset()  # not reseeded; the running episodes are dropped, as uncounted
                log._return[:], log._length[:] = 0.0, 0
            rollout, run.obs = collect_rollout(agent, run.envs, run.obs, log, steps=config.steps_per_rollout,
                                               episodes=config.episodes_per_rollout)
            batch = make_batch(rollout, config)
            if protocol.transe_data == "batch":
                batch["next_obs"] = _next_obs_after_reset(rollout, run.obs).flatten(0, 1)
            if on_rollout is not None:
                on_rollout(batch["obs"], batch["actions"], batch["next_obs"])
            update_config = config
            if protocol.minibatch_count is not None:
                size = max(1, len(batch["advantages"]) // protocol.minibatch_count)
                update_config = dataclasses.replace(config, minibatch_size=size)
            for _ in range(config.updates_per_rollout):
                if config.lr_decay:
                    run.optimizer.param_groups[0]["lr"] = config.lr * (1 - len(losses) / n_updates)
                losses.append(ppo_update(agent, run.optimizer, batch, update_config, generator=run.generator))
                if running is None:
                    run.evaluate_now(agent, eval_episodes, greedy=eval_greedy)
                else:
                    t = time.perf_counter()
                    run.eval_means.append(running(agent))
                    run.eval_steps.append(log.steps)
                    run.eval_time += time.perf_counter() - t
        run.envs.close()
        if running is not None:
            running.close()
        return run.finish(agent, eval_episodes, greedy=eval_greedy)


def run_record(p: dict) -> dict:
    """Train and evaluate the run described by parameters ``p`` (see cnaplib.experiments.as_coded);
    the result record holds the training curves and both metrics."""
    from .ppo import PPOConfig

    protocol = Protocol(**p["protocol"])
    torch.manual_seed(p["seed"])
    agent = build_agent(p["agent"], p["env_id"], p["env_kwargs"], protocol, depth=p["depth"], seed=p["seed"])
    result = train_as_coded(agent, p["env_id"], PPOConfig(**p["ppo"]), protocol, seed=p["seed"],
                            eval_episodes=p["eval_episodes"], eval_greedy=p["eval_greedy"], env_kwargs=p["env_kwargs"])
    record = result.to_dict()
    gradient_steps = [u for u in record.pop("losses") if not np.isnan(u["policy"])]
    return {
        "train": record,
        "best-during-training": result.best,
        "final": result.final,
        "n_parameters": sum(q.numel() for q in agent.parameters() if q.requires_grad),
        "updates_with_gradient_steps": len(gradient_steps),
    }
