"""gym_trairl.train / gym_trairl.transfer on a user's own tasks: Gymnasium's Hopper-v5 with
its actuators scaled, made by factories this test defines, demonstrations as arrays."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gym_trairl
from gym_trairl.rewards import RewardModel


def hopper(gear_scale: float):
    def make() -> gym.Env:
        env = gym.make("Hopper-v5")
        env.unwrapped.model.actuator_gear[:, 0] *= gear_scale
        return env

    make.__name__ = f"hopper_gear{gear_scale}"
    return make


def states_of(make, episodes: int = 3, seed: int = 0) -> list[np.ndarray]:
    """Per-episode states of a random policy: stand-ins for expert demonstrations."""
    env = make()
    env.action_space.seed(seed)
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        states, done = [obs], False
        while not done and len(states) < 60:
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            states.append(obs)
            done = terminated or truncated
        out.append(np.asarray(states))
    env.close()
    return out


def test_a_reward_learned_on_two_user_hoppers_trains_a_third(tmp_path):
    weak, strong = hopper(0.8), hopper(1.2)
    reward = gym_trairl.train(
        {"weak-hopper": weak, "strong-hopper": strong},
        [states_of(weak), np.concatenate(states_of(strong, seed=10))],
        run_dir=tmp_path / "train",
        preset="smoke",
        iterations=2,
    )
    assert isinstance(reward, RewardModel)
    assert reward.source_env_ids == ["weak-hopper", "strong-hopper"]
    assert reward.observation_size == 11 and reward.latent_size == 10
    saved = RewardModel.load(tmp_path / "train" / "reward.safetensors")
    obs = np.random.default_rng(0).normal(size=(5, 11))
    np.testing.assert_allclose(saved(obs), reward(obs), atol=1e-6)
    evaluation, record = gym_trairl.transfer(
        hopper(1.0), tmp_path / "train" / "reward.safetensors", tmp_path / "transfer", "smoke"
    )
    assert record["target"] == "hopper_gear1.0" and record["reward"] == reward.source_env_ids
    assert len(evaluation.returns) == 2 and np.isfinite(evaluation.returns).all()
    # A registered ID works the same way; so does the oracle (no reward).
    oracle, _ = gym_trairl.transfer("Hopper-v5", None, tmp_path / "oracle", "smoke")
    assert len(oracle.returns) == 2


def test_bad_tasks_and_demonstrations_are_named(tmp_path):
    make = hopper(1.0)
    with pytest.raises(ValueError, match="one demonstration set per source task: 2 sources, 1"):
        gym_trairl.train([make, "Hopper-v5"], [states_of(make)], tmp_path / "a", "smoke")
    with pytest.raises(TypeError, match="got dict"):
        gym_trairl.train([make], [{"obs": 1}], tmp_path / "b", "smoke")
    with pytest.raises(ValueError, match=r"finite \(n >= 2, d\) array, found shape \(5,\)"):
        gym_trairl.train([make], [np.zeros(5)], tmp_path / "c", "smoke")
    with pytest.raises(TypeError, match="returned a int, not a gymnasium.Env"):
        gym_trairl.transfer(lambda: 3, None, tmp_path / "d", "smoke")
    with pytest.raises(TypeError, match="registered env ID or a callable"):
        gym_trairl.transfer(3, None, tmp_path / "e", "smoke")


def test_package_declares_its_type_hints():
    """PEP 561: the ``py.typed`` marker is in the package and in its package data, so type
    checkers read gym_trairl's annotations from an installed wheel too."""
    from importlib.resources import files

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    from pathlib import Path

    assert files("gym_trairl").joinpath("py.typed").is_file()
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    package_data = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]
    assert "py.typed" in package_data["gym_trairl"]
