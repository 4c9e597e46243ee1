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

import copy
import math
import time
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
from torch import nn
from tqdm import tqdm  # text bars; tqdm.auto warns where ipywidgets is absent

from .devices import current_device, resolve_device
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

    def to(self, device) -> "MDPGraphs":
        """The same graphs with every tensor on ``device``."""
        return MDPGraphs(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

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
        v = torch.zeros(1, graphs.n_batch, graphs.n_states, device=graphs.rewards.device)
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
    device: str | None = None,
    fast: bool = True,
) -> tuple[ValueIterationExecutor, TrainingHistory]:
    """Train a fresh executor on the value-iteration traces of ``mdps`` (step-wise supervision).

    For each graph in turn, the trace V_0..V_T is cut into chunks of ``steps_per_batch`` steps;
    each chunk is one Adam update on the squared error of the predicted ``V_{t+1} - V_t`` given
    the true ``V_t`` (teacher forcing), averaged over states and steps.

    ``device``: where to train, ``'cpu'``, ``'cuda'`` or ``'auto'`` (default:
    :func:`cnaplib.devices.current_device`). The network is initialised on the CPU from ``seed``
    either way; the trained executor comes back on the CPU, in eval mode.

    ``fast``: for sum aggregation without LayerNorm (the default architecture, and that of every
    shipped executor) write each update out by hand (:class:`_StepByHand`) instead of running
    autograd and ``torch.optim``: the same kernels on the same floats, so the losses and trained
    weights are bit for bit those of ``fast=False`` (tests check whole runs on the CPU), 3.5-4x
    sooner on a CPU (``benchmarks/foundation.py`` times both). The training procedure is the same
    either way; other architectures always take the autograd path.
    """
    config = config or ExecutorConfig()
    if not isinstance(fast, bool):
        raise ValueError(f"fast must be True or False, got {fast!r}")
    if len(mdps) == 0:
        raise ValueError("mdps must hold at least one MDP to train on")
    dev = _torch_device(device)
    with torch_threads(1):  # a tiny network: one thread is faster, and the run reproducible
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        executor = ValueIterationExecutor(config)  # initialised on the CPU: the same weights on any device
        # (graph, its value-iteration trace V_0..V_T (T+1, S)) for each training MDP
        traces = _value_iteration_traces(mdps, config.eps)
        samples = [(MDPGraphs.from_mdps([m]).to(dev), v.to(dev)) for m, v in zip(mdps, traces)]
        n_updates = config.epochs * sum(-(-(len(v) - 1) // config.steps_per_batch) for _, v in samples)
        train = _train_by_hand if fast and _has_step_by_hand(config) else _train_autograd
        losses, seconds = train(executor.to(dev), samples, rng, n_updates, config, progress)
    return executor.cpu().eval(), TrainingHistory(losses, seconds)


def _value_iteration_traces(mdps: list[TabularMDP], eps: float) -> list[torch.Tensor]:
    """Each MDP's value-iteration trace V_0..V_T, float32 (T+1, S); MDPs of one shape in one batch
    (the same floats as one at a time: benchmarks/foundation.py and the training tests check)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for i, m in enumerate(mdps):
        groups.setdefault((m.n_actions, m.n_states), []).append(i)
    traces = [None] * len(mdps)
    for idx in groups.values():
        vi = value_iteration_batch(*stack_mdps([mdps[i] for i in idx]), eps=eps)
        for j, i in enumerate(idx):
            traces[i] = torch.as_tensor(vi[j].values, dtype=torch.float32)
    return traces


def _torch_device(device: str | None) -> torch.device:
    """``device`` (None: :func:`current_device`) resolved to 'cpu' or 'cuda', as a torch device."""
    return torch.device(current_device() if device is None else resolve_device(device, "device"))


def _is_on(tensor: torch.Tensor, device: torch.device) -> bool:
    """Whether ``tensor`` is on ``device`` ('cuda' meaning any GPU, as torch places it)."""
    return tensor.device.type == device.type and (device.index is None or tensor.device.index == device.index)


def _graph_order(rng, n_graphs: int, config: ExecutorConfig):
    """The training graphs' indices in training order: a fresh permutation each epoch."""
    for _ in range(config.epochs):
        yield from rng.permutation(n_graphs)


def _progress_bar(total: int, progress: bool):
    """A bar over the training graphs (disabled unless ``progress``)."""
    return tqdm(total=total, desc="train executor", disable=not progress, unit="graph")


def _train_autograd(executor, samples, rng, n_updates, config, progress):
    """The reference loop: autograd, ``torch.optim.Adam`` and its scheduler, any architecture."""
    opt = torch.optim.Adam(executor.parameters(), lr=config.lr, fused=True)
    # A constant rate needs no scheduler.
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_updates) if config.lr_schedule == "cosine" else None
    losses = []
    start = time.perf_counter()
    with _progress_bar(config.epochs * len(samples), progress) as bar:
        for i in _graph_order(rng, len(samples), config):
            graphs, values = samples[i]
            inputs, targets = values[:-1], values[1:] - values[:-1]  # (T, S)
            for lo in range(0, len(inputs), config.steps_per_batch):
                x = inputs[lo : lo + config.steps_per_batch, None]  # (k, 1, S)
                y = targets[lo : lo + config.steps_per_batch, None]
                loss = torch.mean((executor(x, graphs) - y) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                if sched is not None:
                    sched.step()
                losses.append(loss.detach())  # no .item() per update: one conversion at the end
            bar.update()
            if progress:
                bar.set_postfix(loss=f"{torch.stack(losses[-50:]).mean().item():.2e}")
    losses = torch.stack(losses).tolist() if losses else []
    return losses, time.perf_counter() - start


def _cosine_lrs(lr: float, n_updates: int) -> list[float]:
    """The learning rate of each of ``n_updates`` updates under ``CosineAnnealingLR(T_max=n_updates)``.

    Computed as torch computes it, recursively, ``lr_t = (1 + cos(pi t / T)) / (1 + cos(pi (t-1) / T))
    * lr_{t-1}``, not in closed form, so the floats are its own (a test compares them).
    """
    lrs = [lr] if n_updates > 0 else []
    for t in range(1, n_updates):
        lrs.append((1 + math.cos(math.pi * t / n_updates)) / (1 + math.cos(math.pi * (t - 1) / n_updates)) * lrs[-1])
    return lrs


def _has_step_by_hand(config: ExecutorConfig) -> bool:
    return config.aggregation == "sum" and not config.layernorm


def _train_by_hand(executor, samples, rng, n_updates, config, progress):
    """The loop of :func:`_train_autograd`, each update by :class:`_StepByHand`."""
    step = _StepByHand(executor)
    lrs = _cosine_lrs(config.lr, n_updates) if config.lr_schedule == "cosine" else [config.lr] * n_updates
    losses = []
    start = time.perf_counter()
    # Inference mode: no autograd bookkeeping at all (a fifth of the time); the parameters stay
    # ordinary tensors, updated in place.
    with torch.inference_mode(), _progress_bar(config.epochs * len(samples), progress) as bar:
        for i in _graph_order(rng, len(samples), config):
            graphs, values = samples[i]
            consts = _GraphConstants(graphs)
            t, a, s = len(values) - 1, graphs.n_actions, graphs.n_states
            # The encoder's inputs (V_t(s), r(s, a)) of every step at once, a row per (step, action, state).
            inputs = torch.stack([values[:-1, None, :].expand(t, a, s), graphs.rewards.expand(t, a, s)], dim=-1).view(t * a * s, 2)
            targets = (values[1:] - values[:-1]).view(t * s, 1)  # a row per (step, state)
            for lo in range(0, t, config.steps_per_batch):
                hi = min(lo + config.steps_per_batch, t)
                loss, grads = step.loss_and_grads(inputs[lo * a * s : hi * a * s], targets[lo * s : hi * s], consts)
                step.adam(grads, lrs[len(losses)])
                losses.append(loss)
            bar.update()
            if progress:
                bar.set_postfix(loss=f"{torch.stack(losses[-50:]).mean().item():.2e}")
    losses = torch.stack(losses).tolist() if losses else []
    return losses, time.perf_counter() - start


class _GraphConstants:
    """What :class:`_StepByHand` reads of one graph (B = 1), in the layouts the module's forward has."""

    def __init__(self, graphs: MDPGraphs):
        if graphs.n_batch != 1:
            raise ValueError(f"the step by hand trains on one graph at a time, got a batch of {graphs.n_batch}")
        self.n_actions, self.n_states = graphs.n_actions, graphs.n_states
        m = self.n_actions * self.n_states
        self.adjacency = graphs.adjacency  # (1, A, S, S)
        self.edge_feature_sum = graphs.edge_feature_sum.view(m, 2)
        self.in_degree = graphs.in_degree.view(m, 1)  # the processor's adjacency.sum(-1): the same small integers
        self._per_k = {}

    def for_steps(self, k: int):
        """For k steps per update: the adjacency as the forward's batched matmul reads it (k*A, S, S),
        its transpose, and the in-degrees repeated k times (k*A*S, 1), to multiply without broadcasting."""
        if k not in self._per_k:
            a, s = self.n_actions, self.n_states
            adj = self.adjacency[None].expand(k, 1, a, s, s).reshape(k * a, s, s)
            self._per_k[k] = adj, adj.transpose(1, 2), self.in_degree.repeat(k, 1)
        return self._per_k[k]


class _StepByHand:
    """One training update of a sum-aggregation executor without LayerNorm, written out by hand.

    :meth:`loss_and_grads` is :meth:`ValueIterationExecutor.forward` kernel for kernel, then
    what autograd runs backward through it (its matmul layouts, the max's gradient shared evenly
    among tied actions, the order in which it adds the node embeddings' three gradients), so
    every float is autograd's, in a third of the time: no graph is recorded, no module called.
    Only views and broadcasts differ, which change no float. :meth:`adam` is the kernel of
    ``torch.optim.Adam(fused=True)`` on its defaults. The tests check whole training runs
    against autograd and ``torch.optim`` bit for bit.
    """

    def __init__(self, executor: ValueIterationExecutor):
        self.params = list(executor.parameters())
        w_node, w_edge_enc, _, w_msg, _, w_dec, _ = self.params
        self.hd = w_msg.shape[0]
        # Views of the parameters, made once: Adam updates the parameters in place, and they see it.
        self.w_recv, self.w_send, self.w_edge = w_msg.split(self.hd, dim=1)
        self.w_node_t, self.w_edge_enc_t, self.w_dec_t = w_node.t(), w_edge_enc.t(), w_dec.t()
        self.w_recv_t, self.w_send_t, self.w_edge_t = self.w_recv.t(), self.w_send.t(), self.w_edge.t()
        self.exp_avgs = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in self.params]
        self.step = torch.zeros((), dtype=torch.float32, device=w_msg.device)  # one count for all: they step together
        self._loss_grad_scale = {}
        self._scratch = None

    def adam(self, grads, lr: float):
        """One Adam update (torch.optim.Adam's defaults: betas (0.9, 0.999), eps 1e-8, no weight decay)."""
        self.step += 1
        # The kernel torch.optim.Adam(fused=True) calls, without its per-call bookkeeping.
        torch._fused_adam_(
            self.params, grads, self.exp_avgs, self.exp_avg_sqs, [], [self.step] * len(self.params),
            amsgrad=False, lr=lr, beta1=0.9, beta2=0.999, weight_decay=0.0, eps=1e-8, maximize=False,
            grad_scale=None, found_inf=None,
        )

    def loss_and_grads(self, x, y, g: _GraphConstants):
        """``x`` (k*A*S, 2) the encoder inputs of k steps, ``y`` (k*S, 1) their targets.

        Returns ``(loss, grads)``, the gradients in the order of ``executor.parameters()``.
        """
        _, _, b_edge_enc, _, b_msg, w_dec, b_dec = self.params
        hd, a, s = self.hd, g.n_actions, g.n_states
        m = a * s
        n = x.shape[0]
        k = n // m
        adj, adj_t, deg = g.for_steps(k)

        # Forward.
        h = torch.mm(x, self.w_node_t)  # (n, H): node embeddings
        ehs = torch.mm(g.edge_feature_sum, self.w_edge_enc_t) + g.in_degree * b_edge_enc  # (A*S, H): summed edge embeddings
        agg = deg * (torch.mm(h, self.w_recv_t) + b_msg) + torch.bmm(adj, torch.mm(h, self.w_send_t).view(k * a, s, hd)).view(n, hd)
        edge_term = torch.mm(ehs, self.w_edge_t)
        agg = agg + edge_term if k == 1 else (agg.view(k, m, hd) + edge_term).view(n, hd)
        pre = (h + agg).view(k, a, s, hd)
        hmax = pre.amax(dim=1)  # (k, S, H): max over the action graphs
        hmax2 = hmax.view(k * s, hd)
        diff = torch.addmm(b_dec, hmax2, self.w_dec_t) - y  # (k*S, 1)
        loss = diff.pow(2).mean()

        # Backward. The loss's gradient is d * (2 * fl(1 / N)) = fl(1 / N) * (2 d), autograd's
        # floats: the factor 2 is exact.
        g_out = diff * self._grad_scale(k * s, diff)
        g_hmax = torch.mm(g_out, w_dec)
        g_w_dec = torch.mm(g_out.t(), hmax2)
        g_b_dec = g_out.sum(0)
        tied = torch.eq(pre, hmax.view(k, 1, s, hd), out=self._buffer(pre))  # 1.0 where an action attains the max
        g_pre = ((g_hmax.view(k, 1, s, hd) / tied.sum(1, keepdim=True)) * tied).view(n, hd)
        g_edge = g_pre if k == 1 else g_pre.view(k, m, hd).sum_to_size(1, m, hd).view(m, hd)  # broadcast over k
        g_w_edge_t = torch.mm(ehs.t(), g_edge)
        g_ehs = torch.mm(g_edge, self.w_edge)
        g_send = torch.bmm(adj_t, g_pre.view(k * a, s, hd)).view(n, hd)
        h_t = h.t()
        g_w_send_t = torch.mm(h_t, g_send)
        g_h = g_pre + torch.mm(g_send, self.w_send)
        g_recv = g_pre * deg
        g_b_msg = g_recv.sum(0)
        g_w_recv_t = torch.mm(h_t, g_recv)
        g_h = g_h + torch.mm(g_recv, self.w_recv)
        g_w_msg = torch.cat([g_w_recv_t.t(), g_w_send_t.t(), g_w_edge_t.t()], dim=1)
        g_b_edge_enc = (g_ehs * g.in_degree).sum(0)
        g_w_edge_enc = torch.mm(g_ehs.t(), g.edge_feature_sum)
        g_w_node = torch.mm(g_h.t(), x)
        return loss, [g_w_node, g_w_edge_enc, g_b_edge_enc, g_w_msg, g_b_msg, g_w_dec, g_b_dec]

    def _buffer(self, like: torch.Tensor) -> torch.Tensor:
        """A scratch tensor shaped like ``like``, kept for the next update of that shape."""
        if self._scratch is None or self._scratch.shape != like.shape:
            self._scratch = torch.empty_like(like)
        return self._scratch

    def _grad_scale(self, n: int, like: torch.Tensor) -> float:
        """2 * fl(1 / n): the mean's gradient as autograd's kernel rounds it, times the square's 2."""
        if n not in self._loss_grad_scale:
            self._loss_grad_scale[n] = 2.0 * torch.ones((), dtype=like.dtype).div(n).item()
        return self._loss_grad_scale[n]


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


def evaluate_executor(
    executor: ValueIterationExecutor, mdps: list[TabularMDP], *, eps: float | None = None, device: str | None = None
) -> ExecutorScores:
    """Roll the executor out on each MDP for as many steps as value iteration took, and score it.

    The policy is greedy with respect to the predicted values, computed with the true MDP, and
    compared with the greedy policy of value iteration's values. MDPs of one shape are scored in
    one batch; scores come back in the order of ``mdps``.

    ``device``: where the rollouts run, ``'cpu'``, ``'cuda'`` or ``'auto'`` (default:
    :func:`cnaplib.devices.current_device`); an executor elsewhere is copied there, never moved.
    """
    eps = executor.config.eps if eps is None else eps
    dev = _torch_device(device)
    if any(not _is_on(p, dev) for p in executor.parameters()):
        executor = copy.deepcopy(executor).to(dev)  # the caller's executor stays where it is
    groups: dict[tuple[int, int], list[int]] = {}
    for i, m in enumerate(mdps):
        groups.setdefault((m.n_actions, m.n_states), []).append(i)
    mse, acc, n_iters = (np.zeros(len(mdps)) for _ in range(3))
    for idx in groups.values():
        group = [mdps[i] for i in idx]
        p, r, gamma = stack_mdps(group)
        vi = value_iteration_batch(p, r, gamma, eps=eps)
        pred = executor.rollout(MDPGraphs.from_arrays(p, r, gamma).to(dev), int(vi.n_iterations.max())).cpu().numpy()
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
