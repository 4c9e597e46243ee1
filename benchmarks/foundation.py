"""Foundation benchmarks, measured side by side in one run: value iteration batched vs one MDP at
a time on 500 MDPs, and executor training on 500 graphs with gradients by hand (the default) vs
autograd and torch.optim (``fast=False``), which must give the same weights bit for bit.

    python benchmarks/foundation.py [--repeats 3] [--skip-training] [--device cpu]
"""

import argparse
import importlib
import time

import numpy as np
import torch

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
    parser.add_argument("--device", default="cpu", help="where to train the executor: cpu, cuda or auto")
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
        # torch.optim's first optimizer imports torch._dynamo (seconds, once a process; the path by
        # hand never does): import it now, to compare the training itself.
        importlib.import_module("torch._dynamo")
        print(f"executor training, 500 Erdos-Renyi graphs (20 states, 5 actions), device {args.device}, one thread")
        trained = {}
        for name, fast in (("by hand", True), ("autograd", False)):
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                cpu = time.process_time()
                executor, history = train_executor(mdps, seed=0, progress=False, device=args.device, fast=fast)
                times.append((time.perf_counter() - start, history.seconds, time.process_time() - cpu))
            total, loop, cpu = min(times)
            trained[name] = executor, history
            print(f"  {name:9s} {len(history.losses)} Adam updates in {loop:5.1f} s ({loop / len(history.losses) * 1e3:.3f} ms each); "
                  f"{total:5.1f} s with value iteration ({cpu:5.1f} s CPU)")
        (a, ha), (b, hb) = trained.values()
        same = ha.losses == hb.losses and all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
        print(f"  same losses and weights bit for bit: {same}")


if __name__ == "__main__":
    main()
