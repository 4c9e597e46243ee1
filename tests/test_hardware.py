"""cnaplib.experiments.hardware: what a result records about its machine's arithmetic."""

import os
import re
import subprocess
import sys

import pytest
import torch

from cnaplib.experiments.backends import run_environment
from cnaplib.experiments.hardware import arithmetic_probe, hardware_identity, same_arithmetic

PROBE = "from cnaplib.experiments.hardware import arithmetic_probe; print(arithmetic_probe())"


def probe_in_a_subprocess(**env) -> str:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         env={**os.environ, **env})
    return out.stdout.strip()


def test_every_result_records_the_machines_arithmetic():
    env = run_environment()
    assert {k: env[k] for k in ("cpu", "cpu_capability", "arithmetic_probe")} == hardware_identity()
    assert re.fullmatch(r"[0-9a-f]{16}", env["arithmetic_probe"]) and env["cpu_capability"] == torch.backends.cpu.get_cpu_capability()


def test_the_probe_is_the_same_in_another_process_and_with_other_thread_counts():
    before = torch.get_num_threads()
    assert probe_in_a_subprocess(OMP_NUM_THREADS="2") == probe_in_a_subprocess() == arithmetic_probe()
    assert torch.get_num_threads() == before


@pytest.mark.skipif(torch.backends.cpu.get_cpu_capability() == "DEFAULT", reason="torch uses no vector kernels here already")
def test_the_probe_tells_kernels_that_round_otherwise():
    # torch's scalar kernels instead of its vector ones: the same code, other roundings
    assert probe_in_a_subprocess(ATEN_CPU_CAPABILITY="default") != arithmetic_probe()


def test_same_arithmetic_needs_both_probes():
    a, b = {"arithmetic_probe": "1" * 16}, {"arithmetic_probe": "2" * 16}
    assert same_arithmetic(a, dict(a)) == "same" and same_arithmetic(a, b) == "other"
    assert same_arithmetic({"device": "cpu"}, a) == same_arithmetic(None, a) == "unrecorded"
