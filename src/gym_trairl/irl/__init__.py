"""TraIRL: Algorithm 1 (training in source tasks) and Algorithm 2 (transfer to a target)."""

from gym_trairl.irl.config import PRESETS, TraIRLConfig, get_config
from gym_trairl.irl.trainer import SourceTask, TraIRLTrainer

__all__ = ["PRESETS", "SourceTask", "TraIRLConfig", "TraIRLTrainer", "get_config"]
