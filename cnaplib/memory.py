"""Keep freed memory in the process: big trees allocate the same large buffers over and over.

glibc's malloc serves every block above its mmap threshold (128 KiB at first, adapting up to
32 MiB) with a fresh ``mmap`` and hands it back to the kernel on ``free``. A depth-3 tree of 10
actions builds tensors of several MiB per layer, so each forward pass pays page faults and
zero-filling of memory it just released. Raising the mmap and trim thresholds makes malloc reuse
the blocks instead. On this course's 2-core machine, with both cores busy, CNAP's 3-step forward
and backward passes ran about 1.25x faster; on an idle machine the benchmark measured 1.17x for
the materialised tree and nothing for the implicit leaves. Numbers are unchanged (only where
the bytes live changes).
"""

from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, from glibc's malloc.h
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's ceiling on 64-bit systems
_TRIM_THRESHOLD = 512 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Ask glibc to reuse freed blocks of up to 32 MiB; True if it agreed (False off glibc)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):  # not glibc (macOS, Windows, musl without mallopt)
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
