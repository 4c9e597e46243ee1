"""Environments: gymnasium's classic control (appendix A.4.1), action discretisation (section 3.4.1)."""

from cnaplib.envs.classic import (
    BATCHED_ENVS,
    CLASSIC_ENV_IDS,
    DISSERTATION_ENV_KWARGS,
    AcrobotVectorEnv,
    MountainCarVectorEnv,
    check_env_id,
    has_vector_entry_point,
    make_env,
    make_vector_env,
    max_episode_steps,
)
from cnaplib.envs.discretise import DiscretiseActions, bin_centres

__all__ = [
    "DiscretiseActions",
    "bin_centres",
    "BATCHED_ENVS",
    "CLASSIC_ENV_IDS",
    "DISSERTATION_ENV_KWARGS",
    "AcrobotVectorEnv",
    "MountainCarVectorEnv",
    "check_env_id",
    "has_vector_entry_point",
    "make_env",
    "make_vector_env",
    "max_episode_steps",
]
