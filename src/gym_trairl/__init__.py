"""gym_trairl: transferable inverse reinforcement learning (TraIRL) as a Gymnasium plugin.

Importing the package registers every source and target task of the TraIRL paper::

    import gymnasium as gym
    env = gym.make("gym_trairl:TraIRLAnt-Legs12Disabled-v0")
"""

from gym_trairl.envs import ENV_IDS, register_envs

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "__version__", "register_envs"]

register_envs()
