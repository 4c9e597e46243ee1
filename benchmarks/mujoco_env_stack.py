"""What one environment step costs around MuJoCo's physics: gymnasium's vector stack against ours.

    MUJOCO_GL=egl python benchmarks/mujoco_env_stack.py [--steps 3000] [--repeats 5]

For Swimmer, HalfCheetah and Humanoid (one copy, as the MuJoCo experiments train), the CPU time per
step (``time.process_time``) of

* ``physics``: the bare gymnasium environment (``env.unwrapped.step``, reset where an episode
  ends) with the bins' torques looked up beforehand: what no stack can save;
* ``gymnasium``: ``make_vector_env(id, 1)``, gymnasium's ``SyncVectorEnv`` over ``gym.make``'s
  wrappers and ``DiscretiseActions``, what training used before ``DiscretisedMujocoVectorEnv``;
* ``ours``: ``make_vector_env(id, 1, vectorization_mode="vector_entry_point")``,
  :class:`cnaplib.envs.DiscretisedMujocoVectorEnv`, what training uses now;

each also behind ``NormaliseVector`` (``+ normalise``), as PPO steps it. The same random bins drive
every stack; the stacks alternate within each repeat and a cost is the best of the repeats (the
steadiest on a shared machine). The overhead of a stack is its cost minus the physics'.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from record import write_benchmark  # noqa: E402  (benchmarks/record.py)

from cnaplib.envs import DISCRETISED_MUJOCO_IDS, NormaliseVector, make_vector_env, quiet_mujoco  # noqa: E402
from cnaplib.experiments import RESULTS_DIR  # noqa: E402

ENVS = ("Swimmer-v5", "HalfCheetah-v5", "Humanoid-v5")
STACKS = ("physics", "gymnasium", "gymnasium + normalise", "ours", "ours + normalise")


def build(env: str, stack: str, bins: np.ndarray):
    """(reset, step) of one stack; ``step(t)`` takes the bins of row ``t``."""
    env_id = DISCRETISED_MUJOCO_IDS[env]
    if stack == "physics":  # the torques are looked up before the clock starts
        envs = make_vector_env(env_id, 1, vectorization_mode="vector_entry_point")
        raw = envs._envs[0]
        torques = envs.values[np.arange(bins.shape[1]), bins].astype(np.float32)  # (steps, D)
        limit = envs.max_episode_steps
        state = {"steps": 0}

        def step(t):  # resets where the stacks do (a fallen Humanoid's contacts cost more physics)
            terminated = raw.step(torques[t])[2]
            state["steps"] += 1
            if terminated or state["steps"] == limit:
                raw.reset()
                state["steps"] = 0

        def reset(seed):
            state["steps"] = 0
            return raw.reset(seed=seed)

        return reset, step
    mode = "vector_entry_point" if stack.startswith("ours") else "sync"
    envs = make_vector_env(env_id, 1, vectorization_mode=mode)
    if stack.endswith("normalise"):
        envs = NormaliseVector(envs)
    batches = bins[:, None, :]  # (steps, 1 copy, D)
    return (lambda seed: envs.reset(seed=seed)), (lambda t: envs.step(batches[t]))


def measure(env: str, steps: int, repeats: int) -> dict:
    n_dims = len(make_vector_env(DISCRETISED_MUJOCO_IDS[env], 1).single_action_space.nvec)
    bins = np.random.default_rng(0).integers(0, 11, size=(steps, n_dims))
    stacks = {name: build(env, name, bins) for name in STACKS}
    costs = {name: [] for name in STACKS}
    for _ in range(repeats):
        for name, (reset, step) in stacks.items():
            reset(0)
            start = time.process_time()
            for t in range(steps):
                step(t)
            costs[name].append(1e6 * (time.process_time() - start) / steps)
    best = {name: min(c) for name, c in costs.items()}
    return {"us_per_step": best, "all_us_per_step": costs,
            "overhead_us": {name: best[name] - best["physics"] for name in STACKS[1:]}}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="steps per stack and repeat (episodes of 1000 reset)")
    parser.add_argument("--repeats", type=int, default=5, help="a cost is the best of this many")
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "mujoco_env_stack.json"))
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    quiet_mujoco()
    results = {env: measure(env, args.steps, args.repeats) for env in ENVS}
    print(f"\nCPU-us per step, one copy, best of {args.repeats} x {args.steps} steps\n")
    print("| stack | " + " | ".join(ENVS) + " |")
    print("|---|" + "---:|" * len(ENVS))
    for name in STACKS:
        print(f"| {name} | " + " | ".join(f"{results[e]['us_per_step'][name]:.0f}" for e in ENVS) + " |")
    ratios = {f"{env}: overhead of gymnasium + normalise / ours + normalise":
              results[env]["overhead_us"]["gymnasium + normalise"] / results[env]["overhead_us"]["ours + normalise"]
              for env in ENVS}
    for name, value in ratios.items():
        print(f"{name}: {value:.2f}")
    write_benchmark(args.out, "python benchmarks/mujoco_env_stack.py " + " ".join(sys.argv[1:]),
                    {"steps": args.steps, "repeats": args.repeats, "envs": list(ENVS), "copies": 1,
                     "metric": "CPU microseconds per step (time.process_time), best of the repeats"},
                    results=results, ratios=ratios)


if __name__ == "__main__":
    main()
