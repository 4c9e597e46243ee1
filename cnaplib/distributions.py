"""The factorised joint policy of section 3.4.2.1 (eq. 3.4.3).

For D action dimensions of N bins each, the policy layer emits N * D logits; they split into D
groups, each a categorical over its dimension's bins, and ``pi(a | s) = prod_i pi_i(a_i | s)``.
The output grows as N * D instead of N ** D.

``torch.distributions.Independent(Categorical(logits=grouped), 1)`` is exactly this policy:
log-probability and entropy summed over dimensions, one bin per dimension when sampling, the
per-dimension argmax as the mode. :class:`FactorisedCategorical` does the same arithmetic, op for
op, without the argument validation and the layers of wrapper objects, which cost more than the
arithmetic itself on the small batches of a rollout (about 4x; tests check every method equals
torch's bit for bit, samples included).
"""

from __future__ import annotations

import math

import torch


class FactorisedCategorical:
    """``D`` independent categoricals from logits ``(..., D, N)``, or one from ``(..., N)``.

    ``logits`` are normalised (log-probabilities), as ``Categorical.logits`` are. ``log_prob``
    and ``entropy`` are summed over the D dimensions; ``sample`` and ``mode`` give ``(...)``
    for one categorical, ``(..., D)`` for D of them.
    """

    def __init__(self, logits: torch.Tensor, factorised: bool):
        self.logits = logits - logits.logsumexp(dim=-1, keepdim=True)
        self.factorised = factorised
        self._probs = None

    @property
    def probs(self) -> torch.Tensor:
        if self._probs is None:  # computed once, as torch's lazy property does
            self._probs = torch.softmax(self.logits, dim=-1)
        return self._probs

    def _sum(self, x: torch.Tensor) -> torch.Tensor:
        return x.sum(-1) if self.factorised else x

    def sample(self, sample_shape: torch.Size | tuple = ()) -> torch.Tensor:
        """Draws of shape ``(*sample_shape, ...)`` from torch's global generator, as Categorical.sample."""
        sample_shape = torch.Size(sample_shape)
        probs = self.probs
        draws = torch.multinomial(probs.reshape(-1, probs.shape[-1]), sample_shape.numel(), True).T
        return draws.reshape(*sample_shape, *probs.shape[:-1])

    @property
    def mode(self) -> torch.Tensor:
        return self.probs.argmax(dim=-1)

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a | s) of actions ``(...)`` (one categorical) or ``(..., D)``, summed over D."""
        index = actions.long().unsqueeze(-1)
        if index.shape[:-1] != self.logits.shape[:-1]:  # e.g. one action for a batch: broadcast it
            index, _ = torch.broadcast_tensors(index, self.logits)
            index = index[..., :1]
        return self._sum(self.logits.gather(-1, index).squeeze(-1))

    def entropy(self) -> torch.Tensor:
        # Padded bins have logit -inf and probability 0: clamping makes their term 0, not NaN.
        logits = self.logits.clamp(min=torch.finfo(self.logits.dtype).min)
        return self._sum(-(logits * self.probs).sum(-1))


def factorised_categorical(logits: torch.Tensor, nvec) -> FactorisedCategorical:
    """The policy over ``MultiDiscrete(nvec)`` from logits (..., sum(nvec)); one categorical for one dimension.

    Dimensions with fewer bins than the largest are padded with logits of -inf (probability 0),
    so that all D categoricals fit one (..., D, max(nvec)) tensor.
    """
    nvec = [int(n) for n in nvec]
    if len(nvec) == 0 or min(nvec) < 1:
        raise ValueError(f"nvec must be a non-empty list of positive bin counts, e.g. [10, 10], got {nvec!r}")
    if logits.shape[-1] != sum(nvec):
        raise ValueError(f"logits must end in sum(nvec) = {sum(nvec)} entries, got shape {tuple(logits.shape)}")
    if len(nvec) == 1:
        return FactorisedCategorical(logits, factorised=False)
    if len(set(nvec)) == 1:
        grouped = logits.unflatten(-1, (len(nvec), nvec[0]))  # (..., D, N): group i is dimension i
    else:
        pad = torch.full((*logits.shape[:-1], len(nvec), max(nvec)), -math.inf, dtype=logits.dtype, device=logits.device)
        for i, part in enumerate(logits.split(nvec, dim=-1)):
            pad[..., i, : nvec[i]] = part
        grouped = pad
    return FactorisedCategorical(grouped, factorised=True)
