"""The reward sensitivity analysis."""

from __future__ import annotations

import numpy as np
import torch

from gym_trairl.analysis.sensitivity import reward_sensitivity
from gym_trairl.irl.networks import RewardNet, to_reward_model


def test_sensitivity_finds_the_only_dimension_the_reward_reads():
    torch.manual_seed(0)
    reward = RewardNet(5, hidden_sizes=(4,), output="identity")
    with torch.no_grad():
        reward.net[0].weight[:, [0, 1, 3, 4]] = 0.0  # the reward reads dimension 2 alone
    model = to_reward_model(None, reward, np.zeros(5), np.ones(5), observation_size=5)
    states = np.random.default_rng(0).normal(size=(50, 5))
    sens = reward_sensitivity(model, states, np.ones(5))
    assert np.abs(sens[[0, 1, 3, 4]]).max() < 1e-9
    assert abs(sens[2]) > 1e-3


def test_transfer_check_compares_the_policy_with_the_expert_and_random(
    tmp_path, cheetah_reward_file
):
    from gym_trairl.analysis.transfer_check import check
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    target = "TraIRLHalfCheetah-NoDisability-v0"
    transfer(target, cheetah_reward_file, get_config("smoke"), tmp_path / "t", progress=False)
    rows = {r["policy"]: r for r in check(tmp_path / "t", cheetah_reward_file)}
    assert set(rows) == {"transferred", "random", "expert"}
    assert rows["expert"]["true_return"] > 3000 > rows["random"]["true_return"]
    for row in rows.values():
        assert np.isfinite(row["learned_reward_per_step"]) and "torso_angle" in row
