"""Value iteration and the MDP generators, checked against independent answers."""

import networkx as nx
import numpy as np
import pytest

from cnaplib.mdp import (
    GRAPH_FAMILIES,
    STRUCTURES,
    TabularMDP,
    binary_tree_mdp,
    make_graph,
    random_mdp,
    random_mdps,
    stack_mdps,
    value_iteration,
    value_iteration_batch,
)

SIZES = [(1, 1), (2, 3), (7, 2), (20, 5), (50, 10), (100, 20)]


def linear_solve_values(mdp, policy):
    """V^pi from (I - gamma P_pi) V = r_pi, written here independently of the library."""
    n = mdp.n_states
    p_pi = np.array([mdp.transitions[policy[s], s] for s in range(n)])
    r_pi = np.array([mdp.rewards[s, policy[s]] for s in range(n)])
    return np.linalg.solve(np.eye(n) - mdp.gamma * p_pi, r_pi)


def q_loop(mdp, v):
    """Q(s, a) with plain loops: the Bellman update as written in equation 2.1.4."""
    q = np.zeros((mdp.n_states, mdp.n_actions))
    for s in range(mdp.n_states):
        for a in range(mdp.n_actions):
            q[s, a] = mdp.rewards[s, a] + mdp.gamma * sum(
                mdp.transitions[a, s, t] * v[t] for t in range(mdp.n_states)
            )
    return q


@pytest.mark.parametrize("family", list(GRAPH_FAMILIES))
def test_value_iteration_matches_policy_evaluation(family):
    eps = 1e-6
    mdp = random_mdp(family, 20, 5, seed=3)
    res = value_iteration(mdp, eps=eps)
    v_pi = linear_solve_values(mdp, res.policy)
    # Stopping at ||V_T - V_{T-1}||_inf < eps bounds the error to V* by gamma eps / (1 - gamma);
    # the greedy policy of such a V is optimal here, so its exact value is V*.
    bound = mdp.gamma * eps / (1 - mdp.gamma)
    assert np.abs(res.values[-1] - v_pi).max() <= bound + 1e-12
    q_star = q_loop(mdp, v_pi)
    assert np.allclose(q_star.max(axis=1), v_pi, atol=1e-9)  # V^pi solves the optimality equation
    assert (q_star[np.arange(20), res.policy] >= q_star.max(axis=1) - 1e-9).all()


def test_bellman_residual_and_trace():
    mdp = random_mdp("grid", 20, 4, seed=1)
    res = value_iteration(mdp, eps=1e-4)
    assert np.all(res.values[0] == 0)
    for t in range(res.n_iterations):
        assert np.allclose(res.values[t + 1], q_loop(mdp, res.values[t]).max(axis=1))
    steps = np.abs(np.diff(res.values, axis=0)).max(axis=1)
    assert steps[-1] < 1e-4 <= steps[-2]  # stops at the first step under eps
    # A contraction: each step at most gamma times the one before.
    assert np.all(steps[1:] <= mdp.gamma * steps[:-1] + 1e-12)


def test_batch_equals_one_at_a_time():
    mdps = random_mdps("erdos-renyi", 30, 20, 5, seed=0)
    batch = value_iteration_batch(*stack_mdps(mdps))
    for b, mdp in enumerate(mdps):
        single = value_iteration(mdp)
        np.testing.assert_array_equal(batch[b].values, single.values)
        np.testing.assert_array_equal(batch[b].policy, single.policy)


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("family", list(GRAPH_FAMILIES))
def test_every_family_gives_valid_mdps(family, structure):
    for n_states, n_actions in SIZES:
        mdp = random_mdp(family, n_states, n_actions, seed=n_states, structure=structure)
        assert mdp.transitions.shape == (n_actions, n_states, n_states)
        assert mdp.rewards.shape == (n_states, n_actions)
        assert np.allclose(mdp.transitions.sum(axis=2), 1.0)
        assert (mdp.rewards >= -1).all() and (mdp.rewards <= 1).all()


@pytest.mark.parametrize("family", list(GRAPH_FAMILIES))
def test_transitions_follow_the_graph(family):
    g = make_graph(family, 20, seed=5)
    assert g.number_of_nodes() == 20
    mdp = random_mdp(family, 20, 3, seed=5)
    # With a shared structure, every action's support is one graph's edges (or a dead-end loop).
    support = mdp.transitions > 0
    assert (support == support[0]).all()
    adj = support[0] & ~np.eye(20, dtype=bool)
    assert (adj == adj.T).all()  # undirected graphs


def test_structures_differ():
    shared = random_mdp("erdos-renyi", 20, 4, seed=2, structure="shared")
    per_action = random_mdp("erdos-renyi", 20, 4, seed=2, structure="per-action")
    s, p = shared.transitions > 0, per_action.transitions > 0
    assert (s == s[0]).all()
    assert not (p == p[0]).all()


def test_family_shapes():
    assert nx.is_tree(make_graph("tree", 30, seed=1))
    assert nx.is_tree(make_graph("caterpillar", 30, seed=1)) or nx.number_connected_components(make_graph("caterpillar", 30, seed=1)) == 1
    assert max(d for _, d in make_graph("star", 20).degree()) == 19
    assert nx.is_isomorphic(make_graph("grid", 20), nx.grid_2d_graph(4, 5))
    assert nx.is_isomorphic(make_graph("line", 9), nx.path_graph(9))
    assert nx.is_isomorphic(make_graph("ladder", 20), nx.ladder_graph(10))
    assert nx.number_connected_components(make_graph("caveman", 20)) == 4
    er = make_graph("erdos-renyi", 100, degree=10, seed=0)
    assert 3 < 2 * er.number_of_edges() / 100 < 20


def test_dead_end_gets_a_self_loop():
    # A graph family with isolated nodes: Erdos-Renyi at a tiny expected degree.
    mdp = random_mdp("erdos-renyi", 30, 2, seed=0, degree=1)
    isolated = np.flatnonzero((mdp.transitions[0] > 0).sum(axis=1) == 1)
    loops = [s for s in isolated if mdp.transitions[0, s, s] == 1.0]
    assert loops, "expected at least one isolated state at degree 1"


def test_same_seed_same_mdp():
    a, b = random_mdp("lobster", 20, 5, seed=11), random_mdp("lobster", 20, 5, seed=11)
    np.testing.assert_array_equal(a.transitions, b.transitions)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    c = random_mdp("lobster", 20, 5, seed=12)
    assert not np.array_equal(a.rewards, c.rewards)


def test_binary_tree_rewards_near_the_root():
    mdp = binary_tree_mdp(5, seed=3)
    res = value_iteration(mdp)
    assert mdp.n_actions == 2
    assert set(np.unique(mdp.rewards)) <= {0.0, 1.0}
    assert res.values[-1][0] == res.values[-1].max()  # the root is the best place to be
    assert res.n_iterations <= 7  # finite horizon: exact after depth + 1 sweeps
    sizes = {binary_tree_mdp(5, seed=s).n_states for s in range(10)}
    assert len(sizes) > 1  # trees are cut where they run off the edge


# ---------------------------------------------------------------------------------- bad input


def valid():
    p = np.full((2, 3, 3), 1 / 3)
    r = np.zeros((3, 2))
    return p, r


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda p, r: (p[0], r, 0.9), "transitions must have shape"),
        (lambda p, r: (p, r.T, 0.9), "rewards must have shape"),
        (lambda p, r: (p * -1, r, 0.9), "non-negative"),
        (lambda p, r: (p * 0.5, r, 0.9), "sum to 1"),
        (lambda p, r: (np.where(p > 0, np.nan, p), r, 0.9), "transitions contain NaN"),
        (lambda p, r: (p, r * np.nan, 0.9), "rewards contain NaN"),
        (lambda p, r: (p, r, 1.0), "gamma"),
        (lambda p, r: (p, r, -0.1), "gamma"),
        (lambda p, r: (p, r, float("nan")), "gamma"),
    ],
)
def test_bad_mdp_is_refused(change, match):
    with pytest.raises(ValueError, match=match):
        TabularMDP(*change(*valid()))


def test_bad_generator_arguments():
    with pytest.raises(ValueError, match="graph_type must be one of .*erdos-renyi"):
        random_mdp("hypercube", 20, 5)
    with pytest.raises(ValueError, match="n_states must be a positive integer, got 0"):
        random_mdp("line", 0, 5)
    with pytest.raises(ValueError, match="n_actions"):
        random_mdp("line", 5, 2.5)
    with pytest.raises(ValueError, match="structure must be one of"):
        random_mdp("line", 5, 2, structure="mixed")
    with pytest.raises(ValueError, match="eps must be a positive number"):
        value_iteration(random_mdp("line", 5, 2), eps=0)
    with pytest.raises(RuntimeError, match="did not converge"):
        value_iteration(random_mdp("line", 5, 2), max_iters=3)
