"""Source learners that start episodes from their expert's states (``learner_demo_reset``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gym_trairl  # noqa: F401
from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config
from gym_trairl.irl.transfer import transfer
from gym_trairl.learners.demonstration_resets import DemonstrationResets
from gym_trairl.learners.learner import Learner

REAR, FRONT = "TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"
ANT = "TraIRLAnt-Legs12Disabled-v0"


def visited_states(env_id: str, steps: int = 40, seed: int = 0) -> np.ndarray:
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    states = [env.step(env.action_space.sample())[0] for _ in range(steps)]
    env.close()
    return np.asarray(states)


@pytest.mark.parametrize("env_id", [REAR, ANT])
def test_a_reset_starts_from_a_demonstration_state_observed_as_it_was(env_id):
    states = visited_states(env_id)
    env = DemonstrationResets(gym.make(env_id), states, probability=1.0, seed=3)
    obs, info = env.reset(seed=1)
    assert info["demonstration_reset"]
    assert np.min(np.abs(states - obs).max(axis=1)) < 1e-9  # one of the states, exactly
    env.step(env.action_space.sample())  # the episode goes on from there


def test_the_share_of_demonstration_resets_is_the_probability():
    env = DemonstrationResets(gym.make(REAR), visited_states(REAR), probability=0.5, seed=0)
    shares = [env.reset(seed=k)[1]["demonstration_reset"] for k in range(200)]
    assert 0.4 < np.mean(shares) < 0.6


def test_bad_probabilities_states_and_tasks_are_refused():
    states = visited_states(REAR)
    with pytest.raises(ValueError, match=r"probability in \(0, 1\] expected, got 0"):
        DemonstrationResets(gym.make(REAR), states, probability=0.0)
    with pytest.raises(ValueError, match=r"shape \(n >= 1, 17\) expected, found \(40, 5\)"):
        DemonstrationResets(gym.make(REAR), states[:, :5], probability=0.5)
    feeding = gym.make("TraIRLFeeding-Static-v0")
    zeros = np.zeros((2, feeding.observation_space.shape[0]))
    with pytest.raises(ValueError, match="is not its MuJoCo state"):
        DemonstrationResets(feeding, zeros, probability=0.5)
    with pytest.raises(ValueError, match=r"learner_demo_reset must be in \[0, 1\]"):
        get_config("smoke", learner_demo_reset=1.5)


def test_source_learners_reset_to_their_experts_states_and_a_target_refuses_it(tmp_path):
    config = get_config("smoke", learner_demo_reset=1.0)
    sources = [SourceTask(e, visited_states(e, seed=k)) for k, e in enumerate((REAR, FRONT))]
    trainer = TraIRLTrainer(sources, config, tmp_path / "run")
    for source, learner in zip(sources, trainer.learners, strict=True):
        env = learner.venv.venv.envs[0]
        while not isinstance(env, DemonstrationResets):
            env = env.env
        assert env.states is not None and np.array_equal(env.states, source.expert_states)
    first = trainer.learners[0].collect_rollout()
    assert len(first) == config.learner_rollout_steps
    with pytest.raises(ValueError, match="only a source learner has"):
        Learner(REAR, config, seed=0, reward_fn=None)
    with pytest.raises(ValueError, match="a transfer's target has none"):
        transfer(FRONT, None, config, tmp_path / "transfer")
    assert not (tmp_path / "transfer").exists()
