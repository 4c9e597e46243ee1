"""Figure 4.4.3: its runs are declared in :mod:`cnaplib.experiments.mujoco`."""

from .mujoco import mujoco_experiment

EXPERIMENT = mujoco_experiment("figure-4.4.3")
