"""Maze data sets: random mazes in the style of value iteration networks, and the VIN file.

:func:`generate_mazes` and :func:`generate_levels` draw 8x8 mazes (a border of walls, random
interior walls, a goal, a start that can reach it); :func:`load_vin_mazes` reads the 8x8
grid-world file of the value-iteration-networks project that the dissertation used (section
3.1.2), from a path the user gives: it is never shipped or downloaded. The mazes themselves, their
levels and their environment are in :mod:`cnaplib.envs.maze`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

import numpy as np

from cnaplib.checks import check_positive_int
from cnaplib.envs.maze import Maze, SeedLike, _bfs_batch, _goal_distances


# --------------------------------------------------------------------------------------------
# Random mazes in the style of value iteration networks
# --------------------------------------------------------------------------------------------

DEFAULT_OBSTACLE_DENSITY = 0.4
_BATCH = 512  # layouts drawn per round; fixed, so a seed gives the same sequence whatever n is


def _check_generator_args(size, obstacle_density) -> None:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 4:
        raise ValueError(f"size must be an integer >= 4 (a border and at least 2 x 2 inside), got {size!r}")
    if (
        isinstance(obstacle_density, bool)
        or not isinstance(obstacle_density, (int, float, np.floating))
        or not 0.0 <= obstacle_density < 1.0
    ):
        raise ValueError(f"obstacle_density must be a number in [0, 1), got {obstacle_density!r}")


def _draw_layouts(rng: np.random.Generator, size: int, density: float):
    """A batch of bordered layouts, a random goal on each, and each layout's distances to its goal.

    Returns walls (B, H, W), goals (B, 2), distances (B, H, W) and ok (B,): layouts where the goal
    lies on a road and some other road cell can reach it.
    """
    walls = rng.random((_BATCH, size, size)) < density
    walls[:, [0, -1], :] = True  # the border, as the VIN generator adds
    walls[:, :, [0, -1]] = True
    keys = np.where(walls, -1.0, rng.random(walls.shape)).reshape(_BATCH, -1)
    flat_goal = keys.argmax(axis=1)  # a uniform road cell (a wall only if there is no road)
    goals = np.stack(np.unravel_index(flat_goal, (size, size)), axis=1)
    has_road = keys.max(axis=1) >= 0
    src = np.zeros(walls.shape, dtype=bool)
    src[np.arange(_BATCH), goals[:, 0], goals[:, 1]] = True
    dist = _bfs_batch(~walls, src & has_road[:, None, None])
    ok = has_road & (dist.reshape(_BATCH, -1).max(axis=1) >= 1)
    return walls, goals, dist, ok


def _pick_cell(rng: np.random.Generator, mask: np.ndarray) -> tuple[int, int]:
    """A uniform random True cell of a 2-D mask."""
    cells = np.argwhere(mask)
    r, c = cells[rng.integers(len(cells))]
    return int(r), int(c)


def generate_mazes(
    n: int, *, size: int = 8, seed: SeedLike = 0, obstacle_density: float = DEFAULT_OBSTACLE_DENSITY
) -> list[Maze]:
    """``n`` random ``size`` x ``size`` mazes in the style of the value-iteration-networks data.

    The border cells are walls; each inner cell is a wall with probability ``obstacle_density``
    (independently; VIN drops random small rectangles, which at 8x8 gives a similar mix); the
    goal is a uniform road cell and the start a uniform road cell, other than the goal, that can
    reach it. A layout where no such start exists is drawn again. The same seed gives the same
    mazes, and the first k of ``generate_mazes(n)`` are ``generate_mazes(k)``. With the defaults
    at 8x8 (density 0.4, near the VIN generator's mix with 10 obstacles), 1000 mazes of seed 0
    have levels 1 to 11: {1: 209, 2: 220, 3: 195, 4: 200, 5: 110, 6: 41, 7: 15, 8: 4, 9: 4,
    10: 1, 11: 1}. For a curriculum that needs many mazes of the rare high levels, use
    :func:`generate_levels`.
    """
    n = check_positive_int("n", n)
    _check_generator_args(size, obstacle_density)
    rng = np.random.default_rng(seed)
    mazes: list[Maze] = []
    while len(mazes) < n:
        walls, goals, dist, ok = _draw_layouts(rng, int(size), float(obstacle_density))
        for b in np.flatnonzero(ok)[: n - len(mazes)]:
            start = _pick_cell(rng, dist[b] >= 1)
            mazes.append(Maze(walls[b], start, (int(goals[b, 0]), int(goals[b, 1]))))
    return mazes


def generate_levels(
    n_per_level: int,
    levels: Sequence[int],
    *,
    size: int = 8,
    seed: SeedLike = 0,
    obstacle_density: float = DEFAULT_OBSTACLE_DENSITY,
    max_layouts: int = 1_000_000,
) -> dict[int, list[Maze]]:
    """Exactly ``n_per_level`` random mazes of each level in ``levels``: ``{level: [Maze, ...]}``, ascending.

    Layouts (walls and goal) are drawn as in :func:`generate_mazes`, in batches searched all at
    once. Each layout gives at most one maze, so no two mazes of the result share a layout: a
    level drawn uniformly among the requested levels still short of ``n_per_level`` that the
    layout has a cell at (its distance from the goal), and a uniform start among those cells.
    Drawing the start at the wanted distance, instead of waiting for a uniform start to land there,
    makes the rare high levels cheap (200 mazes for each of levels 1-10 take about a second); the
    price is that a level's mazes are close to, not exactly, :func:`generate_mazes` conditioned on
    that level. Raises ValueError if a level is impossible at this size or not filled after
    ``max_layouts`` layouts.
    """
    n_per_level = check_positive_int("n_per_level", n_per_level)
    _check_generator_args(size, obstacle_density)
    max_layouts = check_positive_int("max_layouts", max_layouts)
    if isinstance(levels, (str, bytes)) or not isinstance(levels, (Sequence, np.ndarray)) or len(levels) == 0:
        raise ValueError(f"levels must be a non-empty sequence of positive integers, got {levels!r}")
    levels = list(levels)
    for lv in levels:
        check_positive_int("each of levels", lv)
    wanted = sorted({int(lv) for lv in levels})
    if len(wanted) != len(levels):
        raise ValueError(f"levels must not repeat a level, got {list(levels)}")
    max_level = (size - 2) ** 2 - 1  # a path through every inner cell
    if wanted[-1] > max_level:
        raise ValueError(f"levels must be at most {max_level} for size={size}, got {wanted[-1]}")
    rng = np.random.default_rng(seed)
    found: dict[int, list[Maze]] = {lv: [] for lv in wanted}
    level_arr = np.array(wanted)
    n_drawn = 0
    while any(len(v) < n_per_level for v in found.values()):
        if n_drawn >= max_layouts:
            short = {lv: len(v) for lv, v in found.items() if len(v) < n_per_level}
            raise ValueError(
                f"could not fill levels {short} (level: mazes found) to n_per_level={n_per_level} in "
                f"max_layouts={max_layouts} layouts; lower obstacle_density or n_per_level, or raise max_layouts"
            )
        walls, goals, dist, ok = _draw_layouts(rng, int(size), float(obstacle_density))
        n_drawn += _BATCH
        flat = dist.reshape(_BATCH, -1)
        present = (flat[:, None, :] == level_arr[None, :, None]).any(axis=2) & ok[:, None]  # (B, L)
        for b in np.flatnonzero(present.any(axis=1)):
            needed = [lv for lv, has in zip(wanted, present[b]) if has and len(found[lv]) < n_per_level]
            if not needed:
                continue
            lv = needed[int(rng.integers(len(needed)))]
            start = _pick_cell(rng, dist[b] == lv)
            found[lv].append(Maze(walls[b], start, (int(goals[b, 0]), int(goals[b, 1]))))
    return found


# --------------------------------------------------------------------------------------------
# The value-iteration-networks data set
# --------------------------------------------------------------------------------------------

_VIN_KEYS = {"train": ("arr_0", "arr_1", "arr_2", "arr_3"), "test": ("arr_4", "arr_5", "arr_6", "arr_7")}


def _vin_split(data, split: str, path) -> tuple[list[Maze], dict[str, int]]:
    """The mazes of one split of a VIN archive, and how many samples were skipped, by reason."""
    k_img, k_row, k_col, _ = _VIN_KEYS[split]
    images = np.asarray(data[k_img], dtype=np.float64)
    if images.ndim != 4 or images.shape[1] != 2 or images.shape[2] < 2 or images.shape[3] < 2:
        raise ValueError(f"{path}: {k_img} ({split} images) must have shape (N, 2, H, W), got {images.shape}")
    n = images.shape[0]
    rows, cols = (np.asarray(data[k], dtype=np.float64) for k in (k_row, k_col))
    for k, v in ((k_row, rows), (k_col, cols)):
        if v.size != n or v.ndim > 2:  # VIN saves (N, 1); (N,) is fine too
            raise ValueError(
                f"{path}: {k} ({split} start rows/cols) must have shape (N,) or (N, 1) with N={n}, got {v.shape}"
            )
    # A non-finite start becomes -1, which is then skipped as off the grid.
    rows, cols = (np.where(np.isfinite(v), v, -1).reshape(n).astype(np.int64) for v in (rows, cols))
    walls_all = images[:, 0] != 0
    # The goal is the cell with the largest value of channel 1: the VIN generator writes 10 there
    # and 0 elsewhere; a one-hot channel works the same way.
    goal_img = images[:, 1].reshape(n, images.shape[2] * images.shape[3])  # (not -1: n may be 0)
    flat_goal = goal_img.argmax(axis=1)
    goal_unique = (goal_img == goal_img.max(axis=1, keepdims=True)).sum(axis=1) == 1
    h, w = images.shape[2:]
    skipped = {"no unique goal": 0, "start off the grid": 0, "start on a wall": 0, "goal on a wall": 0,
               "start on the goal": 0, "goal unreachable": 0}
    mazes: list[Maze] = []
    for i in range(n):
        goal = divmod(int(flat_goal[i]), w)
        start = (int(rows[i]), int(cols[i]))
        walls = walls_all[i]
        if not goal_unique[i]:
            reason = "no unique goal"
        elif not (0 <= start[0] < h and 0 <= start[1] < w):
            reason = "start off the grid"
        elif walls[start]:
            reason = "start on a wall"
        elif walls[goal]:
            reason = "goal on a wall"
        elif start == goal:
            reason = "start on the goal"
        elif _goal_distances(walls.tobytes(), walls.shape, goal)[start] < 0:
            reason = "goal unreachable"
        else:
            mazes.append(Maze(walls, start, goal))
            continue
        skipped[reason] += 1
    return mazes, {k: v for k, v in skipped.items() if v}


def load_vin_mazes(path: str | os.PathLike) -> tuple[list[Maze], list[Maze]]:
    """(train, test) mazes from a value-iteration-networks ``gridworld_8x8.npz`` file. Never downloads.

    The archive holds ``arr_0`` images (N, 2, H, W), channel 0 the obstacles (1 = wall) and
    channel 1 the goal (the unique largest value: VIN writes 10 on the goal, 0 elsewhere),
    ``arr_1``/``arr_2`` the start rows/cols ((N,) or (N, 1), cast to int), ``arr_3`` the action
    labels (ignored), and ``arr_4``..``arr_7`` the same for the test split. Each sample is one
    maze, duplicates kept. Samples that make no valid maze (a start on a wall, an unreachable
    goal, ...) are skipped, with one warning per split that counts them by reason.

    Raises FileNotFoundError for a missing file, ValueError for a file that is not such an archive
    or where a split has no valid maze at all.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"no VIN maze file at {path!r}; get gridworld_8x8.npz from the value-iteration-networks "
            "project (its dataset folder) and pass its path; nothing is downloaded"
        )
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as e:
        raise ValueError(f"{path}: not a readable .npz archive: {e}") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: expected an .npz archive of arrays arr_0..arr_7, got a single array")
    with data:
        missing = [k for keys in _VIN_KEYS.values() for k in keys if k not in data.files]
        if missing:
            raise ValueError(
                f"{path}: missing arrays {missing}; a VIN archive holds arr_0..arr_7, got {sorted(data.files)}"
            )
        splits = []
        for split in ("train", "test"):
            mazes, skipped = _vin_split(data, split, path)
            if not mazes:
                k_img = _VIN_KEYS[split][0]
                n = sum(skipped.values())
                what = f"it has no samples ({k_img} is empty)" if n == 0 else (
                    f"none of its {n} samples makes a valid maze (skipped, by reason: {skipped})"
                )
                raise ValueError(
                    f"path={path!r} holds no valid {split} maze: {what}; each split needs at least one "
                    "sample whose start is a road cell, other than the goal, that can reach a unique goal"
                )
            if skipped:
                warnings.warn(
                    f"{path}: skipped {sum(skipped.values())} {split} samples that make no valid maze: {skipped}",
                    stacklevel=2,
                )
            splits.append(mazes)
    return splits[0], splits[1]
