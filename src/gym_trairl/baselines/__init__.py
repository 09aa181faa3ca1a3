"""The paper's baselines as reward learners beside TraIRL (``benchmarks/transfer.py``
methods): each trains from the same source tasks and demonstrations, with the same RL
learners, checkpoints and resumes the same way, and writes a state-only reward file that
:class:`~gym_trairl.wrappers.AbstractRewardWrapper` applies unchanged.

* :class:`~gym_trairl.baselines.airl_me.AIRLMETrainer`: AIRL with multiple experts.
"""

from gym_trairl.baselines.airl_me import AIRL_ME, AIRLMEConfig, AIRLMESource, AIRLMETrainer

__all__ = ["AIRL_ME", "AIRLMEConfig", "AIRLMESource", "AIRLMETrainer"]
