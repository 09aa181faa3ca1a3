"""The learners' backends: SB3 (torch) and SBX (JAX) PPO and SAC behind one Learner."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

import gym_trairl  # noqa: F401
from gym_trairl.irl import get_config
from gym_trairl.learners.backends import GaussianActorCritic, LeanDummyVecEnv, LeanVecNormalize
from gym_trairl.learners.learner import Learner

TARGET = "TraIRLHalfCheetah-NoDisability-v0"
BACKENDS = ["sb3", "sbx"]


def small_config(backend: str, **changes):
    return get_config("smoke", learner_backend=backend, **changes)


def framework_outputs(learner: Learner, obs: np.ndarray, actions: np.ndarray):
    """Mean, value and log-probability of ``actions`` from the backend's own policy."""
    policy = learner.model.policy
    if learner.config.learner_backend == "sb3":
        with torch.no_grad():
            dist = policy.get_distribution(torch.as_tensor(obs))
            value = policy.predict_values(torch.as_tensor(obs))[:, 0]
            return (
                dist.distribution.mean.numpy(),
                value.numpy(),
                dist.log_prob(torch.as_tensor(actions)).numpy(),
            )
    dist = policy.actor_state.apply_fn(policy.actor_state.params, obs)
    value = policy.vf_state.apply_fn(policy.vf_state.params, obs)[:, 0]
    return np.asarray(dist.mean()), np.asarray(value), np.asarray(dist.log_prob(actions))


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_numpy_snapshot_computes_what_the_backends_policy_computes(backend):
    learner = Learner(TARGET, small_config(backend), seed=0, reward_fn=lambda s: s[:, 8])
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8, 17)).astype(np.float32)
    actions = rng.normal(size=(8, 6)).astype(np.float32)
    snapshot = GaussianActorCritic.from_model(learner.model)
    mean, value = snapshot(obs)
    noise = (actions - mean) / snapshot.std
    log_prob = (-0.5 * noise**2 - snapshot.log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
    expected_mean, expected_value, expected_log_prob = framework_outputs(learner, obs, actions)
    np.testing.assert_allclose(mean, expected_mean, atol=1e-5)
    np.testing.assert_allclose(value, expected_value, atol=1e-5)
    np.testing.assert_allclose(log_prob, expected_log_prob, atol=1e-3)
    learner.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_sampled_log_probabilities_are_the_policys_own(backend):
    learner = Learner(TARGET, small_config(backend), seed=0, reward_fn=lambda s: s[:, 8])
    obs = np.random.default_rng(1).normal(size=(4, 17)).astype(np.float32)
    actions, log_probs, values = learner._actor_critic.sample(obs, np.random.default_rng(2))
    _, expected_value, expected_log_prob = framework_outputs(learner, obs, actions)
    np.testing.assert_allclose(log_probs, expected_log_prob, atol=1e-3)
    np.testing.assert_allclose(values, expected_value, atol=1e-5)
    learner.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_ppo_learner_relabels_its_rollouts_and_updates_the_snapshot(backend):
    config = small_config(backend)
    learner = Learner(TARGET, config, seed=0, reward_fn=lambda s: s[:, 8])
    before = learner._actor_critic(np.zeros((1, 17)))[0].copy()
    states = learner.collect()
    learner.update()
    assert states.shape == (config.learner_steps_per_iteration, 17)
    assert learner.env_steps == config.learner_steps_per_iteration
    buffer = learner.model.rollout_buffer
    # The last rollout holds the relabelled reward (x velocity, index 8, normalized).
    last = states[-config.learner_rollout_steps :, 8]
    corr = np.corrcoef(buffer.rewards.reshape(-1), last)[0, 1]
    assert corr > 0.99
    after = learner._actor_critic(np.zeros((1, 17)))[0]
    assert not np.allclose(before, after)  # the snapshot follows the update
    learner.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_saved_ppo_learner_loads_with_the_same_policy(tmp_path, backend):
    learner = Learner(TARGET, small_config(backend), seed=0, reward_fn=lambda s: s[:, 8])
    learner.collect()
    learner.update()
    learner.save(tmp_path / "learner")
    obs = np.linspace(-1, 1, 17)[None]
    mean, value = learner._actor_critic(obs)
    other = Learner(TARGET, small_config(backend), seed=1, reward_fn=lambda s: s[:, 8])
    other.load(tmp_path / "learner")
    # The policy's networks are saved once, inside the policy, and linked again on load.
    with zipfile.ZipFile(tmp_path / "learner.zip") as saved:
        assert not {"actor", "vf"} & set(json.loads(saved.read("data")))
    for name in ("actor", "vf"):
        if backend == "sbx":
            assert getattr(other.model, name) is getattr(other.model.policy, name)
    loaded_mean, loaded_value = other._actor_critic(obs)
    np.testing.assert_array_equal(loaded_mean, mean)
    np.testing.assert_array_equal(loaded_value, value)
    assert other.env_steps == learner.env_steps
    # Its exported numpy policy acts as the learner does.
    policy = learner.export_policy()
    observations = np.random.default_rng(0).normal(size=(8, 17)) * 3
    for o in observations:
        np.testing.assert_allclose(policy(o), learner.act(o), atol=1e-5)
    assert policy.metadata["backend"] == backend
    other.collect()  # and keeps training
    other.update()
    learner.close()
    other.close()


def trained_sac_learner(backend: str, **changes) -> Learner:
    """A small SAC learner on reward ``s[:, 8]`` after two iterations of 64 steps."""
    config = small_config(
        backend,
        learner="SAC",
        learner_steps_per_iteration=64,
        learner_net_arch=(32, 32),
        learner_kwargs={"batch_size": 32, "learning_starts": 64, "buffer_size": 1000},
        **changes,
    )
    learner = Learner(TARGET, config, seed=0, reward_fn=lambda s: s[:, 8])
    for _ in range(2):
        learner.collect()
        learner.update()
    return learner


def test_sbx_sac_learner_trains_on_relabelled_replay(tmp_path):
    learner = trained_sac_learner("sbx")
    assert learner.env_steps == 128
    sample = learner.model.replay_buffer.sample(16)
    np.testing.assert_allclose(
        sample.rewards.numpy()[:, 0], sample.next_observations.numpy()[:, 8], rtol=1e-5
    )
    # Its exported numpy policy acts as the learner does (the flax actor's deterministic mean).
    policy = learner.export_policy()
    observations = np.random.default_rng(0).normal(size=(8, 17))
    for o in observations:
        np.testing.assert_allclose(policy(o), learner.act(o), atol=1e-5)
    assert policy.metadata["backend"] == "sbx"
    learner.close()


@pytest.mark.parametrize("backend", ["sb3", "sbx"])
def test_a_sac_learner_with_normalized_observations_relabels_from_raw_states(tmp_path, backend):
    learner = trained_sac_learner(backend, learner_normalize_observations=True)
    config = learner.config
    buffer, norm = learner.model.replay_buffer, learner.venv
    assert isinstance(norm, LeanVecNormalize) and norm.obs_rms.count > 100
    # The buffer keeps raw states: the last stored next states are the recorder's.
    raw_next = learner.last_transitions[2]
    np.testing.assert_allclose(buffer.next_observations[64:128, 0], raw_next, rtol=1e-6)
    # Sampled as the policy trains on them: rewards of the raw next states, observations
    # normalized with the running statistics.
    np.random.seed(0)
    sample = buffer.sample(16, env=norm)
    np.random.seed(0)
    raw = buffer.sample(16)
    np.testing.assert_allclose(
        sample.rewards.numpy()[:, 0], raw.next_observations.numpy()[:, 8], rtol=1e-5
    )
    np.testing.assert_allclose(
        sample.next_observations.numpy(),
        norm.normalize_obs(raw.next_observations.numpy()),
        rtol=1e-5,
    )
    assert not np.allclose(sample.next_observations.numpy(), raw.next_observations.numpy())
    # The exported policy normalizes raw observations as the learner does.
    policy = learner.export_policy()
    for o in np.random.default_rng(0).normal(size=(8, 17)) * 3:
        np.testing.assert_allclose(policy(o), learner.act(o), atol=1e-5)
    # A checkpoint restores the statistics with the model (the reset that follows a load
    # adds its one observation to them).
    learner.save(tmp_path / "sac")
    count, mean = norm.obs_rms.count, norm.obs_rms.mean.copy()
    other = Learner(TARGET, config, seed=1, reward_fn=lambda s: s[:, 8])
    other.load(tmp_path / "sac")
    assert count <= other.venv.obs_rms.count <= count + 1
    np.testing.assert_allclose(other.venv.obs_rms.mean, mean, atol=0.05)
    learner.close()
    other.close()


def test_learner_normalize_observations_is_checked():
    with pytest.raises(ValueError, match="normalize_observations=False needs learner='SAC'"):
        get_config("smoke", learner="PPO", learner_normalize_observations=False)
    with pytest.raises(ValueError, match="must be None, True or False, got 'yes'"):
        get_config("smoke", learner="SAC", learner_normalize_observations="yes")
    # SAC without it sees raw observations, as the paper's does.
    config = small_config("sb3", learner="SAC", learner_kwargs={}, learner_net_arch=(8,))
    learner = Learner(TARGET, config, seed=0, reward_fn=None)
    assert not hasattr(learner.venv, "obs_rms")
    learner.close()


def test_the_lean_vec_envs_step_like_sb3s():
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    def run(dummy, normalize):
        venv = normalize(dummy([lambda: gym.make(TARGET, max_episode_steps=20)]), norm_reward=False)
        venv.seed(3)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        for _ in range(45):
            obs, reward, done, info = venv.step(rng.uniform(-1, 1, size=(1, 6)))
            out += [obs, reward, done]
            if done[0]:
                out.append(venv.normalize_obs(info[0]["terminal_observation"]))
        return out

    for lean, sb3 in zip(
        run(LeanDummyVecEnv, LeanVecNormalize), run(DummyVecEnv, VecNormalize), strict=True
    ):
        np.testing.assert_allclose(lean, sb3, rtol=1e-6)


def test_an_unknown_backend_is_rejected():
    with pytest.raises(ValueError, match=r"learner_backend must be one of \('sb3', 'sbx'\)"):
        get_config("cpu", learner_backend="jax")


@pytest.mark.parametrize("backend", BACKENDS)
def test_behaviour_cloning_starts_the_policy_from_the_experts_actions(backend):
    """clone_behaviour fits the policy's mean to the shipped expert's actions on its own
    states: the deterministic policy then acts as the expert does there, in both backends,
    and the numpy snapshot the rollouts use is the cloned policy's."""
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.experts import load_expert

    expert = load_expert(TARGET)
    states, _ = rollout_states(TARGET, expert, episodes=1, seed=0, max_steps=400)
    actions = np.stack([expert(s) for s in states])
    learner = Learner(TARGET, small_config(backend), seed=0, reward_fn=lambda s: s[:, 8])
    before = np.mean([(learner.act(s) - a) ** 2 for s, a in zip(states, actions, strict=True)])
    loss = learner.clone_behaviour(states, actions, steps=300)
    after = np.mean([(learner.act(s) - a) ** 2 for s, a in zip(states, actions, strict=True)])
    assert after < 0.5 * before and loss < 0.5 * before, (before, after, loss)
    obs = learner.venv.normalize_obs(states[:8])
    mean, _ = learner._actor_critic(obs)
    np.testing.assert_allclose(mean, framework_outputs(learner, obs, actions[:8])[0], atol=1e-4)
    with pytest.raises(ValueError, match="states .* and actions .* expected"):
        learner.clone_behaviour(states, actions[:-1], steps=1)
