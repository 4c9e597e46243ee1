"""An explorer for chapter 2: value iteration and the pretrained executor side by side, step by step.

Pick a graph family, a number of states and actions, a discount and a seed: :func:`explore` draws
the random MDP of section 3.2 (:func:`cnaplib.mdp.random_mdp`), runs value iteration and the
executor's own rollout from ``V_0 = 0`` (:meth:`ValueIterationExecutor.predict_values`), and
:func:`draw` shows step ``t`` of both: the graph coloured by each one's ``V_t``, the states whose
greedy action differs circled, and ``V_t`` per state. :func:`explorer_widget` wraps it in
ipywidgets controls, live in JupyterLab (``make lab``). Widgets need a running kernel: the built
book shows :func:`draw`'s figure for fixed settings instead, and says how to open it live.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import check_positive_int
from .mdp import GRAPH_FAMILIES, TabularMDP, greedy_policy, random_mdp, value_iteration

STATIC_ENV = "CNAP_STATIC_WIDGETS"
"""set (the Makefile does, for ``make book`` and ``make test``) where no one can move a slider:
notebooks then show a static figure instead of the live widget"""


@dataclass
class Exploration:
    """One setting's MDP, value iteration's values ``V_0..V_T`` and the executor's, (T + 1, S) each."""

    mdp: TabularMDP
    settings: dict
    vi: np.ndarray
    executor: np.ndarray

    @property
    def n_steps(self) -> int:
        return len(self.vi) - 1

    def greedy(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """The greedy actions (S,) of value iteration's and of the executor's ``V_step``."""
        return greedy_policy(self.mdp, self.vi[step]), greedy_policy(self.mdp, self.executor[step])


def explore(family: str = "erdos-renyi", n_states: int = 12, n_actions: int = 3, gamma: float = 0.9,
            seed: int = 0, executor=None) -> Exploration:
    """Value iteration and ``executor`` (default: the shipped ``erdos-renyi-20x5``) on one random MDP."""
    from .weights import load_pretrained

    if family not in GRAPH_FAMILIES:
        raise ValueError(f"family must be one of {list(GRAPH_FAMILIES)}, got {family!r}")
    n_states, n_actions = check_positive_int("n_states", n_states), check_positive_int("n_actions", n_actions)
    if not 0 < gamma < 1:
        raise ValueError(f"gamma must lie in (0, 1), got {gamma!r}")
    mdp = random_mdp(family, n_states, n_actions, gamma=gamma, seed=seed)
    vi = value_iteration(mdp)
    executor = load_pretrained("erdos-renyi-20x5") if executor is None else executor
    predicted = executor.predict_values(mdp, vi.n_iterations)
    settings = dict(family=family, n_states=n_states, n_actions=n_actions, gamma=gamma, seed=seed)
    return Exploration(mdp, settings, np.asarray(vi.values), np.asarray(predicted))


def draw(data: Exploration, step: int | None = None, fig=None):
    """Step ``step`` (default: the last) of value iteration beside the executor: a matplotlib Figure."""
    import matplotlib.pyplot as plt
    import networkx as nx

    from .figures import graph_layout

    step = data.n_steps if step is None else int(step)
    if not 0 <= step <= data.n_steps:
        raise ValueError(f"step must lie in [0, {data.n_steps}], got {step}")
    support = (data.mdp.transitions > 0).any(axis=0)  # an edge s -> s' under some action
    graph = nx.Graph([(s, t) for s, t in zip(*np.nonzero(support)) if s != t])
    graph.add_nodes_from(range(data.mdp.n_states))
    pos = graph_layout(graph, seed=data.settings["seed"])
    vi_greedy, ex_greedy = data.greedy(step)
    differ = np.flatnonzero(vi_greedy != ex_greedy)
    fig = fig or plt.figure(figsize=(13, 3.9))
    fig.clear()
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 1.3], "wspace": 0.45})
    low, high = min(data.vi[step].min(), data.executor[step].min()), max(data.vi[step].max(), data.executor[step].max())
    for ax, values, title in ((axes[0], data.vi[step], "value iteration"), (axes[1], data.executor[step], "executor")):
        nx.draw_networkx_edges(graph, pos, ax=ax, alpha=0.3)
        nodes = nx.draw_networkx_nodes(graph, pos, nodelist=range(data.mdp.n_states), node_color=values, cmap="viridis",
                                       vmin=low, vmax=high, node_size=160, ax=ax)
        if title == "executor" and len(differ):
            nx.draw_networkx_nodes(graph, pos, nodelist=list(differ), node_color="none", edgecolors="red",
                                   linewidths=2.0, node_size=320, ax=ax)
        ax.set_title(f"{title}: $V_{{{step}}}$", fontsize=10)
        ax.set_axis_off()
    fig.colorbar(nodes, ax=axes[:2], shrink=0.8, label="V")
    states = np.arange(data.mdp.n_states)
    axes[2].plot(states, data.vi[step], "o-", label="value iteration")
    axes[2].plot(states, data.executor[step], "s--", label="executor")
    axes[2].scatter(differ, data.executor[step][differ], s=120, facecolors="none", edgecolors="red", label="greedy action differs")
    axes[2].set(xlabel="state", ylabel=f"$V_{{{step}}}(s)$")
    axes[2].legend(fontsize=8)
    s = data.settings
    fig.suptitle(f"{s['family']}, {s['n_states']} states, {s['n_actions']} actions, gamma {s['gamma']}, seed {s['seed']}: "
                 f"step {step} of {data.n_steps}; greedy actions differ in {len(differ)} of {data.mdp.n_states} states",
                 fontsize=10)
    return fig


def explorer_widget(executor=None):
    """The explorer as ipywidgets controls (family, states, actions, gamma, seed, step); needs a kernel."""
    try:
        import ipywidgets as widgets
    except ImportError as err:  # pinned in requirements.txt; a bare environment may lack it
        raise ImportError("the explorer needs ipywidgets: pip install ipywidgets==8.1.9") from err
    import matplotlib.pyplot as plt
    from IPython.display import display

    from .weights import load_pretrained

    executor = load_pretrained("erdos-renyi-20x5") if executor is None else executor
    controls = {
        "family": widgets.Dropdown(options=list(GRAPH_FAMILIES), value="erdos-renyi", description="family"),
        "n_states": widgets.IntSlider(value=12, min=4, max=40, description="states"),
        "n_actions": widgets.IntSlider(value=3, min=1, max=8, description="actions"),
        "gamma": widgets.FloatSlider(value=0.9, min=0.5, max=0.99, step=0.01, description="gamma"),
        "seed": widgets.IntText(value=0, description="seed"),
    }
    step = widgets.IntSlider(value=0, min=0, max=1, description="step")
    out = widgets.Output()
    state = {}

    def recompute(_=None):
        state["data"] = explore(**{k: c.value for k, c in controls.items()}, executor=executor)
        step.max = state["data"].n_steps
        step.value = state["data"].n_steps
        redraw()

    def redraw(_=None):
        with out:
            out.clear_output(wait=True)
            fig = draw(state["data"], step.value)
            display(fig)
            plt.close(fig)

    for control in controls.values():
        control.observe(recompute, names="value")
    step.observe(redraw, names="value")
    recompute()
    box = widgets.VBox([widgets.HBox(list(controls.values())[:3]), widgets.HBox([*list(controls.values())[3:], step]), out])
    box.controls, box.step = controls, step  # for tests and for readers who script it
    return box
