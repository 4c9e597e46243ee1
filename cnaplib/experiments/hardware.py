"""Which arithmetic a machine does: what a result records beside its code.

The same code and seed give the same numbers bit for bit on one kind of processor, and numbers
that differ in the last bits on a processor with another instruction set. MKL's QR (behind
orthogonal initialisation) and PyTorch's vectorised kernels take other paths on, say, an AVX2-only
AMD EPYC than on a CPU with AVX-512, and reinforcement learning amplifies the last bit into
another run. So a rerun on another kind of machine that differs from a stored result tells us about
the machine, not about the code. :func:`hardware_identity` is recorded in every result's
``environment`` (:func:`cnaplib.experiments.backends.run_environment`), and
:func:`cnaplib.experiments.verify` compares its ``arithmetic_probe``: a hash of a small fixed
computation through those kernels, equal on machines that round alike.
"""

from __future__ import annotations

import functools
import hashlib
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name ('AMD EPYC', say), from /proc/cpuinfo where there is one."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


@functools.lru_cache(maxsize=None)
def arithmetic_probe() -> str:
    """16 hex digits of a hash of a fixed computation through the CPU kernels training uses:
    orthogonal initialisation (LAPACK's QR), a matrix product, tanh, layer normalisation and
    log-softmax in torch on one thread, and a matrix product and exp in numpy. Machines that give
    one probe rounded these alike; machines that give two will not repeat each other's runs."""
    import numpy as np  # here, not above: verify imports this module, and `--help` must not load torch
    import torch

    from ..threads import torch_threads

    h = hashlib.sha256()
    with torch.random.fork_rng(devices=[]), torch_threads(1), torch.no_grad():
        torch.manual_seed(0)
        w = torch.nn.init.orthogonal_(torch.empty(64, 17))
        y = torch.tanh(torch.randn(256, 17) @ w.T)
        z = torch.nn.functional.layer_norm(y, (64,)).log_softmax(-1)
        for t in (w, y, z):
            h.update(t.numpy().tobytes())
    a = np.random.default_rng(0).standard_normal((64, 64))
    h.update((a @ a).tobytes())
    h.update(np.exp(a).tobytes())
    return h.hexdigest()[:16]


def hardware_identity() -> dict:
    """{'cpu', 'cpu_capability' (the vector instructions torch uses: 'AVX2', 'AVX512', ...), 'arithmetic_probe'}."""
    import torch

    return {"cpu": cpu_model(), "cpu_capability": torch.backends.cpu.get_cpu_capability(), "arithmetic_probe": arithmetic_probe()}


def same_arithmetic(stored_environment: dict | None, fresh_environment: dict | None) -> str:
    """'same' or 'other' where both environments record a probe, else 'unrecorded'."""
    a, b = ((e or {}).get("arithmetic_probe") for e in (stored_environment, fresh_environment))
    if a is None or b is None:
        return "unrecorded"
    return "same" if a == b else "other"
