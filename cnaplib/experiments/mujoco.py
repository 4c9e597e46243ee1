"""Figures 4.4.2-4.4.4: CNAP with neighbour sampling on MuJoCo (section 4.4, appendix A.4.3).

Three experiments, one per figure, declared by :func:`mujoco_experiment`:

* ``figure-4.4.2``, Swimmer-v5 (D = 2, 121 joint actions): the PPO baseline, Expand-All, the four
  samplers of the dissertation, Uniform as a control, and the two learnt samplers untrained (the
  original code's behaviour: their heads get no gradient) as an ablation;
* ``figure-4.4.3``, HalfCheetah-v5 (D = 6): PPO and the four samplers;
* ``figure-4.4.4``, Humanoid-v5 and HumanoidStandup-v5 (D = 17): PPO, Manual-Gaussian, Reuse-Policy.

Every one also has Stable-Baselines3's Gaussian PPO (defaults, observations and rewards
normalised as rl-zoo does for MuJoCo) at the same step budget, as a reference row.

Actions are discretised at N = 11 bins per dimension with the original code's ``linspace`` layout
(:mod:`cnaplib.envs.mujoco`); our agents train with PPO as the original code ran it on MuJoCo
(:meth:`cnaplib.ppo.PPOConfig.mujoco`): encoder, transition and executor 64 wide, K = 10
children per node, one message-passing step. At the full budget, CNAP-R's rollouts plan through
the compiled planner (:meth:`cnaplib.agents.CNAP.compile_planning`; the quick budget stays eager,
its runs are too short to earn the compile time). The ``full`` budget is 1,000,000 environment steps
per run (the usual MuJoCo benchmark length; the original code's default is 10 million), 5 seeds.

Each run records:

* the **learning curve**: after every rollout, the mean return of the last 100 finished training
  episodes (in the environment's own reward units), against environment steps, as the
  original code logged it; ``best-during-training`` is its largest value;
* ``final``: the final policy (greedy: each dimension's most likely bin) on 100 fresh test
  episodes, run batched, observations normalised with the training statistics frozen;
* for seed 0, the trained agent and its normaliser (``saved_agent``: tensors as base64 of their
  raw bytes, so the record stays JSON, travels from a Ray worker like any result and loads
  without unpickling anything), which chapter 7 renders.
"""

from __future__ import annotations

import base64
import functools
import time

import numpy as np
import torch

from .registry import Experiment, RunSpec, slug

FIGURES = {
    "figure-4.4.2": ("Swimmer-v5",),
    "figure-4.4.3": ("HalfCheetah-v5",),
    "figure-4.4.4": ("Humanoid-v5", "HumanoidStandup-v5"),
}
"""experiment -> its environments"""

ROWS = {
    "figure-4.4.2": ("ppo", "sb3-ppo", "expand-all", "manual-gaussian", "learnt-gaussian", "reuse-policy",
                     "learnt-sampling", "uniform", "learnt-gaussian-untrained", "learnt-sampling-untrained"),
    "figure-4.4.3": ("ppo", "sb3-ppo", "manual-gaussian", "learnt-gaussian", "reuse-policy", "learnt-sampling"),
    "figure-4.4.4": ("ppo", "sb3-ppo", "manual-gaussian", "reuse-policy"),
}
"""experiment -> its rows: an agent, or CNAP-R with a sampler (``-untrained``: no sampler loss)"""

N_BINS = 11
"""bins per action dimension (footnote of section 4.4.1)"""
BIN_LAYOUT = "linspace"
"""the original code's bins, ``linspace(low, high, N)`` (see :mod:`cnaplib.envs.mujoco`)"""
K = 10
"""children per node (the original code's default)"""
DEPTH = 1
"""message-passing steps"""
WIDTH = 64
"""encoder, transition and executor widths (the original's MuJoCo settings)"""
TOTAL_STEPS = {"quick": 1024, "full": 1_000_000}
"""environment steps per run"""
QUICK_ROLLOUT = 512
"""the quick budget's rollouts are 512 steps (two updates), the full budget's 2048"""
SEEDS = {"quick": (0,), "full": (0, 1, 2, 3, 4)}
EVAL_EPISODES = {"quick": 2, "full": 100}
"""test episodes of the final evaluation"""
SAVED_SEEDS = (0,)
"""the seeds whose trained agent the record keeps (chapter 7)"""
CURVE_WINDOW = 100
"""the learning curve averages the last 100 finished training episodes"""


def agent_of(row: str) -> tuple[str, str | None, bool]:
    """row -> (cnaplib.agents name or 'sb3-ppo', sampler or None, train the sampler)."""
    if row in ("ppo", "sb3-ppo"):
        return row, None, False
    sampler = row.removesuffix("-untrained")
    return "cnap-r", sampler, not row.endswith("-untrained")


def run_id(row: str, env: str, seed: int) -> str:
    """'manual-gaussian-HalfCheetah-v5-seed0'."""
    return f"{row}-{slug(env)}-seed{seed}"


def ppo_config(budget: str):
    """PPOConfig.mujoco at this budget's step count (quick: 512-step rollouts)."""
    from ..ppo import PPOConfig

    extra = {"steps_per_rollout": QUICK_ROLLOUT} if budget == "quick" else {}
    return PPOConfig.mujoco(TOTAL_STEPS[budget], **extra)


def _runs(name: str, budget: str) -> list[RunSpec]:
    from ..agents import AGENTS
    from ..weights import pretrained_info

    config = ppo_config(budget).params()
    runs = []
    for env in FIGURES[name]:
        for row in ROWS[name]:
            agent, sampler, train_sampler = agent_of(row)
            executor = AGENTS.get(agent)
            for seed in SEEDS[budget]:
                params = {
                    "row": row, "agent": agent, "env": env, "seed": seed,
                    "n_bins": N_BINS, "bins": BIN_LAYOUT, "width": WIDTH,
                    "total_steps": TOTAL_STEPS[budget], "eval_episodes": EVAL_EPISODES[budget],
                    "save_agent": seed in SAVED_SEEDS,
                }
                if agent == "sb3-ppo":
                    params["sb3"] = {"policy": "MlpPolicy", "defaults": True, "normalise": True, "gamma": 0.99}
                else:
                    params["ppo"] = config
                if agent == "cnap-r":
                    params.update(sampler=sampler, train_sampler=train_sampler, n_neighbours=K, depth=DEPTH,
                                  executor=executor, executor_sha256=pretrained_info(executor)["sha256"],
                                  compile_planning=budget == "full" and sampler != "expand-all")
                runs.append(RunSpec(name, run_id(row, env, seed), params))
    return runs


def learning_curve(returns, end_steps, at_steps, window: int = CURVE_WINDOW) -> list[float | None]:
    """At each of ``at_steps``, the mean of the last ``window`` returns of episodes finished by
    then (None before the first). ``returns`` and ``end_steps`` in the order episodes finished."""
    returns, end_steps = np.asarray(returns, float), np.asarray(end_steps)
    out = []
    for step in at_steps:
        n = int(np.searchsorted(end_steps, step, side="right"))
        out.append(float(returns[max(0, n - window):n].mean()) if n else None)
    return out


def encode_tensors(state: dict) -> dict:
    """A state dict as JSON: each tensor ``{"dtype", "shape", "base64"}`` of its raw bytes."""
    out = {}
    for key, value in state.items():
        if torch.is_tensor(value):
            array = value.detach().cpu().contiguous().numpy()
            out[key] = {"dtype": str(array.dtype), "shape": list(array.shape), "base64": base64.b64encode(array.tobytes()).decode()}
        else:
            out[key] = value
    return out


def decode_tensors(state: dict) -> dict:
    """:func:`encode_tensors` undone: tensors back from their bytes, other values as they are."""
    out = {}
    for key, value in state.items():
        if isinstance(value, dict) and set(value) == {"dtype", "shape", "base64"}:
            array = np.frombuffer(base64.b64decode(value["base64"]), dtype=value["dtype"]).reshape(value["shape"])
            out[key] = torch.from_numpy(array.copy())
        else:
            out[key] = value
    return out


def build_agent(p: dict):
    """The untrained agent of run parameters ``p``, and its environment id and kwargs."""
    from ..agents import make_agent
    from ..envs import DISCRETISED_MUJOCO_IDS
    from .table_4_2_1 import env_spaces

    env_id = DISCRETISED_MUJOCO_IDS[p["env"]]
    env_kwargs = {"n_bins": p["n_bins"], "bins": p["bins"]}
    obs_dim, nvec = env_spaces(env_id, env_kwargs)
    kwargs = dict(embedding_dim=p["width"], hidden_dim=p["width"], seed=p["seed"])
    if p["agent"] == "cnap-r":
        kwargs.update(depth=p["depth"], sampler=p["sampler"], n_neighbours=p["n_neighbours"], train_sampler=p["train_sampler"])
    torch.manual_seed(p["seed"])
    return make_agent(p["agent"], obs_dim, nvec, **kwargs), env_id, env_kwargs


def load_trained(result: dict):
    """(agent, normaliser, env id, env kwargs) of a stored result that saved its agent."""
    from ..envs import Normaliser

    if "saved_agent" not in result:
        raise ValueError(f"run {result['spec']['run_id']} kept no agent: only seeds {SAVED_SEEDS} do")
    p = result["spec"]["params"]
    agent, env_id, env_kwargs = build_agent(p)
    saved = result["saved_agent"]
    agent.load_state_dict(decode_tensors(saved["agent"]))
    normaliser_state = decode_tensors(saved["normaliser"])
    normaliser = Normaliser(tuple(normaliser_state["obs_mean"].shape) if "obs_mean" in normaliser_state else (agent.obs_dim,), 1)
    normaliser.load_state_dict(normaliser_state)
    normaliser.frozen = True
    return agent.eval(), normaliser, env_id, env_kwargs


def _record(returns, end_steps, total_steps, rollout_steps, final, seconds, extra) -> dict:
    at = list(range(rollout_steps, total_steps + 1, rollout_steps))
    curve = learning_curve(returns, end_steps, at)
    seen = [c for c in curve if c is not None]
    return {
        "curve": {"steps": at, "mean_return": curve},
        "train": {"episode_returns": [float(r) for r in returns], "episode_end_steps": [int(s) for s in end_steps],
                  "total_steps": int(total_steps)},
        "best-during-training": max(seen) if seen else None,
        "final": float(final),
        "train_seconds": seconds,
        **extra,
    }


def _execute(run: RunSpec) -> dict:
    p = run.params
    return _execute_sb3(p) if p["agent"] == "sb3-ppo" else _execute_ours(p)


def _execute_ours(p: dict) -> dict:
    from .. import checkpoints
    from ..envs import Normaliser
    from ..ppo import PPOConfig, train

    agent, env_id, env_kwargs = build_agent(p)
    if p.get("compile_planning"):  # rollouts' single observations through the compiled planner
        agent.compile_planning()
    config = PPOConfig(**p["ppo"])
    normaliser = Normaliser((agent.obs_dim,), config.n_envs, config.gamma)
    start = time.perf_counter()
    result = train(agent, env_id, config, seed=p["seed"], eval_episodes=p["eval_episodes"], eval_greedy=True,
                   progress=False, env_kwargs=env_kwargs, normaliser=normaliser, checkpoint=checkpoints.current())
    extra = {"n_parameters": sum(q.numel() for q in agent.parameters() if q.requires_grad),
             "eval_seconds": result.eval_time_s}
    if p["save_agent"]:
        extra["saved_agent"] = {"agent": encode_tensors(agent.state_dict()), "normaliser": encode_tensors(normaliser.state_dict())}
    # this process's time, or, for a run resumed from a checkpoint, its training time over every process
    seconds = max(time.perf_counter() - start, result.wall_time_s)
    return _record(result.episode_returns, result.episode_end_steps, result.total_steps,
                   config.steps_per_rollout * config.n_envs, result.final, seconds, extra)


def _execute_sb3(p: dict) -> dict:
    """Stable-Baselines3's PPO, its defaults (2048-step rollouts, 10 epochs of 64, GAE 0.95, a
    Gaussian policy) with VecNormalize, on the continuous environment."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from ..devices import current_device
    from ..ppo import evaluate, run_seeds, torch_threads
    from .ppo_reference import SB3Agent

    class Episodes(BaseCallback):  # every finished episode's return (Monitor's, raw rewards)
        def __init__(self):
            super().__init__()
            self.returns, self.end_steps = [], []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
                    self.end_steps.append(int(self.num_timesteps))
            return True

    seed, total = p["seed"], p["total_steps"]
    start = time.perf_counter()
    with torch_threads(1):
        venv = VecNormalize(make_vec_env(lambda: gym.make(p["env"]), n_envs=1, seed=run_seeds(seed)[0]), gamma=p["sb3"]["gamma"])
        n_steps = 2048 if total >= 2048 else QUICK_ROLLOUT
        model = PPO("MlpPolicy", venv, n_steps=n_steps, seed=seed, device=current_device(), verbose=0)
        episodes = Episodes()
        model.learn(total_timesteps=total, callback=episodes)
        venv.training = False
        train_seconds = time.perf_counter() - start
        box = venv.action_space
        final = evaluate(ClippedMode(SB3Agent(model), box.low, box.high), p["env"], p["eval_episodes"],
                         seed=run_seeds(seed)[2], normalise=venv.normalize_obs)
    return _record(episodes.returns, episodes.end_steps, int(model.num_timesteps), n_steps, final,
                   time.perf_counter() - start, {"train_seconds_without_eval": train_seconds})


class ClippedMode(torch.nn.Module):
    """A Gaussian policy's mode clipped to the action box, as SB3's ``predict`` acts (MuJoCo's
    control cost would otherwise charge for force it never applies)."""

    def __init__(self, agent, low, high):
        super().__init__()
        self.agent = agent
        self.register_buffer("low", torch.as_tensor(low))
        self.register_buffer("high", torch.as_tensor(high))

    def policy_and_value(self, obs):
        dist, value = self.agent.policy_and_value(obs)
        return _Mode(torch.maximum(torch.minimum(dist.mean, self.high), self.low)), value


class _Mode:
    def __init__(self, mode):
        self.mode = mode


RESULT_KEYS = ("final", "best-during-training", "curve.steps", "curve.mean_return", "train.episode_returns")
"""what the reports and chapters read"""


def mujoco_experiment(name: str) -> Experiment:
    envs = " and ".join(FIGURES[name])
    return Experiment(
        name, (name, "table-4.4"), functools.partial(_runs, name), _execute,
        f"discretised PPO, CNAP-R with neighbour samplers and SB3's PPO on {envs}",
        result_keys=RESULT_KEYS,
    )
