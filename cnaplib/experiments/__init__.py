"""Declared experiments, the runner that reproduces them, and the results store.

An :class:`Experiment` is a list of runs (:class:`RunSpec`) and a function that executes one.
:func:`reproduce` executes every run that has no result yet and writes each result as one JSON
file, atomically, at ``results_dir/<budget>/<experiment>/<run_id>.json``, with the code that made
it: an interrupted reproduction leaves only complete files, a rerun resumes where it stopped,
and several processes can share one sweep. :func:`verify` reruns stored runs at the current
code and compares them bit for bit. :mod:`cnaplib.report` reads the files back and turns them
into tables beside the dissertation's numbers.

The modules, in the order data flows through them:

* :mod:`~cnaplib.experiments.budgets`: ``quick`` and ``full``, and ``CNAP_BUDGET``;
* :mod:`~cnaplib.experiments.registry`: runs, experiments, and where each experiment is declared;
* :mod:`~cnaplib.experiments.store`: result files, read with checks, and claims on runs;
* :mod:`~cnaplib.experiments.provenance`: which code made a result;
* :mod:`~cnaplib.experiments.runner` (which executes runs through
  :mod:`~cnaplib.experiments.backends`: serial, local workers, Ray) and :mod:`~cnaplib.experiments.verify`;
* one module per experiment: ``table_4_1``, ``table_4_2_1``, ``ppo_reference``, ``table_4_3``,
  ``figure_4_2_2``; ``as_coded`` declares three (``table-4.2.1-as-coded``, ``table-4.3.1-as-coded``,
  ``as-coded-ablation``), the protocol of the dissertation's released code.

Importing this package loads none of the experiment modules (nor torch): the registry imports
each on first use.
"""

from .budgets import BUDGET_ENV, BUDGETS, check_budget, current_budget, resolve_budget
from .provenance import code_identity, source_fingerprint
from .registry import CATALOGUE, EXPERIMENTS, OUTPUTS, Experiment, RunSpec, get_experiment, runs_of, slug
from .runner import ReproduceSummary, reproduce
from .store import RESULTS_DIR, InvalidResultWarning, load_results, result_path
from .verify import VerifyOutcome, verify

__all__ = [
    "BUDGETS", "BUDGET_ENV", "CATALOGUE", "EXPERIMENTS", "Experiment", "InvalidResultWarning", "OUTPUTS", "RESULTS_DIR",
    "ReproduceSummary", "RunSpec", "VerifyOutcome", "check_budget", "code_identity", "current_budget",
    "get_experiment", "load_results", "reproduce", "resolve_budget", "result_path", "runs_of", "slug",
    "source_fingerprint", "verify",
]
