"""The value-iteration executor: message passing, invariances, training, pretrained weights."""

import numpy as np
import pytest
import torch

from cnaplib.executor import (
    ExecutorConfig,
    MDPGraphs,
    MessagePassing,
    ValueIterationExecutor,
    _cosine_lrs,
    _GraphConstants,
    _StepByHand,
    evaluate_executor,
    train_executor,
)
from cnaplib.mdp import (
    TabularMDP,
    binary_tree_mdps,
    greedy_policy,
    random_mdp,
    random_mdps,
    value_iteration,
    value_iteration_batch,
)
from cnaplib.threads import torch_threads
from cnaplib.weights import PRETRAINED, load_pretrained, pretrained_info


def messages_edge_by_edge(layer, h, adjacency, edge_h):
    """The message layer applied literally: M([h_s, h_s', e_ss']) per edge, then aggregated."""
    n = h.shape[0]
    out = torch.zeros_like(h)
    for i in range(n):
        msgs = [
            layer.message(torch.cat([h[i], h[j], edge_h[i, j]]))
            for j in range(n)
            if adjacency[i, j] > 0
        ]
        if msgs:
            stacked = torch.stack(msgs)
            out[i] = stacked.sum(0) if layer.aggregation == "sum" else stacked.amax(0)
    return h + out


@pytest.mark.parametrize("aggregation", ["sum", "max"])
def test_message_passing_equals_edge_by_edge(aggregation):
    torch.manual_seed(0)
    n, hd = 7, 6
    layer = MessagePassing(hd, aggregation)
    h = torch.randn(n, hd)
    adjacency = (torch.rand(n, n) < 0.4).float()
    adjacency[3] = 0  # a node with no incoming message
    edge_h = torch.randn(n, n, hd) * adjacency[..., None]
    expected = messages_edge_by_edge(layer, h, adjacency, edge_h)
    got = layer(h, adjacency, edge_h=edge_h)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("aggregation", ["sum", "max"])
def test_executor_is_equivariant_to_permuting_states(aggregation):
    torch.manual_seed(0)
    executor = ValueIterationExecutor(ExecutorConfig(aggregation=aggregation, layernorm=True))
    mdp = random_mdp("erdos-renyi", 12, 3, seed=1, structure="per-action")
    perm = np.random.default_rng(0).permutation(12)
    values = executor.predict_values(mdp, 5)
    permuted = executor.predict_values(mdp.permuted(perm), 5)
    np.testing.assert_allclose(permuted, values[:, perm], rtol=1e-4, atol=1e-5)


def test_executor_is_invariant_to_permuting_actions():
    torch.manual_seed(0)
    executor = ValueIterationExecutor()
    mdp = random_mdp("erdos-renyi", 10, 4, seed=2, structure="per-action")
    order = [2, 0, 3, 1]
    swapped = type(mdp)(mdp.transitions[order], mdp.rewards[:, order], mdp.gamma)
    np.testing.assert_allclose(executor.predict_values(mdp, 4), executor.predict_values(swapped, 4), rtol=1e-5, atol=1e-6)


def test_shapes_and_batching():
    torch.manual_seed(0)
    executor = ValueIterationExecutor()
    mdps = random_mdps("grid", 3, 20, 5, seed=0)
    graphs = MDPGraphs.from_mdps(mdps)
    assert graphs.adjacency.shape == (3, 5, 20, 20)
    delta = executor(torch.zeros(4, 3, 20), graphs)
    assert delta.shape == (4, 3, 20)
    trace = executor.rollout(graphs, 6)
    assert trace.shape == (7, 3, 20) and torch.all(trace[0] == 0)
    one = executor.predict_values(mdps[1], 6)
    assert one.shape == (7, 20)
    np.testing.assert_allclose(one, trace[:, 1].numpy(), rtol=1e-5, atol=1e-6)


def test_a_training_step_lowers_the_loss():
    torch.manual_seed(0)
    executor = ValueIterationExecutor()
    mdp = random_mdp("erdos-renyi", 20, 5, seed=0)
    trace = torch.as_tensor(value_iteration(mdp).values, dtype=torch.float32)
    graphs = MDPGraphs.from_mdps([mdp])
    x, y = trace[:-1, None], (trace[1:] - trace[:-1])[:, None]
    before = torch.mean((executor(x, graphs) - y) ** 2)
    grads = torch.autograd.grad(before, list(executor.parameters()))
    sq_norm = sum((g**2).sum() for g in grads)
    # A step that first-order Taylor says removes 10% of the loss.
    lr = 0.1 * before.item() / sq_norm.item()
    with torch.no_grad():
        for p, g in zip(executor.parameters(), grads):
            p -= lr * g
    after = torch.mean((executor(x, graphs) - y) ** 2)
    assert after.item() < before.item()


def test_training_is_deterministic_and_learns():
    mdps = random_mdps("erdos-renyi", 30, 20, 5, seed=7)
    a, hist_a = train_executor(mdps, seed=3, progress=False)
    b, hist_b = train_executor(mdps, seed=3, progress=False)
    for (name, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(pa, pb), name
    assert hist_a.losses == hist_b.losses
    # Even 30 graphs teach it a lot: the late loss is far below the early loss.
    assert np.mean(hist_a.losses[-200:]) < 0.2 * np.mean(hist_a.losses[:200])


def test_rollout_length_and_metrics():
    executor = load_pretrained("erdos-renyi-20x5")
    mdps = random_mdps("erdos-renyi", 4, 20, 5, seed=123)
    scores = evaluate_executor(executor, mdps)
    assert scores.n_iterations.tolist() == [value_iteration(m).n_iterations for m in mdps]
    assert scores.mse.shape == scores.accuracy.shape == (4,)
    assert ((0 <= scores.accuracy) & (scores.accuracy <= 100)).all()
    # Hand check of one graph's metrics.
    mdp = mdps[0]
    vi = value_iteration(mdp)
    v = executor.predict_values(mdp, vi.n_iterations)[-1]
    assert scores.mse[0] == pytest.approx(np.mean((v - vi.values[-1]) ** 2), rel=1e-5)
    assert scores.accuracy[0] == pytest.approx(100 * np.mean(greedy_policy(mdp, v) == vi.policy))


def optimal_q(mdp):
    """Q* by policy iteration, each policy evaluated exactly by a linear solve.

    A ground truth of its own: no value iteration, no ``bellman_q``, no executor scoring code.
    """
    s = np.arange(mdp.n_states)
    policy = np.zeros(mdp.n_states, dtype=np.int64)
    for _ in range(1000):
        v = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * mdp.transitions[policy, s], mdp.rewards[s, policy])
        q = mdp.rewards + mdp.gamma * np.einsum("ast,t->sa", mdp.transitions, v)
        better = q.max(axis=1) > q[s, policy] + 1e-12
        if not better.any():
            return q
        policy = np.where(better, q.argmax(axis=1), policy)
    raise AssertionError("policy iteration did not converge")


def independent_scores(executor, mdps):
    """Per graph: the % of states whose greedy action for the executor's values is optimal under
    Q*, and the MSE of those values against value iteration's V_T.

    The protocol of section 4.1: the executor runs from V_0 = 0 for as many steps T as value
    iteration needs to converge to ``eps``, one graph at a time (on one thread: many small steps).
    """
    accuracy, mse = [], []
    for mdp in mdps:
        vi = value_iteration(mdp, eps=executor.config.eps)
        with torch_threads(1):
            v = executor.predict_values(mdp, vi.n_iterations)[-1].astype(np.float64)
        q_star = optimal_q(mdp)
        bound = mdp.gamma * executor.config.eps / (1 - mdp.gamma)  # V_T is that close to V*
        assert np.abs(vi.values[-1] - q_star.max(axis=1)).max() <= bound + 1e-9
        greedy = (mdp.rewards + mdp.gamma * np.einsum("ast,t->sa", mdp.transitions, v)).argmax(axis=1)
        optimal = q_star[np.arange(mdp.n_states), greedy] >= q_star.max(axis=1) - 1e-6  # ties are optimal too
        accuracy.append(100.0 * optimal.mean())
        mse.append(np.mean((v - vi.values[-1]) ** 2))
    return np.array(accuracy), np.array(mse)


def test_independent_scores_on_a_hand_computed_mdp():
    """Two states, two actions, gamma 0.5: from 0, action 1 pays 1 and moves to the absorbing
    state 1; action 0 pays 0 and stays. State 1 pays 2 per step for either action.
    V*(1) = 2 / (1 - 0.5) = 4, Q*(0, 1) = 1 + 0.5 * 4 = 3, and Q*(0, 0) = 0.5 V*(0) = 1.5."""
    p = np.zeros((2, 2, 2))
    p[0, 0, 0] = p[1, 0, 1] = p[:, 1, 1] = 1.0
    mdp = TabularMDP(p, np.array([[0.0, 1.0], [2.0, 2.0]]), 0.5)
    np.testing.assert_allclose(optimal_q(mdp), [[1.5, 3.0], [4.0, 4.0]])

    class Fixed:  # an "executor" that predicts the given values whatever the step
        config = ExecutorConfig()

        def __init__(self, v):
            self.v = np.asarray(v, dtype=np.float64)

        def predict_values(self, mdp, n_steps):
            return np.stack([self.v] * (n_steps + 1))

    v_t = value_iteration(mdp, eps=ExecutorConfig().eps).values[-1]
    accuracy, mse = independent_scores(Fixed([3.0, 4.0]), [mdp])
    assert accuracy[0] == 100.0 and mse[0] == pytest.approx(np.mean((np.array([3.0, 4.0]) - v_t) ** 2))
    # V(1) = -10 makes staying at 0 look better: state 0 goes wrong, state 1 (a tie) stays right.
    assert independent_scores(Fixed([0.0, -10.0]), [mdp])[0][0] == 50.0


@pytest.mark.parametrize("name", list(PRETRAINED))
def test_pretrained_weights_load_and_reach_their_recorded_accuracy(name):
    """The shipped weights reproduce the accuracy and MSE their JSON records, recomputed here
    against an independent ground truth on the same 40 validation graphs (remade from their seed)."""
    info = pretrained_info(name)
    assert info["command"] == f"python -m cnaplib train-executor {name}"
    executor = load_pretrained(name)
    spec = PRETRAINED[name]
    assert set(info["validation"]) == set(spec.validate_on)
    for family, rec in info["validation"].items():
        mdps = spec.validation_mdps(family)
        assert rec["n_graphs"] == len(mdps)
        accuracy, mse = independent_scores(executor, mdps)
        assert accuracy.mean() == pytest.approx(rec["accuracy_mean"], abs=1e-6)
        assert mse.mean() == pytest.approx(rec["mse_mean"], rel=1e-4)


def test_shipped_erdos_renyi_executor_is_accurate():
    # Must-show 3 of the foundation issue: at least 95% on fresh 20x5 graphs, measured here on
    # graphs neither trained nor validated on (training seed 0, validation seed [0, 1]).
    executor = load_pretrained("erdos-renyi-20x5")
    for family in ("erdos-renyi", "barabasi-albert"):
        accuracy, _ = independent_scores(executor, random_mdps(family, 40, 20, 5, seed=[2024, 3]))
        assert accuracy.mean() >= 95, family


def test_bad_executor_arguments():
    with pytest.raises(ValueError, match="aggregation must be one of"):
        ExecutorConfig(aggregation="mean")
    with pytest.raises(ValueError, match="hidden_dim must be a positive integer"):
        ExecutorConfig(hidden_dim=0)
    with pytest.raises(ValueError, match="lr_schedule"):
        ExecutorConfig(lr_schedule="step")
    with pytest.raises(ValueError, match="n_steps must be a non-negative integer"):
        ValueIterationExecutor().predict_values(random_mdp("line", 5, 2), -1)
    with pytest.raises(ValueError, match="name must be one of"):
        load_pretrained("erdos-renyi-99x9")


def test_mixed_shapes_are_scored_in_order():
    executor = load_pretrained("erdos-renyi-20x5")
    mdps = [random_mdp("line", 5, 2, seed=0), random_mdp("line", 6, 3, seed=0), random_mdp("line", 5, 2, seed=1)]
    mixed = evaluate_executor(executor, mdps)
    for i, m in enumerate(mdps):
        alone = evaluate_executor(executor, [m])
        assert mixed.accuracy[i] == alone.accuracy[0]
        assert mixed.mse[i] == pytest.approx(alone.mse[0], rel=1e-5)


# --------------------------------------------------------------------------------------------
# The training step by hand (train_executor's default) against autograd and torch.optim
# --------------------------------------------------------------------------------------------


def train_reference(mdps, config, seed):
    """The training loop as first written: the module's forward, autograd, torch.optim.Adam and
    its scheduler, one ``loss.item()`` per update. Returns (state dict, losses)."""
    with torch_threads(1):
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        executor = ValueIterationExecutor(config)
        opt = torch.optim.Adam(executor.parameters(), lr=config.lr, fused=True)
        samples = []
        for mdp in mdps:
            vi = value_iteration_batch(mdp.transitions[None], mdp.rewards[None], mdp.gamma, eps=config.eps)
            samples.append((MDPGraphs.from_mdps([mdp]), torch.as_tensor(vi.values[:, 0], dtype=torch.float32)))
        n_updates = config.epochs * sum(-(-(len(v) - 1) // config.steps_per_batch) for _, v in samples)
        if config.lr_schedule == "cosine":
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_updates)
        else:
            sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
        losses = []
        for _ in range(config.epochs):
            for i in rng.permutation(len(samples)):
                graphs, values = samples[i]
                inputs, targets = values[:-1], values[1:] - values[:-1]
                for lo in range(0, len(inputs), config.steps_per_batch):
                    x = inputs[lo : lo + config.steps_per_batch, None]
                    y = targets[lo : lo + config.steps_per_batch, None]
                    loss = torch.mean((executor(x, graphs) - y) ** 2)
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    sched.step()
                    losses.append(loss.item())
    return executor.state_dict(), losses


TRAINING_CASES = {
    "default": (lambda: random_mdps("erdos-renyi", 6, 20, 5, seed=11), ExecutorConfig()),
    # k > 1 steps per update (a short last chunk too), two epochs, a constant rate.
    "3 steps per update": (lambda: random_mdps("barabasi-albert", 4, 12, 3, seed=12), ExecutorConfig(steps_per_batch=3, epochs=2)),
    "constant lr": (lambda: random_mdps("grid", 4, 9, 4, seed=13), ExecutorConfig(lr_schedule="constant", hidden_dim=7)),
    # Binary trees have actions tied at the max (absorbing leaves): the max's gradient is shared.
    "binary trees": (lambda: binary_tree_mdps(20, seed=14), ExecutorConfig()),
}


@pytest.mark.parametrize("case", list(TRAINING_CASES))
def test_training_by_hand_is_autograd_bit_for_bit(case):
    make_mdps, config = TRAINING_CASES[case]
    mdps = make_mdps()
    ref_state, ref_losses = train_reference(mdps, config, seed=5)
    for fast in (True, False):
        executor, history = train_executor(mdps, config, seed=5, progress=False, fast=fast)
        assert history.losses == ref_losses, fast
        for name, value in executor.state_dict().items():
            assert torch.equal(value, ref_state[name]), (fast, name)


def test_gradients_by_hand_equal_autograd_with_ties():
    """One step at a random state, where two actions are identical (every state ties between them)
    and one state has no successors; the gradients and loss must be autograd's, bit for bit."""
    torch.manual_seed(3)
    mdp = random_mdp("erdos-renyi", 15, 4, seed=3)
    p, r = mdp.transitions.copy(), mdp.rewards.copy()
    p[2], r[:, 2] = p[0], r[:, 0]
    p[1, 4] = 0  # state 4 hears nothing under action 1 (MDPGraphs does not ask rows to sum to 1)
    graphs = MDPGraphs.from_arrays(p[None], r[None], mdp.gamma)
    executor = ValueIterationExecutor(ExecutorConfig(hidden_dim=8))
    k, a, s = 2, mdp.n_actions, mdp.n_states
    values = torch.randn(k, 1, s)
    target = torch.randn(k, 1, s)
    loss = torch.mean((executor(values, graphs) - target) ** 2)
    expected = torch.autograd.grad(loss, list(executor.parameters()))
    x = torch.stack([values[:, :, None, :].expand(k, 1, a, s), graphs.rewards[None].expand(k, 1, a, s)], dim=-1)
    with torch.no_grad():
        got_loss, got = _StepByHand(executor).loss_and_grads(x.reshape(-1, 2), target.reshape(-1, 1), _GraphConstants(graphs))
    assert torch.equal(got_loss, loss.detach())
    for (name, _), g, e in zip(executor.named_parameters(), got, expected):
        assert g.shape == e.shape and torch.equal(g, e), name


@pytest.mark.parametrize("n_updates", [1, 2, 7, 1000])
def test_cosine_lrs_are_the_schedulers(n_updates):
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.005)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_updates)
    expected = []
    for _ in range(n_updates):
        expected.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert _cosine_lrs(0.005, n_updates) == expected


def test_device_argument():
    mdps = random_mdps("erdos-renyi", 2, 10, 3, seed=4)
    a, hist_a = train_executor(mdps, seed=1, progress=False)
    b, hist_b = train_executor(mdps, seed=1, progress=False, device="cpu")
    assert hist_a.losses == hist_b.losses
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    test = random_mdps("erdos-renyi", 3, 10, 3, seed=5)
    default, on_cpu = evaluate_executor(a, test), evaluate_executor(a, test, device="cpu")
    assert np.array_equal(default.mse, on_cpu.mse) and np.array_equal(default.accuracy, on_cpu.accuracy)
    graphs = MDPGraphs.from_mdps(test).to("cpu")
    assert graphs.adjacency.shape == (3, 3, 10, 10)


def test_bad_device_and_fast_arguments(monkeypatch):
    mdps = random_mdps("erdos-renyi", 1, 5, 2, seed=0)
    with pytest.raises(ValueError, match="device must be one of"):
        train_executor(mdps, progress=False, device="tpu")
    with pytest.raises(ValueError, match="device must be one of"):
        evaluate_executor(ValueIterationExecutor(), mdps, device="gpu")
    with pytest.raises(ValueError, match="fast must be True or False, got 1"):
        train_executor(mdps, progress=False, fast=1)
    monkeypatch.setenv("CNAP_DEVICE", "tpu")
    with pytest.raises(ValueError, match="environment variable CNAP_DEVICE must be one of"):
        train_executor(mdps, progress=False)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_training_and_evaluation_on_a_gpu():
    mdps = random_mdps("erdos-renyi", 3, 20, 5, seed=6)
    cpu, hist_cpu = train_executor(mdps, seed=2, progress=False, device="cpu")
    for fast in (True, False):
        gpu, hist_gpu = train_executor(mdps, seed=2, progress=False, device="cuda", fast=fast)
        assert all(p.device.type == "cpu" for p in gpu.parameters())  # it comes back on the CPU
        # Other kernels, other roundings: close early on, not equal.
        np.testing.assert_allclose(hist_gpu.losses[:20], hist_cpu.losses[:20], rtol=1e-3, atol=1e-5)
    test = random_mdps("erdos-renyi", 4, 20, 5, seed=7)
    on_gpu, on_cpu = evaluate_executor(cpu, test, device="cuda"), evaluate_executor(cpu, test, device="cpu")
    assert all(p.device.type == "cpu" for p in cpu.parameters())  # evaluated on a copy
    np.testing.assert_allclose(on_gpu.mse, on_cpu.mse, rtol=1e-3, atol=1e-6)
    assert np.abs(on_gpu.accuracy - on_cpu.accuracy).max() <= 100 / 20  # at most a state's greedy action flips
