"""Training throughput, measured side by side in one run: our PPO baseline, XLVIN-R at depth 1 and
2, and Stable-Baselines3's PPO, all at equal settings (8 envs x 128 steps, 4 epochs of minibatch
128, no evaluation, one torch thread), on CartPole-v1 and Acrobot-v1.

    python benchmarks/ppo_throughput.py [--rollouts 10] [--repeats 3] [--envs CartPole-v1 Acrobot-v1]

Each contender runs once to warm up (imports, allocator), then ``--repeats`` times; a rate is the
best of those. Rates are env steps per second of wall time and per second of this process's CPU
time: on a machine shared with other work the CPU-time rate is the steadier of the two, and the
ratios are computed from it.
"""

import argparse
import time

import torch
from record import write_benchmark  # benchmarks/record.py

from cnaplib.agents import make_agent
from cnaplib.envs import make_env
from cnaplib.experiments import RESULTS_DIR
from cnaplib.experiments.ppo_reference import train_sb3
from cnaplib.ppo import PPOConfig, torch_threads, train


def timed(fn):
    """(steps, wall seconds, CPU seconds) of one call of ``fn`` (which returns its env steps)."""
    wall, cpu = time.perf_counter(), time.process_time()
    steps = fn()
    return steps, time.perf_counter() - wall, time.process_time() - cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rollouts", type=int, default=10, help="rollouts of 8 envs x 128 steps")
    parser.add_argument("--repeats", type=int, default=3, help="each rate is the best of this many runs")
    parser.add_argument("--envs", nargs="+", default=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "ppo-throughput.json"),
                        help="where the measured rates are written (the book reads them)")
    args = parser.parse_args()
    config = PPOConfig(n_envs=8, n_rollouts=args.rollouts, episodes_per_rollout=None, steps_per_rollout=128,
                       updates_per_rollout=1, ppo_epochs=4, minibatch_size=128)

    def ours(env_id, name, depth):
        env = make_env(env_id)
        obs_dim, n_actions = env.observation_space.shape[0], int(env.action_space.n)

        def run():
            torch.manual_seed(0)
            agent = make_agent(name, obs_dim, n_actions, depth=depth, seed=0)
            return train(agent, env_id, config, seed=0, progress=False, eval_episodes=1).total_steps
        return run

    def sb3(env_id):
        def run():
            with torch_threads(1):
                return train_sb3(env_id, {}, config, seed=0).num_timesteps
        return run

    results = {}
    for env_id in args.envs:
        contenders = {
            "PPO (cnaplib)": ours(env_id, "ppo", 1),
            "XLVIN-R depth 1": ours(env_id, "xlvin-r", 1),
            "XLVIN-R depth 2": ours(env_id, "xlvin-r", 2),
            "PPO (Stable-Baselines3)": sb3(env_id),
        }
        rates = {}
        for name, fn in contenders.items():
            timed(fn)  # warm-up
            runs = [timed(fn) for _ in range(args.repeats)]
            rates[name] = {"wall": max(s / w for s, w, _ in runs), "cpu": max(s / c for s, _, c in runs)}
        ppo, ref = rates["PPO (cnaplib)"]["cpu"], rates["PPO (Stable-Baselines3)"]["cpu"]
        ratios = {"ours / Stable-Baselines3 (steps per CPU second)": ppo / ref}
        for depth in (1, 2):
            ratios[f"XLVIN-R depth {depth} cost per step / our PPO's"] = ppo / rates[f"XLVIN-R depth {depth}"]["cpu"]
        results[env_id] = {"env_steps_per_second": rates, "ratios": ratios}
        print(f"{env_id}, {config.n_envs * config.n_rollouts * config.steps_per_rollout} training steps: "
              f"8 envs x 128 steps x {config.n_rollouts} rollouts, {config.ppo_epochs} epochs of minibatch "
              f"{config.minibatch_size}; one torch thread; best of {args.repeats}")
        for name, rate in rates.items():
            print(f"  {name:26s} {rate['wall']:9.0f} env steps/s wall  {rate['cpu']:9.0f} per CPU second")
        for name, ratio in ratios.items():
            print(f"  {name}: {ratio:5.2f}x")
    settings = {"envs": args.envs, "n_envs": config.n_envs, "steps_per_rollout": config.steps_per_rollout,
                "n_rollouts": config.n_rollouts, "ppo_epochs": config.ppo_epochs,
                "minibatch_size": config.minibatch_size, "torch_threads": 1, "repeats": args.repeats}
    write_benchmark(args.out, "python benchmarks/ppo_throughput.py", settings, results=results)


if __name__ == "__main__":
    main()
