"""Declarations: a run, an experiment, and the registry that finds an experiment by name.

The registry imports nothing back: :data:`CATALOGUE` names the module that declares each
experiment, and the module is imported the first time the experiment is asked for. So listing
the experiments (the command line's ``--help``) costs nothing, and the experiment modules, which
import :class:`Experiment` and :class:`RunSpec` from here, form no circle with it.
"""

from __future__ import annotations

import importlib
import json
import re
from collections.abc import MutableMapping
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from .budgets import resolve_budget

CATALOGUE = {
    "table-4.1": "cnaplib.experiments.table_4_1",
    "table-4.2.1": "cnaplib.experiments.table_4_2_1",
    "ppo-reference": "cnaplib.experiments.ppo_reference",
    "table-4.3": "cnaplib.experiments.table_4_3",
    "figure-4.2.2": "cnaplib.experiments.figure_4_2_2",
    "figure-4.4.2": "cnaplib.experiments.figure_4_4_2",
    "figure-4.4.3": "cnaplib.experiments.figure_4_4_3",
    "figure-4.4.4": "cnaplib.experiments.figure_4_4_4",
    "table-4.2.1-as-coded": "cnaplib.experiments.as_coded",
    "table-4.3.1-as-coded": "cnaplib.experiments.as_coded_4_3_1",
    "as-coded-ablation": "cnaplib.experiments.as_coded_ablation",
    "executor-ablation": "cnaplib.experiments.executor_ablation",
    "more-seeds": "cnaplib.experiments.more_seeds",
}
"""experiment name -> the module that declares it (as ``EXPERIMENT``)"""

OUTPUTS = {
    "table-4.1": ("table-4.1.1", "table-4.1.2", "table-4.1.3"),
    "table-4.2.1": ("table-4.2.1",),
    "ppo-reference": ("ppo-reference",),
    "table-4.3": ("table-4.3.1", "table-4.3.2", "table-4.3.3"),
    "figure-4.2.2": ("figure-4.2.2",),
    "figure-4.4.2": ("figure-4.4.2", "table-4.4"),
    "figure-4.4.3": ("figure-4.4.3", "table-4.4"),
    "figure-4.4.4": ("figure-4.4.4", "table-4.4"),
    "table-4.2.1-as-coded": ("table-4.2.1-as-coded",),
    "table-4.3.1-as-coded": ("table-4.3.1-as-coded",),
    "as-coded-ablation": ("as-coded-ablation",),
    "executor-ablation": ("executor-ablation",),
    "more-seeds": ("table-4.2.1-more-seeds", "table-4.2.1-as-coded-more-seeds"),
}
"""experiment name -> the report tables and figures it feeds (each declaration must agree)"""

RUN_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""run ids are file names and shell words: letters, digits, '.', '_' and '-' only"""


def slug(text: str) -> str:
    """``text`` as a piece of a run id: runs of other characters become one '-'.

    'MountainCarContinuous-v0 (10 bins)' -> 'MountainCarContinuous-v0-10-bins'."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-")


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: a stable id and the parameters that fully determine it."""

    experiment: str
    """the experiment it belongs to"""
    run_id: str
    """stable id, unique within the experiment; the result file is ``<run_id>.json``"""
    params: dict[str, Any] = field(default_factory=dict)
    """JSON-serialisable parameters (ints, floats, strings, lists of them)"""

    def __post_init__(self):
        if not isinstance(self.run_id, str) or not RUN_ID_PATTERN.fullmatch(self.run_id):
            raise ValueError(f"run_id must be letters, digits, '.', '_' and '-' (a shell-safe file name), got {self.run_id!r}")

    def to_dict(self) -> dict:
        """The spec as plain JSON data, exactly as it is stored (and compared) in a result file."""
        return json.loads(json.dumps({"experiment": self.experiment, "run_id": self.run_id, "params": self.params}))


@dataclass(frozen=True)
class Experiment:
    """A declared experiment: which runs it has under a budget and how one run is executed."""

    name: str
    """its id, e.g. 'table-4.1'; also the results folder name"""
    tables: tuple[str, ...]
    """the report tables or figures it feeds (names in cnaplib.report.TABLES or cnaplib.figures.FIGURES)"""
    runs: Callable[[str], list[RunSpec]]
    """budget -> the runs of that budget"""
    execute: Callable[[RunSpec], dict]
    """run -> its JSON-serialisable result (per-item raw values, provenance of its inputs)"""
    description: str = ""
    """one line on what it measures"""
    result_keys: tuple[str, ...] = ()
    """keys a valid result must hold (dotted for nested keys, e.g. 'per_graph.mse'): what the
    report reads. A stored file without one of them is invalid: redone, never tabulated."""


class Registry(MutableMapping):
    """Experiments by name: those of :data:`CATALOGUE`, imported on first use, and any added.

    Adding one (``registry[name] = experiment``) is for tests and for a user's own experiments.
    """

    def __init__(self, catalogue: dict[str, str]):
        self._modules: dict[str, str | None] = dict(catalogue)
        self._loaded: dict[str, Experiment] = {}

    def __getitem__(self, name: str) -> Experiment:
        if name not in self._loaded:
            module = self._modules.get(name)
            if module is None:
                raise KeyError(name)
            experiment = importlib.import_module(module).EXPERIMENT
            if experiment.name != name or experiment.tables != OUTPUTS[name]:
                raise RuntimeError(f"{module} declares {experiment.name!r} feeding {experiment.tables}, the catalogue expects {name!r} feeding {OUTPUTS[name]}")
            self._loaded[name] = experiment
        return self._loaded[name]

    def __setitem__(self, name: str, experiment: Experiment) -> None:
        self._loaded[name] = experiment
        self._modules.setdefault(name, None)

    def __delitem__(self, name: str) -> None:
        del self._modules[name]
        self._loaded.pop(name, None)

    def __contains__(self, name) -> bool:
        return name in self._modules

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._modules))

    def __len__(self) -> int:
        return len(self._modules)


EXPERIMENTS = Registry(CATALOGUE)
"""every declared experiment, by name"""


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name``; ValueError listing the valid names otherwise."""
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {list(EXPERIMENTS)}, got {name!r}")
    return EXPERIMENTS[name]


def runs_of(name: str, budget: str | None = None) -> list[RunSpec]:
    """The runs of experiment ``name`` under ``budget``, with unique run ids checked."""
    experiment = get_experiment(name)
    runs = experiment.runs(resolve_budget(budget))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise ValueError(f"experiment {name!r} declares duplicate run ids: {sorted(i for i in set(ids) if ids.count(i) > 1)}")
    return runs
