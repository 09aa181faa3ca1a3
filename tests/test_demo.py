"""The demonstration's task table covers every registered task."""

from __future__ import annotations

import gym_trairl
from gym_trairl.demo import task_table


def test_the_task_table_has_a_row_for_every_task():
    rows = {row["env_id"]: row for row in task_table(episodes=1)}
    assert set(rows) == set(gym_trairl.ENV_IDS)
    assert rows["TraIRLAnt-Legs12Disabled-v0"]["disabled"] == (1, 2)
    assert rows["TraIRLDrinking-StaticElbowDisabled-v0"]["disabled"] == (3,)
    assert rows["TraIRLFeeding-Static-v0"]["obs_dim"] == 25
