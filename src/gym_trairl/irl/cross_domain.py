"""One-shot cross-domain transfer (paper appendix "Transfer learning from Ant to Half
Cheetah", Fig. "cycle diagram"): a reward learned in one domain trains a policy in a domain
with other observations, from one expert trajectory of the target domain.

The source domain's R_theta, D_omega, p_phi and q_psi^i (a :class:`SourceModel`) stay
fixed. A new encoder p_phi^t (the target's observations to the source's abstract space, the
same latent size) and decoder q_psi^t are trained with

    L = lambda_VAE L_VAE(phi^t, psi^t) + lambda_WGAN L_WGAN(phi^t) + lambda_Cycle L_Cycle(phi^t)

* L_VAE: the target's VAE loss on the one trajectory's states and the target learner's;
* L_WGAN(phi^t) = E_L[D_omega(z)] - E_E[D_omega(z)], z ~ p_phi^t: the fixed critic, so the
  target expert's abstract states go where the critic rates the source experts' (the
  paper's gradient-penalty term is left out: with D_omega fixed it does not constrain the
  critic, only moves the encoder's interpolates);
* L_Cycle = KL(p_phi^t(z | s^t) || p_phi(z | s^i)), s^i = q_psi^i(z^t), z^t ~ p_phi^t(z | s^t):
  a target state's abstract state agrees with that of its reconstruction in the source
  domain (averaged over the source decoders).

One target learner trains on R_theta(mu_phi^t(s)) meanwhile, as in Algorithm 1 (the
encoder's updates change its reward every iteration). The result is an ordinary reward
file (the target's encoder, the source's reward), which ``AbstractRewardWrapper`` applies
to the target and Algorithm 2 transfers to a fresh learner; the adapted learner's own
policy is evaluated too (``source_evaluation.json``, the target's true reward).

``cycle_weight=0`` is the same pipeline without the cycle loss (the paper's comparison).

Zero-shot (``relabel``): no target demonstration at all, a goal criterion instead. The
"expert" states of L_VAE and L_WGAN are the learner's own states with the goal features
replaced by expert-level values (the appendix's variant of hindsight relabelling; for
HalfCheetah, the forward velocity set to a high value), so the fixed critic pulls the
abstract states of goal-reaching states toward the source experts'. The trainer's
normalization comes from states of random actions in the target, relabelled the same way.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import torch

from gym_trairl.irl.abstraction import Decoder, Encoder, sample_latent, vae_loss
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.objectives import critic_value
from gym_trairl.irl.source_model import SourceModel
from gym_trairl.irl.trainer import SourceTask, TraIRLTrainer
from gym_trairl.rewards import RewardModel


def gaussian_kl(mean_p, log_std_p, mean_q, log_std_q) -> torch.Tensor:
    """KL(N(mean_p, std_p^2) || N(mean_q, std_q^2)) of diagonal Gaussians, summed over the
    last dimension."""
    var_p, var_q = torch.exp(2 * log_std_p), torch.exp(2 * log_std_q)
    kl = log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5
    return kl.sum(-1)


class OneShotTrainer(TraIRLTrainer):
    """Adapt a source domain's abstraction to a target domain from one expert trajectory.

    Args:
        target: the target task with its one expert trajectory's states (``SourceTask``).
        source: the source domain's :class:`SourceModel` (or its file).
        config: the target learner's settings, the VAE's sizes and steps (``vae_steps``,
            ``warmup_steps``, ``kl_weight``, ``vae_weight``, ``lr``), ``iterations``; its
            ``latent_size`` is the source model's.
        run_dir, seed, resume, **loop_options: as for :class:`~gym_trairl.irl.TraIRLTrainer`.
        cycle_weight: lambda_Cycle (0: without the cycle loss).
        wgan_weight: lambda_WGAN of the encoder's critic term.
        relabel: zero-shot: ``{observation index: expert-level value}``, the goal
            criterion; ``target``'s states are then only for the normalization (see
            :func:`zero_shot_task`), and each update's expert states are relabelled learner
            states.
    """

    PROGRESS_KEYS = ("w1",)
    WRITES_SOURCE_MODEL = False

    def __init__(
        self,
        target: SourceTask,
        source: SourceModel | str | os.PathLike,
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        cycle_weight: float = 1.0,
        wgan_weight: float = 1.0,
        relabel: Mapping[int, float] | None = None,
        **loop_options,
    ):
        self.source = source if isinstance(source, SourceModel) else SourceModel.load(source)
        d = np.asarray(target.expert_states).shape[-1]
        self.relabel = {int(k): float(v) for k, v in (relabel or {}).items()}
        if any(not 0 <= k < d for k in self.relabel):
            raise ValueError(
                f"relabel indexes observation dimensions 0..{d - 1}, found {sorted(self.relabel)}"
            )
        if not (cycle_weight >= 0 and wgan_weight >= 0):
            raise ValueError(
                f"cycle_weight and wgan_weight should be >= 0, found {cycle_weight}, {wgan_weight}"
            )
        if target.env_id in self.source.sources:
            raise ValueError(
                f"{target.env_id} is a source of the source model: one-shot transfer is for a "
                "task the source model never saw"
            )
        self.cycle_weight, self.wgan_weight = float(cycle_weight), float(wgan_weight)
        config = config.for_task(target.env_id).replace(
            latent_size=self.source.latent_size, domain_values={}
        )
        super().__init__([target], config, run_dir, seed, resume, **loop_options)

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        cfg = self.config
        self._build_buffers()
        self.support = None
        self.expert = [self._tensor(s.expert_states) for s in self.sources]
        self.latent = latent = self.source.latent_size
        self.encoder = Encoder(self.obs_dim, latent, cfg.encoder_hidden)
        self.decoders = torch.nn.ModuleList([Decoder(latent, self.obs_dim, cfg.decoder_hidden)])
        params = [*self.encoder.parameters(), *self.decoders.parameters()]
        self.vae_opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.critic, self.reward = self.source.critic, self.source.reward  # fixed
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    # -- the update --------------------------------------------------------------------------
    def cycle_loss(self, states: torch.Tensor) -> torch.Tensor:
        """L_Cycle of normalized target states, averaged over the source decoders."""
        mean_t, log_std_t = self.encoder(states)
        z = sample_latent(mean_t, log_std_t)
        losses = []
        for decoder in self.source.decoders:
            mean_s, log_std_s = self.source.encoder(decoder(z))
            losses.append(gaussian_kl(mean_t, log_std_t, mean_s, log_std_s).mean())
        return torch.stack(losses).mean()

    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """L_VAE + L_WGAN (the fixed critic) + L_Cycle on the target encoder and decoder;
        the reward and the critic stay the source's."""
        cfg, n = self.config, self.config.batch_size
        buffer = torch.cat(list(self.learner_states[0]))
        steps = max(cfg.vae_steps, cfg.warmup_steps) if self.iteration == 0 else cfg.vae_steps
        stats: dict[str, float] = {}
        for _ in range(steps):
            e = self._relabelled(self._sample(buffer, n // 2)) if self.relabel else None
            if e is None:
                e = self._sample(self.expert[0], n // 2)
            lrn = self._with_background(self._sample(buffer, n // 2), 0)
            states = torch.cat([e, lrn])
            task_loss, recon, kl, z = vae_loss(
                self.encoder, self.decoders[0], states, cfg.kl_weight
            )
            wgan = -critic_value(self.critic, z[: n // 2], z[n // 2 :])
            cycle = self.cycle_loss(states) if self.cycle_weight else torch.zeros(())
            loss = cfg.vae_weight * task_loss + self.wgan_weight * wgan + self.cycle_weight * cycle
            self.vae_opt.zero_grad()
            loss.backward()
            self.vae_opt.step()
            stats = {
                "vae_reconstruction": recon.item(),
                "vae_kl": kl.item(),
                "cycle_loss": float(cycle.detach()),
            }
        stats.update(self._diagnostics(latest))
        return stats

    def _relabelled(self, states: torch.Tensor) -> torch.Tensor:
        """Normalized states with the goal features set to their expert-level values."""
        out = states.clone()
        for k, v in self.relabel.items():
            out[:, k] = float((v - self.obs_mean[k]) / self.obs_std[k])
        return out

    # -- export and checkpoints ----------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """The target's encoder with the source's reward, on the target's normalization."""
        training = {
            "method": "TraIRL zero-shot cross-domain"
            if self.relabel
            else "TraIRL one-shot cross-domain",
            "source_model_sources": self.source.sources,
            "source_model_config": self.source.config.to_dict(),
            "cycle_weight": self.cycle_weight,
            "wgan_weight": self.wgan_weight,
            "relabel": {str(k): v for k, v in self.relabel.items()} or None,
        }
        return self._reward_file(self.encoder, self.reward, training, expert_sample)

    def _torch_state(self) -> dict:
        return {
            "encoder": self.encoder.state_dict(),
            "decoders": self.decoders.state_dict(),
            "vae_opt": self.vae_opt.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }

    def _load_torch_state(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        self.decoders.load_state_dict(state["decoders"])
        self.vae_opt.load_state_dict(state["vae_opt"])
        torch.set_rng_state(state["torch_rng"])


def zero_shot_task(
    env_id, relabel: Mapping[int, float], episodes: int = 5, seed: int = 0
) -> SourceTask:
    """The target of zero-shot transfer: states of random actions in ``env_id`` and the same
    states with the goal features relabelled, for the trainer's normalization (so it spans
    both the reached and the goal values); no demonstration is read."""
    from gym_trairl.analysis.abstraction import rollout_states

    states, _ = rollout_states(env_id, None, episodes=episodes, seed=seed)
    goal = states.copy()
    for k, v in relabel.items():
        goal[:, int(k)] = float(v)
    return SourceTask(env_id, np.concatenate([states, goal]))
