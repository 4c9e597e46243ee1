"""Slow: the committed full-budget results reproduce at the current code (``-m slow``).

One run per experiment (and, for the planners, one planner run) is rerun with
:func:`cnaplib.experiments.verify` and compared with ``results/full/`` bit for bit. These take
minutes to a quarter of an hour, so they stay out of ``make test``; run them with
``.venv/bin/pytest -m slow tests``.

Every value both results hold must be identical. A result written before results recorded their
code may lack a key added since (e.g. ``compiled_planning``); one that records its code may not.
Runs marked xfail were made by earlier code (the report says which) and are due to be rerun:
their failure is the known, reported state of the store, and an unexpected pass is reported too.
"""

from __future__ import annotations

import pytest

from cnaplib.experiments import RESULTS_DIR, load_results, verify

pytestmark = pytest.mark.slow

EARLIER_CODE = "made before the planner rewrite (implicit leaves, compiled planning), which is equal only up to rounding"

RUNS = [
    ("table-4.1", "erdos-renyi-20x5", None),
    ("table-4.2.1", "ppo-CartPole-v1-seed0", None),
    ("table-4.2.1", "xlvin-r-Acrobot-v1-seed1", None),
    ("ppo-reference", "cnaplib-Acrobot-v1-seed0", None),
    ("table-4.3", "ppo-bins5-depth1-seed0", None),
    ("table-4.3", "cnap-r-bins10-depth1-seed0", EARLIER_CODE),
    ("figure-4.2.2", "xlvin-r-mlp-seed0", EARLIER_CODE),
]


@pytest.mark.parametrize(
    "experiment, run_id",
    [pytest.param(e, r, marks=[pytest.mark.xfail(reason=why, strict=False)] if why else []) for e, r, why in RUNS],
)
def test_a_stored_full_budget_run_reproduces_bit_for_bit(experiment, run_id):
    if run_id not in load_results(experiment, "full", RESULTS_DIR):
        pytest.skip(f"{experiment}/{run_id} has no full-budget result in {RESULTS_DIR}")
    (outcome,) = verify(experiment, 1, "full", RESULTS_DIR, runs=run_id, progress=False, log=False)
    assert outcome.first_difference is None, (
        f"{run_id} differs at {outcome.first_difference}: stored {outcome.stored_value!r}, rerun {outcome.fresh_value!r}"
    )
    if outcome.stored_code is not None:  # results that record their code record every key too
        assert outcome.key_changes == [], f"{run_id}: keys {outcome.key_changes}"
