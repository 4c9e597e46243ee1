"""The maze of section 3.1.2: environment rules, levels, the exact MDP and V*, generators, the VIN loader."""

import itertools
import pickle
import warnings

import gymnasium as gym
import networkx as nx
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from cnaplib.envs import (
    BUMP_REWARD,
    GOAL_REWARD,
    MAZE_ENV_ID,
    MOVE_NAMES,
    MOVES,
    REVISIT_REWARD,
    STEP_REWARD,
    Maze,
    MazeEnv,
    bfs_distances,
    generate_levels,
    generate_mazes,
    group_by_level,
    load_vin_mazes,
    maze_mdp,
    maze_values,
    play_mazes,
)
from cnaplib.mdp import greedy_policy, policy_values, value_iteration

A = {name: i for i, name in enumerate(MOVE_NAMES)}  # action by compass name

CORRIDOR = """
######
#S..G#
######
"""

# A loop: from the start (1, 1), east, south-west and north come back onto the start.
ROOM = """
#####
#S..#
#.###
#..G#
#####
"""


@pytest.fixture(scope="module")
def mazes():
    return generate_mazes(60, seed=7)


def play(maze, actions):
    """Reset a one-maze env and step ``actions``; return the list of (obs, reward, terminated, info)."""
    env = MazeEnv([maze])
    obs, info = env.reset(seed=0)
    out = [(obs, 0.0, False, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        assert trunc is False
        out.append((obs, r, term, info))
    return env, out


# ------------------------------------------------------------------ gymnasium API


def test_check_env_unwrapped_and_made():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no spec" and "wrapped env" notes from the checker
        check_env(MazeEnv(render_mode="ansi"))
        env = gym.make(MAZE_ENV_ID, render_mode="ansi")
        check_env(env.unwrapped)
        check_env(env)
    assert env.spec.max_episode_steps == 64
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (3, 8, 8), np.float32)
    assert env.action_space == gym.spaces.Discrete(8)


def test_registration_is_idempotent():
    from cnaplib.envs.maze import register_maze_env

    spec = gym.spec(MAZE_ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered over
        register_maze_env()
    assert gym.spec(MAZE_ENV_ID) is spec


def test_moves_are_the_eight_king_moves_in_compass_order():
    assert MOVE_NAMES == ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
    assert {tuple(m) for m in MOVES} == {(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)} - {(0, 0)}
    angles = np.arctan2(MOVES[:, 1], -MOVES[:, 0])  # 0 at north, growing clockwise
    assert np.all(np.diff(np.unwrap(angles)) > 0)


def test_reset_picks_mazes_at_random_or_by_option(mazes):
    env = MazeEnv(mazes[:5])
    seen = {env.reset(seed=s)[1]["maze"] for s in range(40)}
    assert seen == set(range(5))
    obs, info = env.reset(options={"maze": 3})
    assert info == {"maze": 3, "level": mazes[3].level, "success": False}
    np.testing.assert_array_equal(obs, mazes[3].to_observation())
    for bad in (5, -1, 1.0, True, "0"):
        with pytest.raises(ValueError, match=r"options\['maze'\]"):
            env.reset(options={"maze": bad})
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"level": 2})


def test_render_ansi_shows_walls_start_goal_agent_and_path():
    maze = Maze.from_text(CORRIDOR)
    env = MazeEnv([maze], render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "######\n#A..G#\n######"
    env.step(A["E"])
    assert env.render() == "######\n#SA.G#\n######"
    assert Maze.from_text(maze.render()) == maze
    with pytest.raises(ValueError, match="render_mode"):
        MazeEnv([maze], render_mode="human")


# ------------------------------------------------------------------ the rules, one test each


def test_ordinary_step_costs_a_little_and_moves_the_agent():
    maze = Maze.from_text(CORRIDOR)
    _, out = play(maze, [A["E"]])
    obs, r, term, info = out[1]
    assert r == STEP_REWARD == -0.01 and term is False and info["success"] is False
    assert obs[2, 1, 2] == 1.0 and obs[2].sum() == 1.0  # the agent channel moved east
    np.testing.assert_array_equal(obs[:2], out[0][0][:2])  # walls and goal unchanged


def test_wall_bump_ends_the_episode_and_the_agent_stays():
    maze = Maze.from_text(CORRIDOR)
    env, out = play(maze, [A["N"]])
    obs, r, term, info = out[1]
    assert r == BUMP_REWARD == -1.0 and term is True and info["success"] is False
    assert env.position == (1, 1)
    np.testing.assert_array_equal(obs, out[0][0])


def test_diagonal_between_walls_is_allowed():
    m = Maze.from_text("#####\n#S#.#\n##.G#\n#####")  # (1, 1) -> (2, 2) squeezes between two walls
    env, out = play(m, [A["SE"]])
    assert out[1][1] == STEP_REWARD and env.position == (2, 2)


def test_out_of_bounds_bump_ends_the_episode_and_the_agent_stays():
    maze = Maze(np.zeros((3, 3)), start=(0, 0), goal=(2, 2))  # no border: the grid edge is the wall
    for action in (A["N"], A["W"], A["NW"], A["NE"], A["SW"]):
        env, out = play(maze, [action])
        obs, r, term, info = out[1]
        assert (r, term, info["success"]) == (BUMP_REWARD, True, False)
        assert env.position == (0, 0) and obs[2, 0, 0] == 1.0


def test_revisit_ends_the_episode():
    maze = Maze.from_text(CORRIDOR)
    _, out = play(maze, [A["E"], A["W"]])  # back onto the start, which counts as visited
    assert [o[1] for o in out[1:]] == [STEP_REWARD, REVISIT_REWARD]
    assert out[2][2] is True and out[2][3]["success"] is False
    _, out = play(Maze.from_text(ROOM), [A["E"], A["SW"], A["N"]])  # a loop back onto (1, 1)
    assert [o[1] for o in out[1:]] == [STEP_REWARD, STEP_REWARD, REVISIT_REWARD]
    assert REVISIT_REWARD == -1.0


def test_goal_ends_the_episode_with_success():
    maze = Maze.from_text(CORRIDOR)
    env, out = play(maze, [A["E"], A["E"], A["E"]])
    assert [o[1] for o in out[1:]] == [STEP_REWARD, STEP_REWARD, GOAL_REWARD]
    assert [o[2] for o in out[1:]] == [False, False, True]
    assert [o[3]["success"] for o in out[1:]] == [False, False, True]
    assert GOAL_REWARD == 1.0 and env.position == maze.goal
    with pytest.raises(RuntimeError, match="reset"):
        env.step(A["E"])


def test_bad_actions_are_refused():
    env = MazeEnv([Maze.from_text(CORRIDOR)])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (8, -1, 1.5, "E"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    env.step(np.int64(A["E"]))  # numpy integers are fine


# ------------------------------------------------------------------ levels by BFS against networkx


def king_graph(walls):
    h, w = walls.shape
    g = nx.Graph()
    roads = [(r, c) for r in range(h) for c in range(w) if not walls[r, c]]
    g.add_nodes_from(roads)
    for (r, c), (dr, dc) in itertools.product(roads, [(0, 1), (1, -1), (1, 0), (1, 1)]):
        if 0 <= r + dr < h and 0 <= c + dc < w and not walls[r + dr, c + dc]:
            g.add_edge((r, c), (r + dr, c + dc))
    return g


def test_levels_and_distances_match_networkx(mazes):
    for m in mazes:
        g = king_graph(m.walls)
        assert m.level == nx.shortest_path_length(g, m.start, m.goal)
        expected = np.full(m.shape, -1)
        for cell, d in nx.single_source_shortest_path_length(g, m.start).items():
            expected[cell] = d
        np.testing.assert_array_equal(bfs_distances(m.walls, m.start), expected)


def test_bfs_distances_rejects_bad_sources():
    walls = Maze.from_text(CORRIDOR).walls
    with pytest.raises(ValueError, match=r"source=\(0, 0\) is a wall"):
        bfs_distances(walls, (0, 0))
    with pytest.raises(ValueError, match="outside"):
        bfs_distances(walls, (3, 0))


# ------------------------------------------------------------------ the MDP and V*


def corridor_value(d, gamma):
    """d moves from the goal: d - 1 steps of -0.01 then +1 (discounted); the goal itself is 0."""
    return 0.0 if d == 0 else STEP_REWARD * (1 - gamma ** (d - 1)) / (1 - gamma) + gamma ** (d - 1)


@pytest.mark.parametrize("gamma", [0.99, 0.9, 0.5])
def test_corridor_values_in_closed_form(gamma):
    # A corridor with the goal at its east end, and a lone road cell (1, 6) that cannot reach it.
    maze = Maze.from_text("########\n#S..G#.#\n########")
    v = maze_values(maze, gamma, eps=1e-12)
    expected = np.full(maze.shape, np.nan)
    expected[1, 1:5] = [corridor_value(d, gamma) for d in (3, 2, 1, 0)]
    expected[1, 6] = BUMP_REWARD  # every move bumps
    np.testing.assert_allclose(v, expected, atol=1e-9)
    # spelled out for gamma = 0.99: V(1) = 1, V(2) = -0.01 + 0.99, V(3) = -0.01 - 0.0099 + 0.9801
    if gamma == 0.99:
        np.testing.assert_allclose(v[1, 1:4], [0.9602, 0.98, 1.0], atol=1e-9)


def test_mdp_structure(mazes):
    m = mazes[0]
    mm = maze_mdp(m, 0.9)
    n_road = int((~m.walls).sum())
    assert mm.mdp.n_states == n_road + 1 and mm.mdp.n_actions == 8 and mm.mdp.gamma == 0.9
    assert mm.terminal == n_road
    np.testing.assert_array_equal(mm.index[tuple(mm.cells.T)], np.arange(n_road))
    assert (mm.index[m.walls] == -1).all()
    assert set(np.unique(mm.mdp.transitions)) <= {0.0, 1.0}  # deterministic
    g = mm.index[m.goal]
    assert (mm.mdp.transitions[:, g, g] == 1).all() and (mm.mdp.rewards[g] == 0).all()
    t = mm.terminal
    assert (mm.mdp.transitions[:, t, t] == 1).all() and (mm.mdp.rewards[t] == 0).all()
    # every (state, action) reward is the env's reward for that move
    for s, (r, c) in enumerate(mm.cells):
        if m.goal_distances[r, c] < 1:
            continue  # the goal, or a cell that cannot reach it (no Maze starts there)
        for a in range(8):
            env = MazeEnv([Maze(m.walls, (int(r), int(c)), m.goal)])
            env.reset(seed=0)
            _, reward, _, _, _ = env.step(a)
            assert mm.mdp.rewards[s, a] == reward
            nxt = int(np.argmax(mm.mdp.transitions[a, s]))
            assert nxt == (t if reward == BUMP_REWARD else mm.index[env.position])


def test_value_iteration_matches_the_greedy_policy_linear_solve(mazes):
    for m in mazes[:20]:
        mm = maze_mdp(m, 0.99)
        res = value_iteration(mm.mdp, eps=1e-10, max_iters=100_000)
        v_exact = policy_values(mm.mdp, greedy_policy(mm.mdp, res.optimal_values))
        np.testing.assert_allclose(res.optimal_values, v_exact, atol=1e-7)
        v = maze_values(m)
        np.testing.assert_allclose(v, mm.to_grid(v_exact), atol=1e-5)
        # cells d moves from the goal have the closed-form value, those that cannot reach it -1
        d = m.goal_distances
        for dist in np.unique(d[d >= 0]):
            np.testing.assert_allclose(v[d == dist], corridor_value(dist, 0.99), atol=1e-5)
        np.testing.assert_allclose(v[(d < 0) & ~m.walls], BUMP_REWARD, atol=1e-5)
        assert np.isnan(v[m.walls]).all()


def test_greedy_policy_of_v_star_solves_every_maze_in_level_steps(mazes):
    env = MazeEnv(mazes)
    for i, m in enumerate(mazes):
        mm = maze_mdp(m)
        policy = value_iteration(mm.mdp, eps=1e-8, max_iters=100_000).policy
        env.reset(options={"maze": i})
        steps, terminated = 0, False
        while not terminated:
            _, reward, terminated, truncated, info = env.step(int(policy[mm.index[env.position]]))
            steps += 1
        assert info["success"] and reward == GOAL_REWARD
        assert steps == m.level


def hashed_policy(obs):
    """A deterministic policy that differs from cell to cell and maze to maze: a hash of the observation."""
    flat = obs.reshape(len(obs), -1)
    weights = np.arange(1, flat.shape[1] + 1) % 7 + 1
    return (flat @ weights).astype(np.int64) % 8


def hashed_road_policy(obs):
    """hashed_policy, but in three cells out of four a move onto a road cell, picked by the hash.

    The observation shows walls but not the path walked, so this policy seldom bumps and often
    steps back onto a visited cell: the revisits that hashed_policy, which nearly always bumps,
    never makes on these mazes.
    """
    h, w = obs.shape[-2:]
    actions = []
    for o, k in zip(obs, hashed_policy(obs)):
        target = np.argwhere(o[2])[0] + MOVES  # (8, 2)
        road = [a for a, (r, c) in enumerate(target) if 0 <= r < h and 0 <= c < w and not o[0, r, c]]
        actions.append(k if k % 4 == 0 or not road else road[k % len(road)])
    return np.array(actions)


def test_play_mazes_equals_maze_env_episode_by_episode(mazes):
    endings = {"goal": 0, "bump": 0, "revisit": 0}
    for policy in (hashed_policy, hashed_road_policy):
        success, steps = play_mazes(policy, mazes)
        env = MazeEnv(mazes)
        for i, m in enumerate(mazes):
            obs, _ = env.reset(options={"maze": i})
            n, terminated = 0, False
            while not terminated and n < 64:
                before = env.position
                obs, reward, terminated, _, info = env.step(int(policy(obs[None])[0]))
                n += 1
            assert terminated and (success[i], steps[i]) == (info["success"], n)
            # How the episode ended, from what the env did: a bump (-1) leaves the agent where it
            # was, a revisit (also -1) moves it onto a cell it had visited.
            if info["success"]:
                ending = "goal"
                assert reward == GOAL_REWARD and env.position == m.goal
            elif env.position == before:
                ending = "bump"
                assert reward == BUMP_REWARD
            else:
                ending = "revisit"
                assert reward == REVISIT_REWARD and env.position != m.goal
            endings[ending] += 1
    assert min(endings.values()) >= 5, endings  # play_mazes was checked on every way an episode ends
    # The V* policy solves every maze, in exactly its level's number of moves.
    policies = [(maze_mdp(m), value_iteration(maze_mdp(m).mdp, eps=1e-8, max_iters=100_000).policy) for m in mazes]

    # A maze's walls and goal identify its V* policy (two mazes sharing both share it).
    mm_by_walls = {(m.walls.tobytes(), m.goal): k for k, m in enumerate(mazes)}

    def v_star_policy(obs):
        actions = []
        for o in obs:
            k = mm_by_walls[(o[0].astype(bool).tobytes(), tuple(np.argwhere(o[1])[0]))]
            mm, policy = policies[k]
            actions.append(policy[mm.index[tuple(np.argwhere(o[2])[0])]])
        return np.array(actions)

    success, steps = play_mazes(v_star_policy, mazes)
    assert success.all() and (steps == [m.level for m in mazes]).all()
    with pytest.raises(ValueError, match="policy must give"):
        play_mazes(lambda obs: np.full(len(obs), 9), mazes[:2])


# ------------------------------------------------------------------ generators


def test_generator_is_deterministic_and_valid():
    a, b = generate_mazes(30, seed=3), generate_mazes(30, seed=3)
    assert a == b
    assert generate_mazes(10, seed=3) == a[:10]  # a prefix does not depend on n
    c = generate_mazes(30, seed=4)
    assert sum(x == y for x, y in zip(a, c)) < 3
    for m in a:
        assert m.shape == (8, 8) and m.walls[[0, -1]].all() and m.walls[:, [0, -1]].all()
        assert m.level >= 1


def test_generator_default_levels_cover_one_to_ten():
    levels = group_by_level(generate_mazes(1000, seed=0))
    assert list(levels) == sorted(levels)
    assert set(range(1, 11)) <= set(levels)
    assert sum(len(v) for v in levels.values()) == 1000


def test_generate_levels_gives_exact_counts():
    got = generate_levels(5, [9, 2, 6], seed=1)
    assert list(got) == [2, 6, 9]
    for level, ms in got.items():
        assert len(ms) == 5 and all(m.level == level for m in ms)
    layouts = [m.walls.tobytes() for ms in got.values() for m in ms]
    assert len(set(layouts)) == len(layouts)  # one maze per layout
    assert generate_levels(5, [9, 2, 6], seed=1) == got
    with pytest.raises(ValueError, match="levels must be at most 35"):
        generate_levels(1, [36])
    with pytest.raises(ValueError, match="repeat"):
        generate_levels(1, [2, 2])
    with pytest.raises(ValueError, match="could not fill"):
        generate_levels(1, [30], max_layouts=1000)


def test_generator_argument_errors():
    cases = [({"size": 3}, "size"), ({"size": 8.0}, "size"), ({"obstacle_density": 1.0}, "obstacle_density")]
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=name):
            generate_mazes(1, **kwargs)
    with pytest.raises(ValueError, match="n must be"):
        generate_mazes(0)


# ------------------------------------------------------------------ the VIN loader


def vin_arrays(mazes):
    """A split in the VIN archive's format: images (N, 2, H, W), start rows and cols (N, 1) float, labels."""
    n = len(mazes)
    images = np.zeros((n, 2, *mazes[0].shape))
    images[:, 0] = [m.walls for m in mazes]
    for i, m in enumerate(mazes):
        images[i, 1][m.goal] = 10.0  # VIN's goal channel: 10 on the goal, 0 elsewhere
    rows = np.array([[m.start[0]] for m in mazes], dtype=float)
    cols = np.array([[m.start[1]] for m in mazes], dtype=float)
    return images, rows, cols, np.zeros((n, 1))


def test_load_vin_mazes_round_trip_and_skips(tmp_path, mazes):
    far = [m for m in mazes if m.level >= 2]  # sample 2 must not have its start next to the goal
    train, test = far[:6], far[6:9]
    x, s1, s2, y = vin_arrays(train)
    wall = np.argwhere(train[0].walls)[0]
    s1[1], s2[1] = wall  # sample 1: start on a wall
    x[2, 0] = 1.0  # sample 2: a grid of walls, so the goal ...
    x[2, 0][train[2].goal] = x[2, 0][train[2].start] = 0.0  # ... and start are cut off from each other
    path = tmp_path / "gridworld_8x8.npz"
    np.savez_compressed(path, x, s1, s2, y, *vin_arrays(test))
    with pytest.warns(UserWarning, match=r"skipped 2 train samples.*'start on a wall': 1.*'goal unreachable': 1"):
        got_train, got_test = load_vin_mazes(path)
    assert got_train == [train[i] for i in (0, 3, 4, 5)]
    assert got_test == test


def test_load_vin_mazes_one_hot_goal_and_flat_starts(tmp_path, mazes):
    x, s1, s2, y = vin_arrays(mazes[:3])
    x[:, 1] = (x[:, 1] > 0).astype(float)  # a one-hot goal channel works too
    path = tmp_path / "onehot.npz"
    np.savez(path, x, s1.ravel(), s2.ravel(), y, x, s1.ravel(), s2.ravel(), y)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to skip, so no warning
        train, test = load_vin_mazes(str(path))
    assert train == test == mazes[:3]


def test_load_vin_mazes_errors(tmp_path, mazes):
    with pytest.raises(FileNotFoundError, match="no VIN maze file"):
        load_vin_mazes(tmp_path / "missing.npz")
    x, s1, s2, y = vin_arrays(mazes[:2])
    np.savez(tmp_path / "half.npz", x, s1, s2, y)
    with pytest.raises(ValueError, match=r"missing arrays \['arr_4', 'arr_5', 'arr_6', 'arr_7'\]"):
        load_vin_mazes(tmp_path / "half.npz")
    np.savez(tmp_path / "shape.npz", x[:, 0], s1, s2, y, x, s1, s2, y)
    with pytest.raises(ValueError, match=r"arr_0 .*\(N, 2, H, W\)"):
        load_vin_mazes(tmp_path / "shape.npz")
    np.savez(tmp_path / "starts.npz", x, s1[:1], s2, y, x, s1, s2, y)
    with pytest.raises(ValueError, match="arr_1"):
        load_vin_mazes(tmp_path / "starts.npz")
    (tmp_path / "junk.npz").write_bytes(b"not an archive")
    with pytest.raises(ValueError, match="not a readable .npz"):
        load_vin_mazes(tmp_path / "junk.npz")


# ------------------------------------------------------------------ invalid mazes


OPEN = np.zeros((4, 4), dtype=bool)
SPLIT = np.array([[0, 1, 0], [0, 1, 0], [0, 1, 0]], dtype=bool)


@pytest.mark.parametrize(
    "walls, start, goal, message",
    [
        (np.zeros(16), (0, 0), (1, 1), r"walls must be a 2-D array \(H, W\), got shape \(16,\)"),
        (np.zeros((2, 4, 4)), (0, 0), (1, 1), "walls must be a 2-D array"),
        (np.zeros((1, 4)), (0, 0), (0, 1), r"at least 2 x 2, got shape \(1, 4\)"),
        (np.full((4, 4), 2), (0, 0), (1, 1), "only 0 \\(road\\) and 1 \\(wall\\), got the value 2"),
        (np.full((4, 4), "a"), (0, 0), (1, 1), "walls must hold 0/1 or bool"),
        (OPEN, (4, 0), (1, 1), r"start=\(4, 0\) is outside the 4 x 4 grid"),
        (OPEN, (0, 0), (0, -1), r"goal=\(0, -1\) is outside"),
        (OPEN, (0, 0, 0), (1, 1), "start must be a \\(row, col\\) pair"),
        (OPEN, (0.0, 0), (1, 1), "start must be a \\(row, col\\) pair of integers"),
        (~np.eye(4, dtype=bool) | OPEN, (0, 1), (1, 1), r"start=\(0, 1\) is a wall"),
        (~np.eye(4, dtype=bool), (0, 0), (0, 1), r"goal=\(0, 1\) is a wall"),
        (OPEN, (2, 2), (2, 2), r"start and goal must differ, both are \(2, 2\)"),
        (SPLIT, (0, 0), (2, 2), r"goal unreachable.*start=\(0, 0\).*goal=\(2, 2\)"),
    ],
)
def test_invalid_mazes_raise(walls, start, goal, message):
    with pytest.raises(ValueError, match=message):
        Maze(walls, start, goal)


def test_maze_is_immutable_and_hashable():
    walls = np.zeros((3, 3))
    m = Maze(walls, (0, 0), (2, 2))
    walls[1, 1] = 1  # the maze keeps its own copy
    assert not m.walls[1, 1]
    with pytest.raises(ValueError):
        m.walls[1, 1] = True
    assert m == Maze(np.zeros((3, 3), dtype=int), np.array([0, 0]), (2, 2))  # ints and arrays are fine
    assert len({m, Maze(walls * 0, (0, 0), (2, 2))}) == 1 and m != Maze(walls * 0, (0, 0), (2, 1))
    m2 = pickle.loads(pickle.dumps(m))
    assert m2 == m and not m2.walls.flags.writeable and m2.level == 2
    assert m.level == 2 and repr(m) == "Maze(3x3, start=(0, 0), goal=(2, 2), level=2)"
    obs = m.to_observation((1, 1))
    assert obs.dtype == np.float32 and obs.shape == (3, 3, 3)
    assert obs[1, 2, 2] == 1 and obs[2, 1, 1] == 1 and obs.sum() == 2


def test_env_rejects_bad_maze_lists(mazes):
    for bad, msg in [([], "non-empty"), (mazes[0], "non-empty"), ([mazes[0], "x"], "Maze objects"),
                     ([mazes[0], Maze(OPEN, (0, 0), (1, 1))], "one shape")]:
        with pytest.raises(ValueError, match=msg):
            MazeEnv(bad)
