"""Tasks given as registered env IDs or as env factories, for a user's own environments.

Everywhere a task is expected (a source of :class:`~gym_trairl.irl.TraIRLTrainer`, a target
of :func:`~gym_trairl.irl.transfer.transfer`) either form works: ``"Hopper-v5"``, or a
callable with no arguments that returns a new ``gymnasium.Env`` (``functools.partial(
gym.make, "Hopper-v5", xml_file=...)``, a lambda that edits the model, ...).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym

#: A registered env ID, or a callable returning a new environment.
EnvLike = str | Callable[[], gym.Env]


def make_env(env: EnvLike) -> gym.Env:
    """A new environment from an env ID or a factory; a clear error for anything else."""
    if isinstance(env, str):
        return gym.make(env)
    if not callable(env):
        raise TypeError(
            f"a task is a registered env ID or a callable returning a gymnasium.Env, "
            f"got {type(env).__name__}"
        )
    made = env()
    if not isinstance(made, gym.Env):
        raise TypeError(
            f"the env factory {task_name(env)!r} returned a {type(made).__name__}, "
            "not a gymnasium.Env"
        )
    return made


def task_name(env: EnvLike) -> str:
    """The name a task is recorded under: its ID, or its factory's ``__name__``."""
    if isinstance(env, str):
        return env
    func = getattr(env, "func", env)  # a functools.partial names its function
    return getattr(func, "__name__", type(env).__name__)
