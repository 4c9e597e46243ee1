"""How `make test` shares the CPUs among pytest-xdist's processes (``-n N``).

Whatever ``--dist`` says, the tests go out in work units, each run whole and in order by one
process. Each unit-test file is a unit, so its module fixtures are built once. The notebooks form
two chains, each a unit, which run side by side. A notebook's cells must run in order in one
kernel. A chain also keeps together the notebooks that make or read the same quick results:
chapter 7 replays the agents that chapter 6 trains, chapter 8 reads the quick MuJoCo results
chapter 6 makes, and chapters 3 and 5 both train ppo-reference runs. Two processes must never
train one run at once: the second would leave it to the first and show its chapter without it.
`make test` makes the notebooks' runs ahead (sweeps/chapter-runs.sh), so there the chains only
read and draw; a bare ``pytest -n 2 notebooks`` needs them to train safely.

(xdist's own ``--dist loadgroup`` would do this from marks, but under pytest 9.2 its group suffix
never reaches the test ids, so the tests here would be spread one by one.)
"""

import pytest

NOTEBOOK_CHAINS = {
    "notebooks-a": ["notebooks/01_value_iteration.ipynb", "notebooks/02_gnn_executor.ipynb",
                    "notebooks/06_cnap_mujoco.ipynb", "notebooks/07_interpretation.ipynb",
                    "notebooks/08_what_reproduces.ipynb", "book/appendix_developer.ipynb",
                    "book/appendix_graph_families.ipynb", "book/appendix_hyperparameters.ipynb",
                    "book/running_on_a_cluster.ipynb"],
    "notebooks-b": ["notebooks/03_xlvin.ipynb", "notebooks/04_maze.ipynb", "notebooks/05_cnap_continuous.ipynb"],
}
CHAIN_OF = {notebook: chain for chain, notebooks in NOTEBOOK_CHAINS.items() for notebook in notebooks}


def work_unit(nodeid: str) -> str:
    """The unit a test id goes out in: its notebook's chain, or for any other test its file."""
    path = nodeid.split("::", 1)[0]
    if not path.endswith(".ipynb"):
        return path
    if path not in CHAIN_OF:
        raise pytest.UsageError(f"notebook {path} is in no chain of NOTEBOOK_CHAINS in {__file__}: add it "
                                f"to the chain of the notebooks whose results it makes or reads")
    return CHAIN_OF[path]


def pytest_xdist_make_scheduler(config, log):
    from xdist.scheduler import LoadScopeScheduling

    class WorkUnitScheduling(LoadScopeScheduling):
        """xdist's scope scheduler (the largest units first), with :func:`work_unit` as the scope."""

        def _split_scope(self, nodeid: str) -> str:
            return work_unit(nodeid)

    return WorkUnitScheduling(config, log)
