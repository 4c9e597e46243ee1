"""cnaplib: the library behind the course "Combining Classical Algorithms and Deep RL Agents".

mdp -> executor -> (agents -> ppo) -> experiments -> report: each module says which section of
the dissertation it rebuilds.
"""

__version__ = "0.2.0"
