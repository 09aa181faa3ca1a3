"""gym_trairl: transferable inverse reinforcement learning (TraIRL) as a Gymnasium plugin.

Importing the package registers every source and target task of the TraIRL paper::

    import gymnasium as gym
    env = gym.make("gym_trairl:TraIRLAnt-Legs12Disabled-v0")

:func:`train` and :func:`transfer` (:mod:`gym_trairl.api`) learn a reward from any tasks'
demonstrations and train a policy on it; they import torch only when called.
"""

from gym_trairl.envs import ENV_IDS, register_envs

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "__version__", "register_envs", "train", "transfer"]

register_envs()


def __getattr__(name: str):
    if name in ("train", "transfer"):
        from gym_trairl import api

        return getattr(api, name)
    raise AttributeError(f"module 'gym_trairl' has no attribute {name!r}")
