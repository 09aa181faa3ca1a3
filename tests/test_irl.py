"""TraIRL training (Algorithm 1), transfer (Algorithm 2), objectives, and resumability."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

import gym_trairl  # noqa: F401
from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config
from gym_trairl.irl.config import CPU_DEVIATIONS, PAPER, PRESETS, TraIRLConfig
from gym_trairl.irl.networks import Critic, RewardNet
from gym_trairl.irl.objectives import critic_value, gradient_penalty, reward_covariance_loss
from gym_trairl.irl.transfer import transfer
from gym_trairl.rewards import RewardModel
from gym_trairl.wrappers import AbstractRewardWrapper

REAR, FRONT = "TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"
TARGET = "TraIRLHalfCheetah-NoDisability-v0"


def fake_sources(n: int = 400) -> list[SourceTask]:
    rng = np.random.default_rng(0)
    return [SourceTask(REAR, rng.normal(size=(n, 17))), SourceTask(FRONT, rng.normal(size=(n, 17)))]


# -- configuration ----------------------------------------------------------------------------


def test_paper_preset_is_the_papers_table():
    assert (PAPER.encoder_hidden, PAPER.decoder_hidden) == ((32, 32, 32), (64, 64, 64))
    assert (PAPER.critic_hidden, PAPER.reward_hidden) == ((32, 32), (16, 16))
    assert PAPER.reward_output == "tanh" and PAPER.kl_weight == 0.1
    assert (PAPER.lr, PAPER.weight_decay, PAPER.batch_size) == (3e-4, 1e-3, 2048)
    assert (PAPER.vae_steps, PAPER.critic_steps, PAPER.reward_steps) == (10, 10, 10)
    assert PAPER.vae_weight == PAPER.wgan_weight == PAPER.reward_weight == 1.0
    assert PAPER.learner == "SAC" and PAPER.learner_net_arch == (400, 300)
    assert PAPER.learner_kwargs["batch_size"] == 1024


def test_cpu_and_paper_presets_evaluate_over_25_episodes():
    assert PAPER.eval_episodes == PRESETS["cpu"].eval_episodes == 25


def test_every_cpu_deviation_is_documented():
    cpu, paper = PRESETS["cpu"].to_dict(), PAPER.to_dict()
    changed = {k for k in cpu if cpu[k] != paper[k] and k != "name"}
    assert changed == set(CPU_DEVIATIONS)


def test_unknown_choices_are_rejected():
    with pytest.raises(ValueError, match="abstraction must be one of"):
        get_config("cpu", abstraction="pca")
    with pytest.raises(ValueError, match="unknown TraIRL preset"):
        get_config("fast")


# -- objectives -------------------------------------------------------------------------------


def test_critic_value_is_the_expert_minus_learner_mean():
    critic = Critic(3)
    ze, zl = torch.randn(64, 3), torch.randn(64, 3) + 1
    assert torch.isclose(critic_value(critic, ze, zl), critic(ze).mean() - critic(zl).mean())


def test_gradient_penalty_vanishes_for_a_unit_slope_critic():
    class Linear(torch.nn.Module):
        def forward(self, z):
            return z[:, 0]

    assert gradient_penalty(Linear(), torch.randn(32, 2), torch.randn(32, 2)).item() < 1e-10


def test_reward_step_raises_the_reward_where_the_critic_is_high():
    torch.manual_seed(0)
    reward = RewardNet(1, output="identity")
    z = torch.linspace(-1, 1, 200)[:, None]
    critic_values = z[:, 0]  # the critic rates larger z as more expert-like
    opt = torch.optim.SGD(reward.parameters(), lr=0.5)
    before = reward(z)
    for _ in range(20):
        opt.zero_grad()
        reward_covariance_loss(reward, critic_values, z, standardize=True).backward()
        opt.step()
    after = reward(z)
    slope = lambda r: float(r[-1] - r[0])  # noqa: E731
    assert slope(after) > slope(before) and slope(after) > 0


# -- training ---------------------------------------------------------------------------------


def test_smoke_training_writes_a_reward_file_the_wrapper_loads(tmp_path):
    trainer = TraIRLTrainer(fake_sources(), get_config("smoke"), tmp_path / "run", seed=0)
    trainer.train(progress=False)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert model.source_env_ids == [REAR, FRONT] and model.latent_size == 10
    assert model.config["training"]["config"]["name"] == "smoke"
    import gymnasium as gym

    env = AbstractRewardWrapper(gym.make(TARGET), tmp_path / "run" / "reward.safetensors")
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])


def test_the_log_holds_the_diagnostics(tmp_path):
    trainer = TraIRLTrainer(fake_sources(), get_config("smoke"), tmp_path / "run", seed=0)
    trainer.train(progress=False)
    import csv

    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert len(rows) == get_config("smoke").iterations
    for key in (
        "vae_reconstruction",
        "vae_kl",
        "w1/source0",
        "w1/source1",
        "reward_saturated_share/source0",
        "reward_learner_mean/source1",
        "true_return/source0",
        "env_steps",
        "wall_time_s",
        "irl_time_s",
    ):
        assert key in rows[0], key
    assert int(rows[-1]["env_steps"]) == 2 * 4 * 256
    assert any((tmp_path / "run" / "tensorboard").iterdir())


def test_ground_state_baseline_has_no_encoder(tmp_path):
    config = get_config("smoke", abstraction="none")
    TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0).train(progress=False)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert not model.has_encoder and model.latent_size == 17


@pytest.mark.parametrize(
    ("ablation", "encoder_moves", "decoders_move"),
    [
        ({}, True, True),
        ({"use_vae_loss": False}, True, False),  # L_WGAN alone trains the encoder
        ({"use_encoder_wgan": False}, True, True),
        ({"use_vae_loss": False, "use_encoder_wgan": False}, False, False),
    ],
)
def test_each_ablation_changes_what_it_claims(tmp_path, ablation, encoder_moves, decoders_move):
    config = get_config("smoke", iterations=2, encoder_wgan_weight=1.0, **ablation)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)

    def snapshot(module):
        return [p.detach().clone() for p in module.parameters()]

    encoder, decoders = snapshot(trainer.encoder), snapshot(trainer.decoders)
    critic = snapshot(trainer.critic)
    trainer.train(progress=False)

    def moved(before, module):
        return any(not torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))

    assert moved(encoder, trainer.encoder) == encoder_moves
    assert moved(decoders, trainer.decoders) == decoders_move
    assert moved(critic, trainer.critic)  # the critic and reward always train
    assert (tmp_path / "run" / "reward.safetensors").exists()


def test_single_source_ablation_trains(tmp_path):
    config = get_config("smoke", iterations=2)
    TraIRLTrainer(fake_sources()[:1], config, tmp_path / "run", seed=0).train(progress=False)
    assert RewardModel.load(tmp_path / "run" / "reward.safetensors").source_env_ids == [REAR]


def test_sac_learners_train_on_relabelled_rewards(tmp_path):
    config = get_config(
        "smoke",
        learner="SAC",
        learner_kwargs={"learning_starts": 0, "batch_size": 64},
        iterations=2,
        learner_steps_per_iteration=128,
    )
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    trainer.train(progress=False)
    buffer = trainer.learners[0].model.replay_buffer
    samples = buffer.sample(16)
    expected = trainer.reward_model(samples.next_observations.numpy())
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected, atol=1e-5)


def test_the_reward_variance_penalty_bounds_the_reward(tmp_path):
    def learner_reward_std(penalty: float) -> float:
        config = get_config(
            "smoke",
            iterations=2,
            reward_steps=30,
            reward_lr=1e-2,
            reward_output="identity",
            reward_variance_penalty=penalty,
        )
        trainer = TraIRLTrainer(fake_sources(), config, tmp_path / f"p{penalty}", seed=0)
        trainer.train(progress=False)
        return trainer.history[-1]["reward_learner_std/source0"]

    # With lambda_R = 1 the reward's spread settles near (standardized D) / 2; without it
    # the covariance keeps growing it.
    assert learner_reward_std(1.0) < 0.5 * learner_reward_std(0.0)


def test_ppo_rollouts_within_an_iteration_each_update_the_policy(tmp_path):
    from gym_trairl.learners.learner import Learner

    config = get_config("smoke", learner_steps_per_iteration=256, learner_rollout_steps=64)
    learner = Learner(TARGET, config, seed=0, reward_fn=lambda s: s[:, 8])
    states = learner.collect()
    assert states.shape == (256, 17)
    assert learner.model._n_updates == 3 * config.learner_kwargs["n_epochs"]
    learner.update()
    assert learner.model._n_updates == 4 * config.learner_kwargs["n_epochs"]
    assert learner.env_steps == 256
    learner.close()
    with pytest.raises(ValueError, match="multiple of learner_rollout_steps, got 256 and 100"):
        Learner(TARGET, config.replace(learner_rollout_steps=100), 0, lambda s: s[:, 0])


def test_background_states_replace_the_configured_share_of_learner_states(tmp_path):
    config = get_config("smoke", iterations=1, background_share=0.25, background_scale=10.0)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    states = torch.zeros(400, 17)
    out = trainer._with_background(states, 0)
    changed = (out != 0).any(dim=1)
    assert int(changed.sum()) == 100  # 25% of the rows, each with at least one coordinate
    assert out.abs().max() <= 10.0 and out[changed].abs().max() > 5.0
    assert torch.equal(states, torch.zeros(400, 17))  # the input is not modified
    with pytest.raises(ValueError, match=r"background_share must be in \[0, 1\), got 1.5"):
        get_config("smoke", background_share=1.5)


def test_the_support_penalty_comes_from_the_experts_states_alone(tmp_path):
    config = get_config("smoke", iterations=1, support_penalty=0.5, support_margin=2.0)
    sources = fake_sources()
    trainer = TraIRLTrainer(sources, config, tmp_path / "run", seed=0)
    expert = np.concatenate([s.expert_states for s in sources])
    model = trainer.export()
    assert model.has_support_penalty
    np.testing.assert_allclose(
        model.tensors["support.low"], expert.min(0) - 2.0 * trainer.obs_std, rtol=1e-6
    )
    assert model.support_penalty(expert).max() == 0.0  # no expert state is penalized
    far = expert[:1].copy()
    far[0, 3] = expert[:, 3].max() + 2.0 * trainer.obs_std[3] + 1.5 * trainer.obs_std[3]
    assert model.support_penalty(far[0]) == pytest.approx(0.5 * 1.5, rel=1e-5)
    assert (
        not TraIRLTrainer(sources, get_config("smoke"), tmp_path / "b").export().has_support_penalty
    )
    with pytest.raises(ValueError, match="support_penalty and support_margin must be non-neg"):
        get_config("smoke", support_penalty=-1.0)


def test_expert_anchored_background_states_move_expert_states_out_of_their_range(tmp_path):
    config = get_config(
        "smoke",
        iterations=1,
        background_share=0.5,
        background_scale=10.0,
        background_min=3.0,
        background_anchor="expert",
    )
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    learner = torch.full((400, 17), 100.0)  # far from any expert state
    out = trainer._with_background(learner, 1)
    replaced = (out != 100.0).all(dim=1)
    assert int(replaced.sum()) == 200  # every coordinate of a row is the expert's or redrawn
    expert = trainer.expert[1]
    rows = out[replaced]
    in_expert_range = (rows >= expert.min(0).values) & (rows <= expert.max(0).values)
    redrawn = ~in_expert_range
    assert redrawn.any(dim=1).all() and in_expert_range.sum(dim=1).min() >= 17 - 8
    assert rows[redrawn].abs().min() >= 3.0 and rows.abs().max() <= 10.0
    with pytest.raises(ValueError, match="background_min must be in"):
        get_config("smoke", background_min=10.0, background_scale=10.0)
    with pytest.raises(ValueError, match="background_anchor must be one of"):
        get_config("smoke", background_anchor="target")


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_background_states_reach_the_vae_critic_and_reward(tmp_path, monkeypatch, share):
    config = get_config("smoke", iterations=1, background_share=share, background_scale=50.0)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    # Learner states well inside +-3 expert stds; background coordinates reach +-50.
    latest = [torch.zeros(512, 17) for _ in trainer.sources]
    for buf, states in zip(trainer.learner_states, latest, strict=True):
        buf.append(states)
    buffers = [torch.cat(list(b)) for b in trainer.learner_states]
    seen: list[float] = []
    forward = trainer.encoder.forward

    def spy(states):
        seen.append(states.abs().max().item())
        return forward(states)

    monkeypatch.setattr(trainer.encoder, "forward", spy)
    updates = {
        "vae": lambda: trainer._update_vae(buffers, 1),
        "critic": lambda: trainer._update_critic(buffers, 1),
        "reward": lambda: trainer._update_reward(latest),
    }
    for phase, update in updates.items():
        seen.clear()
        update()
        assert seen, phase
        assert (max(seen) > 10.0) == (share > 0), (phase, max(seen))


def test_the_reward_file_averages_the_last_iterations_parameters(tmp_path):
    config = get_config("smoke", iterations=4, reward_average_iterations=3)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    seen = []
    for k in range(1, 5):
        trainer.train(progress=False, stop_after=k)
        seen.append(
            {n: t.clone() for n, t in trainer.reward.state_dict().items()}
            | {f"enc.{n}": t.clone() for n, t in trainer.encoder.state_dict().items()}
        )
    assert trainer.averaged_count == 3
    for name in seen[-1]:
        key, sub = ("encoder", name[4:]) if name.startswith("enc.") else ("reward", name)
        mean = torch.stack([s[name].float() for s in seen[1:]]).mean(0)
        torch.testing.assert_close(trainer.averaged[key][sub].float(), mean)
    states = np.random.default_rng(1).normal(size=(64, 17))
    saved = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert saved.config["training"]["averaged_iterations"] == 3
    encoder, reward = trainer._averaged_modules()
    averaged = trainer._reward_file(encoder, reward, {}, expert_sample=False)
    np.testing.assert_allclose(saved(states), averaged(states), rtol=1e-5, atol=1e-6)
    last = trainer.export(expert_sample=False)  # what the learners train on: the current one
    assert not np.allclose(saved(states), last(states))


def test_the_average_survives_a_resume_and_is_refused_where_it_cannot_apply(tmp_path):
    config = get_config("smoke", iterations=4, reward_average_iterations=3)
    TraIRLTrainer(fake_sources(), config, tmp_path / "run").train(progress=False, stop_after=3)
    resumed = TraIRLTrainer(fake_sources(), config, tmp_path / "run", resume=True)
    assert resumed.averaged_count == 2
    resumed.train(progress=False)
    assert resumed.averaged_count == 3
    with pytest.raises(ValueError, match=r"reward_average_iterations must be in \[0, iterations\]"):
        get_config("smoke", iterations=4, reward_average_iterations=5)
    from gym_trairl.baselines.rime import RIMETrainer

    with pytest.raises(ValueError, match="exports networks of its own"):
        RIMETrainer(fake_sources(), config, tmp_path / "rime")


def _rated(trainer, ratings):
    """Make the trainer's reward_keep_best_every ratings return ``ratings`` (per rating, a
    mean true return per source) instead of running episodes; other calls go through."""
    real, queue = trainer.learners.call, iter(ratings)

    def call(name, *args):
        if name == "evaluate" and args[0][0][1] >= trainer.KEEP_BEST_SEED_OFFSET:
            return [{"mean": m} for m in next(queue)]
        return real(name, *args)

    trainer.learners.call = call


def test_the_reward_file_is_the_best_rated_iteration_s_and_survives_a_resume(tmp_path):
    """reward_keep_best_every: every such iteration and the last are rated by the source
    learners' true return (mean over the sources); the best-rated iteration's reward is the
    run's reward file, its ratings in kept_reward.json and log.csv; a resumed run keeps the
    choice; bad values are refused."""
    config = get_config("smoke", iterations=4, reward_keep_best_every=2)
    first = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    _rated(first, [(5.0, 1.0)])
    first.train(progress=False, stop_after=3)
    kept = first.kept_reward
    assert first.kept_iteration == 2 and kept.config["training"]["iterations_done"] == 2
    resumed = TraIRLTrainer(fake_sources(), config, tmp_path / "run", resume=True)
    assert resumed.kept_iteration == 2 and [r["rating"] for r in resumed.reward_ratings] == [3.0]
    _rated(resumed, [(1.0, 2.0)])  # the last iteration's rating, 1.5, is lower
    resumed.train(progress=False)
    saved = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert saved.config["training"]["iterations_done"] == 2
    states = np.random.default_rng(1).normal(size=(64, 17))
    np.testing.assert_allclose(saved(states), kept(states), rtol=1e-6)
    assert not np.allclose(saved(states), resumed.export()(states))  # not the last one
    record = json.loads((tmp_path / "run" / "kept_reward.json").read_text())
    assert record["iteration"] == 2 and [r["rating"] for r in record["ratings"]] == [3.0, 1.5]
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    column = log[0].split(",").index("source_rating")
    assert [row.split(",")[column] for row in log[1:]] == ["", "3.0", "", "1.5"]
    with pytest.raises(ValueError, match="reward_keep_best_every must be >= 0"):
        get_config("smoke", reward_keep_best_every=-1)
    with pytest.raises(ValueError, match="each choose the run's reward file"):
        get_config("smoke", iterations=4, reward_keep_best_every=2, reward_average_iterations=2)


def test_source_learners_start_from_their_experts_cloned_actions(tmp_path):
    """learner_bc_steps: each source learner's policy starts at its expert's actions (a
    constant per source here), before the first iteration; sources with states alone, a
    SAC learner and a transfer are refused."""
    import dataclasses

    sources = [
        dataclasses.replace(s, expert_state_actions=(s.expert_states, np.full((400, 6), a)))
        for s, a in zip(fake_sources(), (0.5, -0.5), strict=True)
    ]
    config = get_config("smoke", iterations=1, learner_bc_steps=200)
    trainer = TraIRLTrainer(sources, config, tmp_path / "run", seed=0)
    for learner, a in zip(trainer.learners, (0.5, -0.5), strict=True):
        acted = np.stack([learner.act(s) for s in sources[0].expert_states[:50]])
        assert abs(acted.mean() - a) < 0.05 and np.abs(acted - a).max() < 0.25, acted
    trainer.train(progress=False)
    with pytest.raises(ValueError, match="have expert states only"):
        TraIRLTrainer(fake_sources(), config, tmp_path / "other")
    with pytest.raises(ValueError, match="learner_bc_steps .* needs learner='PPO'"):
        get_config("smoke", learner="SAC", learner_bc_steps=1)
    with pytest.raises(ValueError, match="learner_bc_steps must be >= 0"):
        get_config("smoke", learner_bc_steps=-1)
    with pytest.raises(ValueError, match="a transfer's target has none"):
        transfer(TARGET, None, config, tmp_path / "t", progress=False)


@pytest.mark.parametrize("output", ["clip", "tanh"])
def test_a_reward_ensemble_is_one_reward_file_that_averages_its_members(tmp_path, output):
    """reward_ensemble: the members train side by side from their own initializations; the
    reward file (one MLP, the members stacked) computes the ensemble's reward, the mean of
    the members before the output; the source model keeps every member; baselines refuse."""
    from gym_trairl.irl.networks import RewardEnsemble
    from gym_trairl.irl.source_model import SourceModel

    config = get_config("smoke", iterations=2, reward_ensemble=3, reward_output=output)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run", seed=0)
    before = [[p.detach().clone() for p in m.parameters()] for m in trainer.reward.members]
    trainer.train(progress=False)
    assert isinstance(trainer.reward, RewardEnsemble) and len(trainer.reward.members) == 3
    moved = [
        any(not torch.equal(a, b) for a, b in zip(old, m.parameters(), strict=True))
        for old, m in zip(before, trainer.reward.members, strict=True)
    ]
    assert all(moved)  # every member learns
    z = torch.randn(64, trainer.latent)
    with torch.no_grad():
        pre = torch.stack([m.net(z).squeeze(-1) for m in trainer.reward.members]).mean(0)
        expected = pre.clamp(-10, 10) if output == "clip" else torch.tanh(pre)
        np.testing.assert_allclose(trainer.reward(z).numpy(), expected.numpy(), atol=1e-6)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert model.config["reward"]["ensemble"] == 3
    states = fake_sources()[0].expert_states[:64]
    with torch.no_grad():
        z = trainer.encoder(trainer._tensor(states))[0]
        np.testing.assert_allclose(model(states), trainer.reward(z).numpy(), atol=1e-4)
    source = SourceModel.load(tmp_path / "run" / "source_model.safetensors")
    assert isinstance(source.reward, RewardEnsemble)
    with pytest.raises(ValueError, match="reward_ensemble must be >= 1"):
        get_config("smoke", reward_ensemble=0)
    from gym_trairl.baselines.rime import RIMETrainer

    with pytest.raises(ValueError, match="reward_ensemble averages TraIRL's reward nets"):
        RIMETrainer(fake_sources(), get_config("smoke", reward_ensemble=2), tmp_path / "r")


def test_fresh_learners_train_beside_the_sources_and_start_afresh(tmp_path):
    """learner_fresh_every: a fresh learner per source after the sources' own; its states
    join its source's, it starts afresh every N iterations but the last, and it resumes."""
    sources = fake_sources()
    config = get_config("smoke", iterations=5, learner_fresh_every=2)
    trainer = TraIRLTrainer(sources, config, tmp_path / "run")
    steps = trainer.config.learner_steps_per_iteration
    first = list(trainer.learners)
    assert len(first) == 4 and trainer.fresh_learners == 2
    assert [lrn.seed for lrn in first[2:]] == [500, 501]
    assert trainer.learners.labels[2] == f"the fresh learner beside source 0 ({REAR})"
    trainer.train(progress=False, stop_after=2)  # after iteration 2: the fresh ones start over
    assert trainer.learners[0] is first[0] and trainer.learners[1] is first[1]
    assert all(trainer.learners[k] is not first[k] for k in (2, 3))
    assert [lrn.env_steps for lrn in trainer.learners] == [2 * steps, 2 * steps, 0, 0]
    assert [len(rows) for rows in trainer.learner_states[0]] == [2 * steps, 2 * steps]
    assert {"true_return/fresh0", "true_return/fresh1"} <= set(trainer.history[-1])
    resumed = TraIRLTrainer(sources, config, tmp_path / "run", resume=True)
    assert [lrn.env_steps for lrn in resumed.learners] == [2 * steps, 2 * steps, 0, 0]
    resumed.train(progress=False)  # iteration 4 starts them over; the last (5) does not
    assert [lrn.env_steps for lrn in resumed.learners] == [5 * steps] * 2 + [steps] * 2
    evaluations = json.loads((tmp_path / "run" / "fresh_evaluation.json").read_text())
    assert set(evaluations) == {REAR, FRONT}
    with pytest.raises(ValueError, match="learner_fresh_every must be >= 0"):
        get_config("smoke", learner_fresh_every=-1)
    with pytest.raises(ValueError, match="set one of them to 0"):
        get_config("smoke", learner_fresh_every=2, learner_reinit_every=2)
    from gym_trairl.baselines.rime import RIMETrainer

    with pytest.raises(ValueError, match="learner_fresh_every mixes a fresh learner's states"):
        RIMETrainer(sources, config, tmp_path / "rime")


def test_an_existing_run_needs_resume(tmp_path):
    config = get_config("smoke", iterations=1)
    TraIRLTrainer(fake_sources(), config, tmp_path / "run").train(progress=False)
    with pytest.raises(FileExistsError, match="--resume"):
        TraIRLTrainer(fake_sources(), config, tmp_path / "run")


def test_bad_sources_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="at least one source"):
        TraIRLTrainer([], get_config("smoke"), tmp_path)
    rng = np.random.default_rng(0)
    mixed = [
        SourceTask(REAR, rng.normal(size=(10, 17))),
        SourceTask(FRONT, rng.normal(size=(10, 27))),
    ]
    with pytest.raises(ValueError, match="one d for all"):
        TraIRLTrainer(mixed, get_config("smoke"), tmp_path)


def test_demonstrations_of_another_task_are_rejected(tmp_path, monkeypatch):
    from gym_trairl.experts.demonstrations import collect_demonstrations

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    collect_demonstrations(FRONT, episodes=1, expert=lambda obs: np.zeros(6, dtype=np.float32))
    with pytest.raises(ValueError, match="recorded in 'TraIRLHalfCheetah-FrontDisabled-v0'"):
        SourceTask.from_demonstrations(REAR, "trairl/halfcheetah-frontdisabled-expert-v0")


@pytest.mark.slow
def test_a_killed_run_resumes_and_completes(tmp_path, monkeypatch):
    from gym_trairl.experts.demonstrations import collect_demonstrations

    datasets = tmp_path / "datasets"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets))
    rng = np.random.default_rng(0)
    for env_id in (REAR, FRONT):
        collect_demonstrations(
            env_id, episodes=1, expert=lambda obs: rng.uniform(-1, 1, 6).astype(np.float32)
        )
    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "gym_trairl.cli",
        "train",
        REAR,
        FRONT,
        "--preset",
        "smoke",
        "--iterations",
        "8",
        "--run-dir",
        str(run),
        "--no-progress",
        "--workers",  # a killed learner worker: tests/test_learner_workers.py
        "1",
    ]
    env = {**os.environ, "MINARI_DATASETS_PATH": str(datasets)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    latest = run / "checkpoint" / "latest.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if latest.exists() and json.loads(latest.read_text())["iteration"] >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = json.loads(latest.read_text())["iteration"]
    assert 2 <= done < 8, "the run should have been killed part-way"
    assert not (run / "reward.safetensors").exists()
    out = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(latest.read_text())["iteration"] == 8
    model = RewardModel.load(run / "reward.safetensors")
    assert model.config["training"]["iterations_done"] == 8
    import csv

    rows = list(csv.DictReader((run / "log.csv").open()))
    assert [int(r["iteration"]) for r in rows] == list(range(1, 9))
    # The time spent writing checkpoints is recorded in them, apart from the wall time.
    state = json.loads((run / "checkpoint" / "iter00008" / "state.json").read_text())
    assert state["checkpoint_time"] > 0 and state["wall_time"] > 0


# -- transfer ---------------------------------------------------------------------------------


def test_transfer_trains_on_the_learned_reward_and_evaluates_on_the_true_one(
    tmp_path, cheetah_reward_file
):
    config = get_config("smoke", transfer_steps=512)
    evaluation, record = transfer(
        TARGET, cheetah_reward_file, config, tmp_path / "t", seed=0, progress=False
    )
    assert len(evaluation.returns) == config.eval_episodes and record["env_steps"] == 512
    saved = json.loads((tmp_path / "t" / "result.json").read_text())
    assert saved["evaluation"]["mean"] == pytest.approx(evaluation.mean)
    again, _ = transfer(
        TARGET, cheetah_reward_file, config, tmp_path / "t", resume=True, progress=False
    )
    assert again.mean == pytest.approx(evaluation.mean)
    # The trained policy, as a numpy policy file, has the evaluated return.
    from gym_trairl.evaluation import evaluate
    from gym_trairl.experts.policy import ExpertPolicy

    policy = ExpertPolicy.load(tmp_path / "t" / "policy.safetensors")
    assert policy.metadata["trained_on"] == "learned reward"
    replay = evaluate(TARGET, policy, episodes=config.eval_episodes, seed=0)
    np.testing.assert_allclose(replay.returns, evaluation.returns, rtol=1e-4, atol=1e-3)


def test_transfer_candidates_keep_the_learner_its_own_reward_rates_highest(
    tmp_path, cheetah_reward_file, capsys
):
    from gym_trairl.cli import main

    # 1,024 steps: each candidate finishes one 1,000-step episode to be ranked by.
    run = tmp_path / "t"
    argv = ["transfer", TARGET, "--reward", str(cheetah_reward_file), "--preset", "smoke"]
    argv += ["--run-dir", str(run), "--seed", "3", "--steps", "1024", "--candidates", "2"]
    assert main([*argv, "--no-progress"]) == 0
    assert capsys.readouterr().out.count("(kept)") == 1
    record = json.loads((run / "result.json").read_text())
    candidates = record["candidates"]
    assert [c["seed"] for c in candidates] == [3, 1003]
    scores = [c["own_reward_return"]["mean"] for c in candidates]
    assert all(c["own_reward_return"]["episodes"] == 5 for c in candidates)
    assert record["chosen_candidate"] == int(np.argmax(scores))
    chosen = run / f"candidate{record['chosen_candidate']}"
    assert record["evaluation"] == json.loads((chosen / "result.json").read_text())["evaluation"]
    assert (run / "policy.safetensors").read_bytes() == (chosen / "policy.safetensors").read_bytes()
    config = get_config("smoke", transfer_steps=1024, transfer_candidates=2)
    with pytest.raises(FileExistsError):
        transfer(TARGET, cheetah_reward_file, config, run, seed=3, progress=False)


def test_a_transfer_keeps_the_policy_its_own_reward_rates_best(tmp_path, cheetah_reward_file):
    """transfer_keep_best_every: the policy rated best on the learner's own reward among
    the ratings (every 2 of 4 iterations) is the one saved and evaluated, and a resumed run
    restores the ratings and the kept policy from its checkpoint."""
    import shutil

    from gym_trairl.experts import load_expert
    from gym_trairl.irl.transfer import own_reward_return

    config = get_config("smoke", transfer_steps=1024, transfer_keep_best_every=2)
    run = tmp_path / "t"
    _, record = transfer(TARGET, cheetah_reward_file, config, run, seed=1, progress=False)
    kept = record["kept_policy"]
    assert [r["iteration"] for r in kept["rated"]] == [2, 4]
    scores = [r["own_reward_mean"] for r in kept["rated"]]
    best = max(range(2), key=lambda i: (scores[i], i))
    assert kept["iteration"] == kept["rated"][best]["iteration"]
    # the saved policy is the kept one: its own-reward return is the kept rating
    again = own_reward_return(
        TARGET, RewardModel.load(cheetah_reward_file), config, run / "policy.safetensors", seed=1
    )
    assert again["mean"] == pytest.approx(scores[best], rel=1e-6)
    assert record["own_reward_return"]["mean"] == pytest.approx(scores[best], rel=1e-6)
    assert load_expert(run / "policy.safetensors").metadata["trained_on"] == "learned reward"
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    (copy / "result.json").unlink()
    (copy / "policy.safetensors").unlink()
    _, resumed = transfer(
        TARGET, cheetah_reward_file, config, copy, seed=1, resume=True, progress=False
    )
    assert resumed["kept_policy"] == kept and resumed["evaluation"] == record["evaluation"]
    obs = np.random.default_rng(0).normal(size=(8, 17))
    a, b = (load_expert(r / "policy.safetensors") for r in (run, copy))
    np.testing.assert_array_equal([a(o) for o in obs], [b(o) for o in obs])
    with pytest.raises(ValueError, match="transfer_keep_best_every must be >= 0"):
        get_config("smoke", transfer_keep_best_every=-1)


def test_the_oracles_own_returns_are_its_monitored_true_returns(tmp_path):
    import csv

    config = get_config("smoke", transfer_steps=2048)
    _, record = transfer(TARGET, None, config, tmp_path / "o", seed=0, progress=False)
    rows = list(
        csv.reader((tmp_path / "o" / "learner" / "monitor.csv").read_text().splitlines()[2:])
    )
    np.testing.assert_allclose(
        record["learner_returns"]["returns"], [float(r[0]) for r in rows], atol=1e-3
    )


def test_own_reward_return_is_the_policys_return_on_the_reward_it_trained_on(
    tmp_path, cheetah_reward_file
):
    from gym_trairl.evaluation import EVAL_SEED_OFFSET, evaluate
    from gym_trairl.experts import load_expert
    from gym_trairl.irl.config import CANDIDATE_SELECTION_SEED_OFFSET
    from gym_trairl.irl.transfer import own_reward_return

    config = get_config("smoke", transfer_steps=512)
    _, record = transfer(TARGET, None, config, tmp_path / "o", seed=2, progress=False)
    policy = tmp_path / "o" / "policy.safetensors"
    # The oracle's own reward is the true reward: its evaluation at the selection seeds.
    seeds = CANDIDATE_SELECTION_SEED_OFFSET - EVAL_SEED_OFFSET + 2
    true = evaluate(TARGET, load_expert(policy), episodes=5, seed=seeds)
    np.testing.assert_allclose(record["own_reward_return"]["returns"], true.returns)
    # On a learned reward: the learned reward of every state reached, summed.
    model = RewardModel.load(cheetah_reward_file)
    env = AbstractRewardWrapper(gym.make(TARGET), model)
    obs, _ = env.reset(seed=CANDIDATE_SELECTION_SEED_OFFSET + 2)
    total, done, actor = 0.0, False, load_expert(policy)
    while not done:
        obs, reward, terminated, truncated, _ = env.step(actor(obs))
        total, done = total + reward, terminated or truncated
    learned = own_reward_return(TARGET, model, config, policy, seed=2, episodes=1)
    assert learned["returns"][0] == pytest.approx(total, rel=1e-6)
    # A finished run's record without the field gets it on its next read.
    saved = json.loads((tmp_path / "o" / "result.json").read_text())
    del saved["own_reward_return"]
    (tmp_path / "o" / "result.json").write_text(json.dumps(saved))
    _, again = transfer(TARGET, None, config, tmp_path / "o", seed=2, resume=True, progress=False)
    assert again["own_reward_return"] == record["own_reward_return"]


def test_choose_candidate_takes_the_highest_own_return_and_refuses_records_without_one():
    from gym_trairl.irl.transfer import choose_candidate

    records = [{"own_reward_return": {"mean": m}} for m in (1.0, 3.0, 3.0, -2.0)]
    assert choose_candidate(records) == 1  # the first of a tie
    with pytest.raises(ValueError, match="at least one"):
        choose_candidate([])
    with pytest.raises(ValueError, match="record 1 has no own_reward_return"):
        choose_candidate([records[0], {"own_reward_return": {"mean": None}}])
    with pytest.raises(ValueError, match="transfer_candidates must be positive"):
        get_config("smoke", transfer_candidates=0)


def test_transfer_rejects_a_reward_of_another_domain(tmp_path, cheetah_reward_file):
    with pytest.raises(ValueError, match=r"shape \(17,\)"):
        transfer("TraIRLAnt-Legs13Disabled-v0", cheetah_reward_file, get_config("smoke"), tmp_path)


def test_a_shared_decoder_is_one_module_that_every_source_trains(tmp_path):
    config = get_config("smoke", iterations=1, shared_decoder=True)
    trainer = TraIRLTrainer(fake_sources(), config, tmp_path / "run")
    assert trainer.decoders[0] is trainer.decoders[1]
    before = [p.detach().clone() for p in trainer.decoders[0].parameters()]
    trainer.train(progress=False)
    assert any(
        not torch.equal(a, b) for a, b in zip(before, trainer.decoders[1].parameters(), strict=True)
    )
    resumed = TraIRLTrainer(fake_sources(), config, tmp_path / "run", resume=True)
    assert resumed.decoders[0] is resumed.decoders[1]
    for a, b in zip(
        trainer.decoders[0].parameters(), resumed.decoders[1].parameters(), strict=True
    ):
        assert torch.equal(a, b)


def test_domain_values_apply_to_their_domain_only():
    cpu = get_config("cpu")
    ant = cpu.for_task("TraIRLAnt-Legs12Disabled-v0")
    assert (
        ant.iterations,
        ant.transfer_steps,
        ant.transfer_keep_best_every,
        ant.learner_termination,
    ) == (250, 2_000_000, 25, "offset")
    assert cpu.for_task("TraIRLHalfCheetah-RearDisabled-v0") == cpu
    assert cpu.for_task("Hopper-v5") == cpu and ant.for_task("TraIRLAnt-NoDisability-v0") == ant
    assert TraIRLConfig.from_dict(ant.to_dict()) == ant
    with pytest.raises(ValueError, match="not TraIRLConfig fields"):
        get_config("cpu", domain_values={"Ant": {"iteratons": 3}})


def test_ignored_terminations_reach_the_time_limit_and_keep_the_env_terminations_in_info():
    import gymnasium as gym

    from gym_trairl.learners.learner import IgnoreTermination

    env = IgnoreTermination(gym.make("TraIRLAnt-NoDisability-v0", max_episode_steps=60))
    env.reset(seed=0)
    env.unwrapped.data.qpos[2] = 3.0  # far above the healthy torso height
    steps, flagged = 0, False
    while True:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        flagged |= info.get("terminated_by_env", False)
        assert not terminated
        if truncated:
            break
    assert steps == 60 and flagged
    env.close()


def test_a_learner_that_ignores_terminations_wraps_its_env(tmp_path):
    from gym_trairl.learners.learner import IgnoreTermination, Learner

    config = get_config("smoke", learner_termination="ignore")
    learner = Learner("TraIRLAnt-NoDisability-v0", config, seed=0, reward_fn=None)
    assert isinstance(learner.recorders[0].env.env, IgnoreTermination)
    plain = Learner("TraIRLAnt-NoDisability-v0", get_config("smoke"), seed=0, reward_fn=None)
    assert not isinstance(plain.recorders[0].env.env, IgnoreTermination)
    learner.close()
    plain.close()


def test_the_assistive_domain_uses_the_papers_feeding_sawyer_column():
    feeding = get_config("paper").for_task("TraIRLFeeding-Static-v0")
    assert (feeding.latent_size, feeding.encoder_hidden) == (4, (16, 16))
    assert feeding.decoder_hidden == (16, 16, 16)
    # cpu keeps the paper's critic, reward and learning rates, and the package's VAE.
    cpu = get_config("cpu").for_task("TraIRLFeeding-Static-v0")
    assert (cpu.latent_size, cpu.encoder_hidden) == (10, (32, 32, 32))
    assert (cpu.iterations, cpu.transfer_steps) == (150, 600_000)
    for config in (feeding, cpu):
        assert config.critic_hidden == (16, 16)
        assert config.lr == config.reward_lr == 5e-4
    assert get_config("paper").for_task("TraIRLAnt-Legs12Disabled-v0") == PAPER


def test_every_preset_survives_a_json_round_trip():
    import json

    for preset in PRESETS.values():
        assert TraIRLConfig.from_dict(json.loads(json.dumps(preset.to_dict()))) == preset


class _GoalWhenMovingForward(__import__("gymnasium").Wrapper):
    """HalfCheetah reporting ``goal_reached`` when its forward velocity is positive."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "goal_reached": bool(obs[8] > 0)}


def _goal_env():
    import gymnasium as gym

    return _GoalWhenMovingForward(gym.make(TARGET))


@pytest.mark.parametrize("learner", ["PPO", "SAC"])
def test_the_goal_bonus_adds_c_to_the_learned_reward_of_goal_transitions(learner):
    from gym_trairl.learners.learner import Learner

    config = get_config(
        "smoke",
        learner=learner,
        learner_kwargs={} if learner == "SAC" else get_config("smoke").learner_kwargs,
        learner_normalize_reward=False,
        learner_rollout_steps=None if learner == "SAC" else 128,
    )
    lrn = Learner(_goal_env, config, seed=0, reward_fn=lambda s: np.zeros(len(s)), goal_bonus=2.5)
    states = lrn.collect_rollout()
    goals = lrn.recorders[0].last_goals
    assert goals.shape == (len(states),) and 0 < goals.sum() < len(goals)
    np.testing.assert_array_equal(goals, states[:, 8] > 0)
    lrn.update()
    if learner == "PPO":
        stored = lrn.model.rollout_buffer.rewards.reshape(-1)
    else:
        stored = lrn.model.replay_buffer.rewards[: len(states), 0]
    np.testing.assert_allclose(stored, 2.5 * goals)
    lrn.close()


def test_the_goal_bonus_needs_a_learned_reward_and_an_env_that_reports_goals():
    from gym_trairl.learners.learner import Learner

    config = get_config("smoke")
    with pytest.raises(ValueError, match="oracle"):
        Learner(_goal_env, config, seed=0, reward_fn=None, goal_bonus=1.0)
    lrn = Learner(TARGET, config, seed=0, reward_fn=lambda s: s[:, 8], goal_bonus=1.0)
    with pytest.raises(ValueError, match=r"info\['goal_reached'\]"):
        lrn.collect_rollout()
    lrn.close()
    with pytest.raises(ValueError, match="goal_bonus must be"):
        get_config("smoke", goal_bonus=-1.0)
    for preset in ("paper", "cpu"):
        assert get_config(preset).for_task("TraIRLScratchItch-Static-v0").goal_bonus > 0
        assert get_config(preset).for_task(TARGET).goal_bonus == 0


def test_a_centred_reward_loses_its_running_mean_before_the_ppo_update(tmp_path):
    from gym_trairl.learners.learner import Learner

    config = get_config("smoke", learner_normalize_reward=False, learner_rollout_steps=128)

    def reward(s):  # a large constant and a small difference between states
        return 5.0 + 0.01 * s[:, 8]

    lrn = Learner(TARGET, config, seed=0, reward_fn=reward, center_reward=True)
    states = lrn.collect_rollout()
    lrn.update()
    stored = lrn.model.rollout_buffer.rewards.reshape(-1)
    raw = reward(states)
    np.testing.assert_allclose(lrn.reward_rms.mean, raw.mean(), rtol=1e-3)
    np.testing.assert_allclose(stored, raw - lrn.reward_rms.mean, atol=1e-4)
    assert abs(stored.mean()) < 1e-3 and np.std(stored) > 0
    lrn.save(tmp_path / "lrn")
    other = Learner(TARGET, config, seed=0, reward_fn=reward, center_reward=True)
    other.load(tmp_path / "lrn")
    assert other.reward_rms.mean == pytest.approx(lrn.reward_rms.mean)
    assert other.reward_rms.count == pytest.approx(lrn.reward_rms.count)
    lrn.close()
    other.close()
    with pytest.raises(ValueError, match="reward_fn"):
        Learner(TARGET, config, seed=0, reward_fn=None, center_reward=True)
    with pytest.raises(ValueError, match="transfer_center_reward needs"):
        get_config("smoke", transfer_center_reward=True, learner_termination="offset")
    ant = get_config("cpu", transfer_center_reward=True)
    assert ant.for_task(TARGET).transfer_center_reward
    with pytest.raises(ValueError, match="transfer_center_reward needs"):
        ant.for_task("TraIRLAnt-Legs13Disabled-v0")  # the cpu preset's Ant: "offset"


def test_an_overridden_field_replaces_the_domains_own_value():
    ant = "TraIRLAnt-Legs13Disabled-v0"
    assert get_config("cpu").for_task(ant).learner_termination == "offset"
    assert get_config("cpu", learner_termination="env").for_task(ant).learner_termination == "env"
    shaped = get_config("cpu", goal_bonus=0.0).for_task("TraIRLScratchItch-Static-v0")
    assert shaped.goal_bonus == 0.0 and shaped.latent_size == 10
    assert get_config("cpu", iterations=3).for_task(ant).iterations == 3


def test_the_offset_termination_shifts_the_learned_reward_by_its_lower_bound():
    from gym_trairl.learners.learner import IgnoreTermination, Learner, reward_lower_bound
    from tests.conftest import make_reward_model

    clipped, _, _ = make_reward_model(output="clip")
    bounded, _, _ = make_reward_model(output="tanh")
    assert reward_lower_bound(clipped) == -0.05 and reward_lower_bound(bounded) == -1.0
    config = get_config("smoke", learner_termination="offset")
    lrn = Learner(TARGET, config, seed=0, reward_fn=clipped)
    assert not isinstance(lrn.recorders[0].env.env, IgnoreTermination)
    states = np.random.default_rng(0).normal(size=(6, 17))
    np.testing.assert_allclose(lrn._scaled(states), clipped(states) + 0.05)
    assert np.all(lrn._scaled(states) >= 0)
    lrn.close()
    # Without a lower bound (AIRL-ME's, I2L's, SFM's identity output): minus the reward's
    # minimum on random actions' states, drawn by the learner when it meets such a reward.
    from gym_trairl.learners.learner import alive_offset, needs_offset_states, random_action_states

    identity = make_reward_model(output="identity")[0]
    assert reward_lower_bound(identity) is None
    unbounded = lambda s: identity(s) - 5.0  # noqa: E731  (below zero on random states)
    assert needs_offset_states(config, unbounded) and not needs_offset_states(config, bounded)
    assert not needs_offset_states(config, None)  # the oracle's true reward is not shifted
    full = random_action_states(TARGET)
    lrn = Learner(TARGET, config, seed=0, reward_fn=unbounded)
    assert lrn.alive_offset == pytest.approx(-float(np.min(unbounded(full))))
    assert lrn.alive_offset > 0 and np.all(lrn._scaled(full) >= -1e-9)
    lrn.close()
    lrn = Learner(TARGET, config, seed=0, reward_fn=bounded)
    assert lrn._offset_states is None and lrn.alive_offset == 1.0
    lrn.set_reward(unbounded)  # states drawn only now
    assert len(lrn._offset_states) == len(full) and lrn.alive_offset > 0
    lrn.close()
    with pytest.raises(ValueError, match="an unbounded reward needs the states of random"):
        alive_offset(unbounded, config, None)


def test_the_quantile_offset_lifts_all_but_that_share_of_random_states_to_zero():
    from gym_trairl.learners.learner import (
        OFFSET_STATES_STEPS,
        Learner,
        alive_offset,
        random_action_states,
    )
    from tests.conftest import make_reward_model

    reward = make_reward_model(output="identity")[0]  # unbounded: the quantile needs no bound
    config = get_config("smoke", learner_termination="offset", offset_quantile=0.1)
    states = random_action_states(TARGET, steps=300)
    assert states.shape == (300, 17)
    np.testing.assert_array_equal(states, random_action_states(TARGET, steps=300))
    offset = alive_offset(reward, config, states)
    lifted = reward(states) + offset
    assert np.mean(lifted < -1e-9) <= 0.1 + 1e-9
    assert offset == max(0.0, -float(np.quantile(reward(states), 0.1)))
    # Never negative: a reward already above zero on random states is left as it is.
    assert alive_offset(lambda s: np.ones(len(s)), config, states) == 0.0
    with pytest.raises(ValueError, match="random actions"):
        alive_offset(reward, config, None)
    # The learner draws its own states (the same seeded ones) and recomputes on a new reward.
    lrn = Learner(TARGET, config, seed=3, reward_fn=reward)
    assert len(lrn._offset_states) == OFFSET_STATES_STEPS
    full = random_action_states(TARGET)
    assert lrn.alive_offset == pytest.approx(alive_offset(reward, config, full))
    lower = lambda s: reward(s) - 10.0  # noqa: E731
    lrn.set_reward(lower)
    assert lrn.alive_offset == pytest.approx(10.0 - np.quantile(reward(full), 0.1))
    assert lrn.alive_offset > 0
    lrn.close()
    with pytest.raises(ValueError, match="offset_quantile must be None or in"):
        get_config("smoke", offset_quantile=1.0)


class _FallsEveryFiveSteps(gym.Env):
    """Terminates after 5 steps, whatever the actions: a learner's every episode ends early."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(3, np.float32), {}

    def step(self, action):
        self._t += 1
        return np.full(3, 0.1 * self._t, np.float32), 0.0, self._t == 5, False, {}


def test_the_termination_penalty_is_the_offset_less_a_constant_per_episode():
    from gym_trairl.learners.learner import Learner, alive_offset, termination_penalty
    from tests.conftest import make_reward_model

    clipped = make_reward_model(output="clip")[0]  # lower bound -0.05
    config = get_config("smoke", learner_termination="penalty")
    gamma = config.learner_kwargs["gamma"]
    assert alive_offset(clipped, config) == 0.0
    assert termination_penalty(clipped, config) == pytest.approx(gamma * 0.05 / (1 - gamma))
    assert termination_penalty(None, config) == 0.0  # the oracle's true reward: none
    with pytest.raises(ValueError, match="needs learner='PPO'"):
        get_config("smoke", learner="SAC", learner_termination="penalty")

    # A reward of -1 on every state, c = 1 (minus its median on random states): with "offset"
    # each 5-step episode returns 0, with "penalty" -5 less gamma / (1 - gamma).
    returns = {}
    for mode in ("offset", "penalty"):
        cfg = get_config("smoke", learner_termination=mode, offset_quantile=0.5)
        lrn = Learner(_FallsEveryFiveSteps, cfg, seed=0, reward_fn=lambda s: -np.ones(len(s)))
        lrn.collect_rollout()
        lrn.update()
        returns[mode] = lrn.recent_learner_returns()
        lrn.close()
    assert returns["offset"] and all(r == pytest.approx(0.0) for r in returns["offset"])
    assert all(r == pytest.approx(-5 - gamma / (1 - gamma)) for r in returns["penalty"])
    # Discounted from the first step, the two differ by c / (1 - gamma), whatever the length.
    discount = gamma ** np.arange(5)
    penalty_return = -discount.sum() - discount[-1] * gamma / (1 - gamma)
    assert 0.0 - penalty_return == pytest.approx(1 / (1 - gamma))


def test_the_transfer_command_trains_an_oracle_with_set_fields(tmp_path, capsys):
    from gym_trairl.cli import main

    run = tmp_path / "o"
    argv = ["transfer", TARGET, "--oracle", "--preset", "smoke", "--run-dir", str(run)]
    argv += ["--set", "transfer_steps=300", "--set", "eval_episodes=1", "--no-progress"]
    assert main(argv) == 0
    assert "on the true reward (oracle)" in capsys.readouterr().out
    record = json.loads((run / "result.json").read_text())
    assert record["reward"] == "true reward (oracle)"
    assert record["env_steps"] == 512  # whole iterations of the smoke preset's 256 steps
    assert len(record["evaluation"]["returns"]) == 1
    with pytest.raises(SystemExit):  # --reward and --oracle name two rewards
        main([*argv, "--reward", "r.safetensors"])


def test_set_fields_are_parsed_and_an_unknown_field_is_refused():
    from gym_trairl.irl.config import parse_config_overrides

    parsed = parse_config_overrides(
        ["shared_decoder=TRUE", "kl_weight=0.01", "learner=SAC", "learner_kwargs={'tau': 0.01}"]
    )
    assert parsed == {
        "shared_decoder": True,
        "kl_weight": 0.01,
        "learner": "SAC",
        "learner_kwargs": {"tau": 0.01},
    }
    assert get_config("smoke", **parsed).learner_kwargs == {"tau": 0.01}
    with pytest.raises(ValueError, match="'kl_weigth' is not a TraIRLConfig field"):
        parse_config_overrides(["kl_weigth=0.01"])
    with pytest.raises(ValueError, match="expected FIELD=VALUE"):
        parse_config_overrides(["kl_weight"])
    with pytest.raises(ValueError, match=r"\['kl_weigth'\] are not TraIRLConfig fields"):
        get_config("smoke", kl_weigth=0.01)


def test_expert_states_of_the_wrong_size_are_refused_before_the_run_folder(tmp_path):
    good = SourceTask(REAR, np.zeros((10, 5)))
    bad = SourceTask(FRONT, np.zeros((10, 5)))
    expected = (
        r"source 'TraIRLHalfCheetah-RearDisabled-v0': expert states of shape \(n, 17\) "
        r"expected \(its observation space\), found \(10, 5\)"
    )
    with pytest.raises(ValueError, match=expected):
        TraIRLTrainer([good, bad], get_config("smoke"), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"shape \(n, 17\) expected"):
        gym_trairl.train([REAR], [np.zeros((10, 5))], tmp_path / "api", preset="smoke")
    assert not (tmp_path / "api").exists()


def test_a_reward_file_of_another_task_is_refused_before_the_transfer_folder(
    tmp_path, cheetah_reward_file
):
    # A HalfCheetah reward (17 observations) for an Ant target (27).
    with pytest.raises(ValueError, match="observation"):
        transfer(
            "TraIRLAnt-Legs01Disabled-v0", cheetah_reward_file, get_config("smoke"), tmp_path / "t"
        )
    assert not (tmp_path / "t").exists()
    with pytest.raises(ValueError, match="observation"):
        gym_trairl.transfer(
            "TraIRLAnt-Legs01Disabled-v0", cheetah_reward_file, tmp_path / "api", preset="smoke"
        )
    assert not (tmp_path / "api").exists()


def test_an_all_history_buffer_keeps_every_iterations_learner_states(tmp_path):
    sources = fake_sources()
    config = get_config("smoke", iterations=3, learner_buffer_iterations=0)
    trainer = TraIRLTrainer(sources, config, tmp_path / "run")
    trainer.train(progress=False)
    assert [len(b) for b in trainer.learner_states] == [3, 3]
    resumed = TraIRLTrainer(sources, config, tmp_path / "run", resume=True)
    assert [len(b) for b in resumed.learner_states] == [3, 3]
    with pytest.raises(ValueError, match="must be >= 0"):
        get_config("smoke", learner_buffer_iterations=-1)


def test_learner_reinit_replaces_the_sources_learners_in_turn_but_not_at_the_end(tmp_path):
    sources = fake_sources()
    config = get_config("smoke", iterations=6, learner_reinit_every=2)
    trainer = TraIRLTrainer(sources, config, tmp_path / "run")
    first = list(trainer.learners)
    trainer.train(progress=False, stop_after=2)  # after iteration 2: source 0's turn
    assert trainer.learners[0] is not first[0] and trainer.learners[1] is first[1]
    assert trainer.learners[0].env_steps == 0 and trainer.learners[1].env_steps > 0
    assert trainer.learners[0].seed != first[0].seed
    resumed = TraIRLTrainer(sources, config, tmp_path / "run", resume=True)
    assert [lrn.env_steps for lrn in resumed.learners] == [
        0,
        2 * config.learner_steps_per_iteration,
    ]
    replaced = trainer.learners[0]
    trainer.train(progress=False)  # iteration 4: source 1's; none after the last (6)
    assert trainer.learners[0] is replaced and trainer.learners[1] is not first[1]
    assert trainer.learners[0].env_steps == 4 * config.learner_steps_per_iteration
    assert trainer.learners[1].env_steps == 2 * config.learner_steps_per_iteration
