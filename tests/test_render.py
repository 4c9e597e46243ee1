"""cnaplib.render: test episodes as frames, strips, GIFs and action heatmaps (chapter 7).

The agents are untrained ones built from a quick-budget run's parameters, with a fresh
normaliser; frames are small (64 x 48) and episodes short, since a software-EGL frame costs
about 0.1 s whatever its size.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering, before anything renders

import numpy as np
import torch
import pytest

from cnaplib import render
from cnaplib.envs import Normaliser, quiet_mujoco
from cnaplib.experiments import runs_of
from cnaplib.experiments.mujoco import build_agent

quiet_mujoco()
RENDERS = render.offscreen_rendering_available()
needs_rendering = pytest.mark.skipif(not RENDERS, reason="MuJoCo cannot render offscreen here (MUJOCO_GL)")
W, H, STEPS = 64, 48, 6


def _agent(row: str):
    (run,) = [r for r in runs_of("figure-4.4.2", "quick") if r.params["row"] == row and r.params["seed"] == 0]
    agent, env_id, env_kwargs = build_agent(run.params)
    return agent, Normaliser((agent.obs_dim,), 1), env_id, env_kwargs


@pytest.fixture(scope="module")
def ppo():
    return _agent("ppo")


@pytest.fixture(scope="module")
def cnap():
    return _agent("manual-gaussian")  # CNAP-R: its sampler draws from the agent's own generator


@pytest.fixture(scope="module")
def episode(ppo):
    return render.play_episode(*ppo, seed=3, max_steps=STEPS, width=W, height=H)


def _frames(n, h=12, w=16, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


# ------------------------------------------------------------------------------ episodes


@needs_rendering
def test_episode_frames_have_the_requested_shape_and_change(episode):
    assert episode.length == STEPS and episode.actions.shape == (STEPS, 2)
    assert episode.actions.dtype == np.int64 and episode.actions.min() >= 0 and episode.actions.max() < 11
    assert episode.rewards.shape == (STEPS,) and episode.return_ == pytest.approx(episode.rewards.sum())
    assert len(episode.frames) == STEPS + 1 and episode.frame_steps == list(range(STEPS + 1))
    for frame in episode.frames:
        assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    assert any(not np.array_equal(episode.frames[0], f) for f in episode.frames[1:])


@needs_rendering
def test_same_seed_same_actions_and_frames(cnap):
    a = render.play_episode(*cnap, seed=1, max_steps=3, width=W, height=H)
    b = render.play_episode(*cnap, seed=1, max_steps=3, width=W, height=H)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    assert len(a.frames) == len(b.frames) == 4
    for x, y in zip(a.frames, b.frames):
        np.testing.assert_array_equal(x, y)


def test_a_play_seeds_cnaps_sampler_and_restores_its_generator(cnap):
    agent = cnap[0]
    before = agent.sample_generator.get_state()
    with torch.no_grad():
        agent.policy.weight[:, agent.encoder_dim:] += 5.0  # make the plan decide the actions
    try:
        a = render.play_episode(*cnap, seed=2, max_steps=4, render=False)
        assert torch.equal(agent.sample_generator.get_state(), before)
        agent.sample_generator.manual_seed(12345)  # another state: the play must not depend on it
        b = render.play_episode(*cnap, seed=2, max_steps=4, render=False)
        np.testing.assert_array_equal(a.actions, b.actions)
    finally:
        with torch.no_grad():
            agent.policy.weight[:, agent.encoder_dim:] -= 5.0


def test_an_episode_records_the_positions_its_rewards_come_from(ppo):
    import gymnasium as gym

    from cnaplib.envs import bin_values

    agent, normaliser, env_id, env_kwargs = ppo
    played = render.play_episode(*ppo, seed=4, max_steps=STEPS, render=False)
    env = gym.make(env_id, **env_kwargs).unwrapped
    assert played.qpos.shape == (STEPS + 1, env.model.nq) and played.dt == env.dt
    # Swimmer-v5's reward, from gymnasium's definition: forward speed of the root minus 1e-4 |torque|^2
    torques = bin_values(-1.0, 1.0, 11, "linspace")[0][played.actions]
    expected = np.diff(played.qpos[:, 0]) / env.dt - 1e-4 * (torques ** 2).sum(axis=1)
    np.testing.assert_allclose(played.rewards, expected, rtol=1e-9, atol=1e-12)
    env.close()


def test_an_episode_records_the_observations_its_actions_were_chosen_on(ppo):
    import gymnasium as gym

    agent, normaliser, env_id, env_kwargs = ppo
    played = render.play_episode(*ppo, seed=5, max_steps=STEPS, render=False)
    first, _ = gym.make(env_id, **env_kwargs).reset(seed=5)
    assert played.observations.shape == (STEPS, agent.obs_dim)
    np.testing.assert_array_equal(played.observations[0], first)
    with torch.inference_mode():  # PPO's greedy action is a function of the observation alone (one at a time, as played)
        replayed = [agent.policy_and_value(torch.as_tensor(normaliser.normalise_frozen(obs), dtype=torch.float32)[None])[0].mode[0].numpy()
                    for obs in played.observations]
    np.testing.assert_array_equal(np.stack(replayed), played.actions)


def test_body_motion_reads_the_root_coordinates_of_each_task():
    q = np.zeros((5, 24))
    q[:, 0] = [0.0, 0.1, 0.3, 0.6, 1.0]  # forward
    q[:, 2] = [1.4, 1.3, 1.1, 0.9, 0.5]  # a Humanoid's torso height, falling
    episode = render.Episode(None, np.zeros(4), np.zeros((4, 17), int), 0.0, 4, qpos=q, dt=0.015)
    motion = render.body_motion(episode, "cnaplib/DiscretisedHumanoid-v5")
    assert motion["x travelled (m)"] == pytest.approx(1.0) and motion["mean speed (m/s)"] == pytest.approx(1.0 / 0.06)
    assert (motion["torso height, lowest (m)"], motion["torso height, highest (m)"], motion["torso height, last (m)"]) == (0.5, 1.4, 0.5)
    assert np.isnan(motion["upside down (share of states)"])
    cheetah = q[:, :9].copy()
    cheetah[:, 2] = [0.0, 1.0, 2.0, -3.0, 3.1]  # pitch: upright, tilted, then over the top (|pitch| > pi/2)
    motion = render.body_motion(render.Episode(None, np.zeros(4), np.zeros((4, 6), int), 0.0, 4, qpos=cheetah, dt=0.05),
                                "HalfCheetah-v5")
    assert motion["upside down (share of states)"] == pytest.approx(3 / 5) and np.isnan(motion["torso height, mean (m)"])
    with pytest.raises(ValueError, match="env_id='CartPole-v1'"):
        render.body_motion(episode, "CartPole-v1")
    with pytest.raises(ValueError, match="no qpos"):
        render.body_motion(render.Episode(None, np.zeros(1), np.zeros((1, 2), int), 0.0, 1), "Swimmer-v5")


def test_unrendered_play_is_the_same_episode(ppo, episode):
    dry = render.play_episode(*ppo, seed=3, max_steps=STEPS, render=False)
    assert dry.frames is None and dry.frame_steps == []
    np.testing.assert_array_equal(dry.actions, episode.actions)
    np.testing.assert_array_equal(dry.rewards, episode.rewards)
    np.testing.assert_array_equal(dry.qpos, episode.qpos)


@needs_rendering
def test_episode_frames_renders_only_the_chosen_steps(ppo, episode):
    chosen = render.episode_frames(*ppo, seed=3, n=3, max_steps=STEPS, width=W, height=H)
    assert chosen.frame_steps == [0, 3, 6]
    np.testing.assert_array_equal(chosen.actions, episode.actions)
    for step, frame in zip(chosen.frame_steps, chosen.frames):
        np.testing.assert_array_equal(frame, episode.frames[step])


# ------------------------------------------------------------------------ choosing frames


def test_frames_at_equal_intervals_first_last_evenly_spaced():
    frames = list(range(10))
    assert render.frames_at_equal_intervals(frames, 4) == [0, 3, 6, 9]
    assert render.frames_at_equal_intervals(frames, 1) == [0]
    assert render.frames_at_equal_intervals(frames, 10) == frames
    for length in (2, 7, 1001):
        for n in range(2, min(length, 12) + 1):
            picked = render.frames_at_equal_intervals(list(range(length)), n)
            assert picked[0] == 0 and picked[-1] == length - 1 and len(picked) == n
            gaps = np.diff(picked)
            assert gaps.min() >= 1 and gaps.max() - gaps.min() <= 1


@pytest.mark.parametrize("n", [0, -1, 11, 2.0, True])
def test_frames_at_equal_intervals_bad_n(n):
    with pytest.raises(ValueError, match="n="):
        render.frames_at_equal_intervals(list(range(10)), n)


# --------------------------------------------------------------------------------- files


def test_frame_strip_writes_a_png_that_grows_with_the_frames(tmp_path):
    from PIL import Image

    sizes = {}
    for n in (2, 5):
        path = render.frame_strip({"CNAP-R Manual-Gaussian": _frames(n), "PPO Baseline": _frames(n, seed=1)},
                                  tmp_path / f"strip{n}.png", title="test", step_labels=list(range(0, 10 * n, 10)))
        with Image.open(path) as image:
            image.load()
            assert image.format == "PNG"
            sizes[n] = image.size
    assert sizes[5][0] > sizes[2][0]
    one_row = render.frame_strip({"PPO Baseline": _frames(2)}, tmp_path / "row.png")
    with Image.open(one_row) as image:
        assert image.size[1] < sizes[2][1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["row.png", "strip2.png", "strip5.png"]  # no temp files


def test_save_gif_subsamples_and_limits_its_length(tmp_path):
    pytest.importorskip("PIL")
    from PIL import Image

    path = render.save_gif(_frames(30), tmp_path / "a.gif")  # every 4th and the last: 0, 4, ..., 28, 29
    with Image.open(path) as image:
        assert image.format == "GIF" and image.n_frames == 9 and image.size == (16, 12)
    short = render.save_gif(_frames(30), tmp_path / "b.gif", fps=10, every=1, max_seconds=0.5)
    with Image.open(short) as image:
        assert image.n_frames == 5


def test_side_by_side_places_each_row_under_its_label_and_holds_a_finished_row():
    pytest.importorskip("PIL")
    a, b = _frames(5, h=12, w=16), _frames(3, h=12, w=10, seed=1)  # b ends two frames sooner
    movie = render.side_by_side({"CNAP": a, "PPO": b}, gap=2, label_height=9)
    assert len(movie) == 5 and all(f.shape == (21, 16 + 2 + 10, 3) and f.dtype == np.uint8 for f in movie)
    for t, frame in enumerate(movie):
        np.testing.assert_array_equal(frame[9:, :16], a[t])
        np.testing.assert_array_equal(frame[9:, 18:], b[min(t, 2)])  # held at its last frame
        assert (frame[9:, 16:18] == 255).all()  # the gap stays white
    assert (movie[0][:9] < 255).any() and (movie[0][:9] == movie[4][:9]).all()  # a label, the same on every frame
    bare = render.side_by_side({"CNAP": a}, label_height=0)
    assert all(np.array_equal(f, x) for f, x in zip(bare, a))


def test_action_histogram_and_heatmap():
    from matplotlib.figure import Figure

    actions = np.array([[0, 10], [0, 10], [5, 10], [10, 0]])
    shares = render.action_histogram(actions, 11)
    assert shares.shape == (2, 11)
    np.testing.assert_allclose(shares.sum(axis=1), 1.0)
    assert shares[0, 0] == 0.5 and shares[0, 5] == 0.25 and shares[1, 10] == 0.75
    ax = Figure().add_subplot()
    image = render.action_heatmap(actions, 11, ax, dimension_names=["hip", "knee"])
    assert image.get_array().shape == (2, 11)


# ---------------------------------------------------------------------------- bad inputs


def test_bad_inputs_raise(ppo, tmp_path):
    agent, normaliser, _, env_kwargs = ppo
    with pytest.raises(ValueError, match="env_id='cnaplib/NoSuchEnv-v0'"):
        render.play_episode(agent, normaliser, "cnaplib/NoSuchEnv-v0", env_kwargs, seed=0)
    with pytest.raises(ValueError, match="max_steps=0"):
        render.play_episode(*ppo, seed=0, max_steps=0)
    with pytest.raises(ValueError, match="seed=-1"):
        render.play_episode(*ppo, seed=-1)
    with pytest.raises(ValueError, match="n=0"):
        render.episode_frames(*ppo, seed=0, n=0)
    with pytest.raises(ValueError, match=r"rows=\{\}"):
        render.frame_strip({}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="rows\\['PPO'\\] has no frames"):
        render.frame_strip({"PPO": []}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="frames must be"):
        render.frame_strip({"PPO": [np.zeros((4, 4), np.uint8)]}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="step_labels"):
        render.frame_strip({"PPO": _frames(2)}, tmp_path / "x.png", step_labels=[0])
    with pytest.raises(ValueError, match="rows of one frame height"):
        render.side_by_side({"CNAP": _frames(2, h=12), "PPO": _frames(2, h=10)})
    with pytest.raises(ValueError, match=r"rows\['PPO'\]\[1\] has shape"):
        render.side_by_side({"PPO": [*_frames(1), *_frames(1, w=8)]})
    with pytest.raises(ValueError, match="gap=-1"):
        render.side_by_side({"PPO": _frames(2)}, gap=-1)
    with pytest.raises(ValueError, match="frames is empty"):
        render.save_gif([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="n_bins=0"):
        render.action_histogram(np.zeros((3, 2), int), 0)
    with pytest.raises(ValueError, match="bins must be in"):
        render.action_histogram(np.full((3, 2), 11), 11)
    assert not any(tmp_path.iterdir())
