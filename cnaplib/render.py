"""What the trained agents do: MuJoCo test episodes as pictures (chapter 7; Figures 4.4.5-4.4.8).

Returns and learning curves (Figures 4.4.2-4.4.4) say how well an agent does, not how it moves.
The dissertation shows its MuJoCo agents as strips of frames from one test episode, CNAP-R beside
the PPO baseline (Figures 4.4.5-4.4.8). This module draws the same from the agents the experiments
``figure-4.4.2/3/4`` keep for seed 0 (:func:`cnaplib.experiments.mujoco.load_trained`):

* :func:`play_episode`: one greedy test episode (each dimension's most likely bin), observations
  through the trained normaliser with its statistics frozen, as the final evaluation runs them,
  with a frame rendered after every step (or only after chosen ones: see below);
* :func:`frames_at_equal_intervals` / :func:`equal_interval_indices`: n frames spread evenly over
  the episode, the first and the last included;
* :func:`episode_frames`: both at once, cheaply: it plays the episode once without rendering to
  learn its length, then again rendering only the n chosen steps;
* :func:`frame_strip`: a PNG, one row per agent, the frames side by side, the step number under each;
* :func:`save_gif`: an animated GIF of an episode (Pillow), subsampled and at most ~10 s long;
  :func:`side_by_side` puts several agents' episodes in one, each under its label;
* :func:`body_motion`: how far and fast the robot went, how high its torso was, whether it was
  upside down, from the joint positions the episode records;
* :func:`action_histogram` / :func:`action_heatmap`: how often each action dimension picks each
  bin over the episode, a D x N image; it shows, e.g., whether the discretised agents act mostly
  with full torque (the extreme bins of the ``linspace`` layout, :mod:`cnaplib.envs.mujoco`).

All rendering is offscreen: MuJoCo draws through EGL (``MUJOCO_GL=egl``, set here unless the
environment already chose, e.g. ``MUJOCO_GL=osmesa``; it must be set before the first frame) and
the figures through matplotlib's Agg canvas, never a window. With Mesa's software EGL a frame
costs about 0.1 s whatever its size, so a 1000-step episode rendered at every step takes minutes;
:func:`episode_frames` renders only the frames it shows. Everything is deterministic: the
environment is reset with ``seed``, and torch's random generator and CNAP-R's sampler generator
(``agent.sample_generator``) are seeded with it too, both restored afterwards, so two plays with
one seed give the same actions and the same frames. Files are written atomically (:mod:`cnaplib.io`).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen; gymnasium reads it when it first renders

DEFAULT_SIZE = (320, 240)
"""(width, height) of rendered frames"""
TRACKING_CAMERAS = {
    "Swimmer-v5": {"distance": 5.0, "elevation": -45.0},
    "HalfCheetah-v5": {"distance": 4.0, "elevation": -15.0},
    "Humanoid-v5": {"distance": 3.0, "elevation": -15.0},
    "HumanoidStandup-v5": {"distance": 2.5, "elevation": -20.0},
}
"""per task, a free camera that :func:`play_episode` aims at the robot's torso before every frame:
gymnasium's default cameras stay where the episode started (a HalfCheetah that runs 12 m leaves
their picture), and MuJoCo's own tracking camera follows through a filter updated only when a
frame is drawn, so it lags far behind when only a few frames are. The Humanoids are filmed close
(a lying one closer, and from higher up), so that a frame 240 pixels wide shows their limbs"""
ROOT_COORDINATES = {
    "Swimmer-v5": {"x": 0},
    "HalfCheetah-v5": {"x": 0, "pitch": 2},
    "Humanoid-v5": {"x": 0, "height": 2},
    "HumanoidStandup-v5": {"x": 0, "height": 2},
}
"""per task, where in ``qpos`` the root's forward position (m), its height above the floor (m) and
its pitch (rad, 0 upright; HalfCheetah's root is a planar x, z, pitch) are, for :func:`body_motion`
(a Humanoid's orientation is a quaternion relative to its model's initial pose, which differs
between the two Humanoid tasks, so it is left out)"""
GIF_EVERY = 4
"""save_gif keeps every 4th frame"""
GIF_MAX_SECONDS = 10.0
"""and at most this long an animation"""


@dataclass
class Episode:
    """One test episode. Step t is the agent's t-th action (t = 0 .. length - 1); frame k shows the
    environment after ``frame_steps[k]`` actions (0: just after the reset)."""

    frames: list[np.ndarray] | None
    """the rendered frames, each (height, width, 3) uint8; None when not rendered"""
    rewards: np.ndarray
    """(length,) the reward of each step, in the environment's units"""
    actions: np.ndarray
    """(length, D) the bin each dimension picked at each step"""
    return_: float
    """the sum of the rewards"""
    length: int
    """steps taken"""
    frame_steps: list[int] = field(default_factory=list)
    """the number of actions taken before each frame (every 0 .. length when all are rendered)"""
    terminated: bool = False
    """the episode ended in a terminal state (not by time limit or max_steps)"""
    qpos: np.ndarray | None = None
    """(length + 1, nq) MuJoCo's generalised positions after the reset and after each step (the
    robot's root first: :data:`ROOT_COORDINATES`), to measure what the frames show"""
    dt: float = float("nan")
    """seconds of simulated time per step"""
    observations: np.ndarray | None = None
    """(length, obs_dim) the raw observation (before the normaliser) each action was chosen on"""


# ------------------------------------------------------------------------------- checks


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _check_int(name: str, value, low: int) -> int:
    if not _is_int(value) or value < low:
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    return int(value)


def _check_frame(name: str, frame) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8 or 0 in frame.shape:
        raise ValueError(f"{name} has shape {frame.shape} ({frame.dtype}): frames must be (H, W, 3) uint8")
    return frame


# ------------------------------------------------------------------------------ episodes


def _device(agent):
    try:
        return next(agent.parameters()).device
    except (StopIteration, AttributeError):
        return "cpu"


def _aim_at_torso(env) -> None:
    """Point the offscreen camera at body 1 (the torso of every MuJoCo robot here)."""
    renderer = env.unwrapped.mujoco_renderer
    if renderer.viewer is None:
        env.render()  # makes the viewer, whose camera is then moved
    renderer.viewer.cam.lookat[:] = env.unwrapped.data.xpos[1]


def play_episode(agent, normaliser, env_id: str, env_kwargs: Mapping | None = None, *, seed: int,
                 max_steps: int = 1000, render: bool = True, width: int = DEFAULT_SIZE[0],
                 height: int = DEFAULT_SIZE[1], render_steps: Iterable[int] | None = None,
                 make_kwargs: Mapping | None = None) -> Episode:
    """One greedy test episode of ``agent`` on ``gymnasium.make(env_id, **env_kwargs)`` reset with ``seed``.

    Each step the observation goes through ``normaliser.normalise_frozen`` (None: as it is), the
    agent's ``policy_and_value`` under ``torch.inference_mode`` and the distribution's ``mode``.
    The episode ends when the environment ends it or after ``max_steps`` steps. ``render``: a
    (height, width, 3) frame after the reset and after every step (``length + 1`` frames), or only
    after the numbers of steps in ``render_steps`` (those the episode reaches). ``make_kwargs``:
    more keywords for ``gymnasium.make`` (e.g. ``camera_id``, or ``default_camera_config``; default: the
    task's :data:`TRACKING_CAMERAS` entry, a camera aimed at the robot's torso).
    """
    import gymnasium as gym
    import torch

    from .envs import check_env_id
    from .threads import torch_threads

    check_env_id(env_id)
    seed = _check_int("seed", seed, 0)
    max_steps = _check_int("max_steps", max_steps, 1)
    width, height = _check_int("width", width, 1), _check_int("height", height, 1)
    wanted = None
    if render_steps is not None:
        wanted = set()
        for step in render_steps:
            wanted.add(_check_int("render_steps entry", step, 0))
    kwargs = {**(env_kwargs or {}), **(make_kwargs or {})}
    follow = False
    if render:
        kwargs.update(render_mode="rgb_array", width=width, height=height)
        camera = TRACKING_CAMERAS.get(env_id.removeprefix("cnaplib/Discretised"))
        follow = camera is not None and "default_camera_config" not in kwargs
        if follow:
            kwargs["default_camera_config"] = camera
    env = gym.make(env_id, **kwargs)
    dt = float(env.unwrapped.dt)
    device, was_training = _device(agent), getattr(agent, "training", False)
    frames, frame_steps, rewards, actions, qpos, observations = ([] if render else None), [], [], [], [], []
    terminated = False

    def snap(step: int) -> None:
        if render and (wanted is None or step in wanted):
            if follow:
                _aim_at_torso(env)
            frames.append(np.array(env.render(), dtype=np.uint8, copy=True))
            frame_steps.append(step)

    # CNAP-R's samplers draw from the agent's own generator: seeded for the episode, restored after
    sampler_rng = getattr(agent, "sample_generator", None)
    sampler_state = None if sampler_rng is None else sampler_rng.get_state()
    try:
        if hasattr(agent, "eval"):
            agent.eval()
        with torch.random.fork_rng(devices=[]), torch_threads(1), torch.inference_mode():
            torch.manual_seed(seed)
            if sampler_rng is not None:
                sampler_rng.manual_seed(seed)
            obs, _ = env.reset(seed=seed)
            qpos.append(env.unwrapped.data.qpos.copy())
            snap(0)
            for step in range(1, max_steps + 1):
                observations.append(np.array(obs, dtype=np.float64, copy=True))
                x = normaliser.normalise_frozen(obs) if normaliser is not None else np.asarray(obs)
                dist, _ = agent.policy_and_value(torch.as_tensor(x, dtype=torch.float32, device=device)[None])
                action = dist.mode[0].cpu().numpy()
                obs, reward, terminated, truncated, _ = env.step(action)
                actions.append(action)
                rewards.append(float(reward))
                qpos.append(env.unwrapped.data.qpos.copy())
                snap(step)
                if terminated or truncated:
                    break
    finally:
        env.close()
        if sampler_state is not None:
            sampler_rng.set_state(sampler_state)
        if hasattr(agent, "train"):
            agent.train(was_training)
    actions = np.stack(actions).astype(np.int64).reshape(len(actions), -1)
    rewards = np.asarray(rewards, dtype=np.float64)
    return Episode(frames, rewards, actions, float(rewards.sum()), len(rewards),
                   frame_steps if render else [], bool(terminated), np.stack(qpos), dt, np.stack(observations))


def equal_interval_indices(n_frames: int, n: int) -> list[int]:
    """n indices into ``n_frames`` frames, evenly spaced, the first (0) and the last included
    (n = 1: just the first)."""
    n_frames = _check_int("n_frames", n_frames, 1)
    if not _is_int(n) or not 1 <= n <= n_frames:
        raise ValueError(f"n={n!r} is invalid: must be an integer in [1, {n_frames}] (the number of frames)")
    if n == 1:
        return [0]
    # spacing (n_frames - 1) / (n - 1) >= 1, so rounding half up keeps them distinct and increasing
    return [int(np.floor(k * (n_frames - 1) / (n - 1) + 0.5)) for k in range(n)]


def frames_at_equal_intervals(frames: Sequence, n: int) -> list:
    """n of ``frames`` at equal intervals, the first and the last included (:func:`equal_interval_indices`)."""
    if frames is None or len(frames) == 0:
        raise ValueError(f"frames has {0 if frames is None else len(frames)} frames: need at least n={n!r}")
    if not _is_int(n) or not 1 <= n <= len(frames):
        raise ValueError(f"n={n!r} is invalid: must be an integer in [1, {len(frames)}] (the number of frames)")
    return [frames[i] for i in equal_interval_indices(len(frames), n)]


def episode_frames(agent, normaliser, env_id: str, env_kwargs: Mapping | None = None, *, seed: int, n: int,
                   max_steps: int = 1000, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                   make_kwargs: Mapping | None = None) -> Episode:
    """The episode of :func:`play_episode` with only n frames, at equal intervals over its
    ``length + 1`` states (the start and the end included).

    It plays the episode twice: without rendering, to learn its length, then rendering only those
    steps; the second play must repeat the first (it raises RuntimeError if the actions differ).
    """
    n = _check_int("n", n, 1)
    common = dict(seed=seed, max_steps=max_steps, make_kwargs=make_kwargs)
    dry = play_episode(agent, normaliser, env_id, env_kwargs, render=False, **common)
    if n > dry.length + 1:
        raise ValueError(f"n={n!r} is invalid: the episode has only {dry.length + 1} states to show")
    steps = equal_interval_indices(dry.length + 1, n)
    episode = play_episode(agent, normaliser, env_id, env_kwargs, render=True, width=width, height=height,
                           render_steps=steps, **common)
    if not np.array_equal(episode.actions, dry.actions):
        raise RuntimeError(f"two plays of {env_id} with seed {seed} took different actions: not deterministic")
    return episode


# ------------------------------------------------------------------------------- figures


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)  # Agg, whatever pyplot's backend: nothing opens a window
    return fig


def _png_bytes(fig, dpi: int) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight", pad_inches=0.05)
    return buffer.getvalue()


def frame_strip(rows: Mapping[str, Sequence[np.ndarray]], path, *, title: str | None = None,
                step_labels: Sequence | Mapping[str, Sequence] | None = None, frame_width_in: float = 1.6,
                dpi: int = 110) -> Path:
    """A PNG at ``path``: one row per label of ``rows`` (label -> its frames), the frames side by side.

    Under each frame its step: ``step_labels`` (one label per column, for every row, or a mapping
    label -> that row's labels), default the column's index. An :class:`Episode` played by
    :func:`episode_frames` gives ``frames`` and ``frame_steps`` to pass. Each frame is
    ``frame_width_in`` inches wide, so the image widens with the number of frames. Written
    atomically; returns the path.
    """
    from .io import atomic_write_bytes

    if not isinstance(rows, Mapping) or len(rows) == 0:
        raise ValueError(f"rows={rows!r} is invalid: must be a non-empty mapping label -> frames")
    checked = {}
    for label, frames in rows.items():
        if frames is None or len(frames) == 0:
            raise ValueError(f"rows[{label!r}] has no frames: every row needs at least one")
        checked[str(label)] = [_check_frame(f"rows[{label!r}][{i}]", f) for i, f in enumerate(frames)]
    labels = {}
    for label, frames in checked.items():
        given = step_labels.get(label) if isinstance(step_labels, Mapping) else step_labels
        if given is None:
            given = range(len(frames))
        given = list(given)
        if len(given) != len(frames):
            raise ValueError(f"step_labels has {len(given)} labels for row {label!r} of {len(frames)} frames")
        labels[label] = given
    n_rows, n_cols = len(checked), max(len(f) for f in checked.values())
    h, w = next(iter(checked.values()))[0].shape[:2]
    frame_height_in = frame_width_in * h / w
    fig = _figure((n_cols * frame_width_in, n_rows * (frame_height_in + 0.3) + (0.3 if title else 0.0)))
    axes = fig.subplots(n_rows, n_cols, squeeze=False, gridspec_kw=dict(wspace=0.04, hspace=0.25))
    for r, (label, frames) in enumerate(checked.items()):
        for c in range(n_cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(False)
            if c >= len(frames):
                continue
            ax.imshow(frames[c], interpolation="antialiased")
            step = labels[label][c]
            ax.set_xlabel(f"step {step}" if _is_int(step) else str(step), fontsize=8, labelpad=2)
        axes[r, 0].set_ylabel(label, rotation=0, ha="right", va="center", fontsize=10, labelpad=6)
    if title:
        fig.suptitle(title, fontsize=11)
    path = Path(path)
    atomic_write_bytes(path, _png_bytes(fig, dpi))
    return path


def side_by_side(rows: Mapping[str, Sequence[np.ndarray]], *, gap: int = 4, label_height: int = 18) -> list[np.ndarray]:
    """One movie of several: frame t is every row's frame t, left to right, ``gap`` white pixels
    apart, each under its label (a white band ``label_height`` pixels high; 0: no labels). A row
    that ends sooner (a Humanoid that fell) holds its last frame. Frames must share one height.
    Feed the result to :func:`save_gif`."""
    from PIL import Image, ImageDraw, ImageFont

    if not isinstance(rows, Mapping) or len(rows) == 0:
        raise ValueError(f"rows={rows!r} is invalid: must be a non-empty mapping label -> frames")
    gap, label_height = _check_int("gap", gap, 0), _check_int("label_height", label_height, 0)
    checked = {}
    for label, frames in rows.items():
        if frames is None or len(frames) == 0:
            raise ValueError(f"rows[{label!r}] has no frames: every row needs at least one")
        checked[str(label)] = [_check_frame(f"rows[{label!r}][{i}]", f) for i, f in enumerate(frames)]
        for i, f in enumerate(checked[str(label)]):
            if f.shape != checked[str(label)][0].shape:
                raise ValueError(f"rows[{label!r}][{i}] has shape {f.shape}, its row's first frame "
                                 f"{checked[str(label)][0].shape}: a row's frames must share one shape")
    heights = {label: frames[0].shape[0] for label, frames in checked.items()}
    if len(set(heights.values())) > 1:
        raise ValueError(f"rows of one frame height are needed side by side: their heights are {heights}")
    widths = [frames[0].shape[1] for frames in checked.values()]
    height = next(iter(heights.values())) + label_height
    header = np.full((height, sum(widths) + gap * (len(widths) - 1), 3), 255, np.uint8)
    if label_height:  # the labels are the same on every frame: drawn once
        image = Image.fromarray(header)
        draw, font = ImageDraw.Draw(image), ImageFont.load_default(size=max(8, label_height - 6))
        left = 0
        for label, width in zip(checked, widths):
            draw.text((left + 3, label_height // 2), label, fill=(0, 0, 0), font=font, anchor="lm")
            left += width + gap
        header = np.asarray(image)
    movie = []
    for t in range(max(len(frames) for frames in checked.values())):
        frame, left = header.copy(), 0
        for frames, width in zip(checked.values(), widths):
            frame[label_height:, left:left + width] = frames[min(t, len(frames) - 1)]
            left += width + gap
        movie.append(frame)
    return movie


def save_gif(frames: Sequence[np.ndarray], path, fps: float = 20, *, every: int = GIF_EVERY,
             max_seconds: float = GIF_MAX_SECONDS) -> Path:
    """An animated GIF of ``frames`` at ``path`` (Pillow): every ``every``-th frame (the last one
    too), ``fps`` of them a second, at most ``max_seconds`` long (the frames beyond are dropped),
    looping. Written atomically; returns the path.

    Rendering costs far more than the GIF: for a whole episode, play it with
    ``render_steps=range(0, max_steps + 1, 4)`` and save those frames with ``every=1``.
    """
    from PIL import Image

    from .io import atomic_write_bytes

    if frames is None or len(frames) == 0:
        raise ValueError("frames is empty: a GIF needs at least one frame")
    every = _check_int("every", every, 1)
    if not isinstance(fps, (int, float, np.number)) or isinstance(fps, bool) or not 0 < fps <= 100:
        raise ValueError(f"fps={fps!r} is invalid: must be a number in (0, 100]")
    if not isinstance(max_seconds, (int, float, np.number)) or not max_seconds > 0:
        raise ValueError(f"max_seconds={max_seconds!r} is invalid: must be a number > 0")
    keep = list(range(0, len(frames), every))
    if keep[-1] != len(frames) - 1:
        keep.append(len(frames) - 1)
    keep = keep[:max(1, int(fps * max_seconds))]
    images = [Image.fromarray(_check_frame(f"frames[{i}]", frames[i])) for i in keep]
    # one adaptive palette from the first frame keeps the file small and the colours steady
    palette = images[0].quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    images = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(20, int(round(1000 / fps))), loop=0, optimize=True)
    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def body_motion(episode: Episode, env_id: str) -> dict:
    """What the root of the robot did over ``episode``, measured from its ``qpos``: how far forward
    it went (m) and how fast on average (m/s); for the Humanoids the torso's height (m: mean, lowest,
    highest, last; standing, Humanoid's torso is at 1.4, and below 1.0 the task counts it fallen);
    for HalfCheetah the share of states it was upside down (pitch beyond 90 degrees). What a task
    has no coordinate for is NaN."""
    base = env_id.removeprefix("cnaplib/Discretised")
    if base not in ROOT_COORDINATES:
        raise ValueError(f"env_id={env_id!r} is invalid: body_motion knows {', '.join(ROOT_COORDINATES)}")
    if episode.qpos is None:
        raise ValueError("episode has no qpos: play it with render.play_episode")
    at, q, nan = ROOT_COORDINATES[base], np.asarray(episode.qpos), float("nan")
    travelled = float(q[-1, at["x"]] - q[0, at["x"]])
    height = q[:, at["height"]] if "height" in at else None
    return {
        "x travelled (m)": travelled,
        "mean speed (m/s)": travelled / (episode.length * episode.dt) if episode.length else nan,
        **{f"torso height, {name} (m)": (nan if height is None else float(f(height)))
           for name, f in (("mean", np.mean), ("lowest", np.min), ("highest", np.max), ("last", lambda h: h[-1]))},
        "upside down (share of states)": float(np.mean(np.cos(q[:, at["pitch"]]) < 0)) if "pitch" in at else nan,
    }


def action_histogram(actions, n_bins: int) -> np.ndarray:
    """(D, n_bins): the share of the steps at which each action dimension picked each bin (rows sum to 1)."""
    n_bins = _check_int("n_bins", n_bins, 1)
    actions = np.asarray(actions)
    if actions.ndim != 2 or actions.shape[0] == 0 or actions.dtype.kind not in "iu":
        raise ValueError(f"actions has shape {actions.shape} ({actions.dtype}): must be (T >= 1, D) integer bins")
    if actions.min() < 0 or actions.max() >= n_bins:
        raise ValueError(f"actions go from {actions.min()} to {actions.max()}: bins must be in [0, {n_bins})")
    counts = np.stack([np.bincount(column, minlength=n_bins) for column in actions.T.astype(np.int64)])
    return counts / actions.shape[0]


def action_heatmap(actions, n_bins: int, ax, *, dimension_names: Sequence[str] | None = None,
                   colorbar: bool = True):
    """Draw :func:`action_histogram` on ``ax``: one row per action dimension, one column per bin,
    the colour the share of the steps that picked it. Returns the AxesImage."""
    shares = action_histogram(actions, n_bins)
    image = ax.imshow(shares, aspect="auto", cmap="viridis", vmin=0.0, vmax=1.0, interpolation="nearest")
    ax.set_xticks(range(n_bins))
    ax.set_xlabel("bin")
    ax.set_yticks(range(shares.shape[0]))
    if dimension_names is not None:
        if len(dimension_names) != shares.shape[0]:
            raise ValueError(f"dimension_names has {len(dimension_names)} names for {shares.shape[0]} dimensions")
        ax.set_yticklabels(list(dimension_names))
    ax.set_ylabel("action dimension")
    if colorbar:
        ax.figure.colorbar(image, ax=ax, label="share of steps")
    return image


def offscreen_rendering_available(env_id: str = "cnaplib/DiscretisedSwimmer-v5") -> bool:
    """Whether ``env_id`` renders a frame offscreen here (MuJoCo through ``MUJOCO_GL``)."""
    try:
        import gymnasium as gym

        from . import envs  # registers cnaplib's ids

        envs.check_env_id(env_id)
        env = gym.make(env_id, render_mode="rgb_array", width=16, height=16)
        try:
            env.reset(seed=0)
            frame = env.render()
        finally:
            env.close()
        return isinstance(frame, np.ndarray) and frame.shape == (16, 16, 3)
    except Exception:
        return False
