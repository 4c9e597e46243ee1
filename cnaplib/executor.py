"""The message-passing GNN that imitates value iteration one step at a time (section 3.2).

Each action of an MDP is its own graph on the states. One executor step reads node features
``(V_t(s), r(s, a))`` on every action graph and edge features ``(gamma, p(s'|s, a))``, passes one
round of messages along each graph (a message per edge, one linear layer on
``[h_receiver, h_sender, e]``, summed at the receiver), keeps the residual, takes the max over
the action graphs (the max of the Bellman update) and decodes the value update
``V_{t+1}(s) - V_t(s)``. Trained with teacher forcing on value-iteration traces, it is rolled out
on its own predictions at test time for as many steps as value iteration took.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from tqdm import tqdm  # text bars; tqdm.auto warns where ipywidgets is absent

from .mdp import TabularMDP, bellman_q, stack_mdps, value_iteration_batch
from .threads import torch_threads

AGGREGATIONS = ("sum", "max")
TIE_TOLERANCE = 1e-9


@dataclass
class ExecutorConfig:
    """Architecture and training settings of the value-iteration executor (appendix A.5.1)."""

    hidden_dim: int = 50
    """width of node, edge and message embeddings"""
    aggregation: str = "sum"
    """how a node combines its incoming messages: 'sum' (section 3.2) or 'max'"""
    layernorm: bool = False
    """apply LayerNorm after the residual update"""
    lr: float = 0.005
    """Adam learning rate"""
    eps: float = 1e-4
    """value iteration stops when max_s |V_{t+1} - V_t| < eps; also sets the rollout length"""
    steps_per_batch: int = 1
    """value-iteration steps of one graph per Adam update (1: one update per step, as the original)"""
    epochs: int = 1
    """passes over the training graphs"""
    lr_schedule: str = "cosine"
    """'constant', or 'cosine' decay to 0 over training (a late low rate sharpens long rollouts)"""

    def __post_init__(self):
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        for name in ("hidden_dim", "steps_per_batch", "epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        if not self.eps > 0:
            raise ValueError(f"eps must be positive, got {self.eps!r}")


# --------------------------------------------------------------------------------------------
# Graphs: a batch of MDPs as dense adjacency per action
# --------------------------------------------------------------------------------------------


@dataclass
class MDPGraphs:
    """B MDPs of one shape as B * A dense graphs over the S states.

    In the graph of action a, state s (the receiver) hears from every successor s' with
    ``p(s'|s, a) > 0`` (a sender), as the Bellman update reads V(s'). The edge features are
    ``(gamma, p(s'|s, a))``.
    """

    adjacency: torch.Tensor  # (B, A, S, S): 1 where p(s'|s, a) > 0
    edge_features: torch.Tensor  # (B, A, S, S, 2): (gamma, p)
    rewards: torch.Tensor  # (B, A, S)
    in_degree: torch.Tensor  # (B, A, S, 1): number of successors
    edge_feature_sum: torch.Tensor  # (B, A, S, 2): edge features summed over each state's successors

    @classmethod
    def from_arrays(cls, p: np.ndarray, r: np.ndarray, gamma) -> "MDPGraphs":
        p_t = torch.as_tensor(p, dtype=torch.float32)  # (B, A, S, S)
        adjacency = (p_t > 0).float()
        gamma_t = torch.as_tensor(np.asarray(gamma, dtype=np.float32)).reshape(-1, 1, 1, 1)
        edge_features = torch.stack([gamma_t.expand_as(p_t) * adjacency, p_t], dim=-1)
        rewards = torch.as_tensor(r, dtype=torch.float32).transpose(1, 2).contiguous()  # (B, A, S)
        in_degree = adjacency.sum(-1, keepdim=True)
        return cls(adjacency, edge_features, rewards, in_degree, edge_features.sum(-2))

    @classmethod
    def from_mdps(cls, mdps: list[TabularMDP]) -> "MDPGraphs":
        return cls.from_arrays(*stack_mdps(mdps))

    @property
    def n_batch(self) -> int:
        return self.adjacency.shape[0]

    @property
    def n_actions(self) -> int:
        return self.adjacency.shape[1]

    @property
    def n_states(self) -> int:
        return self.adjacency.shape[2]


# --------------------------------------------------------------------------------------------
# The network
# --------------------------------------------------------------------------------------------


class MessagePassing(nn.Module):
    """One round of messages ``M([h_receiver, h_sender, e])``, aggregated and added to h (eq. 3.2.3-3.2.5).

    ``message`` is a single ``nn.Linear(3H, H)``. With sum aggregation we use its linearity: the
    sum of a node's messages is ``deg * (W_r h + b) + W_s (sum of sender h) + W_e (sum of edge e)``,
    so only per-node sums are needed, never a tensor per edge. A test checks both aggregations
    against the message computed edge by edge.
    """

    def __init__(self, hidden_dim: int, aggregation: str = "sum", layernorm: bool = False):
        super().__init__()
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")
        self.hidden_dim = hidden_dim
        self.aggregation = aggregation
        self.message = nn.Linear(3 * hidden_dim, hidden_dim)
        self.norm = nn.LayerNorm(hidden_dim) if layernorm else nn.Identity()

    def forward(self, h, adjacency, edge_h=None, edge_h_sum=None):
        """h (..., N, H); adjacency (..., N, N) with adjacency[i, j] = 1 for an edge j -> i.

        Sum aggregation needs ``edge_h_sum`` (..., N, H), the sum of the embeddings of each
        node's incoming edges (or ``edge_h`` to sum here); max needs ``edge_h`` (..., N, N, H).
        """
        w_recv, w_send, w_edge = self.message.weight.split(self.hidden_dim, dim=1)  # each (H, H)
        if self.aggregation == "sum":
            if edge_h_sum is None:
                edge_h_sum = torch.einsum("...ij,...ijh->...ih", adjacency, edge_h)
            in_degree = adjacency.sum(-1, keepdim=True)  # (..., N, 1)
            agg = (
                in_degree * (h @ w_recv.T + self.message.bias)
                + adjacency @ (h @ w_send.T)
                + edge_h_sum @ w_edge.T
            )
        else:
            if edge_h is None:
                raise ValueError("max aggregation needs the per-edge embeddings edge_h")
            msg = (
                (h @ w_recv.T)[..., :, None, :]
                + (h @ w_send.T)[..., None, :, :]
                + edge_h @ w_edge.T
                + self.message.bias
            )  # (..., N, N, H)
            msg = msg.masked_fill(adjacency[..., None] == 0, float("-inf")).amax(dim=-2)
            agg = torch.where(adjacency.sum(-1, keepdim=True) > 0, msg, torch.zeros_like(msg))
        return self.norm(h + agg)


class ValueIterationExecutor(nn.Module):
    """Encoder -> message passing per action graph -> max over actions -> decoder of the value update."""

    def __init__(self, config: ExecutorConfig | None = None):
        super().__init__()
        self.config = config or ExecutorConfig()
        hd = self.config.hidden_dim
        self.node_encoder = nn.Linear(2, hd, bias=False)  # (V(s), r(s, a))
        self.edge_encoder = nn.Linear(2, hd)  # (gamma, p(s'|s, a))
        self.processor = MessagePassing(hd, self.config.aggregation, self.config.layernorm)
        self.decoder = nn.Linear(hd, 1)

    def forward(self, values: torch.Tensor, graphs: MDPGraphs) -> torch.Tensor:
        """One step: ``values`` (K, B, S) -> predicted ``V_{t+1} - V_t`` (K, B, S).

        K value vectors over the same B graphs (K steps of one trace, say) go through at once.
        """
        k = values.shape[0]
        b, a, s = graphs.n_batch, graphs.n_actions, graphs.n_states
        v = values[:, :, None, :].expand(k, b, a, s)
        r = graphs.rewards[None].expand(k, b, a, s)
        h = self.node_encoder(torch.stack([v, r], dim=-1))  # (K, B, A, S, H)
        adjacency = graphs.adjacency[None]  # (1, B, A, S, S)
        if self.processor.aggregation == "sum":
            # The edge encoder is linear too: sum the raw edge features, then encode once per node.
            edge_h_sum = graphs.edge_feature_sum @ self.edge_encoder.weight.T + graphs.in_degree * self.edge_encoder.bias
            h = self.processor(h, adjacency, edge_h_sum=edge_h_sum[None])
        else:
            h = self.processor(h, adjacency, edge_h=self.edge_encoder(graphs.edge_features)[None])
        h = h.amax(dim=2)  # max over action graphs: (K, B, S, H)
        return self.decoder(h).squeeze(-1)

    @torch.no_grad()
    def rollout(self, graphs: MDPGraphs, n_steps: int) -> torch.Tensor:
        """Run ``n_steps`` steps on its own predictions from V_0 = 0: returns (n_steps+1, B, S)."""
        v = torch.zeros(1, graphs.n_batch, graphs.n_states)
        trace = [v[0]]
        for _ in range(n_steps):
            v = v + self(v, graphs)
            trace.append(v[0])
        return torch.stack(trace)

    def predict_values(self, mdp: TabularMDP, n_steps: int) -> np.ndarray:
        """The predicted trace (n_steps+1, S) on one MDP, starting from V_0 = 0."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"n_steps must be a non-negative integer, got {n_steps!r}")
        return self.rollout(MDPGraphs.from_mdps([mdp]), int(n_steps))[:, 0].numpy()


# --------------------------------------------------------------------------------------------
# Training and evaluation
# --------------------------------------------------------------------------------------------


@dataclass
class TrainingHistory:
    losses: list[float]  # one per Adam update
    seconds: float

    def to_dict(self):
        return asdict(self)


def train_executor(
    mdps: list[TabularMDP],
    config: ExecutorConfig | None = None,
    *,
    seed: int = 0,
    progress: bool = True,
) -> tuple[ValueIterationExecutor, TrainingHistory]:
    """Train a fresh executor on the value-iteration traces of ``mdps`` (step-wise supervision).

    For each graph in turn, the trace V_0..V_T is cut into chunks of ``steps_per_batch`` steps;
    each chunk is one Adam update on the squared error of the predicted ``V_{t+1} - V_t`` given
    the true ``V_t`` (teacher forcing), averaged over states and steps.
    """
    config = config or ExecutorConfig()
    with torch_threads(1):  # a tiny network: one thread is faster, and the run reproducible
        return _train(mdps, config, seed, progress)


def _train(mdps, config, seed, progress):
    if len(mdps) == 0:
        raise ValueError("mdps must hold at least one MDP to train on")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    executor = ValueIterationExecutor(config)
    opt = torch.optim.Adam(executor.parameters(), lr=config.lr, fused=True)
    samples = []  # (graph, its value-iteration trace) for each training MDP
    for mdp in mdps:
        vi = value_iteration_batch(mdp.transitions[None], mdp.rewards[None], mdp.gamma, eps=config.eps)
        values = torch.as_tensor(vi.values[:, 0], dtype=torch.float32)  # (T+1, S)
        samples.append((MDPGraphs.from_mdps([mdp]), values))
    n_updates = config.epochs * sum(-(-(len(v) - 1) // config.steps_per_batch) for _, v in samples)
    if config.lr_schedule == "cosine":
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_updates)
    else:
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
    losses = []
    start = time.perf_counter()
    total = config.epochs * len(samples)
    with tqdm(total=total, desc="train executor", disable=not progress, unit="graph") as bar:
        for _ in range(config.epochs):
            for i in rng.permutation(len(samples)):
                graphs, values = samples[i]
                inputs, targets = values[:-1], values[1:] - values[:-1]  # (T, S)
                for lo in range(0, len(inputs), config.steps_per_batch):
                    x = inputs[lo : lo + config.steps_per_batch, None]  # (k, 1, S)
                    y = targets[lo : lo + config.steps_per_batch, None]
                    loss = torch.mean((executor(x, graphs) - y) ** 2)
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    sched.step()
                    losses.append(loss.item())
                bar.update()
                bar.set_postfix(loss=f"{np.mean(losses[-50:]):.2e}")
    executor.eval()
    return executor, TrainingHistory(losses, time.perf_counter() - start)


@dataclass
class ExecutorScores:
    """Per-MDP scores: MSE of V (eq. 4.1.1, averaged over states) and policy accuracy (eq. 4.1.2, %).

    A predicted action counts as correct when it is optimal: where value iteration finds actions
    tied (within ``TIE_TOLERANCE``), any of them is right. Random MDPs with continuous rewards
    have no ties, so there this is exactly eq. 4.1.2; the binary trees have many (absorbing
    nodes, say), where comparing argmax indices would only score tie-breaking.
    """

    mse: np.ndarray  # (B,)
    accuracy: np.ndarray  # (B,)
    n_iterations: np.ndarray  # (B,) value-iteration steps = rollout steps


def evaluate_executor(executor: ValueIterationExecutor, mdps: list[TabularMDP], *, eps: float | None = None) -> ExecutorScores:
    """Roll the executor out on each MDP for as many steps as value iteration took, and score it.

    The policy is greedy with respect to the predicted values, computed with the true MDP, and
    compared with the greedy policy of value iteration's values. MDPs of one shape are scored in
    one batch; scores come back in the order of ``mdps``.
    """
    eps = executor.config.eps if eps is None else eps
    groups: dict[tuple[int, int], list[int]] = {}
    for i, m in enumerate(mdps):
        groups.setdefault((m.n_actions, m.n_states), []).append(i)
    mse, acc, n_iters = (np.zeros(len(mdps)) for _ in range(3))
    for idx in groups.values():
        group = [mdps[i] for i in idx]
        p, r, gamma = stack_mdps(group)
        vi = value_iteration_batch(p, r, gamma, eps=eps)
        pred = executor.rollout(MDPGraphs.from_arrays(p, r, gamma), int(vi.n_iterations.max())).numpy()
        b = np.arange(len(group))
        v_pred = pred[vi.n_iterations, b]  # (B, S): each MDP at its own T
        v_true = vi.values[vi.n_iterations, b]
        mse[idx] = ((v_pred - v_true) ** 2).mean(axis=1)
        q_true = bellman_q(p, r, gamma, v_true)  # (B, S, A)
        q_pred = bellman_q(p, r, gamma, v_pred)
        chosen = np.take_along_axis(q_true, q_pred.argmax(axis=2)[..., None], axis=2)[..., 0]
        acc[idx] = 100.0 * (chosen >= q_true.max(axis=2) - TIE_TOLERANCE).mean(axis=1)
        n_iters[idx] = vi.n_iterations
    return ExecutorScores(mse, acc, n_iters.astype(np.int64))
