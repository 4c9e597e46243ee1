"""The MuJoCo experiments of Figures 4.4.2-4.4.4 (cnaplib.experiments.mujoco), their table and
curves (cnaplib.report, cnaplib.learning_curves), and PPO's MuJoCo protocol (PPOConfig.mujoco)."""

import json

import numpy as np
import pytest
import torch
from scipy import stats

from cnaplib import experiments, report
from cnaplib.experiments import mujoco
from cnaplib.figures import welch_interval
from cnaplib.learning_curves import claim_verdicts, curve_data, save, seed_values, written_for
from cnaplib.paper import DISPLAY_NAMES
from cnaplib.ppo import PPOConfig, Rollout, make_batch, ppo_loss


def test_declarations_have_the_issues_rows_seeds_and_budget():
    full = {name: experiments.runs_of(name, "full") for name in mujoco.FIGURES}
    assert [len(v) for v in full.values()] == [10 * 5, 6 * 5, 4 * 5 * 2]
    for name, runs in full.items():
        assert {r.params["env"] for r in runs} == set(mujoco.FIGURES[name])
        ours = [r for r in runs if r.params["agent"] != "sb3-ppo"]
        assert all(r.params["total_steps"] == 1_000_000 and r.params["n_bins"] == 11 and r.params["bins"] == "linspace" for r in ours)
        assert all(r.params["ppo"]["steps_per_rollout"] == 2048 and r.params["ppo"]["n_rollouts"] == 489 for r in ours)
        assert {r.params["seed"] for r in runs} == {0, 1, 2, 3, 4}
        assert all(r.params["save_agent"] == (r.params["seed"] == 0) for r in runs)
    swimmer = {r.params["row"] for r in full["figure-4.4.2"]}
    assert {"expand-all", "uniform", "learnt-gaussian-untrained", "learnt-sampling-untrained"} <= swimmer
    assert {r.params["row"] for r in full["figure-4.4.4"]} == {"ppo", "sb3-ppo", "manual-gaussian", "reuse-policy"}
    sampled = [r for runs in full.values() for r in runs if r.params.get("sampler") not in (None, "expand-all")]
    assert sampled and all(r.params["compile_planning"] for r in sampled)
    assert not any(r.params.get("compile_planning") for r in experiments.runs_of("figure-4.4.2", "quick"))
    untrained = [r for r in full["figure-4.4.2"] if r.params["row"].endswith("-untrained")]
    assert untrained and all(r.params["train_sampler"] is False for r in untrained)


def test_mujoco_ppo_config_is_the_original_codes():
    c = PPOConfig.mujoco()
    assert (c.n_envs, c.steps_per_rollout, c.ppo_epochs, c.minibatch_size) == (1, 2048, 10, 64)
    assert c.steps_per_rollout // c.minibatch_size == 32 and c.n_rollouts * 2048 >= 1_000_000 > (c.n_rollouts - 1) * 2048
    assert (c.lr, c.clip, c.entropy_coef, c.gae_lambda) == (3e-4, 0.2, 0.0, 1.0)
    assert c.clip_value_loss and c.normalise and not c.bootstrap_truncated
    # the extensions appear in a spec only where they differ from their defaults
    assert "clip_value_loss" not in PPOConfig().params() and PPOConfig(**c.params()) == c


def test_discounted_returns_with_truncation_terminal_are_monte_carlo():
    """gae_lambda = 1 without bootstrapping a truncation = the original's use_gae=False returns."""
    t = 6
    rewards = torch.tensor([[1.0], [2.0], [0.5], [1.0], [3.0], [-1.0]])
    values = torch.tensor([[0.3], [0.1], [0.2], [0.7], [0.4], [0.9]])
    truncated = torch.zeros(t, 1, dtype=torch.bool)
    truncated[2] = True  # a time limit at step 2
    rollout = Rollout(obs=torch.zeros(t, 1, 1), actions=torch.zeros(t, 1), logprobs=torch.zeros(t, 1), rewards=rewards,
                      values=values, next_obs=torch.zeros(t, 1, 1), next_values=torch.cat([values[1:], torch.tensor([[5.0]])]),
                      terminated=torch.zeros(t, 1, dtype=torch.bool), truncated=truncated)
    batch = make_batch(rollout, PPOConfig.mujoco(total_steps=6, steps_per_rollout=6))
    g = 0.99
    cut = [1 + g * 2 + g * g * 0.5, 2 + g * 0.5, 0.5]  # the episode cut at step 2 counts as ended there
    later = [1.0 + g * (3.0 + g * (-1.0 + g * 5.0)), 3.0 + g * (-1.0 + g * 5.0), -1.0 + g * 5.0]  # V(last obs) = 5
    expected = torch.tensor(cut + later)
    torch.testing.assert_close(batch["returns"], expected)
    torch.testing.assert_close(batch["advantages"], expected - values.flatten())


def test_clipped_value_loss_against_hand_computed_values():
    values, old, returns = torch.tensor([1.0, 0.0, 2.0]), torch.tensor([0.5, 0.0, 2.5]), torch.tensor([2.0, 1.0, 1.0])
    zeros = torch.zeros(3)
    _, parts = ppo_loss(zeros, zeros, zeros, values, returns, zeros, clip=0.2, old_values=old)
    clipped = torch.tensor([0.7, 0.0, 2.3])  # old + clip(v - old, -0.2, 0.2)
    by_hand = torch.max((values - returns) ** 2, (clipped - returns) ** 2).mean()
    assert parts["value"] == pytest.approx(float(by_hand))
    _, plain = ppo_loss(zeros, zeros, zeros, values, returns, zeros, clip=0.2)
    assert plain["value"] == pytest.approx(float(((values - returns) ** 2).mean())) and plain["value"] < parts["value"]


def test_learning_curve_is_the_mean_of_the_last_episodes_by_then():
    returns, ends = [1.0, 2.0, 3.0, 4.0, 5.0], [100, 150, 300, 420, 430]
    assert mujoco.learning_curve(returns, ends, [50, 150, 400, 500], window=2) == [None, 1.5, 2.5, 4.5]


def test_saved_tensors_round_trip_bit_for_bit_and_without_pickle():
    state = {"w": torch.randn(3, 4), "n": torch.tensor(7, dtype=torch.int64), "gamma": 0.99, "d": torch.randn(2, dtype=torch.float64)}
    text = json.dumps(mujoco.encode_tensors(state))
    back = mujoco.decode_tensors(json.loads(text))
    assert back["gamma"] == 0.99
    for key in ("w", "n", "d"):
        assert back[key].dtype == state[key].dtype and torch.equal(back[key], state[key])


def test_welch_interval_equals_scipys():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 1.0, 5), rng.normal(0.0, 3.0, 7)
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch_interval(a, b) == pytest.approx((ci.low, ci.high))
    with pytest.raises(ValueError, match="at least 2"):
        welch_interval([1.0], [1.0, 2.0])


@pytest.fixture(scope="module")
def quick_swimmer(tmp_path_factory):
    """Two quick runs of Figure 4.4.2 (PPO and Manual-Gaussian), made once for the tests below."""
    results = tmp_path_factory.mktemp("results")
    ids = [mujoco.run_id(row, "Swimmer-v5", 0) for row in ("ppo", "manual-gaussian")]
    experiments.reproduce("figure-4.4.2", budget="quick", results_dir=results, run_ids=ids, progress=False)
    return results, ids


def test_a_quick_run_records_curve_protocols_and_a_loadable_agent(quick_swimmer):
    results, ids = quick_swimmer
    stored = experiments.load_results("figure-4.4.2", "quick", results)
    assert set(stored) == set(ids)
    for result in stored.values():
        assert result["curve"]["steps"] == [512, 1024] and result["train"]["total_steps"] == 1024
        assert np.isfinite(result["final"])
        agent, normaliser, env_id, env_kwargs = mujoco.load_trained(result)
        assert normaliser.frozen and env_id == "cnaplib/DiscretisedSwimmer-v5" and env_kwargs["bins"] == "linspace"
        fresh, _, _ = mujoco.build_agent(result["spec"]["params"])
        assert any(not torch.equal(a, b) for a, b in zip(agent.state_dict().values(), fresh.state_dict().values()))
    text, paths = save("figure-4.4.2", "quick", results)
    assert paths and paths[0].stat().st_size > 10_000 and "Manual-Gaussian" in text


def test_a_rerun_gives_the_same_result_bit_for_bit(quick_swimmer):
    results, ids = quick_swimmer
    stored = experiments.load_results("figure-4.4.2", "quick", results)[ids[1]]
    run = next(r for r in experiments.runs_of("figure-4.4.2", "quick") if r.run_id == ids[1])
    again = mujoco._execute(run)
    assert again["final"] == stored["final"] and again["curve"] == stored["curve"]
    assert again["saved_agent"] == stored["saved_agent"]


def test_table_4_4_and_the_claims_read_the_runs(quick_swimmer):
    results, _ = quick_swimmer
    df = report.table("table-4.4", "quick", results)
    assert set(df.metric) == {"final", "best-during-training"} and df.paper_mean.isna().all()
    have = df[df.n > 0]
    assert set(have.row) == {"ppo", "manual-gaussian"} and set(have.column) == {"Swimmer-v5"}
    assert df[(df.row == "expand-all") & (df.column == "HalfCheetah-v5")].n.iloc[0] == 0  # not declared there
    claims = claim_verdicts("quick", results)
    assert set(claims.verdict) == {"too few seeds"}  # one seed in the quick budget: no verdict
    curves = curve_data("figure-4.4.2", "quick", results)
    assert set(curves["summary"].row) == set(mujoco.ROWS["figure-4.4.2"])


def test_claim_verdicts_on_made_up_seed_values(tmp_path):
    """Each verdict of claim_verdicts, on result files whose final returns are chosen by hand."""
    from cnaplib.experiments.store import result_path, write_result

    rng = np.random.default_rng(0)
    base = {"Humanoid-v5": 400.0, "HumanoidStandup-v5": 50_000.0}
    shift = {("Humanoid-v5", "manual-gaussian"): 100.0, ("Humanoid-v5", "reuse-policy"): -100.0,  # reproduced, reversed
             ("HumanoidStandup-v5", "manual-gaussian"): 0.0, ("HumanoidStandup-v5", "reuse-policy"): 0.0}  # not shown, consistent
    for run in experiments.runs_of("figure-4.4.4", "full"):
        p = run.params
        if p["row"] == "sb3-ppo":
            continue
        final = base[p["env"]] + shift.get((p["env"], p["row"]), 0.0) + rng.normal(0, 5.0)
        record = {"spec": run.to_dict(), "final": final, "best-during-training": final,
                  "curve": {"steps": [2048], "mean_return": [final]}, "train": {"episode_returns": [final]}}
        write_result(result_path("figure-4.4.4", "full", run.run_id, tmp_path), record)
    claims = claim_verdicts("full", tmp_path).set_index(["env", "claim"])
    verdict = {env: dict(zip(part.index.get_level_values("claim"), part.verdict)) for env, part in claims.groupby(level="env")}
    assert verdict["Humanoid-v5"] == {"CNAP-R Manual-Gaussian > PPO Baseline": "reproduced", "CNAP-R Reuse-Policy > PPO Baseline": "reversed"}
    assert verdict["HumanoidStandup-v5"] == {"CNAP-R Manual-Gaussian > PPO Baseline": "not shown", "CNAP-R Reuse-Policy ≈ PPO Baseline": "consistent"}
    humanoid = claims.loc[("Humanoid-v5", "CNAP-R Manual-Gaussian > PPO Baseline")]
    assert humanoid["n"] == "5 / 5" and humanoid["low"] > 0 and 80 < humanoid["difference"] < 120


@pytest.mark.parametrize("shift, noise, expected", [
    (0.0, 5.0, "consistent"),                    # the interval lies within 10% of PPO's mean (5,000)
    (1_000.0, 5.0, "consistent"),                # a difference, but inside the margin: alike
    (0.0, 10_000.0, "not shown"),                # covers 0 only because it is wide
    (-20_000.0, 5.0, "reversed"),                # below the margin
    (20_000.0, 5.0, "not shown (CNAP better)"),  # above it
])
def test_a_claim_of_no_difference_needs_its_interval_inside_the_margin(tmp_path, shift, noise, expected):
    from cnaplib.experiments.store import result_path, write_result

    rng = np.random.default_rng(1)
    for run in experiments.runs_of("figure-4.4.4", "full"):
        p = run.params
        if p["env"] != "HumanoidStandup-v5" or p["row"] not in ("ppo", "reuse-policy"):
            continue
        final = 50_000.0 + rng.normal(0, 5.0) + (shift + rng.normal(0, noise) if p["row"] == "reuse-policy" else 0.0)
        record = {"spec": run.to_dict(), "final": final, "best-during-training": final,
                  "curve": {"steps": [2048], "mean_return": [final]}, "train": {"episode_returns": [final]}}
        write_result(result_path("figure-4.4.4", "full", run.run_id, tmp_path), record)
    claim = claim_verdicts("full", tmp_path).set_index(["env", "claim"]).loc[("HumanoidStandup-v5", "CNAP-R Reuse-Policy ≈ PPO Baseline")]
    assert claim["margin"] == pytest.approx(5_000.0, rel=1e-3) and claim["n"] == "5 / 5"
    assert claim["verdict"] == expected, (claim["low"], claim["high"])


def test_seed_values_are_one_rows_runs_in_seed_order(tmp_path):
    """Written in reverse seed order, read back in seed order; a missing metric is left out."""
    from cnaplib.experiments.store import result_path, write_result

    runs = [r for r in experiments.runs_of("figure-4.4.3", "full") if r.params["env"] == "HalfCheetah-v5"
            and r.params["row"] in ("ppo", "manual-gaussian")]
    for run in sorted(runs, key=lambda r: -r.params["seed"]):
        seed, row = run.params["seed"], run.params["row"]
        final = 10.0 * seed + (1000.0 if row == "ppo" else 0.0)
        record = {"spec": run.to_dict(), "final": final, "best-during-training": None if seed == 2 else final,
                  "curve": {"steps": [2048], "mean_return": [final]}, "train": {"episode_returns": [final]}}
        write_result(result_path("figure-4.4.3", "full", run.run_id, tmp_path), record)
    data = curve_data("figure-4.4.3", "full", tmp_path)
    assert seed_values(data, "HalfCheetah-v5", "ppo").tolist() == [1000.0, 1010.0, 1020.0, 1030.0, 1040.0]
    assert seed_values(data, "HalfCheetah-v5", "manual-gaussian", "best-during-training").tolist() == [0.0, 10.0, 30.0, 40.0]
    assert seed_values(data, "HalfCheetah-v5", "reuse-policy").size == 0  # declared, not run
    with pytest.raises(ValueError, match="metric='mean'"):
        seed_values(data, "HalfCheetah-v5", "ppo", "mean")


def test_written_for_says_when_a_chapters_text_no_longer_matches_the_seeds(capsys):
    """A text checked at [2, 2] seeds passes silently at [2, 2]; at [3, 2] the cell says so and names both."""
    arms = {"manual-gaussian": np.array([1.0, 2.0]), "ppo": np.array([3.0, 4.0])}
    assert written_for(arms, [2, 2]) and capsys.readouterr().out == ""
    arms["manual-gaussian"] = np.array([1.0, 2.0, 5.0])
    assert not written_for(arms, [2, 2])
    said = capsys.readouterr().out
    assert "[2, 2]" in said and "[3, 2]" in said and DISPLAY_NAMES["manual-gaussian"] in said
    with pytest.raises(ValueError, match=r"seeds=\[2\]: give one count per arm \(2"):
        written_for(arms, [2])


def test_table_4_4_shows_cells_still_filling_but_judges_only_complete_ones(tmp_path):
    """Two of a cell's five seeds: table-4.4 shows their mean with n = 2; cell_values leaves it out."""
    from cnaplib.experiments.store import result_path, write_result

    finals = {0: 100.0, 1: 110.0}
    for run in experiments.runs_of("figure-4.4.2", "full"):
        p = run.params
        if p["row"] == "ppo" and p["seed"] in finals:
            record = {"spec": run.to_dict(), "final": finals[p["seed"]], "best-during-training": finals[p["seed"]] + 1,
                      "curve": {"steps": [2048], "mean_return": [1.0]}, "train": {"episode_returns": [1.0]}}
            write_result(result_path("figure-4.4.2", "full", run.run_id, tmp_path), record)
    df = report.table("table-4.4", "full", tmp_path).set_index(["row", "column", "metric"])
    cell = df.loc[("ppo", "Swimmer-v5", "final")]
    assert cell.n == 2 and cell.ours_mean == 105.0 and cell.ours_std == 5.0
    assert df.n.drop(("ppo", "Swimmer-v5", "final")).drop(("ppo", "Swimmer-v5", "best-during-training")).eq(0).all()
    shown = report.side_by_side(report.table("table-4.4", "full", tmp_path))
    assert shown.loc[DISPLAY_NAMES["ppo"], "Swimmer-v5 final"] == "105.0 ± 5.0 (n = 2)"
    assert "1 cell has only some of its seeds so far" in report.provenance(report.table("table-4.4", "full", tmp_path))
    assert report.cell_values("table-4.4", "full", tmp_path) == {}  # no interval on two of five seeds
    assert report.intervals("table-4.4", "full", tmp_path, reps=50).mean_ci_low.isna().all()


def test_the_curves_figure_names_empty_panels_and_counts_seeds_per_panel(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from cnaplib.experiments.store import result_path, write_result
    from cnaplib.learning_curves import draw

    for run in experiments.runs_of("figure-4.4.4", "full"):
        p = run.params
        if p["row"] == "ppo" and p["env"] == "Humanoid-v5" and p["seed"] < 2:
            record = {"spec": run.to_dict(), "final": 1.0, "best-during-training": 1.0,
                      "curve": {"steps": [2048, 4096], "mean_return": [1.0, 2.0]},
                      "train": {"episode_returns": [1.0], "episode_end_steps": [2048], "total_steps": 4096}}
            write_result(result_path("figure-4.4.4", "full", run.run_id, tmp_path), record)
    fig = draw(curve_data("figure-4.4.4", "full", tmp_path))
    humanoid, standup = fig.axes[:2]
    assert [t.get_text() for t in standup.texts] == ["no runs yet"] and not humanoid.texts
    legend = fig.axes[1].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == [f"{DISPLAY_NAMES['ppo']} (2 | 0)"]
    assert "Humanoid-v5 | HumanoidStandup-v5" in legend.get_title().get_text()


def test_the_summary_says_which_machines_made_each_row_where_several_did(tmp_path):
    """Minutes a run are only comparable on one kind of machine: with two kinds in a figure, each row
    names the kinds of its runs; with one kind, no column."""
    from cnaplib.experiments.store import result_path, write_result

    runs = [r for r in experiments.runs_of("figure-4.4.2", "full") if r.params["row"] in ("ppo", "manual-gaussian")]
    machine = {("ppo", 0): ("AVX2", "a" * 16), ("ppo", 1): ("AVX512", "b" * 16), ("manual-gaussian", 0): ("AVX2", "a" * 16)}

    def write(keys):
        for run in runs:
            key = (run.params["row"], run.params["seed"])
            if key in keys:
                capability, probe = machine[key]
                write_result(result_path("figure-4.4.2", "full", run.run_id, tmp_path),
                             {"spec": run.to_dict(), "final": 1.0, "best-during-training": 1.0, "train_seconds": 60.0,
                              "curve": {"steps": [2048], "mean_return": [1.0]}, "train": {"episode_returns": [1.0]},
                              "environment": {"cpu_capability": capability, "arithmetic_probe": probe}})

    write([("ppo", 0), ("manual-gaussian", 0)])
    assert "machines" not in curve_data("figure-4.4.2", "full", tmp_path)["summary"]
    write([("ppo", 1)])
    summary = curve_data("figure-4.4.2", "full", tmp_path)["summary"].set_index("row")
    assert summary.loc["ppo", "machines"] == "1 AVX2 + 1 AVX512" and summary.loc["manual-gaussian", "machines"] == "1 AVX2"
    assert summary.loc["expand-all", "machines"] == "none"
