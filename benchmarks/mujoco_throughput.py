"""MuJoCo training throughput (issue 12): Stable-Baselines3's Gaussian PPO, our discretised PPO and
CNAP-R with each neighbour sampler, at the settings of section 4.4 (one environment, rollouts of
2048 steps, 10 epochs x 32 minibatches of 64; 11 bins per dimension; width 64; K = 10, depth 1).

    MUJOCO_GL=egl python benchmarks/mujoco_throughput.py [--steps 4096] [--repeats 1]
        [--only 'HalfCheetah-v5:*' ...] [--profile HalfCheetah-v5:manual-gaussian]

Configurations are ``ENV:ROW``, ROW one of ``sb3`` (SB3's PPO: defaults, MlpPolicy, VecNormalize,
continuous actions), ``ppo`` (ours, ``PPOConfig.mujoco``) or a CNAP-R sampler:

* HalfCheetah-v5: sb3, ppo, manual-gaussian, learnt-gaussian, reuse-policy, learnt-sampling, uniform;
* Humanoid-v5: sb3, ppo, manual-gaussian, reuse-policy;
* Swimmer-v5: ppo, expand-all (121 children per node), manual-gaussian.

Each configuration runs in a subprocess of its own: it builds the agent, trains once briefly to warm
up (one rollout of 64 steps and its update, no evaluation), then ``--repeats`` times for ``--steps``
environment steps (rounded up to whole 2048-step rollouts; a rate is the best of the repeats). Our
agents train through ``cnaplib.ppo.train`` with a ``cnaplib.envs.Normaliser`` as the experiment
does, ``eval_episodes=1``; the final evaluation's CPU and wall time are measured around
``cnaplib.ppo.evaluate`` and subtracted, so the rates are those of the training loop (rollouts,
normalisation and PPO updates). SB3 is timed around ``model.learn(total_timesteps=S)``. The main
metric is environment steps per second of the subprocess's CPU time (``time.process_time``: on a
shared machine the steadiest), with one torch thread; wall-time rates are secondary. Memory is
the subprocess's peak resident set (``getrusage(RUSAGE_SELF).ru_maxrss``) at its end, and its
growth over the value read before the first training step (after the imports and the agent).

``--only`` takes shell patterns over the names (``'Swimmer-v5:*'``, ``'*:ppo'``). ``--profile
CONFIG`` runs one configuration in this process under cProfile (after the warm-up) and prints where
its time went, then the 25 functions with the most cumulative and the most own time; it writes no
results.
"""

from __future__ import annotations

import argparse
import cProfile
import fnmatch
import json
import os
import pstats
import resource
import subprocess
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from record import write_benchmark  # noqa: E402  (benchmarks/record.py)

from cnaplib.experiments import RESULTS_DIR  # noqa: E402

CONFIGS = {
    "HalfCheetah-v5": ("sb3", "ppo", "manual-gaussian", "learnt-gaussian", "reuse-policy", "learnt-sampling", "uniform"),
    "Humanoid-v5": ("sb3", "ppo", "manual-gaussian", "reuse-policy"),
    "Swimmer-v5": ("ppo", "expand-all", "manual-gaussian"),
}
NAMES = [f"{env}:{row}" for env, rows in CONFIGS.items() for row in rows]
ROLLOUT = 2048
"""steps per rollout (ours and SB3's default)"""
WARMUP_STEPS = 64
"""the warm-up: one rollout of this many steps, then its 10 epochs of one minibatch"""
TARGETS = {  # issue 12's targets: ratio -> (bound, "ge" or "le"), on steps per CPU second
    "HalfCheetah-v5: ours / SB3": (1.5, "ge"),
    "HalfCheetah-v5: CNAP / PPO": (2.0, "le"),
    "Humanoid-v5: CNAP / PPO": (3.0, "le"),
}
RESULT_MARK = "MUJOCO_THROUGHPUT_RESULT "


def maxrss_mib() -> float:
    """This process's peak resident set so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class EvalClock:
    """Wraps ``cnaplib.ppo.evaluate`` (which ``train`` calls by its module global) to time it, or
    to skip it (the warm-up): the training loop's time is then the run's minus the evaluation's."""

    def __init__(self):
        import cnaplib.ppo as ppo

        self.ppo, self.original = ppo, ppo.evaluate
        self.cpu = self.wall = 0.0
        self.skip = False
        ppo.evaluate = self

    def __call__(self, *args, **kwargs):
        if self.skip:
            return 0.0
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            return self.original(*args, **kwargs)
        finally:
            self.cpu += time.process_time() - cpu
            self.wall += time.perf_counter() - wall

    def reset(self):
        self.cpu = self.wall = 0.0


def ours(env: str, row: str, clock: EvalClock):
    """A function ``steps -> (env steps, CPU s, wall s)`` training our agent of ``row`` on ``env``."""
    from cnaplib.envs import Normaliser
    from cnaplib.experiments.mujoco import BIN_LAYOUT, DEPTH, K, N_BINS, WIDTH, agent_of, build_agent
    from cnaplib.ppo import PPOConfig, train

    agent_name, sampler, train_sampler = agent_of(row)
    params = {"agent": agent_name, "env": env, "seed": 0, "n_bins": N_BINS, "bins": BIN_LAYOUT, "width": WIDTH}
    if agent_name == "cnap-r":
        params.update(sampler=sampler, train_sampler=train_sampler, n_neighbours=K, depth=DEPTH)
    # One agent for the warm-up and every timed run: CNAP-R compiles its rollout planner as the
    # full-budget experiment does, once, in the warm-up (a one-off cost of seconds in a run of hours).
    agent, env_id, env_kwargs = build_agent(params)
    if agent_name == "cnap-r" and sampler != "expand-all":
        agent.compile_planning()

    def run(steps: int):
        warmup = steps <= WARMUP_STEPS
        config = PPOConfig.mujoco(steps, steps_per_rollout=min(ROLLOUT, steps))
        normaliser = Normaliser((agent.obs_dim,), config.n_envs, config.gamma)
        clock.reset()
        clock.skip = warmup
        cpu, wall = time.process_time(), time.perf_counter()
        result = train(agent, env_id, config, seed=0, progress=False, eval_episodes=1, env_kwargs=env_kwargs,
                       normaliser=normaliser, threads=1)
        cpu, wall = time.process_time() - cpu - clock.cpu, time.perf_counter() - wall - clock.wall
        extra = {"eval_cpu_s": clock.cpu, "eval_wall_s": clock.wall, "train_result_eval_time_s": result.eval_time_s,
                 "n_parameters": sum(q.numel() for q in agent.parameters() if q.requires_grad)}
        return result.total_steps, cpu, wall, extra

    return run


def sb3(env: str):
    """The same for Stable-Baselines3's PPO (defaults, MlpPolicy, VecNormalize) on the continuous task."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from cnaplib.envs import quiet_mujoco
    from cnaplib.ppo import run_seeds

    quiet_mujoco()

    def run(steps: int):
        venv = VecNormalize(make_vec_env(lambda: gym.make(env), n_envs=1, seed=run_seeds(0)[0]), gamma=0.99)
        n_steps = min(ROLLOUT, steps)
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps), seed=0, device="cpu", verbose=0)
        cpu, wall = time.process_time(), time.perf_counter()
        model.learn(total_timesteps=steps)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        venv.close()
        return int(model.num_timesteps), cpu, wall, {
            "n_parameters": sum(q.numel() for q in model.policy.parameters() if q.requires_grad)}

    return run


def runner(name: str, clock: EvalClock | None = None):
    env, row = name.split(":")
    return sb3(env) if row == "sb3" else ours(env, row, clock or EvalClock())


def measure(name: str, steps: int, repeats: int) -> dict:
    """One configuration, in this process: warm-up, then the best of ``repeats`` timed runs."""
    torch.set_num_threads(1)
    run = runner(name)
    rss_before = maxrss_mib()
    run(WARMUP_STEPS)
    runs = [run(steps) for _ in range(repeats)]
    best_cpu = max(runs, key=lambda r: r[0] / r[1])
    best_wall = max(runs, key=lambda r: r[0] / r[2])
    rss = maxrss_mib()
    return {
        "steps": best_cpu[0],
        "steps_per_cpu_s": best_cpu[0] / best_cpu[1],
        "cpu_ms_per_step": 1000 * best_cpu[1] / best_cpu[0],
        "steps_per_wall_s": best_wall[0] / best_wall[2],
        "cpu_s": [r[1] for r in runs], "wall_s": [r[2] for r in runs],
        "maxrss_mib": rss, "maxrss_before_training_mib": rss_before, "maxrss_growth_mib": rss - rss_before,
        **best_cpu[3],
    }


def in_subprocess(name: str, steps: int, repeats: int) -> dict:
    command = [sys.executable, __file__, "--worker", name, "--steps", str(steps), "--repeats", str(repeats)]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    out = subprocess.run(command, stdout=subprocess.PIPE, text=True, env=env, check=True).stdout
    lines = [line for line in out.splitlines() if line.startswith(RESULT_MARK)]
    return json.loads(lines[-1][len(RESULT_MARK):])


# ---------------------------------------------------------------------------------- ratios and table


def ratios(results: dict) -> dict:
    """The ratios of issue 12 (on steps per CPU second), each with its target where it has one."""
    def rate(name):
        return results[name]["steps_per_cpu_s"] if name in results else None

    def row(value, target=None):
        out = {"value": value}
        if target is not None:
            bound, sense = target
            out.update(target=bound, sense=sense, met=bool(value >= bound if sense == "ge" else value <= bound))
        return out

    out = {}
    for env in ("HalfCheetah-v5", "Humanoid-v5"):
        ppo, ref = rate(f"{env}:ppo"), rate(f"{env}:sb3")
        if ppo and ref:
            out[f"{env}: ours / SB3 (steps per CPU-s)"] = row(ppo / ref, TARGETS.get(f"{env}: ours / SB3"))
        for sampler in CONFIGS[env][2:]:
            if ppo and rate(f"{env}:{sampler}"):
                out[f"{env}: CNAP-R {sampler} cost per step / our PPO's"] = row(
                    ppo / rate(f"{env}:{sampler}"), TARGETS.get(f"{env}: CNAP / PPO"))
    swim = {name: results.get(f"Swimmer-v5:{name}") for name in CONFIGS["Swimmer-v5"]}
    if swim["ppo"]:
        for sampler in ("expand-all", "manual-gaussian"):
            if swim[sampler]:
                out[f"Swimmer-v5: CNAP-R {sampler} cost per step / our PPO's"] = row(
                    swim[sampler]["cpu_ms_per_step"] / swim["ppo"]["cpu_ms_per_step"])
    if swim["expand-all"] and swim["manual-gaussian"]:
        ea, mg = swim["expand-all"], swim["manual-gaussian"]
        out["Swimmer-v5: Expand-All cost per step / Manual-Gaussian's"] = row(ea["cpu_ms_per_step"] / mg["cpu_ms_per_step"])
        out["Swimmer-v5: Expand-All peak RSS / Manual-Gaussian's"] = row(ea["maxrss_mib"] / mg["maxrss_mib"])
        out["Swimmer-v5: Expand-All RSS growth minus Manual-Gaussian's (MiB)"] = row(
            ea["maxrss_growth_mib"] - mg["maxrss_growth_mib"])
    return out


def print_table(results: dict, ratio_rows: dict, steps_note: str) -> None:
    print(f"\nMuJoCo training throughput, {steps_note}; one torch thread; CPU time of each configuration's process\n")
    print("| configuration | env steps | steps / CPU-s | CPU-ms / step | steps / wall-s | peak RSS (MiB) | RSS growth (MiB) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in results.items():
        print(f"| {name} | {r['steps']} | {r['steps_per_cpu_s']:.0f} | {r['cpu_ms_per_step']:.2f} | "
              f"{r['steps_per_wall_s']:.0f} | {r['maxrss_mib']:.0f} | {r['maxrss_growth_mib']:.0f} |")
    print("\n| ratio | value | target | met |")
    print("|---|---:|---:|:---:|")
    for name, r in ratio_rows.items():
        target = f"{'>=' if r['sense'] == 'ge' else '<='} {r['target']}" if "target" in r else ""
        met = ("yes" if r["met"] else "**no**") if "met" in r else ""
        print(f"| {name} | {r['value']:.2f} | {target} | {met} |")


# ---------------------------------------------------------------------------------- profile

PARTS = [  # label, [(file suffix, function name or "*substring*")], caller (file suffix, function) or None
    ("train (all, incl. evaluation)", [("cnaplib/ppo.py", "train")], None),
    ("evaluation (excluded from the rates)", [("mujoco_throughput.py", "__call__")], None),
    ("rollout: collect_rollout", [("cnaplib/ppo.py", "collect_rollout")], None),
    ("  env: NormaliseVector.step (all of envs.step)", [("cnaplib/envs/mujoco.py", "step")], ("cnaplib/ppo.py", "collect_rollout")),
    ("    SyncVectorEnv.step (the wrapped env stack)", [("gymnasium/vector/sync_vector_env.py", "step")], ("cnaplib/envs/mujoco.py", "step")),
    ("      MuJoCo physics: mj_step", [("", "*mj_step*")], None),
    ("      DiscretiseActions.action", [("cnaplib/envs/discretise.py", "action")], None),
    ("    Normaliser.normalise_obs", [("cnaplib/envs/mujoco.py", "normalise_obs")], ("cnaplib/envs/mujoco.py", "step")),
    ("    Normaliser.scale_reward", [("cnaplib/envs/mujoco.py", "scale_reward")], ("cnaplib/envs/mujoco.py", "step")),
    ("    Normaliser.normalise_frozen (final obs)", [("cnaplib/envs/mujoco.py", "normalise_frozen")], ("cnaplib/envs/mujoco.py", "step")),
    ("  policy_and_value in the rollout", [("cnaplib/agents/baseline.py", "policy_and_value")], ("cnaplib/ppo.py", "collect_rollout")),
    ("  dist.sample in the rollout", [("cnaplib/distributions.py", "sample")], ("cnaplib/ppo.py", "collect_rollout")),
    ("  dist.log_prob in the rollout", [("cnaplib/distributions.py", "log_prob")], ("cnaplib/ppo.py", "collect_rollout")),
    ("  EpisodeLog.record", [("cnaplib/ppo.py", "record")], ("cnaplib/ppo.py", "collect_rollout")),
    ("make_batch (GAE)", [("cnaplib/ppo.py", "make_batch")], None),
    ("update: ppo_update", [("cnaplib/ppo.py", "ppo_update")], None),
    ("  policy_and_value in the update", [("cnaplib/agents/baseline.py", "policy_and_value")], ("cnaplib/ppo.py", "ppo_update")),
    ("  dist.log_prob + entropy in the update", [("cnaplib/distributions.py", "log_prob"), ("cnaplib/distributions.py", "entropy")], ("cnaplib/ppo.py", "ppo_update")),
    ("  the loss (_loss_and_parts)", [("cnaplib/ppo.py", "_loss_and_parts")], ("cnaplib/ppo.py", "ppo_update")),
    ("  auxiliary_loss (TransE, sampler loss)", [("cnaplib/agents/cnap.py", "auxiliary_loss"), ("cnaplib/agents/xlvin.py", "auxiliary_loss")], ("cnaplib/ppo.py", "ppo_update")),
    ("  backward", [("torch/_tensor.py", "backward")], ("cnaplib/ppo.py", "ppo_update")),
    ("  clip_grad_norm_", [("torch/nn/utils/clip_grad.py", "clip_grad_norm_")], None),
    ("  optimizer.step (Adam)", [("torch/optim/adam.py", "step")], None),
    ("  optimizer.zero_grad", [("torch/optim/optimizer.py", "zero_grad")], ("cnaplib/ppo.py", "ppo_update")),
    ("planner, rollout + update: CNAP.plan", [("cnaplib/agents/cnap.py", "plan")], None),
    ("  expand_sampled_tree", [("cnaplib/agents/tree.py", "expand_sampled_tree")], None),
    ("    sampler draws (CNAP.draw)", [("cnaplib/agents/cnap.py", "draw")], None),
    ("    encode_actions (CNAP._encode)", [("cnaplib/agents/cnap.py", "_encode")], None),
    ("    Transition.forward", [("cnaplib/agents/transition.py", "forward")], ("cnaplib/agents/tree.py", "expand_sampled_tree")),
    ("  TreeExecutor.forward_sampled", [("cnaplib/agents/tree.py", "forward_sampled")], None),
    ("  XLVIN._plan_implicit (expand-all)", [("cnaplib/agents/xlvin.py", "_plan_implicit")], None),
    ("encode_actions (all callers)", [("cnaplib/agents/actions.py", "encode_actions")], None),
    ("Encoder.forward (all callers)", [("cnaplib/agents/encoder.py", "forward")], None),
]


def _matches(key, where) -> bool:
    file, _, fn = key
    for suffix, name in where:
        if name.startswith("*") and name.endswith("*"):
            if name[1:-1] in fn and file.endswith(suffix):
                return True
        elif fn == name and file.endswith(suffix):
            return True
    return False


def part_seconds(stats: pstats.Stats, where, caller) -> float:
    total = 0.0
    for key, (_, _, _, ct, callers) in stats.stats.items():
        if not _matches(key, where):
            continue
        if caller is None:
            total += ct
        else:
            total += sum(c[3] for ckey, c in callers.items() if _matches(ckey, [caller]))
    return total


def profile(name: str, steps: int) -> None:
    torch.set_num_threads(1)
    clock = EvalClock()
    run = runner(name, clock)
    run(WARMUP_STEPS)
    profiler = cProfile.Profile()
    cpu = time.process_time()
    env_steps, train_cpu, _, _ = profiler.runcall(run, steps)
    cpu = time.process_time() - cpu
    stats = pstats.Stats(profiler)
    print(f"{name}, {env_steps} env steps under cProfile: {cpu:.2f} CPU-s in all, {train_cpu:.2f} CPU-s "
          f"without the evaluation ({1000 * train_cpu / env_steps:.2f} CPU-ms per step; the profiler inflates "
          "Python-heavy parts)")
    if name.endswith(":sb3"):
        print("(the parts below are cnaplib's; for SB3 read the function lists)")
    else:
        total = part_seconds(stats, *PARTS[0][1:])
        for label, where, caller in PARTS:
            seconds = part_seconds(stats, where, caller)
            if seconds:
                print(f"  {label:50s} {seconds:7.2f} s  {100 * seconds / total:5.1f}%")
    for order in ("cumulative", "tottime"):
        print(f"\n--- top 25 by {order} ---")
        stats.sort_stats(order).print_stats(25)


# ---------------------------------------------------------------------------------- main


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4096, help="env steps per configuration (whole 2048-step rollouts)")
    parser.add_argument("--repeats", type=int, default=1, help="each rate is the best of this many runs")
    parser.add_argument("--only", nargs="+", default=["*"], metavar="PATTERN",
                        help=f"configurations to run, shell patterns over: {' '.join(NAMES)}")
    parser.add_argument("--steps-for", nargs="+", default=[], metavar="PATTERN=STEPS",
                        help="fewer (or more) steps for the matching configurations, e.g. 'Humanoid-v5:*=2048'")
    parser.add_argument("--profile", metavar="CONFIG", choices=NAMES, help="profile one configuration instead")
    parser.add_argument("--worker", metavar="CONFIG", choices=NAMES, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "mujoco_throughput.json"),
                        help="where the measured rates are written")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    if args.worker:
        print(RESULT_MARK + json.dumps(measure(args.worker, args.steps, args.repeats)), flush=True)
        return
    if args.profile:
        profile(args.profile, args.steps)
        return
    try:
        overrides = [(p, int(s)) for p, s in (item.rsplit("=", 1) for item in args.steps_for)]
    except ValueError:
        parser.error(f"--steps-for takes PATTERN=STEPS items, got {args.steps_for}")
    names = [n for n in NAMES if any(fnmatch.fnmatchcase(n, p) for p in args.only)]
    if not names:
        parser.error(f"--only {args.only} matches none of {NAMES}")
    results, start = {}, time.perf_counter()
    for name in names:
        steps = next((s for p, s in reversed(overrides) if fnmatch.fnmatchcase(name, p)), args.steps)
        t = time.perf_counter()
        results[name] = in_subprocess(name, steps, args.repeats)
        r = results[name]
        print(f"  {name:34s} {r['steps_per_cpu_s']:7.0f} steps/CPU-s  {r['cpu_ms_per_step']:6.2f} CPU-ms/step  "
              f"{r['steps_per_wall_s']:7.0f} steps/wall-s  peak RSS {r['maxrss_mib']:5.0f} MiB  "
              f"({time.perf_counter() - t:.0f} s)", flush=True)
    ratio_rows = ratios(results)
    counts = sorted({r["steps"] for r in results.values()})
    note = f"{'/'.join(map(str, counts))} env steps per configuration (rollouts of {ROLLOUT}, 10 epochs x 32 minibatches of 64), best of {args.repeats}"
    print_table(results, ratio_rows, note)
    print(f"\n(all configurations: {time.perf_counter() - start:.0f} s of wall time)")
    settings = {"steps": args.steps, "steps_for": dict(overrides), "repeats": args.repeats, "configurations": names,
                "rollout": ROLLOUT, "ppo_epochs": 10, "minibatch_size": 64, "n_bins": 11, "width": 64, "K": 10,
                "depth": 1, "torch_threads": 1, "warmup_steps": WARMUP_STEPS, "cpu_count": os.cpu_count(),
                "memory": "ru_maxrss of each configuration's subprocess at its end (MiB); growth: over the value "
                          "before its first training step",
                "rates": "env steps per CPU second of the subprocess (time.process_time), the final evaluation's "
                         "CPU time subtracted; wall rates likewise"}
    write_benchmark(args.out, "python benchmarks/mujoco_throughput.py " + " ".join(sys.argv[1:]), settings,
                    results=results, ratios=ratio_rows)


if __name__ == "__main__":
    main()
