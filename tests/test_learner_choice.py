"""The learner-choice benchmark: its candidates build learners, a test target is refused,
and a run's record is reused and summarized."""

from __future__ import annotations

import json

import pytest

from gym_trairl.irl.config import get_config
from gym_trairl.learners.learner import Learner
from tests.conftest import load_benchmark

ANT01 = "TraIRLAnt-Legs01Disabled-v0"


@pytest.fixture
def choice(tmp_path, monkeypatch):
    module = load_benchmark("learner_choice")
    common = load_benchmark("common")
    monkeypatch.setattr(module, "RESULTS_DIR", tmp_path / "results")
    monkeypatch.setattr(common, "RESULTS_DIR", tmp_path / "results")
    return module


@pytest.mark.parametrize("name", sorted(load_benchmark("learner_choice").CANDIDATES))
def test_every_candidate_builds_its_learner_with_its_settings(name):
    _, overrides = load_benchmark("learner_choice").CANDIDATES[name]
    config = get_config("cpu", learner_backend="sb3", **overrides)
    on_ant = config.for_task(ANT01)
    for field, value in overrides.items():  # over the preset's Ant values, too
        assert getattr(on_ant, field) == (tuple(value) if isinstance(value, list) else value)
    learner = Learner(ANT01, on_ant, seed=0, reward_fn=None)
    try:
        model = learner.model
        expected = dict(on_ant.learner_kwargs)
        assert type(model).__name__ == config.learner
        if config.learner == "SAC":
            assert model.learning_starts == expected["learning_starts"]
            assert config.for_task(ANT01).transfer_steps == overrides["transfer_steps"]
            return
        assert model.learning_rate == expected["learning_rate"]
        assert model.gamma == expected["gamma"]
        assert model.n_steps == (config.learner_rollout_steps or config.learner_steps_per_iteration)
        assert model.policy.log_std.detach().mean().item() == pytest.approx(
            config.learner_log_std_init
        )
    finally:
        learner.close()


def test_a_test_target_is_refused(choice):
    with pytest.raises(SystemExit):
        choice.main(["--target", "TraIRLAnt-Legs13Disabled-v0"])


def test_a_committed_record_is_reused_and_summarized(choice, monkeypatch):
    record = {
        "candidate": "ppo-cpu",
        "target": ANT01,
        "seed": 0,
        "overrides": {},
        "env_steps": 1000,
        "wall_time_s": 60.0,
        "evaluation": {"mean": 1234.0, "std": 5.0},
        "machine": {
            "git_commit": "abc1234",
            "platform": "p",
            "cpu_count": 2,
            "python": "3",
            "date_utc": "2026-12-24 19:00",
        },
    }
    path = choice.result_path(ANT01, "ppo-cpu", 0)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(record))

    def no_training(*args, **kwargs):
        raise AssertionError("a committed candidate is not trained again")

    monkeypatch.setattr("gym_trairl.irl.transfer.transfer", no_training)
    choice.main(["--candidates", "ppo-cpu"])
    summary = json.loads((choice.RESULTS_DIR / "learner_choice.json").read_text())
    assert summary["rows"][0]["per_seed"] == [1234.0] and summary["rows"][0]["commits"] == [
        "abc1234"
    ]
    assert (
        "| Ant-Legs01Disabled-v0 | `ppo-cpu` |"
        in (choice.RESULTS_DIR / "learner_choice.md").read_text()
    )
