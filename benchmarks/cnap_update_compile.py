"""Would compiling CNAP's planner pay in the PPO update? (issue 12's CNAP-cost target)

CNAP-R on MuJoCo compiles its one-step planner for the rollout's single observations
(``CNAP.compile_planning``), where a step is a string of small operations. In a PPO update the
planner runs on a minibatch of 64 states with K = 10 children each (640 rows) and is
differentiated. This benchmark measures, side by side in one process with one torch thread, one
forward and backward pass of that planner (the encoder, the draw and the planned X), eager and
through ``torch.compile``, alternating the two over ``--repeats`` rounds. It also reports the time to
compile and checks that both give the same X and the same gradients, to float rounding.

    python benchmarks/cnap_update_compile.py [--env HalfCheetah-v5] [--passes 200] [--repeats 3] [--profile]

``--profile`` prints, instead, where the eager pass spends its time (torch's profiler, the 15
operations with the most own CPU time over 50 passes) and writes nothing.
"""

from __future__ import annotations

import argparse
import sys
import time

import torch
from record import write_benchmark  # noqa: E402  (benchmarks/record.py)

from cnaplib.agents import make_agent
from cnaplib.experiments import RESULTS_DIR

SHAPES = {"HalfCheetah-v5": (17, 6), "Humanoid-v5": (348, 17), "Swimmer-v5": (8, 2)}
"""task -> (observation size, action dimensions) of gymnasium's -v5 tasks"""
MINIBATCH, N_BINS, K, WIDTH = 64, 11, 10, 64
"""the MuJoCo settings of section 4.4: 2048 / 32 states a minibatch, 11 bins, 10 children, width 64"""


def make(env: str):
    obs_dim, n_dims = SHAPES[env]
    return make_agent("cnap-r", obs_dim, [N_BINS] * n_dims, sampler="manual-gaussian", n_neighbours=K,
                      embedding_dim=WIDTH, hidden_dim=WIDTH, seed=0)


def one_pass(agent, plan, obs) -> torch.Tensor:
    """Encoder, draw and plan for a minibatch, then backward: what an update pays for the planner."""
    z = agent.encoder(obs)
    drawn = agent.draw(z[:, None, :]).detach()
    x = plan(z, drawn)
    x.square().sum().backward()
    return x.detach()


def ms_per_pass(agent, plan, obs, passes: int) -> float:
    start = time.process_time()
    for _ in range(passes):
        one_pass(agent, plan, obs)
    return (time.process_time() - start) / passes * 1e3


def same_function(agent, compiled, obs) -> dict:
    """X and every parameter's gradient, eager against compiled, on one minibatch with one draw."""
    with torch.no_grad():
        drawn = agent.draw(agent.encoder(obs)[:, None, :])
    grads = []
    for plan in (agent._plan_one_step, compiled):
        agent.zero_grad(set_to_none=True)
        x = plan(agent.encoder(obs), drawn)
        x.square().sum().backward()
        grads.append((x.detach(), [p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in agent.parameters()]))
    (xe, ge), (xc, gc) = grads
    grad_diff = max(float((a - b).abs().max()) for a, b in zip(ge, gc))
    return {"max_abs_diff_x": float((xe - xc).abs().max()), "max_abs_diff_grad": grad_diff,
            "allclose": bool(torch.allclose(xe, xc, atol=1e-5) and all(torch.allclose(a, b, atol=1e-4) for a, b in zip(ge, gc)))}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=sorted(SHAPES), default="HalfCheetah-v5")
    parser.add_argument("--passes", type=int, default=200, help="forward and backward passes per timing")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of eager then compiled (the best of each counts)")
    parser.add_argument("--profile", action="store_true", help="profile the eager pass instead (writes nothing)")
    args = parser.parse_args(argv)
    if args.passes < 1 or args.repeats < 1:
        parser.error(f"--passes and --repeats must be at least 1, got {args.passes} and {args.repeats}")
    torch.set_num_threads(1)
    agent = make(args.env)
    obs = torch.randn(MINIBATCH, SHAPES[args.env][0], generator=torch.Generator().manual_seed(0))
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        for _ in range(10):
            one_pass(agent, agent._plan_one_step, obs)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(50):
                one_pass(agent, agent._plan_one_step, obs)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
        return
    compiled = torch.compile(agent._plan_one_step, dynamic=False)
    start = time.perf_counter()
    one_pass(agent, compiled, obs)  # compiles the forward and the backward graph
    compile_s = time.perf_counter() - start
    for plan in (agent._plan_one_step, compiled):  # warm-up
        for _ in range(10):
            one_pass(agent, plan, obs)
    eager, comp = [], []
    for _ in range(args.repeats):
        eager.append(ms_per_pass(agent, agent._plan_one_step, obs, args.passes))
        comp.append(ms_per_pass(agent, compiled, obs, args.passes))
    check = same_function(agent, compiled, obs)
    result = {"eager_ms": min(eager), "compiled_ms": min(comp), "compiled_over_eager": min(comp) / min(eager),
              "compile_seconds": compile_s, "all_eager_ms": eager, "all_compiled_ms": comp, **check}
    print(f"{args.env}, minibatch {MINIBATCH} x K {K}, forward and backward of the planner (CPU ms per pass, "
          f"best of {args.repeats}): eager {result['eager_ms']:.2f}, compiled {result['compiled_ms']:.2f} "
          f"({result['compiled_over_eager']:.2f}x); compiling took {compile_s:.0f} s; "
          f"same function to rounding: {check['allclose']} (X {check['max_abs_diff_x']:.1e}, "
          f"gradients {check['max_abs_diff_grad']:.1e})")
    write_benchmark(RESULTS_DIR / "benchmarks" / "cnap_update_compile.json", "python " + " ".join(sys.argv),
                    {"env": args.env, "passes": args.passes, "repeats": args.repeats, "minibatch": MINIBATCH,
                     "n_bins": N_BINS, "k": K, "width": WIDTH, "threads": 1}, **result)


if __name__ == "__main__":
    main()
