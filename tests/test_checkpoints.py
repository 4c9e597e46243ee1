"""Checkpoints: a run interrupted and resumed ends exactly as a run never interrupted.

A resumed run would give the same numbers as a run started again from zero (both are
deterministic), so every resume test also counts the rollouts the second process collects.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import cnaplib.ppo as ppo
from cnaplib import checkpoints
from cnaplib.envs import DISCRETISED_MUJOCO_IDS, Normaliser, NormaliseVector
from cnaplib.envs.mujoco_vector import DiscretisedMujocoVectorEnv
from cnaplib.experiments import EXPERIMENTS, Experiment, mujoco, reproduce, runs_of
from cnaplib.experiments.backends import Serial, execute_run
from cnaplib.ppo import PPOConfig, train

from toy_experiment import toy  # noqa: F401 (pytest fixture)

ROLLOUTS, STEPS = 4, 64


def _steps(env, actions):
    return [env.step(a) for a in actions]


def _same_steps(a, b) -> bool:
    for x, y in zip(a, b):
        if not all(np.array_equal(u, v) for u, v in zip(x[:4], y[:4])):
            return False
        fx, fy = x[4].get("final_obs"), y[4].get("final_obs")
        if (fx is None) != (fy is None):
            return False
        if fx is not None and not all((p is None and q is None) or np.array_equal(p, q) for p, q in zip(fx, fy)):
            return False
    return True


def test_a_vector_env_set_to_another_ones_state_steps_as_it_does():
    from gymnasium.vector import AutoresetMode

    def make():
        return DiscretisedMujocoVectorEnv("Humanoid-v5", 2, autoreset_mode=AutoresetMode.SAME_STEP)

    rng = np.random.default_rng(0)
    env = make()
    env.reset(seed=3)
    _steps(env, rng.integers(0, 11, size=(150, 2, 17)))
    other = make()
    other.reset(seed=99)  # elsewhere in its own episodes: everything must come from the state
    other.set_state(env.get_state())
    actions = rng.integers(0, 11, size=(300, 2, 17))
    first, second = _steps(env, actions), _steps(other, actions)
    assert sum(int(s[2].sum()) for s in first) >= 3  # falls, and resets drawn from the restored generators
    assert _same_steps(first, second)
    with pytest.raises(ValueError, match="num_envs=1"):
        DiscretisedMujocoVectorEnv("Humanoid-v5", 1).set_state(env.get_state())


def test_the_normalised_env_carries_its_statistics_and_running_returns():
    from gymnasium.vector import AutoresetMode

    def make():
        inner = DiscretisedMujocoVectorEnv("HalfCheetah-v5", 2, autoreset_mode=AutoresetMode.SAME_STEP, max_episode_steps=40)
        return NormaliseVector(inner, Normaliser((17,), 2))

    rng = np.random.default_rng(1)
    env = make()
    env.reset(seed=0)
    _steps(env, rng.integers(0, 11, size=(90, 2, 6)))
    other = make()
    other.reset(seed=5)
    other.set_state(env.get_state())
    assert np.array_equal(other.normaliser.returns, env.normaliser.returns) and env.normaliser.returns.any()
    actions = rng.integers(0, 11, size=(100, 2, 6))
    assert _same_steps(_steps(env, actions), _steps(other, actions))  # truncations at 40 steps included


def _params(row: str, env: str = "HalfCheetah-v5") -> dict:
    """The quick run's parameters of ``row`` on ``env`` (its agent; the PPO settings are the test's)."""
    figure = next(name for name, envs in mujoco.FIGURES.items() if env in envs)
    return next(r.params for r in runs_of(figure, "quick") if r.params["row"] == row and r.params["env"] == env)


def _config() -> PPOConfig:
    return PPOConfig.mujoco(ROLLOUTS * STEPS, steps_per_rollout=STEPS, minibatch_size=16, ppo_epochs=2)


def _train(p, checkpoint=None, every=0.0):
    agent, env_id, env_kwargs = mujoco.build_agent(p)
    normaliser = Normaliser((agent.obs_dim,), 1)
    result = train(agent, env_id, _config(), seed=p["seed"], eval_episodes=1, progress=False, env_kwargs=env_kwargs,
                   normaliser=normaliser, checkpoint=checkpoint, checkpoint_every_s=every)
    return result, agent, normaliser


class _Counted:
    """collect_rollout, counted, raising KeyboardInterrupt at call ``stop`` (1-based) if given."""

    def __init__(self, monkeypatch, stop=None):
        self.calls, self.stop, self._real = 0, stop, ppo.collect_rollout
        monkeypatch.setattr(ppo, "collect_rollout", self)

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.calls == self.stop:
            raise KeyboardInterrupt("simulated: the session ended")
        return self._real(*args, **kwargs)


def _same_run(a, b) -> bool:
    (ra, agent_a, norm_a), (rb, agent_b, norm_b) = a, b
    da, db = ra.to_dict(), rb.to_dict()
    for key in ("wall_time_s", "eval_time_s"):
        da.pop(key), db.pop(key)
    same_agents = all(torch.equal(x, y) for x, y in zip(agent_a.state_dict().values(), agent_b.state_dict().values()))
    same_norm = all(np.array_equal(np.asarray(x), np.asarray(y))
                    for x, y in zip(norm_a.state_dict().values(), norm_b.state_dict().values()))
    return da == db and same_agents and same_norm


@pytest.mark.parametrize("row", ["ppo", "manual-gaussian", "learnt-gaussian", "learnt-sampling", "reuse-policy"])
def test_a_run_resumed_from_its_checkpoint_ends_as_one_never_interrupted(tmp_path, monkeypatch, row):
    p = _params(row)
    whole = _train(p)
    path = tmp_path / "run.ckpt"
    counted = _Counted(monkeypatch, stop=ROLLOUTS)
    with pytest.raises(KeyboardInterrupt):
        _train(p, path)
    assert counted.calls == ROLLOUTS and path.exists()  # killed in the last rollout, after three checkpoints
    resumed_count = _Counted(monkeypatch)
    resumed = _train(p, path)
    assert resumed_count.calls == 1  # only the rollout that was lost
    assert _same_run(whole, resumed)
    assert not path.exists()  # a finished run leaves no checkpoint


def test_expand_all_on_swimmer_resumes_too(tmp_path, monkeypatch):
    p = _params("expand-all", "Swimmer-v5")
    whole = _train(p)
    path = tmp_path / "run.ckpt"
    counted = _Counted(monkeypatch, stop=3)
    with pytest.raises(KeyboardInterrupt):
        _train(p, path)
    assert counted.calls == 3
    again = _Counted(monkeypatch)
    assert _same_run(whole, _train(p, path)) and again.calls == ROLLOUTS - 2


def test_a_checkpoint_of_another_run_is_set_aside_not_resumed(tmp_path, monkeypatch):
    p = _params("ppo")
    path = tmp_path / "run.ckpt"
    counted = _Counted(monkeypatch, stop=3)
    with pytest.raises(KeyboardInterrupt):
        _train({**p, "seed": p["seed"] + 1}, path)
    assert counted.calls == 3 and path.exists()
    again = _Counted(monkeypatch)
    with pytest.warns(checkpoints.StaleCheckpointWarning, match="differs in: seed"):
        result = _train(p, path)
    assert again.calls == ROLLOUTS  # from the beginning
    assert (tmp_path / "run.ckpt.stale").exists() and not path.exists()
    monkeypatch.undo()
    assert _same_run(result, _train(p))


def test_an_unreadable_checkpoint_is_set_aside(tmp_path):
    path = tmp_path / "run.ckpt"
    path.write_bytes(b"not a checkpoint")
    with pytest.warns(checkpoints.StaleCheckpointWarning, match="unreadable"):
        _train(_params("ppo"), path)
    assert (tmp_path / "run.ckpt.stale").read_bytes() == b"not a checkpoint"


def test_checkpoints_are_written_no_more_often_than_asked(tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(checkpoints, "save", lambda path, payload: saved.append(payload["rollouts_done"]))
    _train(_params("ppo"), tmp_path / "a.ckpt", every=0.0)
    assert saved == list(range(1, ROLLOUTS))  # after every rollout but the last
    saved.clear()
    _train(_params("ppo"), tmp_path / "b.ckpt", every=3600.0)
    assert saved == []
    with pytest.raises(ValueError, match="checkpoint_every_s"):
        checkpoints.Every(-1)


def test_environments_that_cannot_save_their_state_are_refused():
    from cnaplib.agents import make_agent

    agent = make_agent("ppo", 4, [2])
    config = PPOConfig(n_envs=1, steps_per_rollout=16, episodes_per_rollout=None, n_rollouts=1)
    with pytest.raises(ValueError, match="checkpoint=.*CartPole-v1.*cannot save their state"):
        train(agent, "CartPole-v1", config, seed=0, progress=False, checkpoint="x.ckpt")


def test_the_runner_gives_each_local_run_a_checkpoint_beside_its_result(tmp_path, toy, monkeypatch):
    seen = {}
    t = toy()
    experiment = EXPERIMENTS["toy"]

    def execute(run):
        seen[run.run_id] = checkpoints.current()
        return t.execute(run)

    monkeypatch.setitem(EXPERIMENTS, "toy", Experiment("toy", (), experiment.runs, execute, result_keys=experiment.result_keys))
    reproduce("toy", "quick", tmp_path, progress=False)
    folder = tmp_path / "quick" / "toy"
    assert seen == {f"x{i}": folder / f"x{i}.ckpt" for i in range(3)}
    assert checkpoints.current() is None  # only while a run executes
    run = experiment.runs("quick")[0]
    out = execute_run(run, tmp_path / "w.ckpt")  # what a local worker process runs
    assert out["result"] == {"per_item": [0]} and seen["x0"] == tmp_path / "w.ckpt"
    assert Serial("cpu").checkpoint_of(run) is None  # a backend the runner has not given a folder: none


def test_the_discretised_ids_are_the_checkpointable_envs():
    for env_id in DISCRETISED_MUJOCO_IDS.values():
        envs = ppo.make_vector_env(env_id, 1, vectorization_mode="vector_entry_point")
        assert hasattr(envs, "get_state") and hasattr(envs, "set_state")
        envs.close()


def test_reproduce_stopped_midway_resumes_the_run_from_its_checkpoint(tmp_path, monkeypatch):
    """Through the runner and the experiment, as a stopped sweep is taken up again: the result
    file equals that of a reproduction never stopped, measured times and provenance aside."""
    from cnaplib.experiments.verify import comparable

    run_id = mujoco.run_id("ppo", "HalfCheetah-v5", 0)
    reproduce("figure-4.4.3", "quick", tmp_path / "whole", progress=False, run_ids=[run_id])
    monkeypatch.setattr(checkpoints.Every, "due", lambda self: True)  # a checkpoint after every rollout
    counted = _Counted(monkeypatch, stop=2)  # the quick run has two rollouts: stop in the second
    with pytest.raises(KeyboardInterrupt):
        reproduce("figure-4.4.3", "quick", tmp_path / "stopped", progress=False, run_ids=[run_id])
    folder = tmp_path / "stopped" / "quick" / "figure-4.4.3"
    assert counted.calls == 2 and (folder / f"{run_id}.ckpt").exists() and not (folder / f"{run_id}.json").exists()
    again = _Counted(monkeypatch)
    reproduce("figure-4.4.3", "quick", tmp_path / "stopped", progress=False, run_ids=[run_id])
    assert again.calls == 1 and not (folder / f"{run_id}.ckpt").exists()
    whole, resumed = (json.loads((root / "quick" / "figure-4.4.3" / f"{run_id}.json").read_text())
                      for root in (tmp_path / "whole", tmp_path / "stopped"))
    assert json.dumps(comparable(resumed), sort_keys=True) == json.dumps(comparable(whole), sort_keys=True)  # NaN == NaN
