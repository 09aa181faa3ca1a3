"""Every reward learner points the right way on the point task of
:mod:`gym_trairl.analysis.direction`: after a short training, its reward rates the
expert's states above random actions' states and correlates with the true reward."""

from __future__ import annotations

import numpy as np
import pytest

from gym_trairl.analysis.direction import METHODS, direction, make_trainer
from gym_trairl.baselines import I2LConfig


def assert_points_the_right_way(reward, name: str) -> None:
    d = direction(reward)
    assert d.gap > 0, f"{name} rates random actions' states above the expert's (gap {d.gap:.3f})"
    assert d.pearson > 0.3, (
        f"{name}'s reward correlates with the true reward at r = {d.pearson:.2f}"
    )


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """Each method's reward after its short training, trained once for the module."""
    cache = {}

    def get(method: str):
        if method not in cache:
            run = tmp_path_factory.mktemp(method) / "run"
            cache[method] = make_trainer(method, run).train(progress=False)
        return cache[method]

    return get


@pytest.mark.parametrize("method", METHODS)
def test_the_learned_reward_rates_the_expert_above_random_actions(method, learned):
    assert_points_the_right_way(learned(method), method)


def test_the_check_fails_for_a_reward_turned_upside_down(learned):
    model = learned("trairl")
    with pytest.raises(AssertionError, match="rates random actions' states above"):
        assert_points_the_right_way(lambda s: -np.asarray(model(s)), "negated TraIRL")


def test_i2l_on_the_presets_log_std_learns_the_reward_upside_down(tmp_path):
    """Why I2L's learners start from its authors' log std: on the preset's (std 0.135) its
    reward rates the states the learner stays in above the expert's."""
    preset = I2LConfig(learner_log_std_init=None, authors_iterations=None)
    d = direction(make_trainer("i2l", tmp_path / "run", i2l=preset).train(progress=False))
    assert d.gap < 0 and d.pearson < 0 and not d.right_way


def test_an_unknown_method_and_stray_options_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown reward learner 'gail'"):
        make_trainer("gail", tmp_path / "a")
    with pytest.raises(ValueError, match="takes no trainer options"):
        make_trainer("trairl", tmp_path / "b", i2l=I2LConfig())
