"""The RL learners of Algorithms 1 and 2: Stable-Baselines3's PPO and SAC, trained by SB3
(torch) or SBX (JAX), on a learned reward that keeps changing.

* :mod:`.learner`: :class:`Learner`, one source's or a target's learner (relabelled rollouts
  and replay, termination handling, goal shaping, evaluation, checkpoints);
* :mod:`.backends`: the SB3 / SBX model factory and the numpy policy snapshot;
* :mod:`.demonstration_resets`: episodes that start from an expert's states.
"""

from gym_trairl.learners.learner import Learner

__all__ = ["Learner"]
