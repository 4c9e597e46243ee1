"""Training throughput on the discretised MountainCarContinuous (10 bins), measured side by side in
one run: the discretised PPO baseline and CNAP-R with 1, 2 and 3 message-passing steps, at equal
settings (the dissertation's 5 environments and 5 epochs of minibatch 128; no evaluation).

    python benchmarks/cnap_throughput.py [--rollouts 3] [--steps 200] [--repeats 1]

Each contender trains for ``rollouts`` rollouts of ``steps`` steps in every environment; the rate
is training env steps per second of wall time (rollouts and PPO updates together). Also measured:
one forward pass of the policy on 100 observations, what each step of a 100-episode evaluation
costs (an evaluation is 999 of them unless the flag is reached).

First, what makes the 3-step tree affordable, in the same run: its forward pass on 100
observations with the leaves materialised (``plan(..., return_tree=True)``, the tree built node
by node) or implicit (the default path), before and after ``keep_freed_memory()`` (which the
command line calls; it cannot be undone in a process, so it comes second), and the implicit
path compiled (``compile_planning``, timed after its compilation). The training rates are then
measured eagerly, with freed memory kept.
"""

import argparse
import time

import torch
from record import write_benchmark  # benchmarks/record.py

from cnaplib.agents import make_agent
from cnaplib.envs import DISCRETISED_MCC_ID
from cnaplib.experiments import RESULTS_DIR
from cnaplib.memory import keep_freed_memory
from cnaplib.ppo import PPOConfig, torch_threads, train

N_BINS = 10


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rollouts", type=int, default=3, help="rollouts (one PPO update each)")
    parser.add_argument("--steps", type=int, default=200, help="steps of each of the 5 envs per rollout")
    parser.add_argument("--repeats", type=int, default=1, help="each timing is the best of this many runs")
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "cnap-throughput.json"),
                        help="where the measured rates are written (the book reads them)")
    args = parser.parse_args()
    config = PPOConfig(n_envs=5, n_rollouts=args.rollouts, episodes_per_rollout=None, steps_per_rollout=args.steps,
                       updates_per_rollout=1, ppo_epochs=5, minibatch_size=128)

    def ours(name, depth):
        def run():
            torch.manual_seed(0)
            agent = make_agent(name, 2, N_BINS, depth=depth, seed=0)
            start = time.perf_counter()
            result = train(agent, DISCRETISED_MCC_ID, config, seed=0, progress=False, env_kwargs={"n_bins": N_BINS},
                           eval_episodes=1)
            return result.total_steps / (time.perf_counter() - start - result.eval_time_s)
        return run

    contenders = {
        "PPO (discretised)": ours("ppo", 1),
        "CNAP-R 1 step": ours("xlvin-r", 1),
        "CNAP-R 2 steps": ours("xlvin-r", 2),
        "CNAP-R 3 steps": ours("xlvin-r", 3),
    }
    def forward_ms(name, depth, n=100):
        agent = make_agent(name, 2, N_BINS, depth=depth, seed=0)
        obs = torch.zeros(n, 2).uniform_(-0.5, 0.05)
        with torch.no_grad(), torch_threads(1):
            agent.policy_and_value(obs)
            repeats = 3 if depth == 3 else 20
            start = time.perf_counter()
            for _ in range(repeats):
                agent.policy_and_value(obs)
        return 1000 * (time.perf_counter() - start) / repeats

    def tree_ms(leaves, n=100, repeats=3):
        agent = make_agent("xlvin-r", 2, N_BINS, depth=3, seed=0)
        if leaves == "compiled":
            agent.compile_planning()
        with torch.no_grad(), torch_threads(1):
            z = agent.encoder(torch.zeros(n, 2).uniform_(-0.5, 0.05))
            agent.plan(z, return_tree=leaves == "materialised")  # (and compiles, once per chunk shape)
            start = time.perf_counter()
            for _ in range(repeats):
                agent.plan(z, return_tree=leaves == "materialised")
        return 1000 * (time.perf_counter() - start) / repeats

    tree = {}
    for memory, variants in (("default malloc", ("materialised", "implicit")),
                             ("freed memory kept", ("materialised", "implicit", "compiled"))):
        if memory == "freed memory kept":
            keep_freed_memory()
        for leaves in variants:
            key = f"{leaves} leaves, {memory}" if leaves != "compiled" else f"implicit leaves, {memory}, compiled"
            tree[key] = min(tree_ms(leaves) for _ in range(max(args.repeats, 2)))
            print(f"  3-step tree, {key:50s} {tree[key]:7.1f} ms on 100 observations", flush=True)

    rates, forward = {}, {}
    for (name, fn), (agent, depth) in zip(contenders.items(), [("ppo", 1), ("xlvin-r", 1), ("xlvin-r", 2), ("xlvin-r", 3)]):
        rates[name] = max(fn() for _ in range(args.repeats))
        forward[name] = min(forward_ms(agent, depth) for _ in range(args.repeats))
        print(f"  {name:20s} {rates[name]:9.0f} env steps/s; policy on 100 observations {forward[name]:7.1f} ms", flush=True)
    ppo = rates["PPO (discretised)"]
    steps = config.n_envs * config.n_rollouts * config.steps_per_rollout
    print(f"{DISCRETISED_MCC_ID} ({N_BINS} bins), {steps} training steps: 5 envs x {args.steps} steps x "
          f"{args.rollouts} rollouts, {config.ppo_epochs} epochs of minibatch {config.minibatch_size}; one torch thread")
    for depth in (1, 2, 3):
        name = f"CNAP-R {depth} step" + ("s" if depth > 1 else "")
        print(f"  {name} cost per step: {ppo / rates[name]:6.1f}x the baseline's (tree of {sum(N_BINS**d for d in range(depth + 1))} nodes)")
    settings = {"env": DISCRETISED_MCC_ID, "n_bins": N_BINS, "n_envs": config.n_envs,
                "steps_per_rollout": config.steps_per_rollout, "n_rollouts": config.n_rollouts,
                "ppo_epochs": config.ppo_epochs, "minibatch_size": config.minibatch_size,
                "torch_threads": 1, "repeats": args.repeats}
    write_benchmark(args.out, "python benchmarks/cnap_throughput.py", settings,
                    env_steps_per_second=rates, forward_ms_100_obs=forward, tree_forward_ms_100_obs=tree)


if __name__ == "__main__":
    main()
