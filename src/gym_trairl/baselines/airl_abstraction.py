"""AIRL with the TraIRL abstraction (paper appendix "Integrate abstract states into other
IRL algorithms"): TraIRL's VAE, with AIRL's discriminator in place of f-IRL's critic and
covariance reward.

The encoder and the decoders are TraIRL's (one GLU encoder shared by the sources, the
preset's decoders), trained with L_VAE on expert and learner states of every source as in
Algorithm 1. The AIRL discriminator of source i reads the state reward through the
abstraction, the encoder frozen (as TraIRL's reward update freezes it):

    f_i(s, s') = g(mu_phi(s)) + gamma * (1 - done) * h_i(s') - h_i(s)
    D_i = sigmoid(f_i - log pi_i(a | s))

with the per-source shaping terms h_i on the (normalized) ground state, as in AIRL-ME
(:mod:`gym_trairl.baselines.airl_me`, whose settings, loop and learners this uses
unchanged). The reward that transfers is g(mu_phi(s)), written as a reward file with the
encoder, like TraIRL's.

What differs from TraIRL's own recipe, and why: no WGAN critic (AIRL's discriminator takes
its place), so the encoder's WGAN term and the critic's background states are not used;
background states (``background_share``) still reach the VAE, as in TraIRL. The paper
gives no settings of its own for this variant: g, h_i and the discriminator's optimizer
are AIRL-ME's table, the VAE is the preset's.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, replace

import torch

from gym_trairl.baselines.airl_me import AIRL_ME, AIRLMEConfig, AIRLMESource, AIRLMETrainer
from gym_trairl.baselines.common import VAEAbstraction
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.networks import RewardNet, mlp
from gym_trairl.rewards import RewardModel

#: AIRL-ME's discriminator settings on TraIRL's learners (the preset's log std): the paper's
#: backbone ablation keeps everything of TraIRL but the reward learner.
AIRL_ME_BACKBONE = replace(AIRL_ME, learner_log_std_init=None)


class AIRLAbstractionTrainer(VAEAbstraction, AIRLMETrainer):
    """AIRL-ME's discriminators on TraIRL's abstract state: g(mu_phi(s)) transfers.

    Args: as for :class:`~gym_trairl.baselines.airl_me.AIRLMETrainer`; ``config`` also
    gives the VAE (``encoder_hidden``, ``decoder_hidden``, ``shared_decoder``,
    ``latent_size``, ``lr``, ``kl_weight``, ``vae_steps``, ``warmup_steps``,
    ``background_share``).
    """

    PROGRESS_KEYS = ("expert_accuracy",)

    def __init__(
        self,
        sources: Sequence[AIRLMESource],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        airl: AIRLMEConfig = AIRL_ME_BACKBONE,
        **loop_options,
    ):
        # AIRL-ME is the ground-state variant.
        config = self.abstraction_config("AIRL with abstraction", config)
        super().__init__(
            sources, config, run_dir, seed=seed, resume=resume, airl=airl, **loop_options
        )

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        airl, d = self.airl, self.obs_dim
        self._build_buffers()
        self.support = None  # g's reward file carries no support penalty
        self._build_abstraction()
        self.g = RewardNet(self.latent, airl.reward_hidden, output="identity")
        self.h = torch.nn.ModuleList([mlp([d, *airl.shaping_hidden, 1]) for _ in self.sources])
        params = [*self.g.parameters(), *self.h.parameters()]
        self.opt = torch.optim.Adam(params, lr=airl.lr, weight_decay=airl.weight_decay)
        self.expert_transitions = [self._transition_tensor(s) for s in self.transitions]
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    # -- the reward update -------------------------------------------------------------------
    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """L_VAE on the sources' expert and learner states (next states of the buffers'
        transitions), then AIRL's discriminator updates through the frozen encoder."""
        stats = self._update_vae_on_rows()
        stats.update(super().update_reward(latest))
        return stats

    def _g(self, s: torch.Tensor) -> torch.Tensor:
        """g(mu_phi(s)) of normalized states, the encoder frozen."""
        return self.g(self._abstract(s))

    def _logits(self, i, s, s2, done, logp) -> torch.Tensor:
        h = self.h[i]
        f = self._g(s) + self.airl.gamma * (1.0 - done) * h(s2).squeeze(-1) - h(s).squeeze(-1)
        return f - logp

    def _reward_means(self, i: int, latest: torch.Tensor) -> tuple[float, float]:
        expert = self._tensor(self.transitions[i].next_states[: self.airl.batch_size])
        learner = self._tensor(self._split(latest)[2].numpy())
        return float(self._g(expert).mean()), float(self._g(learner).mean())

    # -- export and checkpoints ----------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """g(mu_phi(s)) as a reward file with the encoder, on the experts' normalization."""
        training = {"method": "AIRL (abstraction)", "airl": asdict(self.airl)}
        return self._abstract_reward_model(self.g, training, expert_sample)

    def _torch_state(self) -> dict:
        return {**super()._torch_state(), **self._vae_state()}

    def _load_torch_state(self, state: dict) -> None:
        super()._load_torch_state(state)
        self._load_vae_state(state)
