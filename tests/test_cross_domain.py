"""The source model file and one-shot cross-domain transfer, on the smoke preset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config
from gym_trairl.irl.cross_domain import OneShotTrainer, gaussian_kl
from gym_trairl.irl.source_model import SourceModel
from gym_trairl.rewards import RewardModel

REAR, FRONT = "TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"
HOPPER = "Hopper-v5"  # a domain with other observations (11) than HalfCheetah's (17)


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    rng = np.random.default_rng(0)
    sources = [
        SourceTask(REAR, rng.normal(size=(400, 17))),
        SourceTask(FRONT, rng.normal(size=(400, 17))),
    ]
    run = tmp_path_factory.mktemp("source") / "run"
    trainer = TraIRLTrainer(sources, get_config("smoke", iterations=2), run, seed=0)
    trainer.train(progress=False)
    return trainer, run


def test_a_trairl_run_writes_its_source_model_and_it_round_trips(source_run, tmp_path):
    trainer, run = source_run
    loaded = SourceModel.load(run / "source_model.safetensors")
    again = SourceModel.from_checkpoint(run)
    x = torch.randn(8, 17)
    with torch.no_grad():
        expected = trainer.encoder(x)[0]
        for model in (loaded, again):
            np.testing.assert_allclose(model.encoder(x)[0].numpy(), expected.numpy(), atol=1e-6)
            np.testing.assert_allclose(
                model.critic(expected).numpy(), trainer.critic(expected).numpy(), atol=1e-6
            )
            z = torch.randn(4, model.latent_size)
            np.testing.assert_allclose(
                model.decoders[0](z).numpy(), trainer.decoders[0](z).numpy(), atol=1e-6
            )
    assert len(loaded.decoders) == 1  # smoke shares its decoder, as cpu does
    assert loaded.sources == [REAR, FRONT] and loaded.observation_size == 17
    assert not any(p.requires_grad for p in loaded.encoder.parameters())
    with pytest.raises(ValueError, match="gym_trairl.source_model"):
        SourceModel.load(run / "reward.safetensors")
    from gym_trairl.cli import main

    assert main(["source-model", str(run), "--out", str(tmp_path / "s.safetensors")]) == 0
    assert SourceModel.load(tmp_path / "s.safetensors").sources == [REAR, FRONT]


def test_the_gaussian_kl_has_its_closed_form():
    zero, one = torch.zeros(3), torch.ones(3)
    assert float(gaussian_kl(zero, zero, zero, zero)) == 0.0
    assert float(gaussian_kl(zero, zero, one, zero)) == pytest.approx(1.5)  # 0.5 per dim
    # KL(N(0, 1) || N(0, e^2)) per dim: log(sigma_q / sigma_p) + sigma_p^2 / (2 sigma_q^2) - 1/2
    expected = 3 * (1.0 + 1.0 / (2 * np.e**2) - 0.5)
    assert float(gaussian_kl(zero, zero, zero, one)) == pytest.approx(expected)


def test_one_shot_adapts_a_new_encoder_to_another_domain_under_the_source_reward(
    source_run, tmp_path
):
    import gymnasium as gym

    from gym_trairl.wrappers import AbstractRewardWrapper

    _, run = source_run
    source = SourceModel.load(run / "source_model.safetensors")
    target = SourceTask(HOPPER, np.random.default_rng(1).normal(size=(120, 11)))
    config = get_config("smoke", iterations=2)
    trainer = OneShotTrainer(target, source, config, tmp_path / "one-shot", seed=0)
    before = [p.detach().clone() for p in trainer.encoder.parameters()]
    trainer.train(progress=False)
    assert any(
        not torch.equal(a, b) for a, b in zip(before, trainer.encoder.parameters(), strict=True)
    )
    assert trainer.history[-1]["cycle_loss"] > 0
    model = RewardModel.load(tmp_path / "one-shot" / "reward.safetensors")
    assert model.observation_size == 11 and model.config["latent_size"] == source.latent_size
    assert model.config["training"]["source_model_sources"] == [REAR, FRONT]
    # The reward net is the source's, unchanged.
    src_reward = RewardModel.load(run / "reward.safetensors")
    for name, value in src_reward.tensors.items():
        if name.startswith("reward."):
            np.testing.assert_allclose(model.tensors[name], value, atol=1e-7)
    env = AbstractRewardWrapper(gym.make(HOPPER), model)
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])
    assert (tmp_path / "one-shot" / "source_evaluation.json").exists()
    assert not (tmp_path / "one-shot" / "source_model.safetensors").exists()


def test_one_shot_without_the_cycle_loss_and_its_bad_inputs(source_run, tmp_path):
    _, run = source_run
    target = SourceTask(HOPPER, np.random.default_rng(1).normal(size=(120, 11)))
    config = get_config("smoke", iterations=1)
    path = run / "source_model.safetensors"
    plain = OneShotTrainer(target, path, config, tmp_path / "a", cycle_weight=0.0)
    plain.train(progress=False)
    assert plain.history[-1]["cycle_loss"] == 0.0
    with pytest.raises(ValueError, match="never saw"):
        OneShotTrainer(SourceTask(REAR, np.zeros((10, 17))), path, config, tmp_path / "b")
    with pytest.raises(ValueError, match="should be >= 0"):
        OneShotTrainer(target, path, config, tmp_path / "c", cycle_weight=-1.0)


def test_zero_shot_relabels_the_learners_goal_features_as_its_expert_states(source_run, tmp_path):
    from gym_trairl.irl.cross_domain import zero_shot_task

    _, run = source_run
    target = zero_shot_task(HOPPER, {5: 3.0}, episodes=1)
    x = target.expert_states
    assert np.any(x[:, 5] == 3.0) and np.any(x[:, 5] != 3.0)  # the normalization spans both
    config = get_config("smoke", iterations=1)
    path = run / "source_model.safetensors"
    trainer = OneShotTrainer(target, path, config, tmp_path / "z", relabel={5: 3.0})
    states = torch.as_tensor(np.random.default_rng(0).normal(size=(4, 11)), dtype=torch.float32)
    relabelled = trainer._relabelled(states)
    goal = (3.0 - trainer.obs_mean[5]) / trainer.obs_std[5]
    np.testing.assert_allclose(relabelled[:, 5].numpy(), goal, rtol=1e-5)
    np.testing.assert_array_equal(relabelled[:, :5].numpy(), states[:, :5].numpy())
    trainer.train(progress=False)
    model = RewardModel.load(tmp_path / "z" / "reward.safetensors")
    assert model.config["training"]["relabel"] == {"5": 3.0}
    with pytest.raises(ValueError, match="relabel indexes"):
        OneShotTrainer(target, path, config, tmp_path / "y", relabel={11: 1.0})
