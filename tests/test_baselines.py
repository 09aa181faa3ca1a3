"""The baselines' reward learners on the smoke preset: AIRL-ME, RIME and I2L."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gym_trairl.baselines import (
    I2L,
    AIRLAbstractionTrainer,
    AIRLMEConfig,
    AIRLMESource,
    AIRLMETrainer,
    I2LConfig,
    I2LTrainer,
    PriorityBuffer,
    RIMEConfig,
    RIMETrainer,
    SFMConfig,
    SFMTrainer,
)
from gym_trairl.baselines.common import transition_rows
from gym_trairl.irl import SourceTask, get_config
from gym_trairl.irl.objectives import gradient_penalty
from gym_trairl.rewards import RewardModel
from gym_trairl.wrappers import AbstractRewardWrapper

REAR, FRONT = "TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"
SMALL = AIRLMEConfig(batch_size=128, discriminator_steps=2)


def fake_transitions(env_id: str, n: int = 300, seed: int = 0) -> AIRLMESource:
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(n + 1, 17))
    return AIRLMESource(
        env_id, states[:-1], rng.uniform(-1, 1, (n, 6)), states[1:], np.zeros(n, dtype=bool)
    )


def test_airl_me_writes_a_state_only_reward_the_wrapper_applies(tmp_path):
    import gymnasium as gym

    sources = [fake_transitions(REAR), fake_transitions(FRONT, seed=1)]
    trainer = AIRLMETrainer(
        sources, get_config("smoke", iterations=2), tmp_path / "run", airl=SMALL
    )
    g_before = [p.detach().clone() for p in trainer.g.parameters()]
    trainer.train(progress=False)
    assert any(not torch.equal(a, b) for a, b in zip(g_before, trainer.g.parameters(), strict=True))
    row = trainer.history[-1]
    assert 0.0 <= row["expert_accuracy/source0"] <= 1.0 and "discriminator_loss/source1" in row
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert not model.has_encoder and model.config["training"]["method"] == "AIRL-ME"
    assert model.source_env_ids == [REAR, FRONT]
    # The learners trained on g of the states they reached.
    obs = np.random.default_rng(2).normal(size=(4, 17))
    with torch.no_grad():
        g = trainer.g(trainer._tensor(obs)).numpy()
    np.testing.assert_allclose(model(obs), g, atol=1e-5)
    env = AbstractRewardWrapper(gym.make("TraIRLHalfCheetah-NoDisability-v0"), model)
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])


def test_airl_me_discriminator_reaches_its_optimum_on_two_fixed_transition_sets(tmp_path):
    """Expert transitions are a (3/4) and b (1/4), the learner's a (1/4) and b (3/4), with
    log pi = 0: the optimal D = sigmoid(f) has f(a) = log 3 and f(b) = -log 3."""
    airl = AIRLMEConfig(batch_size=512, discriminator_steps=200, lr=3e-3, weight_decay=0.0)
    trainer = AIRLMETrainer(
        [fake_transitions(REAR)], get_config("smoke"), tmp_path / "r", airl=airl
    )

    def rows(sign: float, n: int) -> torch.Tensor:
        s = np.full((n, 17), 0.5 * sign)
        return trainer._transition_tensor((s, np.zeros((n, 6)), s, np.zeros(n)))

    expert = torch.cat([rows(1, 300), rows(-1, 100)])
    learner = torch.cat([rows(1, 100), rows(-1, 300)])
    trainer.expert_transitions = [expert]
    trainer.learner_states[0].append(learner)
    trainer.learners[0].log_prob = lambda states, actions: np.zeros(len(states))
    trainer.update_reward([learner])
    both = torch.cat([rows(1, 1), rows(-1, 1)])
    s, _, s2, done = trainer._split(both)
    with torch.no_grad():
        f = trainer._logits(
            0, trainer._tensor(s.numpy()), trainer._tensor(s2.numpy()), done.float(), 0
        )
    np.testing.assert_allclose(f.numpy(), [np.log(3), -np.log(3)], atol=0.2)


def test_airl_me_gradient_penalty_flattens_the_discriminator_at_the_experts(tmp_path):
    """airl_gradient_penalty (R1): on expert and learner transitions a small step apart, the
    discriminator trained with the penalty has a smaller input gradient at the experts'
    transitions and a smaller gap between the two than the one trained without it."""
    from dataclasses import replace

    from gym_trairl.baselines import trainer_for

    def trained(penalty: float):
        airl = AIRLMEConfig(
            batch_size=256, discriminator_steps=150, lr=3e-3, weight_decay=0.0,
            gradient_penalty=penalty,
        )  # fmt: skip
        trainer = AIRLMETrainer(
            [fake_transitions(REAR)], get_config("smoke"), tmp_path / f"r{penalty}", airl=airl
        )
        rng = np.random.default_rng(0)
        s_e, s_l = rng.normal(0.1, 0.1, (400, 17)), rng.normal(-0.1, 0.1, (400, 17))
        zeros = (np.zeros((400, 6)), np.zeros(400))
        trainer.expert_transitions = [trainer._transition_tensor((s_e, zeros[0], s_e, zeros[1]))]
        learner = trainer._transition_tensor((s_l, zeros[0], s_l, zeros[1]))
        trainer.learner_states[0].append(learner)
        trainer.learners[0].log_prob = lambda states, actions: np.zeros(len(states))
        trainer.update_reward([learner])
        rows = trainer.expert_transitions[0][:200]
        s, _, s2, done = trainer._split(rows)
        args = (trainer._tensor(s.numpy()), trainer._tensor(s2.numpy()), done.float())
        norm = float(trainer._input_gradient_norm(0, *args).mean().detach())
        with torch.no_grad():
            gap = float(trainer.g(args[0]).mean() - trainer.g(trainer._tensor(s_l)).mean())
        return norm, gap

    (free_norm, free_gap), (held_norm, held_gap) = trained(0.0), trained(10.0)
    assert held_norm < 0.5 * free_norm and abs(held_gap) < abs(free_gap)
    with pytest.raises(ValueError, match="has no AIRL-ME discriminator"):
        trainer_for("rime", [REAR], get_config("smoke"), tmp_path / "x", airl_gradient_penalty=1)
    assert replace(AIRLMEConfig(), gradient_penalty=1.0).gradient_penalty == 1.0


def test_airl_me_penalty_at_interpolates_bounds_the_slope_between_learner_and_expert(tmp_path):
    """airl_penalty_at="interpolates" (WGAN-GP's one-centred penalty, as DAC): between two
    well-separated sets the discriminator's input gradient stays near norm 1, where the one
    trained without the penalty grows far steeper."""
    from gym_trairl.baselines import trainer_for

    rng = np.random.default_rng(0)
    s_e, s_l = rng.normal(0.5, 0.1, (400, 17)), rng.normal(-0.5, 0.1, (400, 17))
    zeros = (np.zeros((400, 6)), np.zeros(400))

    def slope(penalty: float) -> float:
        airl = AIRLMEConfig(
            batch_size=256, discriminator_steps=150, lr=3e-3, weight_decay=0.0,
            gradient_penalty=penalty, gradient_penalty_at="interpolates",
        )  # fmt: skip
        trainer = AIRLMETrainer(
            [fake_transitions(REAR)], get_config("smoke"), tmp_path / f"i{penalty}", airl=airl
        )
        trainer.expert_transitions = [trainer._transition_tensor((s_e, zeros[0], s_e, zeros[1]))]
        learner = trainer._transition_tensor((s_l, zeros[0], s_l, zeros[1]))
        trainer.learner_states[0].append(learner)
        trainer.learners[0].log_prob = lambda states, actions: np.zeros(len(states))
        trainer.update_reward([learner])
        mix = trainer._tensor(0.5 * s_e[:200] + 0.5 * s_l[:200])
        return float(
            trainer._input_gradient_norm(0, mix, mix, torch.zeros(200)).sqrt().mean().detach()
        )

    free, held = slope(0.0), slope(10.0)
    assert 0.5 < held < 1.5 and free > 2 * held
    with pytest.raises(ValueError, match="gradient_penalty_at should be one of"):
        AIRLMEConfig(gradient_penalty_at="learner")
    with pytest.raises(ValueError, match="has no AIRL-ME discriminator"):
        trainer_for("i2l", [REAR], get_config("smoke"), tmp_path / "x", airl_penalty_at="expert")


def test_airl_me_resumes_where_it_stopped(tmp_path):
    sources = [fake_transitions(REAR), fake_transitions(FRONT, seed=1)]
    config = get_config("smoke", iterations=2)
    part = AIRLMETrainer(sources, config, tmp_path / "run", airl=SMALL)
    part.train(progress=False, stop_after=1)
    resumed = AIRLMETrainer(sources, config, tmp_path / "run", resume=True, airl=SMALL)
    obs = np.random.default_rng(3).normal(size=(5, 17))
    np.testing.assert_allclose(resumed.export()(obs), part.export()(obs), atol=1e-7)
    assert resumed.iteration == 1 and len(resumed.learner_states[0]) == 1
    np.testing.assert_array_equal(
        resumed.learner_states[1][0].numpy(), part.learner_states[1][0].numpy()
    )
    resumed.train(progress=False)
    assert resumed.iteration == 2 and [r["iteration"] for r in resumed.history] == [1, 2]
    assert (tmp_path / "run" / "reward.safetensors").exists()


def test_airl_me_needs_ppo_and_aligned_transitions(tmp_path):
    sources = [fake_transitions(REAR)]
    with pytest.raises(ValueError, match="AIRL-ME needs PPO learners"):
        AIRLMETrainer(sources, get_config("smoke", learner="SAC"), tmp_path / "a")
    bad = fake_transitions(FRONT)
    bad = AIRLMESource(FRONT, bad.states, bad.actions[:-1], bad.next_states, bad.terminated)
    with pytest.raises(ValueError, match="should have one length"):
        AIRLMETrainer([bad], get_config("smoke"), tmp_path / "b")


# -- AIRL with abstraction ---------------------------------------------------------------------
def test_airl_with_abstraction_writes_g_of_the_encoders_state_and_resumes(tmp_path):
    import gymnasium as gym

    sources = [fake_transitions(REAR), fake_transitions(FRONT, seed=1)]
    config = get_config("smoke", iterations=2)
    part = AIRLAbstractionTrainer(sources, config, tmp_path / "run", airl=SMALL)
    enc_before = [p.detach().clone() for p in part.encoder.parameters()]
    part.train(progress=False, stop_after=1)
    # L_VAE trained the encoder.
    assert any(
        not torch.equal(a, b) for a, b in zip(enc_before, part.encoder.parameters(), strict=True)
    )
    resumed = AIRLAbstractionTrainer(sources, config, tmp_path / "run", resume=True, airl=SMALL)
    obs = np.random.default_rng(3).normal(size=(5, 17))
    np.testing.assert_allclose(resumed.export()(obs), part.export()(obs), atol=1e-6)
    resumed.train(progress=False)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert model.has_encoder and model.config["training"]["method"] == "AIRL (abstraction)"
    with torch.no_grad():
        g = resumed.g(resumed.encoder(resumed._tensor(obs))[0]).numpy()
    np.testing.assert_allclose(model(obs), g, atol=1e-5)
    assert model.expert_sample is not None
    env = AbstractRewardWrapper(gym.make("TraIRLHalfCheetah-NoDisability-v0"), model)
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])


def test_airl_with_abstractions_discriminator_leaves_the_encoder_frozen(tmp_path):
    config = get_config("smoke", vae_steps=0, warmup_steps=0)
    trainer = AIRLAbstractionTrainer([fake_transitions(REAR)], config, tmp_path / "r", airl=SMALL)
    other = fake_transitions(REAR, seed=5)
    learner = trainer._transition_tensor(
        (other.states, other.actions, other.next_states, other.terminated)
    )
    trainer.learner_states[0].append(learner)
    trainer.learners[0].log_prob = lambda states, actions: np.zeros(len(states))
    enc = [p.detach().clone() for p in trainer.encoder.parameters()]
    g = [p.detach().clone() for p in trainer.g.parameters()]
    trainer.update_reward([learner])
    assert all(torch.equal(a, b) for a, b in zip(enc, trainer.encoder.parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(g, trainer.g.parameters(), strict=True))
    with pytest.raises(ValueError, match="abstraction='vae'"):
        AIRLAbstractionTrainer(
            [fake_transitions(REAR)], get_config("smoke", abstraction="none"), tmp_path / "n"
        )


# -- SFM with abstraction ----------------------------------------------------------------------
def test_sfm_points_w_from_the_learners_features_to_the_experts(tmp_path):
    """gamma = 0: psi(s) regresses phi(s'); every expert transition reaches A, every learner
    transition B, so w = (phi(A) - phi(B)) / |phi(A) - phi(B)| and r(A) > r(B)."""
    sfm = SFMConfig(gamma=0.0, steps=400, lr=1e-2, batch_size=64, initial_states=4)
    config = get_config("smoke", vae_steps=0, warmup_steps=0)
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=17), rng.normal(size=17)
    n = 200

    def to(target):
        s = rng.normal(size=(n, 17))
        return s, rng.uniform(-1, 1, (n, 6)), np.tile(target, (n, 1)), np.zeros(n, dtype=bool)

    expert = AIRLMESource(REAR, *to(a))
    trainer = SFMTrainer([expert], config, tmp_path / "r", sfm=sfm)
    learner = transition_rows(*to(b))
    trainer.learner_states[0].append(learner)
    stats = trainer.update_reward([learner])
    za, zb = trainer._abstract(trainer._tensor(np.stack([a, b])))
    expected = (za - zb) / (za - zb).norm()
    w = trainer.reward.net[-1].weight[0].detach()
    np.testing.assert_allclose(w.numpy(), expected.numpy(), atol=0.05)
    model = trainer.export()
    ra, rb = model(np.stack([a, b]))
    assert ra > rb and stats["sf_gap/source0"] > 0
    assert model.has_encoder and model.config["reward"]["hidden_sizes"] == []


def test_sfm_trains_checkpoints_and_resumes(tmp_path):
    sources = [fake_transitions(REAR), fake_transitions(FRONT, seed=1)]
    config = get_config("smoke", iterations=2)
    sfm = SFMConfig(steps=3, batch_size=32, initial_states=2)
    part = SFMTrainer(sources, config, tmp_path / "run", sfm=sfm)
    part.train(progress=False, stop_after=1)
    resumed = SFMTrainer(sources, config, tmp_path / "run", resume=True, sfm=sfm)
    obs = np.random.default_rng(3).normal(size=(5, 17))
    np.testing.assert_allclose(resumed.export()(obs), part.export()(obs), atol=1e-6)
    resumed.train(progress=False)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert model.config["training"]["method"] == "SFM (abstraction)"
    assert "sf_gap/source1" in resumed.history[-1]
    with pytest.raises(ValueError, match="abstraction='vae' expected"):
        SFMTrainer(sources, get_config("smoke", abstraction="none"), tmp_path / "n")


# -- RIME --------------------------------------------------------------------------------------
RIME_SMALL = RIMEConfig(batch_size=128, discriminator_steps=2)


def fake_states(env_id: str, n: int = 300, seed: int = 0) -> SourceTask:
    return SourceTask(env_id, np.random.default_rng(seed).normal(size=(n, 17)))


def test_gradient_penalty_of_a_linear_net_is_its_slope_minus_one_squared():
    net = torch.nn.Linear(3, 1, bias=False)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[3.0, 0.0, 4.0]]))  # slope 5 everywhere
    x, y = torch.randn(64, 3), torch.randn(64, 3)
    assert gradient_penalty(net, x, y).item() == pytest.approx(16.0)


def test_rime_discriminator_reaches_the_gan_optimum_on_two_fixed_state_sets(tmp_path):
    """Expert states are a (3/4) and b (1/4), the learner's a (1/4) and b (3/4): the optimal
    discriminator (no gradient penalty) has sigmoid(D(a)) = 3/4 and sigmoid(D(b)) = 1/4."""
    sources = [fake_states(REAR)]
    rime = RIMEConfig(batch_size=512, discriminator_steps=300, gradient_penalty=0.0, lr=3e-3)
    trainer = RIMETrainer(sources, get_config("smoke"), tmp_path / "run", rime=rime)
    a, b = torch.full((1, 17), 0.5), torch.full((1, 17), -0.5)
    expert = torch.cat([a.repeat(300, 1), b.repeat(100, 1)])
    learner = torch.cat([a.repeat(100, 1), b.repeat(300, 1)])
    trainer.expert = [expert]
    trainer.learner_states[0].append(learner)
    trainer.update_reward([learner])
    with torch.no_grad():
        for d in trainer.discriminators:
            for head in d.heads:
                p = torch.sigmoid(head(torch.cat([a, b]))).squeeze(-1)
                np.testing.assert_allclose(p.numpy(), [0.75, 0.25], atol=0.05)


def test_rime_learners_train_on_the_min_over_experts_and_the_export_on_the_min_of_all(tmp_path):
    import gymnasium as gym

    sources = [fake_states(REAR), fake_states(FRONT, seed=1)]
    trainer = RIMETrainer(
        sources, get_config("smoke", iterations=2), tmp_path / "run", rime=RIME_SMALL
    )
    before = [p.detach().clone() for p in trainer.discriminators.parameters()]
    trainer.train(progress=False)
    after = list(trainer.discriminators.parameters())
    assert any(not torch.equal(x, y) for x, y in zip(before, after, strict=True))
    row = trainer.history[-1]
    assert 0.0 <= row["expert_accuracy/source1"] <= 1.0 and "discriminator_loss/source0" in row
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert not model.has_encoder and model.config["training"]["method"] == "RIME"
    assert model.config["reward"]["heads"] == 4 and model.config["reward"]["combine"] == "min"
    obs = np.random.default_rng(2).normal(size=(6, 17))
    with torch.no_grad():
        logits = torch.cat([d.logits(trainer._tensor(obs)) for d in trainer.discriminators], 1)
        per_learner = [
            torch.nn.functional.softplus(d.logits(trainer._tensor(obs)))
            for d in trainer.discriminators
        ]
    np.testing.assert_allclose(
        model(obs), torch.nn.functional.softplus(logits.min(1).values).numpy(), atol=1e-5
    )
    for j, rewards in enumerate(per_learner):
        np.testing.assert_allclose(
            trainer.learner_reward(j)(obs), rewards.min(1).values.numpy(), atol=1e-5
        )
        assert trainer.learners[j].reward_fn is not None
    env = AbstractRewardWrapper(gym.make("TraIRLHalfCheetah-NoDisability-v0"), model)
    env.reset(seed=0)
    reward = env.step(env.action_space.sample())[1]
    assert np.isfinite(reward) and reward > 0  # a softplus


def test_rime_resumes_where_it_stopped(tmp_path):
    sources = [fake_states(REAR), fake_states(FRONT, seed=1)]
    config = get_config("smoke", iterations=2)
    part = RIMETrainer(sources, config, tmp_path / "run", rime=RIME_SMALL)
    part.train(progress=False, stop_after=1)
    resumed = RIMETrainer(sources, config, tmp_path / "run", resume=True, rime=RIME_SMALL)
    obs = np.random.default_rng(3).normal(size=(5, 17))
    np.testing.assert_allclose(resumed.export()(obs), part.export()(obs), atol=1e-7)
    np.testing.assert_allclose(
        resumed.learner_reward(1)(obs), part.learner_reward(1)(obs), atol=1e-7
    )
    resumed.train(progress=False)
    assert resumed.iteration == 2 and [r["iteration"] for r in resumed.history] == [1, 2]
    assert (tmp_path / "run" / "reward.safetensors").exists()


def test_rime_rejects_an_empty_batch(tmp_path):
    with pytest.raises(ValueError, match="positive batch size"):
        RIMETrainer(
            [fake_states(REAR)], get_config("smoke"), tmp_path / "a", rime=RIMEConfig(batch_size=0)
        )


@pytest.mark.parametrize(
    "method", ["rime", "airl-me", "airl-abstraction", "sfm-abstraction", "i2l"]
)
def test_trairl_train_method_runs_a_baseline_from_local_demonstrations(
    tmp_path, monkeypatch, method, capsys
):
    from gym_trairl.cli import main
    from gym_trairl.experts.demonstrations import collect_demonstrations

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    rng = np.random.default_rng(0)
    for env_id in (REAR, FRONT):
        collect_demonstrations(
            env_id, episodes=1, expert=lambda obs: rng.uniform(-1, 1, 6).astype(np.float32)
        )
    run = tmp_path / "run"
    argv = ["train", REAR, FRONT, "--method", method, "--preset", "smoke", "--iterations", "1"]
    assert main([*argv, "--run-dir", str(run), "--no-progress"]) == 0
    model = RewardModel.load(run / "reward.safetensors")
    names = {
        "rime": "RIME",
        "airl-me": "AIRL-ME",
        "airl-abstraction": "AIRL (abstraction)",
        "sfm-abstraction": "SFM (abstraction)",
        "i2l": "I2L",
    }
    assert model.config["training"]["method"] == names[method]
    assert "reward file" in capsys.readouterr().out


def test_an_unknown_reward_learner_is_named(tmp_path):
    from gym_trairl.baselines import trainer_for

    with pytest.raises(ValueError, match="unknown reward learner 'gail'"):
        trainer_for("gail", [REAR], get_config("smoke"), tmp_path)


@pytest.mark.parametrize("method", ["airl-me", "i2l", "rime"])
def test_a_baselines_own_learner_log_std_is_an_option_of_the_baselines_that_have_one(
    tmp_path, monkeypatch, method
):
    from gym_trairl.baselines import trainer_for
    from gym_trairl.experts.demonstrations import collect_demonstrations

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    rng = np.random.default_rng(0)
    collect_demonstrations(
        REAR, episodes=1, expert=lambda obs: rng.uniform(-1, 1, 6).astype(np.float32)
    )
    config = get_config("smoke")
    if method == "rime":
        with pytest.raises(ValueError, match="has none"):
            trainer_for(method, [REAR], config, tmp_path / "r", baseline_log_std_init=-1.0)
        return
    trainer = trainer_for(method, [REAR], config, tmp_path / "r", baseline_log_std_init=-1.5)
    log_std = trainer.learners[0].model.policy.log_std.detach().numpy()
    np.testing.assert_allclose(log_std, -1.5)
    if method == "airl-me":
        other = trainer_for(method, [REAR], config, tmp_path / "s", airl_discriminator_steps=2)
        assert other.airl.discriminator_steps == 2
        with pytest.raises(ValueError, match="has neither"):
            trainer_for(method, [REAR], config, tmp_path / "t", i2l_authors_iterations=None)
    else:
        with pytest.raises(ValueError, match="no AIRL-ME discriminator"):
            trainer_for(method, [REAR], config, tmp_path / "s", airl_discriminator_steps=2)
        assert trainer.steps_scale == math.ceil(2441 / config.iterations)
        unscaled = trainer_for(method, [REAR], config, tmp_path / "t", i2l_authors_iterations=None)
        assert unscaled.i2l.authors_iterations is None and unscaled.steps_scale == 1


# -- I2L ---------------------------------------------------------------------------------------
def short_episode_sources(steps: int = 100) -> list[SourceTask]:
    """Sources whose episodes end after ``steps`` steps, so the smoke preset finishes some."""
    import gymnasium as gym

    return [
        SourceTask(
            e,
            fake_states(e, seed=k).expert_states,
            lambda e=e: gym.make(e, max_episode_steps=steps),
        )
        for k, e in enumerate((REAR, FRONT))
    ]


I2L_SMALL = I2LConfig(
    batch_size=64, critic_steps=2, discriminator_steps=2, critic_warmup=1, authors_iterations=None
)


def test_the_priority_buffer_keeps_the_best_episodes_and_rescoring_reorders_them():
    buffer = PriorityBuffer(2)
    rows = [torch.full((3, 4), float(k)) for k in range(4)]
    assert buffer.offer(1.0, rows[1]) and buffer.offer(0.0, rows[0])
    assert buffer.offer(2.0, rows[2])  # the worst (0.0) leaves
    assert not buffer.offer(0.5, rows[3])
    assert sorted(score for score, _ in buffer.entries) == [1.0, 2.0] and len(buffer) == 2
    buffer.rescore(lambda r: -float(r[0, 0]))  # now episode 1 is the best
    assert buffer.offer(-1.5, rows[3])  # beats episode 2's new score -2
    assert sorted(float(r[0, 0]) for _, r in buffer.entries) == [1.0, 3.0]
    with pytest.raises(ValueError, match="positive capacity"):
        PriorityBuffer(0)


def test_i2l_cuts_rollouts_into_episodes_across_iterations(tmp_path):
    trainer = I2LTrainer(
        short_episode_sources(), get_config("smoke"), tmp_path / "r", i2l=I2L_SMALL
    )
    width = 2 * 17 + 6 + 1
    rows = torch.zeros(10, width)
    rows[[3, 6], -1] = 1.0  # episodes end at rows 3 and 6
    first = trainer._episodes(0, rows)
    assert [len(e) for e in first] == [4, 3] and len(trainer.partial[0]) == 3
    more = torch.zeros(2, width)
    more[1, -1] = 1.0
    assert [len(e) for e in trainer._episodes(0, more)] == [5] and trainer.partial[0] is None


def test_i2l_critic_rates_the_expert_above_the_buffer_within_its_weight_clip(tmp_path):
    i2l = I2LConfig(
        critic_steps=200, critic_warmup=0, batch_size=128, critic_lr=1e-3, authors_iterations=None
    )
    trainer = I2LTrainer(short_episode_sources(), get_config("smoke"), tmp_path / "r", i2l=i2l)
    trainer.expert[0] = torch.full((200, 17), 1.0)
    s = np.full((100, 17), -1.0) * trainer.obs_std + trainer.obs_mean  # normalized: -1
    rows = torch.as_tensor(np.hstack([s, np.zeros((100, 6)), s, np.zeros((100, 1))]))
    trainer.buffers[0].offer(0.0, rows)
    trainer._update_critic(0)
    critic = trainer.critics[0]
    with torch.no_grad():
        assert critic(torch.full((1, 17), 1.0)).item() > critic(torch.full((1, 17), -1.0)).item()
    assert all(float(p.detach().abs().max()) <= 0.05 + 1e-7 for p in critic.parameters())


def test_i2l_fills_its_buffers_trains_its_discriminator_and_resumes(tmp_path):
    import gymnasium as gym

    config = get_config("smoke", iterations=2)
    part = I2LTrainer(short_episode_sources(), config, tmp_path / "run", i2l=I2L_SMALL)
    f_before = [p.detach().clone() for p in part.f.parameters()]
    part.train(progress=False, stop_after=1)
    assert all(len(b) >= 1 for b in part.buffers)  # 256 steps: two 100-step episodes each
    assert any(not torch.equal(a, b) for a, b in zip(f_before, part.f.parameters(), strict=True))
    assert "discriminator_loss/source1" in part.history[-1]
    resumed = I2LTrainer(
        short_episode_sources(), config, tmp_path / "run", resume=True, i2l=I2L_SMALL
    )
    obs = np.random.default_rng(5).normal(size=(4, 17))
    np.testing.assert_allclose(resumed.export()(obs), part.export()(obs), atol=1e-7)
    assert [len(b) for b in resumed.buffers] == [len(b) for b in part.buffers]
    assert resumed.log_z.item() == pytest.approx(part.log_z.item())
    resumed.train(progress=False)
    model = RewardModel.load(tmp_path / "run" / "reward.safetensors")
    assert model.config["training"]["method"] == "I2L" and not model.has_encoder
    env = AbstractRewardWrapper(gym.make("TraIRLHalfCheetah-NoDisability-v0"), model)
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])
    with pytest.raises(ValueError, match="I2L needs PPO learners"):
        I2LTrainer(short_episode_sources(), get_config("smoke", learner="SAC"), tmp_path / "s")


def test_i2l_makes_as_many_critic_and_discriminator_updates_as_the_authors_runs():
    assert I2L.steps_scale(75) == 33 and I2L.steps_scale(250) == 10  # 2,441 iterations
    assert I2L.steps_scale(5000) == 1
    assert I2LConfig(authors_iterations=None).steps_scale(75) == 1
