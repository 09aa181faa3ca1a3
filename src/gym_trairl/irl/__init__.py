"""TraIRL: Algorithm 1 (training in source tasks) and Algorithm 2 (transfer to a target)."""

from gym_trairl.irl.config import PRESETS, TraIRLConfig, get_config

__all__ = ["PRESETS", "SourceTask", "TraIRLConfig", "TraIRLTrainer", "get_config"]


def __getattr__(name: str):
    # The trainer imports the learners (gym_trairl.learners), which import this package's
    # config and tasks: it is loaded on first use, not with the package.
    if name in ("SourceTask", "TraIRLTrainer"):
        from gym_trairl.irl import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
