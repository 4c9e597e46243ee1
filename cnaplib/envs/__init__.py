"""Environments: gymnasium's classic control (appendix A.4.1), and later the maze and wrappers."""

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

__all__ = [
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
