"""What the baselines' trainers share: transition rows and their export as a reward file."""

from __future__ import annotations

import numpy as np
import torch

from gym_trairl.irl.networks import to_reward_model
from gym_trairl.rewards import RewardModel


def require_ppo(method: str, config) -> None:
    """An adversarial baseline's discriminator reads log pi: its learners must be PPO."""
    if config.learner != "PPO":
        raise ValueError(
            f"{method} needs PPO learners (its discriminator reads log pi), got {config.learner}"
        )


def transition_rows(states, actions, next_states, flags) -> torch.Tensor:
    """Raw rows ``[s, a, s', flag]`` (float64), one per transition; :func:`split_transitions`
    takes them apart."""
    flags = np.asarray(flags, dtype=float)[:, None]
    return torch.as_tensor(np.hstack([states, actions, next_states, flags]), dtype=torch.float64)


def split_transitions(rows: torch.Tensor, obs_dim: int):
    """``(s, a, s', flag)`` of rows ``[s, a, s', flag]`` (the flag: done, or episode end)."""
    d = obs_dim
    a = rows.shape[1] - 2 * d - 1
    return rows[:, :d], rows[:, d : d + a], rows[:, d + a : 2 * d + a], rows[:, -1]


def ground_reward_model(trainer, net, training: dict, expert_sample: bool = False) -> RewardModel:
    """``net`` as a ground-state reward file (no encoder) on ``trainer``'s fixed expert-state
    normalization; ``training`` (the method and its settings) is stored with the trainer's
    config, seed and iterations. ``expert_sample``: store a sample of the sources' expert
    states with it (what an exported reward file holds, see ``trairl check``)."""
    model = to_reward_model(
        None,
        net,
        trainer.obs_mean,
        trainer.obs_std,
        source_env_ids=[s.env_id for s in trainer.sources],
        training={
            **training,
            "config": trainer.config.to_dict(),
            "seed": trainer.seed,
            "iterations_done": trainer.iteration,
        },
        observation_size=trainer.obs_dim,
    )
    if expert_sample:
        model = model.with_expert_sample({s.env_id: s.expert_states for s in trainer.sources})
    return model
