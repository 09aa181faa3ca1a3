"""What the baselines' trainers share: transition rows and their export as a reward file."""

from __future__ import annotations

import math

import numpy as np
import torch

from gym_trairl.irl.trainer import VAEUpdates
from gym_trairl.rewards import RewardModel


def require_ppo(method: str, config) -> None:
    """An adversarial baseline's discriminator reads log pi: its learners must be PPO."""
    if config.learner != "PPO":
        raise ValueError(
            f"{method} needs PPO learners (its discriminator reads log pi), got {config.learner}"
        )


def with_learner_log_std(method: str, config, log_std: float | None):
    """``config`` with the initial log std of the PPO policy that ``method``'s authors' code
    starts from (``None``: the preset's own).

    An adversarial discriminator ``sigmoid(f - log pi(a | s))`` reads the learner's density,
    and with the ``cpu`` preset's log std of -2 (std 0.135) a learner explores too little for
    its discriminator to learn a direction (``docs/training_notes.md``, "The baselines'
    direction"). The transfers and the oracle keep the preset's learner.
    """
    if log_std is None:
        return config
    if not math.isfinite(log_std):
        raise ValueError(f"{method}: learner_log_std_init should be finite, got {log_std}")
    return config.replace(learner_log_std_init=float(log_std))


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
    return trainer._reward_file(None, net, training, expert_sample)


class VAEAbstraction(VAEUpdates):
    """TraIRL's abstraction for a method whose buffers hold transition rows: the encoder
    and decoders of Algorithm 1 (the preset's sizes, ``shared_decoder``, optimizer), trained
    with L_VAE on the sources' expert states and the next states of the learners' rows.
    Mixed into an :class:`~gym_trairl.irl.loop.IRLLoop` subclass."""

    @staticmethod
    def abstraction_config(method: str, config):
        """``config`` for a method on TraIRL's abstraction: it needs ``abstraction="vae"``,
        and with no WGAN critic of its own the encoder learns from L_VAE alone."""
        if config.abstraction != "vae":
            raise ValueError(
                f"{method} uses TraIRL's abstraction: abstraction='vae' expected, got "
                f"{config.abstraction!r}"
            )
        return config.replace(use_encoder_wgan=False)

    def _build_abstraction(self) -> None:
        """The expert states as tensors and the VAE (``VAEUpdates._build_vae``)."""
        self.expert = [self._tensor(s.expert_states) for s in self.sources]
        self._build_vae()

    def _update_vae_on_rows(self) -> dict:
        """L_VAE for this iteration (``warmup_steps`` in the first) on the buffers' rows."""
        cfg = self.config
        buffers = [
            self._tensor(split_transitions(torch.cat(list(b)), self.obs_dim)[2].numpy())
            for b in self.learner_states
        ]
        steps = max(cfg.vae_steps, cfg.warmup_steps) if self.iteration == 0 else cfg.vae_steps
        return self._update_vae(buffers, steps)

    def _abstract(self, states: torch.Tensor) -> torch.Tensor:
        """mu_phi of normalized states, the encoder frozen."""
        with torch.no_grad():
            return self.encoder(states)[0]

    def _vae_state(self) -> dict:
        return {
            "encoder": self.encoder.state_dict(),
            "decoders": self.decoders.state_dict(),
            "vae_opt": self.vae_opt.state_dict(),
        }

    def _load_vae_state(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        self.decoders.load_state_dict(state["decoders"])
        self.vae_opt.load_state_dict(state["vae_opt"])

    def _abstract_reward_model(self, net, training: dict, expert_sample: bool) -> RewardModel:
        """``net`` on mu_phi as a reward file with the encoder (no support penalty)."""
        return self._reward_file(self.encoder, net, training, expert_sample)
