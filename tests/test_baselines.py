"""The baselines' reward learners: AIRL-ME on the smoke preset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gym_trairl.baselines import AIRLMEConfig, AIRLMESource, AIRLMETrainer
from gym_trairl.irl import get_config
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
