"""The 8-direction grid-world maze of section 3.1.2, its exact tabular MDP, and maze data sets.

Section 3.1.2 describes the environment: "a square grid where each cell is a road (0) or a wall
(1). The agent starts at a specified position, aiming to reach a goal cell. At each timestep, it
chooses to proceed in eight directions." Its rules, as :class:`MazeEnv` implements them:

* a move into a wall, or off the grid, gives ``BUMP_REWARD = -1`` and ends the episode; the agent
  stays where it was;
* a move into a cell the agent has already visited (the start counts as visited) gives
  ``REVISIT_REWARD = -1`` and ends the episode; the agent moves there (the move itself is legal);
* reaching the goal gives ``GOAL_REWARD = +1`` and ends the episode;
* any other move gives ``STEP_REWARD = -0.01``, "to penalise prolonged episode[s]".

``env.render()`` is "a textual representation of current state" (render mode ``"ansi"``).

Moves are the eight king moves of :data:`MOVES`. A move is legal iff its target cell is on the
grid and a road; a diagonal move between two walls is allowed ("no corner cutting" is not a rule
here). This is also how the value-iteration-networks gridworld moves, whose data set the
dissertation uses. Because a move's legality depends on the target cell only, every legal move
can be undone, so the distance from a cell to the goal equals the distance from the goal to it.

The mazes "are ranked by difficulty levels: defined as the length of the shortest path from start
to goal cell" (:attr:`Maze.level`, found by breadth-first search, :func:`bfs_distances`). The
dissertation uses the 8x8 gridworld data of the value-iteration-networks project
(:func:`load_vin_mazes`; it is not shipped and never downloaded); :func:`generate_mazes` and
:func:`generate_levels` draw mazes of the same kind, so nothing here needs the file (both live in
:mod:`cnaplib.envs.maze_data`).

Later, the dissertation regresses an XLVIN agent's latent embeddings against the ground-truth V* of every cell.
:func:`maze_mdp` builds the maze's exact tabular MDP (a :class:`cnaplib.mdp.TabularMDP`) and
:func:`maze_values` its V* on the grid, by value iteration (section 2.1.1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cnaplib.checks import check_positive_int
from cnaplib.mdp import TabularMDP, value_iteration

SeedLike = int | np.random.Generator | np.random.SeedSequence | None

# --------------------------------------------------------------------------------------------
# Moves and rewards
# --------------------------------------------------------------------------------------------

MOVE_NAMES = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""The action names, clockwise from north; action ``a`` is ``MOVES[a]``."""

MOVES = np.array([(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)], dtype=np.int64)
"""(drow, dcol) of the 8 actions, in the order of :data:`MOVE_NAMES`; row 0 is the top (north)."""
MOVES.setflags(write=False)

N_ACTIONS = len(MOVES)

BUMP_REWARD = -1.0  # into a wall or off the grid: the episode ends, the agent stays
REVISIT_REWARD = -1.0  # into a cell already visited: the episode ends
GOAL_REWARD = 1.0  # onto the goal: the episode ends
STEP_REWARD = -0.01  # any other move: the episode goes on

MAZE_ENV_ID = "cnaplib/Maze-v0"

WALL, ROAD, START, GOAL, AGENT, VISITED = "#", ".", "S", "G", "A", "o"  # characters of the text picture


# --------------------------------------------------------------------------------------------
# Breadth-first search
# --------------------------------------------------------------------------------------------


def _bfs_batch(roads: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Move counts from the ``sources`` cells to every cell of B grids at once: (B, H, W), -1 unreachable.

    ``roads`` and ``sources`` are (B, H, W) bool; sources must be roads. The search grows every
    grid's frontier by one move per sweep (a shift of the frontier per move), so a sweep costs a
    few array operations whatever B is.
    """
    n, h, w = roads.shape
    dist = np.full(roads.shape, -1, dtype=np.int64)
    frontier = sources & roads
    dist[frontier] = 0
    seen = frontier.copy()
    padded = np.zeros((n, h + 2, w + 2), dtype=bool)  # a False rim: moves off the grid reach nothing
    d = 0
    while frontier.any():
        d += 1
        padded[:, 1:-1, 1:-1] = frontier
        reached = np.zeros_like(frontier)
        for dr, dc in MOVES:  # cell c is reached if c - move was on the frontier
            reached |= padded[:, 1 - dr : 1 - dr + h, 1 - dc : 1 - dc + w]
        frontier = reached & roads & ~seen
        seen |= frontier
        dist[frontier] = d
    return dist


def _as_walls(walls) -> np.ndarray:
    """``walls`` as a fresh (H, W) bool array, or ValueError saying what is wrong."""
    try:
        arr = np.array(walls)
    except Exception as e:  # ragged nested lists, say
        raise ValueError(f"walls must be a 2-D array of 0/1 or bool, got {walls!r}: {e}") from None
    if arr.ndim != 2:
        raise ValueError(f"walls must be a 2-D array (H, W), got shape {arr.shape}")
    if arr.shape[0] < 2 or arr.shape[1] < 2:
        raise ValueError(f"walls must be at least 2 x 2, got shape {arr.shape}")
    if arr.dtype != bool:
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise ValueError(f"walls must hold 0/1 or bool, got dtype {arr.dtype}")
        if not np.isin(arr, (0, 1)).all():
            bad = arr[~np.isin(arr, (0, 1))].flat[0].item()
            raise ValueError(f"walls must hold only 0 (road) and 1 (wall), got the value {bad!r}")
        arr = arr.astype(bool)
    return arr


def _as_cell(name: str, cell, shape: tuple[int, int]) -> tuple[int, int]:
    """``cell`` as a (row, col) tuple of ints inside ``shape``, or ValueError naming ``name``."""
    try:
        row, col = cell
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair, got {cell!r}") from None
    for v in (row, col):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}")
    row, col = int(row), int(col)
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise ValueError(f"{name}={(row, col)} is outside the {shape[0]} x {shape[1]} grid")
    return row, col


def bfs_distances(walls, source) -> np.ndarray:
    """The fewest moves from ``source`` to every cell: an (H, W) int array, -1 where unreachable.

    Walls are unreachable (-1); ``source`` must be a road. Moves are the 8 of :data:`MOVES`.
    """
    walls = _as_walls(walls)
    source = _as_cell("source", source, walls.shape)
    if walls[source]:
        raise ValueError(f"source={source} is a wall; it must be a road")
    src = np.zeros(walls.shape, dtype=bool)
    src[source] = True
    return _bfs_batch(~walls[None], src[None])[0]


@lru_cache(maxsize=4096)
def _goal_distances(walls_bytes: bytes, shape: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    # Mazes that share a layout and a goal (the VIN data has ~7 starts per layout) share one search.
    walls = np.frombuffer(walls_bytes, dtype=bool).reshape(shape)
    src = np.zeros(shape, dtype=bool)
    src[goal] = True
    dist = _bfs_batch(~walls[None], src[None])[0]
    dist.setflags(write=False)
    return dist


# --------------------------------------------------------------------------------------------
# The maze
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Maze:
    """One maze: ``walls`` (H, W) bool (True = wall), a ``start`` and a ``goal`` (row, col).

    Validated on construction: walls a 2-D 0/1 array of at least 2 x 2, start and goal on roads
    of the grid and distinct, and the goal reachable from the start. ``walls`` is stored as a
    read-only copy, so a Maze never changes; two mazes are equal when all three agree.
    """

    walls: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]
    _distances: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        walls = _as_walls(self.walls)
        start = _as_cell("start", self.start, walls.shape)
        goal = _as_cell("goal", self.goal, walls.shape)
        if walls[start]:
            raise ValueError(f"start={start} is a wall; it must be a road")
        if walls[goal]:
            raise ValueError(f"goal={goal} is a wall; it must be a road")
        if start == goal:
            raise ValueError(f"start and goal must differ, both are {start}")
        dist = _goal_distances(walls.tobytes(), walls.shape, goal)
        if dist[start] < 0:
            raise ValueError(f"goal unreachable: no path of moves from start={start} to goal={goal}")
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "_distances", dist)

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape

    @property
    def goal_distances(self) -> np.ndarray:
        """(H, W) read-only: the fewest moves from each cell to the goal, -1 if it cannot reach it."""
        return self._distances

    @property
    def level(self) -> int:
        """The difficulty level of section 3.1.2: the fewest moves from start to goal."""
        return int(self._distances[self.start])

    def to_observation(self, position: tuple[int, int] | None = None) -> np.ndarray:
        """(3, H, W) float32: walls, goal one-hot, agent one-hot at ``position`` (default the start)."""
        position = self.start if position is None else _as_cell("position", position, self.shape)
        obs = np.zeros((3, *self.shape), dtype=np.float32)
        obs[0] = self.walls
        obs[1][self.goal] = 1.0
        obs[2][position] = 1.0
        return obs

    def render(self, position: tuple[int, int] | None = None, visited: np.ndarray | None = None) -> str:
        """A text picture, one line per row: ``#`` wall, ``.`` road, ``S`` start, ``G`` goal.

        ``visited`` (an (H, W) bool mask) marks cells with ``o``; ``position`` puts the agent ``A``.
        """
        grid = np.where(self.walls, WALL, ROAD).astype("<U1")
        if visited is not None:
            grid[np.asarray(visited, dtype=bool) & ~self.walls] = VISITED
        grid[self.start] = START
        grid[self.goal] = GOAL
        if position is not None:
            grid[_as_cell("position", position, self.shape)] = AGENT
        return "\n".join("".join(row) for row in grid)

    @classmethod
    def from_text(cls, text: str) -> "Maze":
        """The maze of a picture in :meth:`render`'s characters (``#``, ``.``, one ``S``, one ``G``)."""
        lines = [line.strip() for line in text.strip().splitlines()]
        if len({len(line) for line in lines}) != 1:
            raise ValueError(f"text must have rows of one length, got lengths {[len(x) for x in lines]}")
        grid = np.array([list(line) for line in lines])
        allowed = (WALL, ROAD, START, GOAL)
        if not np.isin(grid, allowed).all():
            bad = grid[~np.isin(grid, allowed)].flat[0]
            raise ValueError(f"text may only hold the characters {''.join(allowed)!r}, got {bad!r}")
        for char, name in ((START, "start"), (GOAL, "goal")):
            if (grid == char).sum() != 1:
                raise ValueError(f"text must hold exactly one {char!r} ({name}), got {(grid == char).sum()}")
        start = tuple(int(v) for v in np.argwhere(grid == START)[0])
        goal = tuple(int(v) for v in np.argwhere(grid == GOAL)[0])
        return cls(grid == WALL, start, goal)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Maze):
            return NotImplemented
        return self.start == other.start and self.goal == other.goal and np.array_equal(self.walls, other.walls)

    def __reduce__(self):
        # Pickle (vector envs in subprocesses) and copy rebuild through __init__, so the copy is
        # validated and its walls read-only again.
        return (type(self), (self.walls, self.start, self.goal))

    def __hash__(self) -> int:
        return hash((self.walls.shape, self.walls.tobytes(), self.start, self.goal))

    def __repr__(self) -> str:
        h, w = self.shape
        return f"Maze({h}x{w}, start={self.start}, goal={self.goal}, level={self.level})"


def group_by_level(mazes: Sequence[Maze]) -> dict[int, list[Maze]]:
    """The mazes by level, levels ascending, each list in the mazes' order."""
    groups: dict[int, list[Maze]] = {}
    for m in mazes:
        if not isinstance(m, Maze):
            raise ValueError(f"mazes must hold Maze objects, got a {type(m).__name__}")
        groups.setdefault(m.level, []).append(m)
    return dict(sorted(groups.items()))


# --------------------------------------------------------------------------------------------
# The environment
# --------------------------------------------------------------------------------------------

DEFAULT_N_MAZES = 100
DEFAULT_SEED = 0


@lru_cache(maxsize=1)
def default_mazes() -> tuple[Maze, ...]:
    """The mazes a :class:`MazeEnv` plays without ``mazes``: ``generate_mazes(100, seed=0)``, 8x8."""
    from cnaplib.envs.maze_data import generate_mazes  # the generator builds on Maze

    return tuple(generate_mazes(DEFAULT_N_MAZES, size=8, seed=DEFAULT_SEED))


class MazeEnv(gym.Env):
    """The maze of section 3.1.2 as a gymnasium environment; see the module docstring for the rules.

    ``mazes`` are the mazes to play (all of one shape); ``reset`` draws one uniformly with
    ``self.np_random``, or takes ``options={"maze": i}``. Actions are ``Discrete(8)``, action
    ``a`` moving by ``MOVES[a]``. The observation is (3, H, W) float32 in [0, 1]: walls, the goal
    one-hot and the agent one-hot. ``info`` holds ``maze`` (the index of the maze played),
    ``level`` (its level) and ``success`` (True only on the step that reaches the goal).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, mazes: Sequence[Maze] | None = None, *, render_mode: str | None = None):
        mazes = default_mazes() if mazes is None else mazes
        if isinstance(mazes, Maze) or not isinstance(mazes, Sequence) or len(mazes) == 0:
            raise ValueError(f"mazes must be a non-empty sequence of Maze, got {mazes!r}")
        for i, m in enumerate(mazes):
            if not isinstance(m, Maze):
                raise ValueError(f"mazes must hold Maze objects, got a {type(m).__name__} at index {i}")
        shapes = sorted({m.shape for m in mazes})
        if len(shapes) != 1:
            raise ValueError(f"mazes must all have one shape, got shapes {shapes}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.mazes: tuple[Maze, ...] = tuple(mazes)
        self.render_mode = render_mode
        self.shape: tuple[int, int] = shapes[0]
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Box(0.0, 1.0, (3, *self.shape), np.float32)
        self.maze_index: int | None = None
        self.maze: Maze | None = None
        self.position: tuple[int, int] | None = None
        self.visited: np.ndarray | None = None
        self._obs: np.ndarray | None = None
        self._done = False

    def _check_options(self, options) -> int | None:
        if options is None:
            return None
        if not isinstance(options, dict) or set(options) - {"maze"}:
            raise ValueError(f"options must be None or a dict with the only key 'maze', got {options!r}")
        if "maze" not in options:
            return None
        i = options["maze"]
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(self.mazes):
            raise ValueError(f"options['maze'] must be an integer in [0, {len(self.mazes)}), got {i!r}")
        return int(i)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        index = self._check_options(options)
        if index is None:
            index = int(self.np_random.integers(len(self.mazes)))
        self.maze_index, self.maze = index, self.mazes[index]
        self.position = self.maze.start
        self.visited = np.zeros(self.shape, dtype=bool)
        self.visited[self.position] = True
        self._obs = self.maze.to_observation()
        self._done = False
        return self._obs.copy(), self._info(success=False)

    def step(self, action):
        if self.maze is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended; call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in [0, {N_ACTIONS}), got {action!r}")
        dr, dc = MOVES[int(action)]
        row, col = self.position[0] + int(dr), self.position[1] + int(dc)
        h, w = self.shape
        success = False
        if not (0 <= row < h and 0 <= col < w) or self.maze.walls[row, col]:
            reward, terminated = BUMP_REWARD, True  # the agent stays where it was
        else:
            revisit = bool(self.visited[row, col])
            self._move_to((row, col))
            if revisit:
                reward, terminated = REVISIT_REWARD, True
            elif (row, col) == self.maze.goal:
                reward, terminated, success = GOAL_REWARD, True, True
            else:
                reward, terminated = STEP_REWARD, False
        self._done = terminated
        return self._obs.copy(), reward, terminated, False, self._info(success)

    def _move_to(self, cell: tuple[int, int]) -> None:
        self._obs[2][self.position] = 0.0
        self._obs[2][cell] = 1.0
        self.position = cell
        self.visited[cell] = True

    def _info(self, success: bool) -> dict:
        return {"maze": self.maze_index, "level": self.maze.level, "success": success}

    def render(self) -> str | None:
        if self.render_mode is None:
            gym.logger.warn("MazeEnv.render() without a render_mode does nothing; make it with render_mode='ansi'")
            return None
        if self.maze is None:
            raise RuntimeError("call reset() before render()")
        return self.maze.render(self.position, self.visited)


def play_mazes(policy, mazes: Sequence[Maze], *, max_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Play one episode of every maze at once, from its start, by :class:`MazeEnv`'s rules.

    ``policy`` maps observations (B, 3, H, W) float32, those of the still-running mazes, to B
    actions. Returns ``(success, steps)``, both (M,): whether each episode reached the goal and
    how many moves it made. ``max_steps`` (default H * W, the registered time limit) cuts the
    rest off as failures. The same episodes as MazeEnv, batched: one policy call per step.
    """
    if len(mazes) == 0:
        raise ValueError("mazes must hold at least one Maze")
    shapes = {m.shape for m in mazes}
    if len(shapes) != 1:
        raise ValueError(f"mazes must all have one shape, got shapes {sorted(shapes)}")
    (h, w), m = shapes.pop(), len(mazes)
    max_steps = h * w if max_steps is None else check_positive_int("max_steps", max_steps)
    obs = np.stack([maze.to_observation() for maze in mazes])  # (M, 3, H, W)
    position = np.array([maze.start for maze in mazes])  # (M, 2)
    goal = np.array([maze.goal for maze in mazes])
    visited = obs[:, 2].astype(bool)
    success, steps = np.zeros(m, dtype=bool), np.zeros(m, dtype=np.int64)
    running = np.arange(m)
    for _ in range(max_steps):
        if len(running) == 0:
            break
        actions = np.asarray(policy(obs[running]), dtype=np.int64).reshape(-1)
        if actions.shape != (len(running),) or ((actions < 0) | (actions >= N_ACTIONS)).any():
            raise ValueError(f"policy must give {len(running)} actions in [0, {N_ACTIONS}), got {actions!r}")
        steps[running] += 1
        target = position[running] + MOVES[actions]  # (R, 2)
        inside = (target >= 0).all(1) & (target[:, 0] < h) & (target[:, 1] < w)
        r, c = np.where(inside, target[:, 0], 0), np.where(inside, target[:, 1], 0)
        bump = ~inside | obs[running, 0, r, c].astype(bool)
        moving = running[~bump]
        tr, tc = r[~bump], c[~bump]
        revisit = visited[moving, tr, tc]
        obs[moving, 2, position[moving, 0], position[moving, 1]] = 0.0  # the agent leaves its cell
        obs[moving, 2, tr, tc] = 1.0
        visited[moving, tr, tc] = True
        position[moving] = np.stack([tr, tc], axis=1)
        reached = ~revisit & (tr == goal[moving, 0]) & (tc == goal[moving, 1])
        success[moving[reached]] = True
        going_on = np.zeros(m, dtype=bool)
        going_on[moving[~revisit & ~reached]] = True
        running = running[going_on[running]]
    return success, steps


def register_maze_env() -> None:
    """Register :class:`MazeEnv` as ``cnaplib/Maze-v0`` once (a second call does nothing).

    ``max_episode_steps`` is 64 = 8 x 8, a safety net only: every step that does not end the
    episode visits a new road cell, so no episode on an 8x8 maze lasts longer. For larger mazes,
    pass ``max_episode_steps=H * W`` to ``gym.make``.
    """
    if MAZE_ENV_ID not in gym.registry:
        gym.register(id=MAZE_ENV_ID, entry_point="cnaplib.envs.maze:MazeEnv", max_episode_steps=8 * 8)


register_maze_env()


# --------------------------------------------------------------------------------------------
# The exact tabular MDP and V*
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MazeMDP:
    """A maze's tabular MDP and the map between its states and the grid.

    State ``s < len(cells)`` is the road cell ``cells[s]`` (row-major order); the last state,
    :attr:`terminal`, is where wall bumps lead. ``index[row, col]`` is the state of a road cell,
    -1 on walls. Actions are those of :class:`MazeEnv`.
    """

    mdp: TabularMDP
    cells: np.ndarray  # (S_road, 2) int: (row, col) of each road state
    index: np.ndarray  # (H, W) int: the state of each cell, -1 on walls

    @property
    def terminal(self) -> int:
        return len(self.cells)

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        """Per-state values (S,) as an (H, W) float array, NaN on walls (the terminal state dropped)."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (self.mdp.n_states,):
            raise ValueError(f"values must have shape ({self.mdp.n_states},), got {values.shape}")
        grid = np.full(self.index.shape, np.nan)
        grid[self.cells[:, 0], self.cells[:, 1]] = values[: self.terminal]
        return grid


def _check_gamma(gamma) -> float:
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating)) or not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be a number with 0 <= gamma < 1, got {gamma!r}")
    return float(gamma)


def maze_mdp(maze: Maze, gamma: float = 0.99) -> MazeMDP:
    """The exact, deterministic MDP of ``maze``'s rules, on its road cells plus one terminal state.

    From a road cell other than the goal, action a moves by ``MOVES[a]``: onto a road cell with
    ``STEP_REWARD``, onto the goal with ``GOAL_REWARD``, and a bump (wall or off the grid) leads to
    the absorbing terminal state with ``BUMP_REWARD``. The goal cell is absorbing with reward 0:
    arriving there ends the episode, so V*(goal) = 0, and keeping it as its own state gives every
    road cell, the goal included, a value on the grid. The terminal state loops with reward 0.

    The revisit rule is left out: it depends on the path, not on the cell, so it is not Markov in
    the cell. An optimal policy never revisits a cell (it follows a shortest path to the goal), so
    V* of the cells is the same with or without the rule.
    """
    if not isinstance(maze, Maze):
        raise ValueError(f"maze must be a Maze, got a {type(maze).__name__}")
    gamma = _check_gamma(gamma)
    roads = ~maze.walls
    h, w = maze.shape
    cells = np.argwhere(roads)  # (S, 2), row-major
    n_road = len(cells)
    terminal = n_road
    index = np.full(maze.shape, -1, dtype=np.int64)
    index[roads] = np.arange(n_road)
    target = cells[None, :, :] + MOVES[:, None, :]  # (A, S, 2)
    on_grid = (target[..., 0] >= 0) & (target[..., 0] < h) & (target[..., 1] >= 0) & (target[..., 1] < w)
    tr, tc = np.clip(target[..., 0], 0, h - 1), np.clip(target[..., 1], 0, w - 1)
    legal = on_grid & roads[tr, tc]
    nxt = np.where(legal, index[tr, tc], terminal)  # (A, S)
    goal = index[maze.goal]
    reward = np.where(~legal, BUMP_REWARD, np.where(nxt == goal, GOAL_REWARD, STEP_REWARD))
    nxt[:, goal], reward[:, goal] = goal, 0.0  # the goal is absorbing
    n = n_road + 1
    p = np.zeros((N_ACTIONS, n, n))
    a, s = np.meshgrid(np.arange(N_ACTIONS), np.arange(n_road), indexing="ij")
    p[a, s, nxt] = 1.0
    p[:, terminal, terminal] = 1.0
    r = np.zeros((n, N_ACTIONS))
    r[:n_road] = reward.T
    cells.setflags(write=False)
    index.setflags(write=False)
    return MazeMDP(TabularMDP(p, r, gamma), cells, index)


def maze_values(maze: Maze, gamma: float = 0.99, *, eps: float = 1e-8, max_iters: int = 100_000) -> np.ndarray:
    """V* of every cell of ``maze`` as an (H, W) float array, NaN on walls, by value iteration.

    Value iteration (:func:`cnaplib.mdp.value_iteration`) on :func:`maze_mdp` stops when a sweep
    changes no value by ``eps`` or more, so ``|V - V*| <= gamma * eps / (1 - gamma)``. A cell d
    moves from the goal has ``V* = STEP_REWARD * (1 - gamma**(d-1)) / (1 - gamma) + gamma**(d-1)``
    (d - 1 steps, then the goal) when that beats bumping (-1), which it does for every d when
    gamma <= 0.99; cells that cannot reach the goal have V* = -1 there.
    """
    mm = maze_mdp(maze, gamma)
    result = value_iteration(mm.mdp, eps=eps, max_iters=max_iters)
    return mm.to_grid(result.optimal_values)
