"""Fixtures shared by test_experiments and test_report: a table-4.1 that runs in seconds.

A plain module, not conftest.py, so it cannot collide with other conftest fixtures; the test
modules import the fixtures by name.
"""

from __future__ import annotations

import hashlib
import io

import pytest
import torch

from cnaplib.experiments import table_4_1

N_GRAPHS = 3


@pytest.fixture(scope="session")
def tiny_executor():
    """The shipped executor when its weights exist, else a tiny one trained here in seconds."""
    try:
        return table_4_1._load_executor(table_4_1.TABLE_4_1_EXECUTOR)
    except FileNotFoundError:
        from cnaplib.executor import ExecutorConfig, train_executor
        from cnaplib.mdp import random_mdps

        executor, _ = train_executor(random_mdps("erdos-renyi", 5, 20, 5, seed=1), ExecutorConfig(), progress=False)
        buf = io.BytesIO()
        torch.save(executor.state_dict(), buf)
        return executor, hashlib.sha256(buf.getvalue()).hexdigest()


def make_small(monkeypatch, tiny_executor) -> int:
    """Patch table 4.1 to N_GRAPHS graphs per cell in both budgets and the given executor."""
    monkeypatch.setitem(table_4_1.N_TEST_GRAPHS, "quick", N_GRAPHS)
    monkeypatch.setitem(table_4_1.N_TEST_GRAPHS, "full", N_GRAPHS)
    monkeypatch.setattr(table_4_1, "_load_executor", lambda name: tiny_executor)
    monkeypatch.setattr(table_4_1, "_executor_sha256", lambda name: tiny_executor[1])
    return N_GRAPHS


@pytest.fixture
def small_table_4_1(monkeypatch, tiny_executor):
    """Table 4.1 with N_GRAPHS graphs per cell in both budgets; returns N_GRAPHS."""
    return make_small(monkeypatch, tiny_executor)
