"""The analyses of a learned reward and its abstraction."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gym_trairl.analysis.reward_sensitivity import reward_sensitivity
from gym_trairl.irl.networks import RewardNet, to_reward_model


def test_sensitivity_finds_the_only_dimension_the_reward_reads():
    torch.manual_seed(0)
    reward = RewardNet(5, hidden_sizes=(4,), output="identity")
    with torch.no_grad():
        reward.net[0].weight[:, [0, 1, 3, 4]] = 0.0  # the reward reads dimension 2 alone
    model = to_reward_model(None, reward, np.zeros(5), np.ones(5), observation_size=5)
    states = np.random.default_rng(0).normal(size=(50, 5))
    sens = reward_sensitivity(model, states, np.ones(5))
    assert np.abs(sens[[0, 1, 3, 4]]).max() < 1e-9
    assert abs(sens[2]) > 1e-3


def test_transfer_check_compares_the_policy_with_the_expert_and_random(
    tmp_path, cheetah_reward_file
):
    from gym_trairl.analysis.transfer_check import check
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    target = "TraIRLHalfCheetah-NoDisability-v0"
    transfer(target, cheetah_reward_file, get_config("smoke"), tmp_path / "t", progress=False)
    rows = {r["policy"]: r for r in check(tmp_path / "t", cheetah_reward_file)}
    assert set(rows) == {"transferred", "random", "expert"}
    assert rows["expert"]["true_return"] > 3000 > rows["random"]["true_return"]
    for row in rows.values():
        assert np.isfinite(row["learned_reward_per_step"]) and "torso_angle" in row
        # The true reward's terms, per step, add up to the true return.
        terms = row["reward_forward"] + row["reward_ctrl"]
        assert terms * row["steps"] == pytest.approx(row["true_return"], rel=1e-6, abs=1e-6)


# -- the abstraction analyses (trairl analyze) -------------------------------------------------
def test_algorithm_3_similarity_is_one_exactly_where_the_encoder_ignores_a_dimension():
    from gym_trairl.analysis.latent_sensitivity import sensitivity_profile
    from tests.conftest import make_reward_model

    model, encoder, reward = make_reward_model()
    with torch.no_grad():
        encoder.glu.gate.weight[:, 3] = 0.0
        encoder.glu.linear.weight[:, 3] = 0.0  # phi does not read dimension 3
    model = to_reward_model(encoder, reward, np.zeros(17), np.ones(17))
    states = np.random.default_rng(1).normal(size=(40, 17))
    profile = sensitivity_profile(model, states, eps=0.1)
    assert profile[3] == pytest.approx(1.0, abs=1e-12)
    assert np.all(profile[np.arange(17) != 3] < 1.0)
    per_dimension = sensitivity_profile(model, states, eps=np.full(17, 0.1))
    np.testing.assert_allclose(per_dimension, profile)
    with pytest.raises(ValueError, match=r"shape \(n >= 1, 17\)"):
        sensitivity_profile(model, states[:, :5])


def test_exact_w1_of_a_shifted_sample_is_the_shift():
    from gym_trairl.analysis.abstraction import exact_w1

    x = np.random.default_rng(2).normal(size=(300, 3))
    shift = np.array([3.0, 0.0, 4.0])
    assert exact_w1(x, x + shift) == pytest.approx(5.0, rel=1e-9)
    assert exact_w1(x, x[::-1]) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="one d"):
        exact_w1(x, x[:, :2])


def test_critic_w1_estimates_the_distance_of_two_shifted_gaussians():
    from gym_trairl.analysis.abstraction import critic_w1

    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(2000, 3)), rng.normal(size=(2000, 3)) + np.array([2.0, 0.0, 0.0])
    assert critic_w1(x, y, steps=300, seed=0) == pytest.approx(2.0, abs=0.35)


def test_pearson_r_of_an_affine_function_of_the_learned_reward_is_one():
    from gym_trairl.analysis.abstraction import reward_correlation
    from tests.conftest import make_reward_model

    model, _, _ = make_reward_model(output="identity")
    states = np.random.default_rng(4).normal(size=(100, 17))
    out = reward_correlation(model, states, 2.0 * model(states) + 1.0)
    assert out["r"] == pytest.approx(1.0) and out["p"] < 1e-10 and out["n"] == 100
    with pytest.raises(ValueError, match="one true reward per state"):
        reward_correlation(model, states, np.zeros(99))


def test_trairl_analyze_writes_json_markdown_and_png(tmp_path, cheetah_reward_file):
    import json

    from gym_trairl.cli import main

    out = tmp_path / "analysis"
    reward = str(cheetah_reward_file)
    common = ["--episodes", "1", "--out-dir", str(out)]
    assert main(["analyze", "sensitivity", reward, *common, "--name", "s", "--relative"]) == 0
    w1 = ["analyze", "w1", reward, *common, "--name", "w", "--sample", "100"]
    tasks = ["TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-NoDisability-v0"]
    assert main([*w1, "--critic-steps", "20", "--tasks", *tasks]) == 0
    target = "TraIRLHalfCheetah-NoDisability-v0"
    pearson = ["analyze", "pearson", reward, *common, "--name", "p", "--target", target]
    assert main([*pearson, "--policy", "random"]) == 0
    for name in ("s", "w", "p"):
        for ext in ("json", "md", "png"):
            assert (out / f"{name}.{ext}").stat().st_size > 0
    s = json.loads((out / "s.json").read_text())
    assert len(s["similarity"]) == 17 and s["names"][8] == "rootx velocity (forward)"
    assert s["command"].startswith("trairl analyze sensitivity")
    w = json.loads((out / "w.json").read_text())
    assert [row["tasks"] for row in w["pairs"]] == [tasks]
    p = json.loads((out / "p.json").read_text())
    assert set(p["correlation"]) == {"expert", "random", "all of them"}
    assert "Machine:" in (out / "p.md").read_text()


def test_check_tells_a_target_near_the_source_experts_from_one_far_away():
    from gym_trairl.analysis.check import check_transfer
    from tests.conftest import make_reward_model

    model, _, _ = make_reward_model()
    rng = np.random.default_rng(0)
    sources = model.source_env_ids
    experts = {e: rng.normal(size=(300, 17)) for e in sources}
    model = model.with_expert_sample(experts, per_task=200)
    target = "TraIRLHalfCheetah-NoDisability-v0"

    def explore(near: bool):
        def states(env_id: str) -> dict:
            x = experts.get(env_id, experts[sources[0]])
            if env_id in sources:
                return {"random": x + rng.normal(scale=1.0, size=x.shape)}
            return {"random": x if near else x + 6.0}

        return states

    common = dict(sample_size=200, critic_steps=50)
    near = check_transfer(model, target, explore=explore(True), **common)
    far = check_transfer(model, target, explore=explore(False), **common)
    assert near["expert_sample"]["rows"] == 400
    assert near["w1_ratio"] < 1.0 < 1.5 < far["w1_ratio"]
    assert (near["verdict"], far["verdict"]) == ("likely", "unlikely")
    with pytest.raises(ValueError, match="observation"):
        check_transfer(model, "TraIRLAnt-Legs13Disabled-v0", explore=explore(True), **common)


def test_trairl_check_exits_1_when_the_verdict_is_unlikely(tmp_path, cheetah_reward_file):
    import json

    from gym_trairl.cli import main

    out = tmp_path / "check.json"
    args = [str(cheetah_reward_file), "--target", "TraIRLHalfCheetah-NoDisability-v0"]
    args += ["--episodes", "1", "--horizon", "30", "--sample", "50", "--critic-steps", "10"]
    status = main(["check", *args, "--json", str(out)])
    result = json.loads(out.read_text())
    assert status == (0 if result["verdict"] == "likely" else 1)
    assert result["expert_sample"]["from"].startswith("rollouts of the shipped")
    assert main(["check", *args, "--threshold", "1e-9"]) == 1


def test_neighbour_mixing_is_one_for_interleaved_tasks_and_zero_for_separate_ones():
    from gym_trairl.analysis.tsne import neighbour_mixing

    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 3))
    tasks = np.repeat(["a", "b"], 200)
    assert neighbour_mixing(x, tasks, k=10) == pytest.approx(1.0, abs=0.1)
    apart = x + np.where(tasks == "a", 0.0, 50.0)[:, None]
    assert neighbour_mixing(apart, tasks, k=10) == 0.0
    with pytest.raises(ValueError, match="two or more tasks"):
        neighbour_mixing(x, np.repeat("a", 400))


def test_trairl_analyze_tsne_embeds_both_spaces(tmp_path, cheetah_reward_file):
    import json

    from gym_trairl.cli import main

    out = tmp_path / "analysis"
    tasks = ["TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-NoDisability-v0"]
    args = ["analyze", "tsne", str(cheetah_reward_file), "--episodes", "1", "--tasks", *tasks]
    args += ["--per-set", "40", "--perplexity", "5", "--out-dir", str(out), "--name", "t"]
    assert main(args) == 0
    data = json.loads((out / "t.json").read_text())
    assert data["rows"] == 160 == sum(data["points_per_task_and_kind"].values())
    assert 0.0 <= data["neighbour_mixing"]["ground"] <= 2.0
    assert (out / "t.png").stat().st_size > 0


def test_the_reward_ladder_scores_rungs_from_random_actions_to_the_expert(tmp_path, capsys):
    """trairl analyze ladder on a random 17-dim reward: the true reward's progress runs
    from 0 (random actions) to 1 (the expert), and each rung's learned reward is reported."""
    import json

    from gym_trairl.analysis import probes
    from gym_trairl.cli import main
    from tests.conftest import make_reward_model

    path = tmp_path / "r.safetensors"
    make_reward_model(obs_size=17, latent=4)[0].save(path)
    out = tmp_path / "analysis"
    task = "TraIRLHalfCheetah-NoDisability-v0"
    args = ["analyze", "ladder", str(path), "--task", task, "--episodes", "1"]
    assert main([*args, "--out-dir", str(out), "--name", "ladder"]) == 0
    data = json.loads((out / "ladder.json").read_text())
    true = {float(k): v for k, v in data["true"]["progress"].items()}
    assert true[1.0] == 0.0 and true[0.0] == 1.0
    assert data["true"]["mean"]["0.0"] > data["true"]["mean"]["1.0"] + 1  # the expert runs
    row = data["rewards"][str(path)]
    assert {float(k) for k in row["mean"]} == set(probes.RUNGS)
    assert all(v >= 0 for v in row["std"].values()) and row["progress"]["1.0"] == 0.0
    assert probes.progress({1.0: 2.0, 0.5: 2.0, 0.0: 2.0})[0.5] is None  # no gap, no scale
    assert probes.progress({1.0: 0.0, 0.5: 1.0, 0.0: 4.0})[0.5] == 0.25
    assert (out / "ladder.png").stat().st_size > 0
    md = (out / "ladder.md").read_text()
    assert "eps 0.25" in md and "trairl analyze ladder" in md  # the command that made it
    # a task without a shipped expert, and a missing reward file: one clear error each
    assert main(["analyze", "ladder", str(path), "--task", "TraIRLAnt-Leg0Disabled-v0"]) == 2
    assert "shipped expert expected" in capsys.readouterr().err
    assert main(["analyze", "ladder", str(tmp_path / "none.safetensors"), "--task", task]) == 2
    assert "not found" in capsys.readouterr().err


def test_the_flip_probe_rates_an_upside_down_cheetah(tmp_path):
    """trairl analyze flip: random actions from a start on its back are upside down (root
    angle near pi) and every set and swept angle gets a mean learned reward."""
    from gym_trairl.analysis import probes
    from gym_trairl.analysis.abstraction import rollout_states
    from tests.conftest import make_reward_model

    task = "TraIRLHalfCheetah-FrontDisabled-v0"
    flipped, _ = rollout_states(task, None, 1, 0, max_steps=20, on_reset=probes._turn_over)
    upright, _ = rollout_states(task, None, 1, 0, max_steps=20)
    assert np.abs(flipped[:, probes.ROOT_ANGLE]).min() > 2.0
    assert np.abs(upright[:, probes.ROOT_ANGLE]).max() < 1.0
    path = tmp_path / "r.safetensors"
    make_reward_model(obs_size=17, latent=4)[0].save(path)
    models = probes.load_rewards([path])
    data = probes.flip_probe(models, [task], episodes=1, steps=20)
    entry = data["rewards"][str(path)][task]
    assert len(entry["expert, root angle swept"]) == len(probes.FLIP_ANGLES)
    assert all(np.isfinite(entry[k]) for k in ("expert", "random", "random, upside down"))
    assert "upside down" in probes.flip_markdown(data)
    with pytest.raises(ValueError, match="HalfCheetah tasks expected"):
        probes.flip_probe(models, ["TraIRLAnt-Leg0Disabled-v0"])
