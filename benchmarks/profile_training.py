"""Where the time of a PPO training run goes: a profile of our PPO or XLVIN on CartPole or Acrobot.

    python benchmarks/profile_training.py [--agent ppo|xlvin-r|xlvin-b] [--depth 2] [--env CartPole-v1]

Trains once to warm up, then once under cProfile (8 envs x 128 steps x 10 rollouts, 4 epochs, one
torch thread, as benchmarks/ppo_throughput.py) and prints the share of the run spent in each part
of the loop, then the 15 functions with the most time of their own.
"""

import argparse
import cProfile
import pstats

import torch

from cnaplib.agents import make_agent
from cnaplib.envs import make_env
from cnaplib.ppo import PPOConfig, train

PARTS = {  # what we report -> the (file suffix, function name) pairs cProfile names it by
    "rollout: all": [("cnaplib/ppo.py", "collect_rollout")],
    "rollout: environment steps": [("cnaplib/envs/classic.py", "step"),  # batched, or gymnasium's loop
                                   ("gymnasium/vector/sync_vector_env.py", "step")],
    "policy_and_value (rollout + update)": [("cnaplib/agents/baseline.py", "policy_and_value")],
    "update: all": [("cnaplib/ppo.py", "ppo_update")],
    "update: backward": [("torch/_tensor.py", "backward")],
    "update: auxiliary (TransE) loss": [("cnaplib/agents/xlvin.py", "auxiliary_loss")],
    "update: clip_grad_norm_": [("torch/nn/utils/clip_grad.py", "clip_grad_norm_")],
    "update: Adam step": [("torch/optim/adam.py", "step")],
    "GAE": [("cnaplib/ppo.py", "compute_gae")],
}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent", default="ppo", choices=["ppo", "xlvin-r", "xlvin-b"])
    parser.add_argument("--depth", type=int, default=1)
    parser.add_argument("--env", default="CartPole-v1")
    args = parser.parse_args()
    config = PPOConfig(n_envs=8, n_rollouts=10, episodes_per_rollout=None, steps_per_rollout=128,
                       updates_per_rollout=1, ppo_epochs=4, minibatch_size=128)
    env = make_env(args.env)

    def run():
        torch.manual_seed(0)
        agent = make_agent(args.agent, env.observation_space.shape[0], int(env.action_space.n), depth=args.depth, seed=0)
        train(agent, args.env, config, seed=0, progress=False, eval_episodes=1)

    run()  # warm-up: imports, first allocations
    profile = cProfile.Profile()
    profile.runcall(run)
    stats = pstats.Stats(profile)
    total = max(ct for (file, _, name), (_, _, _, ct, _) in stats.stats.items() if name == "train" and file.endswith("cnaplib/ppo.py"))
    print(f"{args.agent} (depth {args.depth}) on {args.env}: {total:.2f} s under the profiler")
    for part, where in PARTS.items():
        seconds = sum(ct for (file, _, fn), (_, _, _, ct, _) in stats.stats.items()
                      if any(fn == name and file.endswith(suffix) for suffix, name in where))
        print(f"  {part:38s} {seconds:6.2f} s  {100 * seconds / total:5.1f}%")
    stats.sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
