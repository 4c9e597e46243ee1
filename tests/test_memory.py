"""The malloc setting the command line makes for long runs."""

import platform

import pytest
import torch

from cnaplib.memory import keep_freed_memory


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_glibc_accepts_the_thresholds_and_torch_still_computes():
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # idempotent
    x = torch.ones(2048, 2048)  # 16 MiB: now below the mmap threshold
    assert float((x @ x)[0, 0]) == 2048.0
