"""Torch's intra-op thread count, set for a block and restored after it."""

from __future__ import annotations

import contextlib

import torch


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run the block with ``n`` torch intra-op threads (None: unchanged), then restore.

    Two reasons to pin one thread. Speed: small networks on small batches pay an OpenMP
    fork-join per op with two threads, which on a loaded 2-core machine made PPO on CartPole 20x
    slower. Reproducibility: some kernels (the QR behind orthogonal initialisation, say) round
    differently with a different thread count, and RL amplifies the last bit into another run.
    """
    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
