"""The source learners in worker processes and Ray actors (gym_trairl.learners.workers)."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import torch

from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config
from gym_trairl.learners.workers import (
    InProcessLearners,
    LearnerSpec,
    LearnerWorkerDied,
    ProcessLearners,
    default_workers,
)
from tests.conftest import SLOW

REAR, FRONT = "TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"
SMOKE = get_config("smoke", iterations=2)


def sources() -> list[SourceTask]:
    rng = np.random.default_rng(0)
    return [
        SourceTask(REAR, rng.normal(size=(400, 17))),
        SourceTask(FRONT, rng.normal(size=(400, 17))),
    ]


def train(run_dir, **placement) -> dict[str, np.ndarray]:
    """The reward file's tensors (its metadata holds wall times)."""
    from safetensors.numpy import load_file

    trainer = TraIRLTrainer(sources(), SMOKE, run_dir, seed=3, **placement)
    try:
        trainer.train(progress=False)
    finally:
        trainer.close()
    return load_file(run_dir / "reward.safetensors")


@pytest.fixture(scope="module")
def in_process_reward(tmp_path_factory) -> dict[str, np.ndarray]:
    return train(tmp_path_factory.mktemp("sequential") / "run", workers=1)


def assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@SLOW
def test_two_worker_processes_give_the_reward_file_of_one_process(tmp_path, in_process_reward):
    assert_same(train(tmp_path / "run", workers=2), in_process_reward)


def test_ray_actors_give_the_reward_file_of_one_process(tmp_path, in_process_reward, local_ray):
    assert_same(train(tmp_path / "run", workers=2, ray_address="local"), in_process_reward)


@SLOW
def test_a_killed_worker_stops_the_training_naming_its_source_and_the_run_resumes(tmp_path):
    run = tmp_path / "run"
    trainer = TraIRLTrainer(sources(), SMOKE, run, seed=3, workers=2)
    trainer.train(progress=False, stop_after=1)
    os.kill(trainer.learners.pids[1], signal.SIGKILL)  # worker 1 holds source 1
    with pytest.raises(LearnerWorkerDied, match=rf"source 1 \({FRONT}\).*SIGKILL.*resume"):
        trainer.train(progress=False)
    assert not (run / "reward.safetensors").exists()
    resumed = TraIRLTrainer(sources(), SMOKE, run, seed=3, resume=True, workers=2)
    assert resumed.iteration == 1  # the checkpoint of the last finished iteration
    try:
        model = resumed.train(progress=False)
    finally:
        resumed.close()
    assert model.config["training"]["iterations_done"] == SMOKE.iterations
    assert (run / "reward.safetensors").exists()


def test_an_env_factory_that_cannot_be_pickled_is_refused_before_the_run_starts(tmp_path):
    import gymnasium as gym

    tasks = [
        SourceTask(s.env_id, s.expert_states, make_env=lambda: gym.make(REAR)) for s in sources()
    ]
    with pytest.raises(ValueError, match="cannot be pickled.*workers=1"):
        TraIRLTrainer(tasks, SMOKE, tmp_path / "run", workers=2)
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="workers should be an int >= 1"):
        TraIRLTrainer(sources(), SMOKE, tmp_path / "run", workers=0)


def spec(seed: int, env=REAR) -> LearnerSpec:
    return LearnerSpec(source=env, env=env, config=SMOKE, seed=seed, reward_fn=None)


def test_in_process_learners_draw_from_their_own_generators():
    torch.manual_seed(0)
    np.random.seed(0)
    expected = torch.rand(3), np.random.rand(3)
    torch.manual_seed(0)
    np.random.seed(0)
    group = InProcessLearners([spec(1), spec(2)])
    try:
        group.call("collect_iteration")
        group.call("update")  # PPO shuffles its minibatches with numpy's global generator
        assert group.call("env_steps", [()]) == [SMOKE.learner_steps_per_iteration]  # the first
    finally:
        group.close()
    # The training's own numbers are untouched by the learners'.
    torch.testing.assert_close(torch.rand(3), expected[0])
    np.testing.assert_array_equal(np.random.rand(3), expected[1])


def test_a_remote_learner_answers_calls_and_reads_and_its_errors_keep_their_type():
    group = ProcessLearners([spec(1)], workers=1)
    try:
        learner = group[0]
        assert learner.env_steps == 0
        (rollouts,) = group.call("collect_iteration")
        assert learner.env_steps == SMOKE.learner_steps_per_iteration
        states = np.concatenate([r.states for r in rollouts])
        actions = np.concatenate([r.actions for r in rollouts])
        assert learner.log_prob(states, actions).shape == (len(states),)
        with pytest.raises(ValueError, match="clone_behaviour: states"):
            learner.clone_behaviour(states[:, :3], actions, 1)
    finally:
        group.close()


def test_an_error_in_one_worker_leaves_the_others_answers_in_order():
    group = ProcessLearners([spec(1), spec(2, FRONT)], workers=2)
    try:
        bad = np.zeros((4, 3))
        with pytest.raises(ValueError, match="clone_behaviour: states"):
            group.call("clone_behaviour", [(np.zeros((4, 17)), np.zeros((4, 6)), 1), (bad, bad, 1)])
        assert group.call("env_steps") == [0, 0]  # no stale answer left behind
        assert group.call("env_steps", [()]) == [0]  # args for the first learner only
    finally:
        group.close()


def test_the_default_is_the_usable_cores_capped_at_the_sources():
    assert default_workers(1) == 1
    assert 1 <= default_workers(64) <= len(os.sched_getaffinity(0))
