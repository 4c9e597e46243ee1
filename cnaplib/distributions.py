"""The factorised joint policy of section 3.4.2.1 (eq. 3.4.3).

For D action dimensions of N bins each, the policy layer emits N * D logits; they split into D
groups, each a categorical over its dimension's bins, and ``pi(a | s) = prod_i pi_i(a_i | s)``.
The output grows as N * D instead of N ** D. ``torch.distributions.Independent`` gives exactly
this: log-probability and entropy summed over dimensions, one bin per dimension when sampling,
and the per-dimension argmax as the mode.
"""

from __future__ import annotations

import math

import torch
from torch.distributions import Categorical, Independent


def factorised_categorical(logits: torch.Tensor, nvec) -> Categorical | Independent:
    """The policy over ``MultiDiscrete(nvec)`` from logits (..., sum(nvec)); a plain Categorical for one dimension.

    Dimensions with fewer bins than the largest are padded with logits of -inf (probability 0),
    so that all D categoricals fit one (..., D, max(nvec)) tensor.
    """
    nvec = [int(n) for n in nvec]
    if len(nvec) == 0 or min(nvec) < 1:
        raise ValueError(f"nvec must be a non-empty list of positive bin counts, e.g. [10, 10], got {nvec!r}")
    if logits.shape[-1] != sum(nvec):
        raise ValueError(f"logits must end in sum(nvec) = {sum(nvec)} entries, got shape {tuple(logits.shape)}")
    if len(nvec) == 1:
        return Categorical(logits=logits)
    if len(set(nvec)) == 1:
        grouped = logits.unflatten(-1, (len(nvec), nvec[0]))  # (..., D, N): group i is dimension i
    else:
        pad = torch.full((*logits.shape[:-1], len(nvec), max(nvec)), -math.inf, dtype=logits.dtype, device=logits.device)
        for i, part in enumerate(logits.split(nvec, dim=-1)):
            pad[..., i, : nvec[i]] = part
        grouped = pad
    return Independent(Categorical(logits=grouped), 1)
