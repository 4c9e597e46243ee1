"""A toy experiment that exercises the runner and the store without any model.

A plain module imported by name (like fixtures_table_4_1), so its fixture cannot collide.
"""

from __future__ import annotations

import pytest

from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec


class Toy:
    """Three runs; ``execute`` squares a number, counts its calls and can fail on a chosen run."""

    def __init__(self, fail_on: str | None = None, exc: type[BaseException] = RuntimeError):
        self.calls: list[str] = []
        self.fail_on = fail_on
        self.exc = exc

    def runs(self, budget):
        return [RunSpec("toy", f"x{i}", {"x": i, "budget": budget}) for i in range(3)]

    def execute(self, run):
        self.calls.append(run.run_id)
        if run.run_id == self.fail_on:
            raise self.exc("simulated interruption")
        return {"per_item": [run.params["x"] ** 2]}


@pytest.fixture
def toy(monkeypatch):
    def install(result_keys=("per_item",), **kwargs):
        t = Toy(**kwargs)
        monkeypatch.setitem(EXPERIMENTS, "toy", Experiment("toy", (), t.runs, t.execute, result_keys=result_keys))
        return t

    return install


def files(folder):
    """The names in ``folder``, sorted (empty if it does not exist)."""
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []
