"""table-4.3.1-as-coded: its runs are declared in :mod:`cnaplib.experiments.as_coded`."""

from .as_coded import EXPERIMENT_4_3_1

EXPERIMENT = EXPERIMENT_4_3_1
