"""Wrappers that apply a learned TraIRL reward; nothing here trains or imports torch.

* :class:`AbstractRewardWrapper`: a single ``gymnasium.Env``.
* :class:`VectorAbstractRewardWrapper`: a ``gymnasium.vector.VectorEnv``, batched.
* :class:`AbstractRewardVecEnvWrapper`: a Stable-Baselines3 ``VecEnv``, batched (imported
  on first use, since it needs Stable-Baselines3).
"""

from gym_trairl.wrappers.abstract_reward import AbstractRewardWrapper, VectorAbstractRewardWrapper

__all__ = ["AbstractRewardVecEnvWrapper", "AbstractRewardWrapper", "VectorAbstractRewardWrapper"]


def __getattr__(name: str):
    if name == "AbstractRewardVecEnvWrapper":
        from gym_trairl.wrappers.sb3 import AbstractRewardVecEnvWrapper

        return AbstractRewardVecEnvWrapper
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
