"""Training throughput on CartPole, measured side by side in one run: our PPO baseline, XLVIN-R at
depth 1 and 2, and Stable-Baselines3's PPO, all at equal settings (no evaluation).

    python benchmarks/ppo_throughput.py [--rollouts 10] [--repeats 2]
"""

import argparse
import time

import torch
from record import write_benchmark  # benchmarks/record.py

from cnaplib.agents import make_agent
from cnaplib.experiments import RESULTS_DIR
from cnaplib.ppo import PPOConfig, torch_threads, train
from cnaplib.experiments.ppo_reference import train_sb3


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rollouts", type=int, default=10, help="rollouts of 8 envs x 128 steps")
    parser.add_argument("--repeats", type=int, default=2, help="each timing is the best of this many runs")
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "ppo-throughput.json"),
                        help="where the measured rates are written (the book reads them)")
    args = parser.parse_args()
    config = PPOConfig(n_envs=8, n_rollouts=args.rollouts, episodes_per_rollout=None, steps_per_rollout=128,
                       updates_per_rollout=1, ppo_epochs=4, minibatch_size=128)
    steps = config.n_envs * config.n_rollouts * config.steps_per_rollout

    def ours(name, depth):
        def run():
            torch.manual_seed(0)
            agent = make_agent(name, 4, 2, depth=depth, seed=0)
            start = time.perf_counter()
            result = train(agent, "CartPole-v1", config, seed=0, progress=False)
            return result.total_steps / (time.perf_counter() - start - result.eval_time_s)
        return run

    def sb3():
        start = time.perf_counter()
        with torch_threads(1):
            model = train_sb3("CartPole-v1", {}, config, seed=0)
        return model.num_timesteps / (time.perf_counter() - start)

    contenders = {
        "PPO (cnaplib)": ours("ppo", 1),
        "XLVIN-R depth 1": ours("xlvin-r", 1),
        "XLVIN-R depth 2": ours("xlvin-r", 2),
        "PPO (Stable-Baselines3)": sb3,
    }
    rates = {name: max(fn() for _ in range(args.repeats)) for name, fn in contenders.items()}
    print(f"CartPole-v1, {steps} training steps: 8 envs x 128 steps x {config.n_rollouts} rollouts, "
          f"{config.ppo_epochs} epochs of minibatch {config.minibatch_size}; one torch thread")
    for name, rate in rates.items():
        print(f"  {name:26s} {rate:9.0f} env steps/s")
    ppo, ref = rates["PPO (cnaplib)"], rates["PPO (Stable-Baselines3)"]
    print(f"  ours / Stable-Baselines3:      {ppo / ref:5.2f}x the steps per second")
    for depth in (1, 2):
        print(f"  XLVIN-R depth {depth} cost per step: {ppo / rates[f'XLVIN-R depth {depth}']:5.2f}x our PPO's")
    settings = {"env": "CartPole-v1", "n_envs": config.n_envs, "steps_per_rollout": config.steps_per_rollout,
                "n_rollouts": config.n_rollouts, "ppo_epochs": config.ppo_epochs,
                "minibatch_size": config.minibatch_size, "torch_threads": 1, "repeats": args.repeats}
    write_benchmark(args.out, "python benchmarks/ppo_throughput.py", settings, env_steps_per_second=rates)


if __name__ == "__main__":
    main()
