"""Figure 4.2.2: does XLVIN's executor compute something like V*? (sections 4.2.2 and 4.2.3)

Only an environment whose MDP we can write down can answer this; the maze (:mod:`cnaplib.envs.maze`)
is one. An XLVIN-R agent is trained by **curriculum** (section 4.2.2): PPO on the training mazes of
the easiest level, moving on to the next level once its greedy policy solves more than 95% of that
level's training mazes (or once the level's update budget is spent: the run records which). A
copy of the agent is kept after each level. For each copy we measure

* (a) how well a **linear** function of its Encoder output ``z(s)`` and of its Executor output
  ``X(s)`` predicts ``V*(s)``, over the cells of mazes: R-squared, fitted on the cells of training
  mazes and scored on the cells of held-out mazes (the dissertation's reading: Encoder about 0.85,
  Executor about 1.0);
* (b) its success rate on held-out mazes of every level (generalisation, section 4.2.3).
* (c) diagnostics the R-squared argument needs (:func:`r2_diagnostics`): the same fit on [z, X]
  jointly and on the value head's own output, and each against ``V^pi`` of the agent's own greedy
  policy as well as against V*. Results made before (c) existed lack its keys;
  :func:`diagnostics` shows them as not measured.

The untrained agent is measured too, as level 0: what the random features already explain.

The mazes are drawn by :func:`cnaplib.envs.generate_levels`, not read from the
value-iteration-networks file the dissertation used (``load_vin_mazes`` reads that file where a
user has it; the project never downloads it).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from ..envs import MAZE_ENV_ID, Maze, generate_levels, make_vector_env, maze_values, play_mazes
from .registry import Experiment, RunSpec
from ..threads import torch_threads

AGENT = "xlvin-r"
"""section 4.2.2 tests XLVIN-R; its executor was pretrained on MDPs with 8 actions, the maze's moves.
Its Encoder here is convolutional (:class:`cnaplib.agents.ConvEncoder`), as the observation is an
image: in our trial runs chapter 3's MLP on the flattened grid memorised its training mazes and
solved few fresh ones. The full budget keeps one such run, ``xlvin-r-mlp-seed0``, to show it."""


@dataclass
class CurriculumConfig:
    """The maze curriculum of section 4.2.2 and the PPO budget of each level."""

    levels: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """difficulty levels (shortest-path lengths), trained in this order"""
    n_train: int = 500
    """training mazes per level"""
    n_test: int = 100
    """held-out test mazes per level"""
    threshold: float = 0.95
    """advance once the greedy policy solves more than this fraction of the level's training mazes"""
    max_updates: int = 150
    """PPO updates at most per level; then the curriculum advances anyway (recorded)"""
    check_every: int = 10
    """PPO updates between two success checks on the training mazes"""
    check_mazes: int = 200
    """training mazes a success check plays (the level's first ones): the 95% rule is judged on them"""
    n_envs: int = 8
    """parallel training environments"""
    steps_per_rollout: int = 64
    """steps of every environment per rollout (one PPO update each)"""
    ppo_epochs: int = 4
    """passes over a rollout's batch"""
    depth: int = 1
    """executor steps (tree depth)"""
    r2_mazes: int = 20
    """mazes per level whose cells fit (training split) and score (test split) the R-squared"""
    maze_seed: int = 2026
    """seed of the maze generator; the test mazes use maze_seed + 1"""

    def __post_init__(self):
        levels = tuple(int(x) for x in self.levels)
        if not levels or any(b <= a for a, b in zip(levels, levels[1:])) or levels[0] < 1:
            raise ValueError(f"CurriculumConfig.levels must be increasing positive levels, got {self.levels!r}")
        self.levels = levels
        if not 0 < self.threshold < 1:
            raise ValueError(f"CurriculumConfig.threshold must lie in (0, 1), got {self.threshold!r}")
        for name in ("n_train", "n_test", "max_updates", "check_every", "check_mazes", "n_envs", "steps_per_rollout", "ppo_epochs", "depth", "r2_mazes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"CurriculumConfig.{name} must be a positive integer, got {value!r}")
        if self.r2_mazes > min(self.n_train, self.n_test):
            raise ValueError(f"CurriculumConfig.r2_mazes={self.r2_mazes} must not exceed n_train and n_test ({self.n_train}, {self.n_test})")

    def ppo(self):
        """The PPOConfig of every level: Table A.5.3's hyperparameters, this budget."""
        from ..ppo import PPOConfig

        return PPOConfig(n_envs=self.n_envs, n_rollouts=self.max_updates, episodes_per_rollout=None,
                         steps_per_rollout=self.steps_per_rollout, ppo_epochs=self.ppo_epochs)


BUDGET_CONFIGS = {
    "quick": CurriculumConfig(levels=(1, 2), n_train=100, n_test=20, max_updates=10, check_every=5, check_mazes=50, r2_mazes=10),
    "full": CurriculumConfig(),
}
SEEDS = {"quick": (0,), "full": (0, 1)}
"""the dissertation does not say how many seeds Figure 4.2.2 used; two fit our CPU budget (22 min each here)"""
MLP_SEEDS = {"quick": (), "full": (0,)}
"""runs with chapter 3's MLP encoder instead, for comparison (not in the figure)"""


def run_name(encoder: str, seed: int) -> str:
    """'xlvin-r-seed0' (the figure's convolutional runs) or 'xlvin-r-mlp-seed0'."""
    return f"{AGENT}-seed{seed}" if encoder == "conv" else f"{AGENT}-{encoder}-seed{seed}"


def maze_sets(config: CurriculumConfig) -> tuple[dict[int, list[Maze]], dict[int, list[Maze]]]:
    """(training, test) mazes by level; no test maze equals a training maze."""
    train = generate_levels(config.n_train, config.levels, seed=config.maze_seed)
    test_pool = generate_levels(2 * config.n_test, config.levels, seed=config.maze_seed + 1)
    test = {}
    for level, pool in test_pool.items():
        seen = set(train[level])
        fresh = [m for m in pool if m not in seen]
        if len(fresh) < config.n_test:
            raise ValueError(f"level {level}: only {len(fresh)} test mazes differ from the training mazes; lower n_test")
        test[level] = fresh[: config.n_test]
    return train, test


# --------------------------------------------------------------------------------------------
# Training by curriculum
# --------------------------------------------------------------------------------------------


def greedy_policy_of(agent):
    """A ``play_mazes`` policy: the agent's most likely action for each observation."""

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        dist, _ = agent.policy_and_value(torch.as_tensor(obs))
        return dist.mode.cpu().numpy()

    return policy


def success_rate(agent, mazes: list[Maze]) -> float:
    """Fraction of ``mazes`` the agent's greedy policy solves from their start."""
    was_training = agent.training
    agent.eval()
    try:
        return float(play_mazes(greedy_policy_of(agent), mazes)[0].mean())
    finally:
        agent.train(was_training)


@dataclass
class LevelRecord:
    """What training at one level of the curriculum did."""

    level: int
    updates: int
    """PPO updates spent at this level"""
    train_success: float
    """greedy success on the level's (checked) training mazes when the curriculum moved on"""
    passed: bool
    """whether that beat the threshold (else the update budget ran out)"""
    seconds: float
    success_curve: list[float]
    """success on the training mazes at every check"""


def train_curriculum(agent, train: dict[int, list[Maze]], config: CurriculumConfig, *, seed: int,
                     progress: bool = False) -> tuple[list[LevelRecord], list[dict]]:
    """Train ``agent`` level by level; returns the records and a state-dict copy after each level."""
    from ..ppo import EpisodeLog, collect_rollout, make_batch, make_optimizer, ppo_update

    ppo_config = config.ppo()
    optimizer = make_optimizer(agent, ppo_config.lr)
    generator = torch.Generator().manual_seed(seed)
    records, snapshots = [], []
    for level in tqdm(config.levels, desc=f"curriculum seed {seed}", disable=not progress):
        start = time.perf_counter()
        envs = make_vector_env(MAZE_ENV_ID, config.n_envs, mazes=train[level])  # SAME_STEP autoreset
        obs, _ = envs.reset(seed=seed * 10_000 + level * 100)
        log, updates = EpisodeLog(config.n_envs), 0
        checked = train[level][: config.check_mazes]
        curve = [success_rate(agent, checked)]
        while curve[-1] <= config.threshold and updates < config.max_updates:
            rollout, obs = collect_rollout(agent, envs, obs, log, steps=config.steps_per_rollout)
            batch = make_batch(rollout, ppo_config)
            agent.on_rollout(batch["obs"], batch["actions"], batch["next_obs"])
            ppo_update(agent, optimizer, batch, ppo_config, generator=generator)
            updates += 1
            if updates % config.check_every == 0 or updates == config.max_updates:
                curve.append(success_rate(agent, checked))
        envs.close()
        records.append(LevelRecord(level, updates, curve[-1], curve[-1] > config.threshold,
                                   time.perf_counter() - start, curve))
        snapshots.append(copy.deepcopy(agent.state_dict()))
    return records, snapshots


# --------------------------------------------------------------------------------------------
# What the embeddings know: R-squared of a linear fit against V*
# --------------------------------------------------------------------------------------------


def maze_cells(mazes: list[Maze], gamma: float = 0.99) -> dict[str, np.ndarray]:
    """The observation and ``V*`` of every cell of every maze from which the goal can be reached,
    goal excluded: the states an episode can visit (walled-off roads cannot be). The same for
    every agent, so computed once per set of mazes."""
    obs, values = [], []
    for maze in mazes:
        v = maze_values(maze, gamma)
        for cell in map(tuple, np.argwhere(maze.goal_distances > 0)):
            obs.append(maze.to_observation(cell))
            values.append(v[cell])
    return {"obs": np.stack(obs), "v": np.asarray(values)}


@torch.no_grad()
def embed_cells(agent, cells: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``z`` (Encoder) and ``X`` (Executor) of the agent at the cells of :func:`maze_cells`, with their ``V*``."""
    z = agent.encoder(torch.as_tensor(cells["obs"]))
    return {"z": z.numpy(), "X": agent.plan(z).numpy(), "v": cells["v"]}


def cell_dataset(agent, mazes: list[Maze], gamma: float = 0.99) -> dict[str, np.ndarray]:
    """``z``, ``X`` and ``V*`` of the agent at every reachable cell of every maze (see :func:`maze_cells`)."""
    return embed_cells(agent, maze_cells(mazes, gamma))


def linear_r2(features_fit, target_fit, features_score, target_score) -> float:
    """R-squared on the scoring set of the least-squares affine fit on the fitting set."""
    design = np.hstack([features_fit, np.ones((len(features_fit), 1))])
    coef, *_ = np.linalg.lstsq(design, target_fit, rcond=None)
    pred = np.hstack([features_score, np.ones((len(features_score), 1))]) @ coef
    residual = np.sum((target_score - pred) ** 2)
    total = np.sum((target_score - target_score.mean()) ** 2)
    return float(1 - residual / total)


def r2_scores(agent, fit_cells: dict[str, np.ndarray], score_cells: dict[str, np.ndarray]) -> dict[str, float]:
    """R-squared of V* from z (Encoder) and from X (Executor), fitted on ``fit_cells`` and scored on
    ``score_cells`` (both from :func:`maze_cells`): held-out, and in-sample on the fitting cells."""
    fit, score = embed_cells(agent, fit_cells), embed_cells(agent, score_cells)
    out = {}
    for name, key in (("encoder", "z"), ("executor", "X")):
        out[name] = linear_r2(fit[key], fit["v"], score[key], score["v"])
        out[f"{name}_in_sample"] = linear_r2(fit[key], fit["v"], fit[key], fit["v"])
    out["n_fit_cells"], out["n_score_cells"] = int(len(fit["v"])), int(len(score["v"]))
    return out


def greedy_policy_values(agent, mazes: list[Maze], gamma: float = 0.99) -> np.ndarray:
    """``V^pi`` of the agent's own greedy policy at the cells of :func:`maze_cells`, in its order.

    The policy is read at every road cell of every maze (one batched forward pass), and its exact
    value on the maze's MDP (:func:`cnaplib.envs.maze_mdp`, which leaves the revisit rule out) is
    :func:`cnaplib.mdp.policy_values`; the absorbing terminal state takes action 0 (any is the same).
    """
    from ..envs import maze_mdp
    from ..mdp import policy_values

    mdps = [maze_mdp(maze, gamma) for maze in mazes]
    obs = np.stack([maze.to_observation(tuple(c)) for maze, mm in zip(mazes, mdps) for c in mm.cells])
    with torch.no_grad():
        actions = agent.policy_and_value(torch.as_tensor(obs))[0].mode.cpu().numpy()
    values, start = [], 0
    for maze, mm in zip(mazes, mdps):
        policy = np.append(actions[start : start + len(mm.cells)], 0)
        start += len(mm.cells)
        grid = mm.to_grid(policy_values(mm.mdp, policy))
        values.extend(grid[cell] for cell in map(tuple, np.argwhere(maze.goal_distances > 0)))
    return np.asarray(values)


def _r2(features_fit, target_fit, features_score, target_score) -> float | None:
    """:func:`linear_r2`, or None where the scored target is constant (R-squared undefined)."""
    if np.ptp(target_score) == 0:
        return None
    return linear_r2(features_fit, target_fit, features_score, target_score)


def _raw_r2(prediction, target) -> float | None:
    """R-squared of ``prediction`` as it stands (no fit): 1 - SSE / SST; None for a constant target."""
    total = np.sum((target - target.mean()) ** 2)
    return None if total == 0 else float(1 - np.sum((target - prediction) ** 2) / total)


DIAGNOSTIC_FEATURES = ("encoder", "executor", "joint", "value_head")
"""what the diagnostics fit: z, X, [z, X] jointly, and the value head's own output v(s)"""
TARGETS = {"v_star": "V*", "v_pi": "V^pi of its greedy policy"}
"""what they are fitted to"""


@torch.no_grad()
def r2_diagnostics(agent, fit_mazes: list[Maze], score_mazes: list[Maze], fit_cells: dict[str, np.ndarray],
                   score_cells: dict[str, np.ndarray]) -> dict[str, float | None]:
    """The R-squared the argument of section 4.2.2 needs beyond :func:`r2_scores` (issue 13).

    For each target, V* and ``V^pi`` of the agent's own greedy policy (:func:`greedy_policy_values`),
    the held-out and in-sample R-squared of an affine fit on z, X, [z, X] jointly and the value
    head's output (keys ``<features>_<target>`` and ``..._in_sample``), and the value head's
    output scored as it stands, with no fit (``value_head_raw_<target>``). ``fit_cells`` and
    ``score_cells`` come from :func:`maze_cells` of ``fit_mazes`` and ``score_mazes``. Also the
    mean of ``V* - V^pi`` over the scored cells (``v_pi_gap``): how far the policy is from optimal.
    """
    out = {}
    data = {}
    for split, mazes, cells in (("fit", fit_mazes, fit_cells), ("score", score_mazes, score_cells)):
        e = embed_cells(agent, cells)
        value = agent.value(agent.features(torch.as_tensor(e["z"]))).squeeze(-1).numpy()
        data[split] = {
            "features": {"encoder": e["z"], "executor": e["X"], "joint": np.hstack([e["z"], e["X"]]), "value_head": value[:, None]},
            "v_star": e["v"],
            "v_pi": greedy_policy_values(agent, mazes),
        }
    fit, score = data["fit"], data["score"]
    for target in TARGETS:
        for name in DIAGNOSTIC_FEATURES:
            out[f"{name}_{target}"] = _r2(fit["features"][name], fit[target], score["features"][name], score[target])
            out[f"{name}_{target}_in_sample"] = _r2(fit["features"][name], fit[target], fit["features"][name], fit[target])
        out[f"value_head_raw_{target}"] = _raw_r2(score["features"]["value_head"][:, 0], score[target])
    out["v_pi_gap"] = float(np.mean(score["v_star"] - score["v_pi"]))
    return out


def diagnostics(budget: str | None = None, results_dir=None):
    """The diagnostics of :func:`r2_diagnostics` from the stored runs of the figure's agent: one line
    per (seed, model, target, features, cells) with its R-squared, NaN where a run did not measure
    it (results made before the diagnostics existed)."""
    import pandas as pd

    from ..figures import available_budget
    from .store import RESULTS_DIR, load_results

    results_dir = RESULTS_DIR if results_dir is None else results_dir
    budget = available_budget("figure-4.2.2", results_dir) if budget is None else budget
    results = {k: r for k, r in load_results("figure-4.2.2", budget, results_dir).items()
               if r["spec"]["params"].get("encoder", "conv") == "conv"}
    lines = []
    for result in results.values():
        for model in result["models"]:
            r2 = model["r2"]
            for target in TARGETS:
                for name in (*DIAGNOSTIC_FEATURES, "value_head_raw"):
                    for cells, suffix in (("held-out mazes", ""), ("fitting mazes", "_in_sample")):
                        if name == "value_head_raw" and suffix:
                            continue
                        key = f"{name}_{target}{suffix}"
                        if target == "v_star" and name in ("encoder", "executor"):
                            key = f"{name}{suffix}"  # r2_scores' own keys, measured by every run
                        value = r2.get(key)
                        lines.append({"seed": result["spec"]["params"]["seed"], "trained_up_to": model["trained_up_to"],
                                      "target": target, "features": name, "cells": cells,
                                      "r2": np.nan if value is None else float(value)})
    df = pd.DataFrame(lines, columns=["seed", "trained_up_to", "target", "features", "cells", "r2"])
    df.attrs.update(budget=budget, n_seeds=len(results),
                    measured=bool(len(df)) and bool(df[df.target == "v_pi"].r2.notna().any()))
    return df


# --------------------------------------------------------------------------------------------
# The experiment: one run per seed
# --------------------------------------------------------------------------------------------


def _runs(budget: str) -> list[RunSpec]:
    from ..agents import AGENTS
    from ..weights import pretrained_info

    config = BUDGET_CONFIGS[budget]
    seeds = [("conv", seed) for seed in SEEDS[budget]] + [("mlp", seed) for seed in MLP_SEEDS[budget]]
    return [
        RunSpec("figure-4.2.2", run_name(encoder, seed), {
            "agent": AGENT,
            "encoder": encoder,  # "conv": cnaplib.agents.ConvEncoder on the (3, H, W) grid; "mlp": flattened
            "seed": seed,
            "curriculum": dataclasses.asdict(config),
            "ppo": config.ppo().params(),
            "executor": AGENTS[AGENT],
            "executor_sha256": pretrained_info(AGENTS[AGENT])["sha256"],
        })
        for encoder, seed in seeds
    ]


def _execute(run: RunSpec) -> dict:
    from ..agents import make_agent

    p = run.params
    config = CurriculumConfig(**p["curriculum"])
    train, test = maze_sets(config)
    h, w = train[config.levels[0]][0].shape
    torch.manual_seed(p["seed"])
    shape = (3, h, w) if p["encoder"] == "conv" else None
    agent = make_agent(p["agent"], 3 * h * w, 8, depth=config.depth, seed=p["seed"], encoder_shape=shape)
    fit_mazes = [m for level in config.levels for m in train[level][: config.r2_mazes]]
    score_mazes = [m for level in config.levels for m in test[level][: config.r2_mazes]]
    fit_cells, score_cells = maze_cells(fit_mazes), maze_cells(score_mazes)
    with torch_threads(1):
        models = [("untrained", 0, copy.deepcopy(agent.state_dict()))]
        records, snapshots = train_curriculum(agent, train, config, seed=p["seed"])
        models += [(f"level {r.level}", r.level, s) for r, s in zip(records, snapshots)]
        analysis = []
        for name, level, state in models:
            agent.load_state_dict(state)
            agent.eval()
            analysis.append({
                "model": name,
                "trained_up_to": level,
                "r2": {**r2_scores(agent, fit_cells, score_cells),
                       **r2_diagnostics(agent, fit_mazes, score_mazes, fit_cells, score_cells)},
                "test_success": {str(lv): success_rate(agent, test[lv]) for lv in config.levels},
            })
    return {
        "levels": list(config.levels),
        "curriculum": [dataclasses.asdict(r) for r in records],
        "models": analysis,
    }


EXPERIMENT = Experiment(
    "figure-4.2.2",
    ("figure-4.2.2",),
    _runs,
    _execute,
    "XLVIN-R trained on mazes by curriculum: R-squared of z and X against V*, success on every level",
    result_keys=("models", "curriculum", "levels"),
)
