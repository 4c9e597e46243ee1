"""as-coded-ablation: its runs are declared in :mod:`cnaplib.experiments.as_coded`."""

from .as_coded import EXPERIMENT_ABLATION

EXPERIMENT = EXPERIMENT_ABLATION
