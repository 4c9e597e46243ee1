"""Tabular MDPs, the synthetic graph families they are drawn on, and value iteration.

Dissertation sections 2.1.1 (value iteration), 3.2 (MDPs on graphs) and appendix A.3 (graph
families). Shapes follow one convention everywhere: ``transitions[a, s, s']`` is (A, S, S) and
``rewards[s, a]`` is (S, A); a batch puts B in front.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import networkx as nx
import numpy as np

from .checks import check_discount, check_indices, check_positive_int, check_positive_number

SeedLike = int | np.random.Generator | np.random.SeedSequence | None

ROW_SUM_TOLERANCE = 1e-6
"""how far from 1 a row of transition probabilities may sum (TabularMDP and value_iteration_batch)"""

# --------------------------------------------------------------------------------------------
# The MDP container
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A finite MDP: ``transitions[a, s, s'] = p(s' | s, a)``, ``rewards[s, a] = r(s, a)``."""

    transitions: np.ndarray
    rewards: np.ndarray
    gamma: float

    def __post_init__(self):
        p = np.asarray(self.transitions, dtype=np.float64)
        r = np.asarray(self.rewards, dtype=np.float64)
        object.__setattr__(self, "transitions", p)
        object.__setattr__(self, "rewards", r)
        if p.ndim != 3 or p.shape[1] != p.shape[2]:
            raise ValueError(f"transitions must have shape (A, S, S), got {p.shape}")
        n_actions, n_states = p.shape[0], p.shape[1]
        if n_actions < 1 or n_states < 1:
            raise ValueError(f"transitions must have at least one action and one state, got {p.shape}")
        if r.shape != (n_states, n_actions):
            raise ValueError(
                f"rewards must have shape (S, A) = {(n_states, n_actions)} to match transitions "
                f"{p.shape}, got {r.shape}"
            )
        if np.isnan(p).any():
            raise ValueError("transitions contain NaN")
        if np.isnan(r).any():
            raise ValueError("rewards contain NaN")
        if np.isinf(r).any():
            raise ValueError("rewards contain inf")
        if (p < 0).any():
            a, s, t = np.argwhere(p < 0)[0]
            raise ValueError(f"transitions must be non-negative, got transitions[{a}, {s}, {t}] = {p[a, s, t]}")
        row_sums = p.sum(axis=2)
        bad = np.abs(row_sums - 1.0) > ROW_SUM_TOLERANCE
        if bad.any():
            a, s = np.argwhere(bad)[0]
            raise ValueError(
                f"each row transitions[a, s, :] must sum to 1, got transitions[{a}, {s}, :].sum() = {row_sums[a, s]}"
            )
        gamma = check_discount("gamma", self.gamma)  # a number (numpy floats too; not a bool or a string)
        object.__setattr__(self, "gamma", gamma)

    @property
    def n_states(self) -> int:
        return self.transitions.shape[1]

    @property
    def n_actions(self) -> int:
        return self.transitions.shape[0]

    def permuted(self, perm: np.ndarray) -> "TabularMDP":
        """The same MDP with state ``perm[i]`` renamed to ``i`` (used to test equivariance)."""
        perm = np.asarray(perm)
        return TabularMDP(self.transitions[:, perm][:, :, perm], self.rewards[perm], self.gamma)


def stack_mdps(mdps: list[TabularMDP]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack MDPs of one shape into ``P (B, A, S, S)``, ``R (B, S, A)``, ``gamma (B,)``."""
    shapes = {(m.n_actions, m.n_states) for m in mdps}
    if len(shapes) != 1:
        raise ValueError(f"mdps must all have one shape (A, S) to be stacked, got {sorted(shapes)}")
    return (
        np.stack([m.transitions for m in mdps]),
        np.stack([m.rewards for m in mdps]),
        np.array([m.gamma for m in mdps]),
    )


# --------------------------------------------------------------------------------------------
# Graph families (appendix A.3). Each builder returns an undirected graph on nodes 0..n-1.
# --------------------------------------------------------------------------------------------


def _closest_factors(n: int) -> tuple[int, int]:
    """(m, k) with m * k = n and m <= k as close as possible (a 20-node grid is 4 x 5)."""
    m = max(i for i in range(1, math.isqrt(n) + 1) if n % i == 0)
    return m, n // m


def _erdos_renyi(n, degree, rng):
    return nx.gnp_random_graph(n, min(1.0, degree / n), seed=_nx_seed(rng))


def _barabasi_albert(n, degree, rng):
    if n < 2:
        return nx.empty_graph(n)
    return nx.barabasi_albert_graph(n, max(1, min(degree, n - 1)), seed=_nx_seed(rng))


def _star(n, degree, rng):
    return nx.star_graph(n - 1)  # one centre and n - 1 leaves: n nodes


def _caveman(n, degree, rng):
    n_cliques, clique_size = _closest_factors(n)
    return nx.caveman_graph(n_cliques, clique_size)


def _caterpillar(n, degree, rng):
    """A backbone path of b ~ U[1, n) nodes and the other n - b nodes hung on it at random."""
    g = nx.empty_graph(n)
    if n < 2:
        return g
    b = int(rng.integers(1, n))
    g.add_edges_from((i - 1, i) for i in range(1, b))
    g.add_edges_from((i, int(rng.integers(b))) for i in range(b, n))
    return g


def _lobster(n, degree, rng):
    """A backbone of b nodes, legs f - b hung on it, and the remaining n - f nodes hung on the legs."""
    g = nx.empty_graph(n)
    if n < 3:
        return _caterpillar(n, degree, rng)
    b = int(rng.integers(1, n - 1))
    f = int(rng.integers(b + 1, n))
    g.add_edges_from((i - 1, i) for i in range(1, b))
    g.add_edges_from((i, int(rng.integers(b))) for i in range(b, f))
    g.add_edges_from((i, int(rng.integers(b, f))) for i in range(f, n))
    return g


def _tree(n, degree, rng):
    # A random tree with power-law degrees; networkx retries internally, we retry on a new seed.
    if n < 3:
        return nx.path_graph(n)  # the only trees on 1 or 2 nodes
    for _ in range(100):
        try:
            return nx.random_powerlaw_tree(n, seed=_nx_seed(rng), tries=10_000)
        except nx.NetworkXError:
            continue
    raise RuntimeError(f"could not draw a power-law tree with {n} nodes")


def _grid(n, degree, rng):
    m, k = _closest_factors(n)
    return nx.convert_node_labels_to_integers(nx.grid_2d_graph(m, k))


def _ladder(n, degree, rng):
    g = nx.ladder_graph(n // 2)  # two rails of n // 2 nodes
    if n % 2:
        g.add_edge(0, n - 1)  # an odd node out hangs on the first rung
    return g


def _line(n, degree, rng):
    return nx.path_graph(n)


def _nx_seed(rng: np.random.Generator) -> int:
    return int(rng.integers(2**31 - 1))


GRAPH_FAMILIES: dict[str, Callable[[int, int, np.random.Generator], nx.Graph]] = {
    "erdos-renyi": _erdos_renyi,
    "barabasi-albert": _barabasi_albert,
    "star": _star,
    "caveman": _caveman,
    "caterpillar": _caterpillar,
    "lobster": _lobster,
    "tree": _tree,
    "grid": _grid,
    "ladder": _ladder,
    "line": _line,
}


def _check_family(graph_type: str) -> None:
    if graph_type not in GRAPH_FAMILIES:
        raise ValueError(f"graph_type must be one of {list(GRAPH_FAMILIES)}, got {graph_type!r}")




STRUCTURES = ("shared", "per-action")


def _check_degree(degree, n_states):
    if degree is None:
        return max(1, n_states // 2)
    check_positive_int("degree", degree)
    return int(degree)


def make_graph(graph_type: str, n_states: int, *, degree: int | None = None, seed: SeedLike = 0) -> nx.Graph:
    """One graph of the family ``graph_type`` on nodes ``0..n_states-1`` (figure A.3.1).

    ``degree`` is the expected degree of an Erdos-Renyi graph (edge probability degree / n) and
    the edges each new Barabasi-Albert node attaches with; the other families ignore it. It
    defaults to ``n_states // 2``, as in the XLVIN executor code the dissertation builds on.
    """
    _check_family(graph_type)
    check_positive_int("n_states", n_states)
    degree = _check_degree(degree, n_states)
    g = GRAPH_FAMILIES[graph_type](int(n_states), degree, np.random.default_rng(seed))
    assert g.number_of_nodes() == n_states, (graph_type, n_states, g.number_of_nodes())
    return g


def random_mdp(
    graph_type: str,
    n_states: int,
    n_actions: int,
    *,
    gamma: float = 0.9,
    seed: SeedLike = 0,
    structure: str = "shared",
    degree: int | None = None,
) -> TabularMDP:
    """A random MDP on graphs of ``graph_type``: action a moves along the edges of its graph.

    Section 3.2: every action has its graph on the states; ``p(s'|s, a)`` is drawn uniformly on
    that graph's edges and normalised, and ``r(s, a) ~ U[-1, 1]``.

    ``structure`` says where the edges come from:

    * ``"shared"``: one graph is drawn and every action uses its edges, each action with its own
      random probabilities. This is what the XLVIN executor code does (its seeded generator
      returns the same graph for every action), and the protocol behind Tables 4.1.1-4.1.3.
    * ``"per-action"``: each action draws its own graph, so actions also differ in where they
      can lead. A harder problem; chapter 2 compares the two.

    A state with no edge in an action's graph (an isolated Erdos-Renyi node, say) gets a
    self-loop of probability 1 for that action, so every row is a distribution.
    """
    _check_family(graph_type)
    check_positive_int("n_states", n_states)
    check_positive_int("n_actions", n_actions)
    if structure not in STRUCTURES:
        raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
    degree = _check_degree(degree, n_states)
    rng = np.random.default_rng(seed)
    n_draws = 1 if structure == "shared" else n_actions
    graphs = [GRAPH_FAMILIES[graph_type](n_states, degree, rng) for _ in range(n_draws)]
    mask = np.stack([nx.to_numpy_array(g, nodelist=range(n_states)) > 0 for g in graphs])
    mask = np.broadcast_to(mask, (n_actions, n_states, n_states))
    p = rng.uniform(0.0, 1.0, size=mask.shape) * mask
    a_idx, s_idx = np.nonzero(p.sum(axis=2) == 0)  # dead ends
    p[a_idx, s_idx, s_idx] = 1.0
    p /= p.sum(axis=2, keepdims=True)
    r = rng.uniform(-1.0, 1.0, size=(n_states, n_actions))
    return TabularMDP(p, r, gamma)


def _children(seed, n: int) -> list[np.random.SeedSequence]:
    """n independent child seeds of ``seed`` (an int, a list of ints, or a SeedSequence)."""
    check_positive_int("n_mdps", n)
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(n)


def random_mdps(graph_type: str, n_mdps: int, n_states: int, n_actions: int, *, seed=0, **kwargs) -> list[TabularMDP]:
    """``n_mdps`` independent draws of :func:`random_mdp` (same keywords), each from its own child seed."""
    children = _children(seed, n_mdps)
    return [random_mdp(graph_type, n_states, n_actions, seed=c, **kwargs) for c in children]


# --------------------------------------------------------------------------------------------
# Binary-tree MDPs for the XLVIN-B executor (section 4.2)
# --------------------------------------------------------------------------------------------


def binary_tree_mdp(
    depth: int = 5,
    *,
    gamma: float = 0.9,
    seed: SeedLike = 0,
    threshold: float = 0.5,
) -> TabularMDP:
    """A binary tree where action 0 steers left and action 1 right; staying near the root pays.

    Section 4.2 describes XLVIN-B's training graphs as binary trees whose "nodes closer to the
    root have reward 1, while the nodes farther away have reward 0", to discourage "a monotone
    pursuit in a single direction". We read "closer to the root" as a position: each node holds a
    position x, the root a random x0, and an action moves a child to ``x * (1 + drift) -/+ step``
    (the drift makes the centre unstable, as a pole is). Moving to a child with ``|x| <= threshold``
    earns 1; a child beyond it earns 0 and is absorbing, as are the leaves at ``depth``. Pushing
    the same way every time runs off the edge; alternating stays on. ``step`` and ``drift`` are
    drawn per tree, so every seed gives a different tree and different values.
    """
    check_positive_int("depth", depth)
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold!r}")
    rng = np.random.default_rng(seed)
    step = rng.uniform(0.2, 0.6) * threshold
    drift = rng.uniform(0.0, 0.5)
    positions = [rng.uniform(-0.5, 0.5) * threshold]
    children: list[tuple[int, int] | None] = []
    frontier = [0]
    for level in range(depth + 1):
        next_frontier = []
        for node in frontier:
            x = positions[node]
            if level == depth or abs(x) > threshold:
                children.append(None)  # absorbing
                continue
            kids = []
            for sign in (-1.0, 1.0):
                positions.append(x * (1.0 + drift) + sign * step)
                kids.append(len(positions) - 1)
            children.append(tuple(kids))
            next_frontier.extend(kids)
        frontier = next_frontier
    n = len(positions)
    # children[] was filled in breadth-first order, which is node order.
    p = np.zeros((2, n, n))
    r = np.zeros((n, 2))
    for node, kids in enumerate(children):
        if kids is None:
            p[:, node, node] = 1.0
            continue
        for a, kid in enumerate(kids):
            p[a, node, kid] = 1.0
            r[node, a] = float(abs(positions[kid]) <= threshold)
    return TabularMDP(p, r, gamma)


def binary_tree_mdps(n_mdps: int, depth: int = 5, *, gamma: float = 0.9, seed=0) -> list[TabularMDP]:
    """``n_mdps`` independent draws of :func:`binary_tree_mdp`."""
    children = _children(seed, n_mdps)
    return [binary_tree_mdp(depth, gamma=gamma, seed=c) for c in children]


# --------------------------------------------------------------------------------------------
# Value iteration (equation 2.1.4), batched
# --------------------------------------------------------------------------------------------


def bellman_q(p: np.ndarray, r: np.ndarray, gamma, v: np.ndarray) -> np.ndarray:
    """Q(s, a) = r(s, a) + gamma * sum_s' p(s'|s, a) V(s'), batched: p (B,A,S,S), v (B,S) -> (B,S,A)."""
    gamma = np.asarray(gamma, dtype=np.float64).reshape(-1, 1, 1)
    return r + gamma * np.einsum("bast,bt->bsa", p, v)


@dataclass(frozen=True)
class ValueIterationResult:
    """Value iteration on one MDP: the whole trace and the greedy policy."""

    values: np.ndarray  # (T+1, S): V_0 = 0, ..., V_T
    policy: np.ndarray  # (S,): argmax_a Q_T(s, a), ties to the lowest action

    @property
    def n_iterations(self) -> int:
        return self.values.shape[0] - 1

    @property
    def optimal_values(self) -> np.ndarray:
        return self.values[-1]


@dataclass(frozen=True)
class BatchValueIterationResult:
    """Value iteration on B MDPs at once. Converged MDPs hold their last value in the trace."""

    values: np.ndarray  # (T_max+1, B, S)
    n_iterations: np.ndarray  # (B,): T of each MDP
    policy: np.ndarray  # (B, S)

    def __getitem__(self, b: int) -> ValueIterationResult:
        return ValueIterationResult(self.values[: self.n_iterations[b] + 1, b], self.policy[b])

    def __len__(self) -> int:
        return len(self.n_iterations)


def _check_vi_args(eps, max_iters):
    check_positive_number("eps", eps)
    check_positive_int("max_iters", max_iters)


def _numeric_array(name: str, value) -> np.ndarray:
    """``value`` as a float64 array, if it holds real numbers (not bools, strings or objects)."""
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be an array of real numbers, got dtype {a.dtype}: {value!r}")
    return a.astype(np.float64, copy=False)


def _check_batch(p, r, gamma) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arrays of :func:`value_iteration_batch`, checked: stochastic p, finite r, 0 <= gamma < 1."""
    p, r = _numeric_array("p", p), _numeric_array("r", r)
    if p.ndim != 4 or p.shape[2] != p.shape[3]:
        raise ValueError(f"p must have shape (B, A, S, S), got {p.shape}")
    n_batch, n_actions, n_states = p.shape[:3]
    if r.shape != (n_batch, n_states, n_actions):
        raise ValueError(f"r must have shape (B, S, A) = {(n_batch, n_states, n_actions)} to match p {p.shape}, got {r.shape}")
    if not np.isfinite(r).all():
        i = tuple(int(j) for j in np.argwhere(~np.isfinite(r))[0])
        raise ValueError(f"r must be finite, got r[{', '.join(map(str, i))}] = {r[i]}")
    if not (p >= 0).all():  # also catches NaN
        i = tuple(int(j) for j in np.argwhere(~(p >= 0))[0])
        raise ValueError(f"p must hold probabilities (non-negative), got p[{', '.join(map(str, i))}] = {p[i]}")
    row_sums = p.sum(axis=3)
    bad = np.abs(row_sums - 1.0) > ROW_SUM_TOLERANCE
    if bad.any():
        b, a, s = np.argwhere(bad)[0]
        raise ValueError(
            f"each row p[b, a, s, :] must sum to 1 (within {ROW_SUM_TOLERANCE}), got "
            f"p[{b}, {a}, {s}, :].sum() = {row_sums[b, a, s]}"
        )
    if np.ndim(gamma) == 0:  # one discount for the whole batch
        check_discount("gamma", gamma)
        return p, r, gamma
    g = _numeric_array("gamma", gamma)
    if g.shape != (n_batch,):
        raise ValueError(f"gamma must be a number or an array of shape (B,) = ({n_batch},), got shape {g.shape}")
    bad_g = ~((g >= 0.0) & (g < 1.0))  # also catches NaN
    if bad_g.any():
        b = int(np.argmax(bad_g))
        raise ValueError(f"gamma must be numbers with 0 <= gamma < 1, got gamma[{b}] = {g[b]!r}")
    return p, r, g


def value_iteration_batch(
    p: np.ndarray, r: np.ndarray, gamma, *, eps: float = 1e-4, max_iters: int = 10_000
) -> BatchValueIterationResult:
    """Value iteration on a batch ``p (B,A,S,S)``, ``r (B,S,A)``, from V_0 = 0.

    An MDP stops at the first T with ``max_s |V_T(s) - V_{T-1}(s)| < eps``; then
    ``max_s |V_T(s) - V*(s)| <= gamma * eps / (1 - gamma)``. All MDPs advance together in one
    einsum per sweep; there is no loop over MDPs or states.

    ``p`` must be stochastic (non-negative rows summing to 1 within ``ROW_SUM_TOLERANCE``), ``r``
    finite and ``gamma`` (one number, or one per MDP) in [0, 1): else ValueError.
    """
    _check_vi_args(eps, max_iters)
    p, r, gamma = _check_batch(p, r, gamma)
    return _value_iteration_batch(p, r, gamma, eps, max_iters)


def _value_iteration_batch(p, r, gamma, eps, max_iters) -> BatchValueIterationResult:
    """:func:`value_iteration_batch` on arguments already checked."""
    n_batch, n_states = r.shape[0], r.shape[1]
    v = np.zeros((n_batch, n_states))
    trace = [v]
    n_iters = np.zeros(n_batch, dtype=np.int64)
    active = np.ones(n_batch, dtype=bool)
    for it in range(1, max_iters + 1):
        v_new = bellman_q(p, r, gamma, v).max(axis=2)
        v_new = np.where(active[:, None], v_new, v)
        done_now = active & (np.abs(v_new - v).max(axis=1) < eps)
        n_iters[active] = it
        active &= ~done_now
        trace.append(v_new)
        v = v_new
        if not active.any():
            break
    else:
        raise RuntimeError(f"value iteration did not converge to eps={eps} in max_iters={max_iters} sweeps")
    policy = bellman_q(p, r, gamma, v).argmax(axis=2)
    return BatchValueIterationResult(np.stack(trace), n_iters, policy)


def value_iteration(mdp: TabularMDP, *, eps: float = 1e-4, max_iters: int = 10_000) -> ValueIterationResult:
    """Value iteration on one MDP (algorithm 1); returns the trace V_0..V_T and the greedy policy."""
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    _check_vi_args(eps, max_iters)  # the MDP itself was checked when it was made
    res = _value_iteration_batch(mdp.transitions[None], mdp.rewards[None], mdp.gamma, eps, max_iters)
    return res[0]


def greedy_policy(mdp: TabularMDP, values: np.ndarray) -> np.ndarray:
    """argmax_a r(s, a) + gamma * E[V(s')] (equation 2.1.5), ties to the lowest action."""
    q = bellman_q(mdp.transitions[None], mdp.rewards[None], mdp.gamma, np.asarray(values)[None])
    return q[0].argmax(axis=1)


def policy_values(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """Exact V^pi of a deterministic policy: solve (I - gamma P_pi) V = r_pi.

    ``policy`` (S,) holds one action index in ``range(A)`` per state: else ValueError.
    """
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    policy = check_indices("policy", policy, mdp.n_actions, (mdp.n_states,))
    s = np.arange(mdp.n_states)
    p_pi = mdp.transitions[policy, s, :]  # (S, S)
    r_pi = mdp.rewards[s, policy]
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * p_pi, r_pi)
