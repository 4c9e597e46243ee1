"""Foundation benchmarks, measured side by side in one run: value iteration batched vs one MDP at
a time on 500 MDPs, and executor training on 500 graphs.

    python benchmarks/foundation.py [--repeats 3]
"""

import argparse
import time

import numpy as np

from cnaplib.executor import train_executor
from cnaplib.mdp import random_mdps, stack_mdps, value_iteration, value_iteration_batch


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="timings are the best of this many runs")
    parser.add_argument("--skip-training", action="store_true", help="only the value-iteration benchmark")
    args = parser.parse_args()

    mdps = random_mdps("erdos-renyi", 500, 20, 5, seed=0)
    p, r, gamma = stack_mdps(mdps)
    t_batch, batch = best_of(lambda: value_iteration_batch(p, r, gamma), args.repeats)
    t_loop, loop = best_of(lambda: [value_iteration(m) for m in mdps], args.repeats)
    assert all(np.array_equal(batch[i].values, loop[i].values) for i in range(len(mdps)))
    print(f"value iteration, 500 MDPs (20 states, 5 actions, eps 1e-4, {batch.n_iterations.mean():.0f} sweeps on average)")
    print(f"  batched        {t_batch * 1e3:8.1f} ms")
    print(f"  one at a time  {t_loop * 1e3:8.1f} ms")
    print(f"  ratio          {t_loop / t_batch:8.1f}x")

    if not args.skip_training:
        start = time.perf_counter()
        _, history = train_executor(mdps, seed=0, progress=False)
        total = time.perf_counter() - start
        print("executor training, 500 Erdos-Renyi graphs (20 states, 5 actions)")
        print(f"  {len(history.losses)} Adam updates in {history.seconds:.1f} s "
              f"({history.seconds / len(history.losses) * 1e3:.2f} ms each); {total:.1f} s with value iteration")


if __name__ == "__main__":
    main()
