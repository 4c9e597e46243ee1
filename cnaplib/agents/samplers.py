"""Neighbour samplers (section 3.4.2.2): which K children each node of CNAP's latent tree gets.

With D action dimensions of N bins each there are N^D joint actions: 11^6 = 1.8 million for
HalfCheetah, 11^17 for Humanoid. A tree that expands all of them is impossible, so CNAP expands
K sampled actions per node. Every sampler here has one interface,

    sampler(z (B, P, k), generator) -> actions (B, P, K, D)   # K joint actions for each of P nodes
    sampler.loss(z (B, k), actions (B, D)) -> Tensor | None    # its training signal, if it learns

and samples for all nodes, children and dimensions at once (no Python loop over any of them):

* ``uniform``: every bin of every dimension equally likely (a control);
* ``manual-gaussian``: per dimension ``round(N((N - 1)/2, N/4))``, clipped to the bins, whatever
  the state. The original code draws ``N(N/2, N/4)`` and truncates towards zero; since
  ``floor(x) = round(x - 1/2)`` that is the same distribution;
* ``learnt-gaussian``: the same, with a mean and a standard deviation per dimension from linear
  heads on the node's embedding. The original code has one scalar mean and one scalar std,
  repeated over the dimensions, so every dimension gets the same distribution; we give each
  dimension its own (D means, D stds), which costs 2D outputs and lets the head express
  anything a per-dimension Gaussian can;
* ``reuse-policy``: the policy head itself, applied to the node. The head reads ``[z, X]``; a node
  inside the tree has no plan ``X`` of its own, so the sampler uses the head's ``z`` part,
  ``W_z z + b`` (the policy with the planner's contribution left out);
* ``learnt-sampling``: a factorised categorical head of its own (N logits per dimension).

``expand-all`` (every joint action, where N^D is small: Swimmer's 121) is not a sampler: the
agent then expands the same full action set at every node (:class:`cnaplib.agents.XLVIN`).

**The learnt samplers get a gradient.** In the original code they get none: its Learnt-Gaussian
draws with ``torch.normal`` and casts to integers, its learnt sampling draws a categorical, and
nothing differentiates through either, so their heads stay as initialised. Here each learnt
sampler is trained by maximum likelihood on the actions the agent took at the root,
``-log q(a_t | z(s_t))`` (z detached: the sampler does not shape the encoder). In expectation that
is the cross-entropy from the behaviour policy to the sampler, so the sampler learns to propose
children where the policy acts. ``train=False`` keeps the original's behaviour (no signal).
Reuse-Policy's weights are the policy's, trained by PPO.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..checks import check_positive_int

SAMPLERS = ("expand-all", "manual-gaussian", "learnt-gaussian", "reuse-policy", "learnt-sampling", "uniform")
"""every way of choosing a node's children; all but expand-all are :class:`NeighbourSampler` s"""
LEARNT = ("learnt-gaussian", "learnt-sampling")
"""the samplers with parameters of their own, trained by :meth:`NeighbourSampler.loss`"""


def check_sampler(name: str) -> str:
    """``name`` if it is one of :data:`SAMPLERS`, else a ValueError listing them."""
    if name not in SAMPLERS:
        raise ValueError(f"sampler must be one of {list(SAMPLERS)}, got {name!r}")
    return name


def _gumbel_argmax(logits: torch.Tensor, k: int, generator: torch.Generator | None) -> torch.Tensor:
    """K independent draws per categorical: logits (B, P, D, N) -> bins (B, P, K, D) (Gumbel-max)."""
    shape = (*logits.shape[:2], k, *logits.shape[2:])  # (B, P, K, D, N)
    u = torch.rand(shape, generator=generator).to(logits.device)
    gumbel = -torch.log(-torch.log(u.clamp(min=1e-20)))
    return (logits[:, :, None] + gumbel).argmax(dim=-1)


class NeighbourSampler(nn.Module):
    """K joint actions for every node: ``forward(z, generator)``; ``loss`` trains it, if it learns."""

    name = ""

    def __init__(self, n_dims: int, n_bins: int, k: int, *, train: bool = True):
        super().__init__()
        self.n_dims = check_positive_int("n_dims", n_dims)
        if isinstance(n_bins, bool) or not isinstance(n_bins, int) or n_bins < 2:
            raise ValueError(f"n_bins must be an integer >= 2, got {n_bins!r}")
        self.n_bins = n_bins
        self.k = check_positive_int("n_neighbours (K)", k)
        self.train_signal = bool(train)

    def forward(self, z: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """z (B, P, k) node embeddings -> actions (B, P, K, D), long, each in [0, N)."""
        raise NotImplementedError

    def log_prob(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log q(a | z), summed over dimensions: z (..., k), actions (..., D) -> (...)."""
        raise NotImplementedError

    def loss(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor | None:
        """Its training signal on a batch: z (B, k) (detached here), the actions taken (B, D)."""
        if not self.train_signal or not any(p.requires_grad for p in self.parameters()):
            return None
        return -self.log_prob(z.detach(), actions).mean()


class UniformSampler(NeighbourSampler):
    """Every bin of every dimension equally likely, whatever the state."""

    name = "uniform"

    def forward(self, z, generator=None):
        shape = (*z.shape[:2], self.k, self.n_dims)
        return torch.randint(self.n_bins, shape, generator=generator).to(z.device)

    def log_prob(self, z, actions):
        return torch.full(actions.shape[:-1], -self.n_dims * math.log(self.n_bins), device=actions.device)


class _GaussianSampler(NeighbourSampler):
    """Per dimension ``round(mu + sigma * eps)`` clipped to ``[0, N)``, eps ~ N(0, 1)."""

    def mean_std(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, sigma) in bin units, each (..., D)."""
        raise NotImplementedError

    def forward(self, z, generator=None):
        mu, sigma = self.mean_std(z)  # (B, P, D)
        eps = torch.randn((*z.shape[:2], self.k, self.n_dims), generator=generator).to(z.device)
        draws = mu[:, :, None] + sigma[:, :, None] * eps
        return draws.round().clamp(0, self.n_bins - 1).long()

    def log_prob(self, z, actions):
        """The exact probability of the bin under rounding and clipping: the Gaussian's mass on
        ``[a - 1/2, a + 1/2)``, the end bins taking the tails."""
        mu, sigma = self.mean_std(z)
        a = actions.to(mu.dtype)
        normal = torch.distributions.Normal(mu, sigma, validate_args=False)
        upper = torch.where(a >= self.n_bins - 1, torch.ones_like(a), normal.cdf(a + 0.5))
        lower = torch.where(a <= 0, torch.zeros_like(a), normal.cdf(a - 0.5))
        return (upper - lower).clamp(min=1e-12).log().sum(-1)


class ManualGaussianSampler(_GaussianSampler):
    """``N((N - 1)/2, N/4)`` per dimension, rounded and clipped: the centre bins, whatever the state."""

    name = "manual-gaussian"

    def forward(self, z, generator=None):
        # _GaussianSampler.forward's arithmetic, in place and without the constant tensors
        eps = torch.randn((*z.shape[:2], self.k, self.n_dims), generator=generator)
        return eps.mul_(self.n_bins / 4).add_((self.n_bins - 1) / 2).round_().clamp_(0, self.n_bins - 1).long().to(z.device)

    def mean_std(self, z):
        shape = (*z.shape[:-1], self.n_dims)
        return (torch.full(shape, (self.n_bins - 1) / 2, device=z.device),
                torch.full(shape, self.n_bins / 4, device=z.device))


class LearntGaussianSampler(_GaussianSampler):
    """A mean and a standard deviation per dimension from linear heads on the node's embedding.

    ``mu = (N - 1)/2 + m(z)`` and ``sigma = N/4 * exp(s(z))``: with the heads at zero it is
    Manual-Gaussian, where an untrained head starts (small initial weights).
    """

    name = "learnt-gaussian"

    def __init__(self, embedding_dim: int, n_dims: int, n_bins: int, k: int, *, train: bool = True):
        super().__init__(n_dims, n_bins, k, train=train)
        self.mean_head = nn.Linear(embedding_dim, n_dims)
        self.log_std_head = nn.Linear(embedding_dim, n_dims)
        for head in (self.mean_head, self.log_std_head):
            nn.init.orthogonal_(head.weight, 0.01)
            nn.init.zeros_(head.bias)

    def mean_std(self, z):
        mu = (self.n_bins - 1) / 2 + self.mean_head(z)
        sigma = self.n_bins / 4 * self.log_std_head(z).clamp(-5.0, 2.0).exp()
        return mu, sigma


class _CategoricalSampler(NeighbourSampler):
    """K independent draws from a factorised categorical, logits (..., D, N) from :meth:`logits`."""

    def logits(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, z, generator=None):
        return _gumbel_argmax(self.logits(z), self.k, generator)

    def log_prob(self, z, actions):
        logp = self.logits(z).log_softmax(-1)  # (..., D, N)
        batch = torch.broadcast_shapes(logp.shape[:-2], actions.shape[:-1])
        logp = logp.expand(*batch, *logp.shape[-2:])
        return logp.gather(-1, actions.long().expand(*batch, actions.shape[-1])[..., None]).squeeze(-1).sum(-1)


class LearntSampler(_CategoricalSampler):
    """A factorised categorical head of its own on the node's embedding (N logits per dimension)."""

    name = "learnt-sampling"

    def __init__(self, embedding_dim: int, n_dims: int, n_bins: int, k: int, *, train: bool = True):
        super().__init__(n_dims, n_bins, k, train=train)
        self.head = nn.Linear(embedding_dim, n_dims * n_bins)
        nn.init.orthogonal_(self.head.weight, 0.01)  # near-uniform at first, like the policy head
        nn.init.zeros_(self.head.bias)

    def logits(self, z):
        return self.head(z).unflatten(-1, (self.n_dims, self.n_bins))


class ReusePolicySampler(_CategoricalSampler):
    """The policy head's ``z`` part on the node: ``W_z z + b``, read as the factorised policy.

    The head is the agent's, not a copy: it is held outside the module tree (so its weights are
    saved once, with the agent) and trained by PPO.
    """

    name = "reuse-policy"

    def __init__(self, policy: nn.Linear, embedding_dim: int, n_dims: int, n_bins: int, k: int):
        super().__init__(n_dims, n_bins, k, train=False)
        if policy.out_features != n_dims * n_bins or policy.in_features < embedding_dim:
            raise ValueError(f"the policy head {policy} cannot give {n_dims} x {n_bins} logits from a {embedding_dim}-wide z")
        self._policy = (policy,)  # a tuple: not registered as a submodule
        self.embedding_dim = embedding_dim

    def logits(self, z):
        policy = self._policy[0]
        return (z @ policy.weight[:, : self.embedding_dim].T + policy.bias).unflatten(-1, (self.n_dims, self.n_bins))


def make_sampler(name: str, *, embedding_dim: int, n_dims: int, n_bins: int, k: int,
                 policy: nn.Linear | None = None, train: bool = True) -> NeighbourSampler:
    """The sampler called ``name`` (any of :data:`SAMPLERS` but expand-all).

    ``policy``: the agent's policy head (Reuse-Policy reads it); ``train``: give the learnt
    samplers their training signal (False: the original code's untrained heads).
    """
    check_sampler(name)
    if name == "expand-all":
        raise ValueError("sampler='expand-all' expands every joint action: it is the agent's full tree, not a sampler")
    if name == "uniform":
        return UniformSampler(n_dims, n_bins, k)
    if name == "manual-gaussian":
        return ManualGaussianSampler(n_dims, n_bins, k)
    if name == "learnt-gaussian":
        return LearntGaussianSampler(embedding_dim, n_dims, n_bins, k, train=train)
    if name == "learnt-sampling":
        return LearntSampler(embedding_dim, n_dims, n_bins, k, train=train)
    if policy is None:
        raise ValueError("sampler='reuse-policy' needs the agent's policy head: pass policy")
    return ReusePolicySampler(policy, embedding_dim, n_dims, n_bins, k)
