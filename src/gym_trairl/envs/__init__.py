"""The TraIRL task family and its registration table.

Every ID is generated from :data:`TASKS`: one row per task, its entry point and keyword
arguments. Importing :mod:`gym_trairl` registers them all with Gymnasium.
"""

from __future__ import annotations

import warnings
from itertools import combinations

import gymnasium as gym

from gym_trairl.envs.ant import ANT_NUM_LEGS, TraIRLAntEnv
from gym_trairl.envs.assistive import (
    ELBOW_JOINT,
    EPISODE_STEPS,
    PLACEMENT_NOISE_V1,
    PLACEMENT_NOISE_V2,
    WRIST_JOINT,
    TraIRLAssistiveEnv,
)
from gym_trairl.envs.half_cheetah import TraIRLHalfCheetahEnv

__all__ = [
    "ENV_IDS",
    "VALIDATION_ENV_IDS",
    "TASKS",
    "TraIRLAntEnv",
    "TraIRLAssistiveEnv",
    "TraIRLHalfCheetahEnv",
    "register_envs",
]

#: Episode length of the locomotion tasks (Gymnasium's v5 default); the assistive tasks'
#: is :data:`gym_trairl.envs.assistive.EPISODE_STEPS` (200).
MAX_EPISODE_STEPS = 1000


def _ant_tasks() -> dict[str, dict]:
    tasks = {"TraIRLAnt-NoDisability-v0": {"disabled_legs": ()}}
    for count in (1, 2, 3):
        for legs in combinations(range(ANT_NUM_LEGS), count):
            label = ("Leg" if count == 1 else "Legs") + "".join(map(str, legs))
            tasks[f"TraIRLAnt-{label}Disabled-v0"] = {"disabled_legs": legs}
    return tasks


def _assistive_tasks() -> dict[str, dict]:
    """The twelve assistive tasks as ``-v0`` (the robot in one place) and as ``-v1`` (the
    robot placed anew in every episode, ``PLACEMENT_NOISE_V1``); the eight feeding and
    scratch-itch tasks also as ``-v2`` (placed anew over twice the range,
    ``PLACEMENT_NOISE_V2``)."""
    tasks = {}
    for prefix, task, joint, joint_name in (
        ("Feeding", "feeding", WRIST_JOINT, "Wrist"),
        ("ScratchItch", "scratch_itch", WRIST_JOINT, "Wrist"),
        ("Drinking", "drinking", ELBOW_JOINT, "Elbow"),
    ):
        for tremor in (False, True):
            patient = "Tremor" if tremor else "Static"
            base = {"task": task, "tremor": tremor}
            tasks[f"TraIRL{prefix}-{patient}-v0"] = {**base, "disabled_joints": ()}
            disabled = {**base, "disabled_joints": (joint,)}
            tasks[f"TraIRL{prefix}-{patient}{joint_name}Disabled-v0"] = disabled
    placed = {
        env_id.removesuffix("-v0") + "-v1": {
            **kw,
            "placement_noise": PLACEMENT_NOISE_V1[kw["task"]],
        }
        for env_id, kw in tasks.items()
    }
    wide = {
        env_id.removesuffix("-v0") + "-v2": {
            **kw,
            "placement_noise": PLACEMENT_NOISE_V2[kw["task"]],
        }
        for env_id, kw in tasks.items()
        if kw["task"] in PLACEMENT_NOISE_V2
    }
    return {**tasks, **placed, **wide}


_ASSISTIVE = _assistive_tasks()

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
    **{
        env_id: ("gym_trairl.envs.assistive:TraIRLAssistiveEnv", kw)
        for env_id, kw in _ASSISTIVE.items()
    },
}

#: Every task of the paper (its source and target tasks).
ENV_IDS: tuple[str, ...] = tuple(TASKS)

#: Tasks outside the paper, registered as validation targets: values of a recipe are chosen
#: on them, never on a test target. ID -> (entry point, keyword arguments).
VALIDATION_TASKS: dict[str, tuple[str, dict]] = {
    "TraIRLHalfCheetah-Weakened-v0": (
        "gym_trairl.envs.half_cheetah:TraIRLHalfCheetahEnv",
        {"disabled_legs": (), "gear_scale": 0.75},
    ),
    "TraIRLHalfCheetah-Strengthened-v0": (
        "gym_trairl.envs.half_cheetah:TraIRLHalfCheetahEnv",
        {"disabled_legs": (), "gear_scale": 1.25},
    ),
}

#: Every validation task's ID.
VALIDATION_ENV_IDS: tuple[str, ...] = tuple(VALIDATION_TASKS)


#: Gymnasium's hint on ``gym.make`` of an ID whose name is also registered with a higher
#: version ("The environment X-v0 is out of date. You should consider upgrading to version
#: `v2`."). The assistive ``-v0``, ``-v1`` and ``-v2`` IDs are variants of one task (where
#: the robot stands), not releases that replace each other, so for this package's IDs the
#: hint misleads and is filtered (any other package's IDs keep it).
VARIANT_VERSION_HINT = r".*The environment TraIRL\S+ is out of date\."


def ignore_variant_version_hint() -> None:
    """Filter Gymnasium's "out of date" hint for this package's IDs (see
    :data:`VARIANT_VERSION_HINT`); called on import, idempotent."""
    warnings.filterwarnings("ignore", message=VARIANT_VERSION_HINT, category=DeprecationWarning)


def register_envs() -> None:
    """Register every task of :data:`TASKS` and :data:`VALIDATION_TASKS` (idempotent), and
    filter Gymnasium's "out of date" hint for their variants
    (:func:`ignore_variant_version_hint`)."""
    ignore_variant_version_hint()
    for env_id, (entry_point, kwargs) in {**TASKS, **VALIDATION_TASKS}.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                max_episode_steps=EPISODE_STEPS if env_id in _ASSISTIVE else MAX_EPISODE_STEPS,
                kwargs=kwargs,
            )
