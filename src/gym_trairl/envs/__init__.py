"""The TraIRL task family and its registration table.

Every ID is generated from :data:`TASKS`: one row per task, its entry point and keyword
arguments. Importing :mod:`gym_trairl` registers them all with Gymnasium.
"""

from __future__ import annotations

from itertools import combinations

import gymnasium as gym

from gym_trairl.envs.ant import ANT_NUM_LEGS, TraIRLAntEnv
from gym_trairl.envs.half_cheetah import TraIRLHalfCheetahEnv

__all__ = ["ENV_IDS", "TASKS", "TraIRLAntEnv", "TraIRLHalfCheetahEnv", "register_envs"]

#: Episode length of every registered MuJoCo task (Gymnasium's v5 default).
MAX_EPISODE_STEPS = 1000


def _ant_tasks() -> dict[str, dict]:
    tasks = {"TraIRLAnt-NoDisability-v0": {"disabled_legs": ()}}
    for count in (1, 2, 3):
        for legs in combinations(range(ANT_NUM_LEGS), count):
            label = ("Leg" if count == 1 else "Legs") + "".join(map(str, legs))
            tasks[f"TraIRLAnt-{label}Disabled-v0"] = {"disabled_legs": legs}
    return tasks


#: ID -> (entry point, keyword arguments) of every registered task.
TASKS: dict[str, tuple[str, dict]] = {
    **{
        f"TraIRLHalfCheetah-{name}-v0": ("gym_trairl.envs.half_cheetah:TraIRLHalfCheetahEnv", kw)
        for name, kw in (
            ("NoDisability", {"disabled_legs": ()}),
            ("RearDisabled", {"disabled_legs": ("rear",)}),
            ("FrontDisabled", {"disabled_legs": ("front",)}),
        )
    },
    **{env_id: ("gym_trairl.envs.ant:TraIRLAntEnv", kw) for env_id, kw in _ant_tasks().items()},
}

#: Every ID registered by this package.
ENV_IDS: tuple[str, ...] = tuple(TASKS)


def register_envs() -> None:
    """Register every task of :data:`TASKS` with Gymnasium (idempotent)."""
    for env_id, (entry_point, kwargs) in TASKS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                max_episode_steps=MAX_EPISODE_STEPS,
                kwargs=kwargs,
            )
