"""Successor feature matching with the TraIRL abstraction as its feature function (paper
appendix "Integrate abstract states into other IRL algorithms"; SFM: Jain et al., 2024,
"Non-adversarial inverse reinforcement learning via successor feature matching").

SFM matches the expert's successor features with the learner's, without a discriminator.
Here the base features are TraIRL's abstract state, phi(s) = mu_phi(s) (the encoder and
decoders of Algorithm 1, trained with L_VAE on expert and learner states), and each source i
has two successor-feature networks, one for its expert's behaviour and one for its
learner's, trained with the temporal-consistency loss of the paper's appendix, in its
state-only form (a state reward scores the state reached):

    psi(s) ~ phi(s') + gamma * (1 - done) * psi_target(s')       (squared error, per row)

on the expert's transitions and on the learner's (the last ``learner_buffer_iterations``
iterations), psi_target a Polyak average of psi. The reward is linear in the features,

    r(s) = w . phi(s),   w = mean_i [psi_E,i(s_0) - psi_L,i(s_0)] / ||...||,

s_0 drawn from each source's reset distribution: w points from the learner's discounted
features to the expert's, the direction in which SFM's policy update moves (its
``psi . w`` objective). Every source's PPO learner trains on r; r transfers, written as a
reward file with the encoder and a linear reward head (no hidden layer).

What differs from SFM as published, and why:

* state-only successor features psi(s) instead of psi(s, a), and PPO learners on the
  state reward w . phi(s') instead of SFM's actor on psi(s, a) . w: the project's learners
  and reward files are state-only (a reward any RL library can use in a target);
* w is the normalized gap itself, recomputed every iteration, instead of being learned by
  gradient steps on the gap;
* the settings (:data:`SFM`) are not the paper's (it gives none for this variant): a
  [64, 64] Tanh network per successor feature, Adam 3e-4, 50 steps of batch 256 per
  iteration, gamma 0.99, Polyak 0.005.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from gym_trairl.baselines.airl_me import AIRLMESource
from gym_trairl.baselines.common import VAEAbstraction, split_transitions, transition_rows
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.loop import IRLLoop
from gym_trairl.irl.networks import RewardNet, mlp
from gym_trairl.irl.tasks import make_env
from gym_trairl.learners.learner import Rollout
from gym_trairl.rewards import RewardModel


@dataclass(frozen=True)
class SFMConfig:
    """The successor features' settings.

    Attributes:
        hidden: each successor-feature network's Tanh layers.
        lr, batch_size, steps: Adam on every network; rows per step (per network); steps
            per iteration.
        gamma: the discount of the successor features.
        polyak: the target networks' averaging rate per step.
        initial_states: resets of each source drawn for s_0.
    """

    hidden: tuple[int, ...] = (64, 64)
    lr: float = 3e-4
    batch_size: int = 256
    steps: int = 50
    gamma: float = 0.99
    polyak: float = 0.005
    initial_states: int = 64


#: The defaults.
SFM = SFMConfig()


class SFMTrainer(VAEAbstraction, IRLLoop):
    """Successor feature matching on TraIRL's abstract state; r(s) = w . mu_phi(s) transfers.

    Args:
        sources: the source tasks with their experts' transitions.
        config: the learners, their budget and the VAE (a TraIRL preset; its critic and
            reward fields are not used).
        run_dir, seed, resume, **loop_options: as for :class:`~gym_trairl.irl.loop.IRLLoop`
            (``workers``, ``ray_address``).
        sfm: the successor features' settings.
    """

    PROGRESS_KEYS = ("sf_gap",)

    def __init__(
        self,
        sources: Sequence[AIRLMESource],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        sfm: SFMConfig = SFM,
        **loop_options,
    ):
        config = self.abstraction_config("SFM here", config)
        if sfm.batch_size < 1 or sfm.steps < 0 or sfm.initial_states < 1:
            raise ValueError(f"SFM settings should be positive, found {sfm}")
        self.sfm = sfm
        self.transitions = list(sources)
        super().__init__(
            [s.as_source_task() for s in sources], config, run_dir, seed, resume, **loop_options
        )

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        sfm = self.sfm
        self._build_buffers()
        self.support = None
        self._build_abstraction()
        k = self.latent

        def net():
            return mlp([self.obs_dim, *sfm.hidden, k])

        self.psi_expert = torch.nn.ModuleList([net() for _ in self.sources])
        self.psi_learner = torch.nn.ModuleList([net() for _ in self.sources])
        self.psi_targets = copy.deepcopy(torch.nn.ModuleList([self.psi_expert, self.psi_learner]))
        for p in self.psi_targets.parameters():
            p.requires_grad_(False)
        params = [*self.psi_expert.parameters(), *self.psi_learner.parameters()]
        self.sf_opt = torch.optim.Adam(params, lr=sfm.lr)
        self.reward = RewardNet(k, (), output="identity")
        with torch.no_grad():
            self.reward.net[-1].weight.zero_()
            self.reward.net[-1].bias.zero_()
        self.expert_rows = [
            transition_rows(s.states, s.actions, s.next_states, s.terminated)
            for s in self.transitions
        ]
        self.initial = [self._tensor(self._initial_states(s)) for s in self.sources]
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    def _initial_states(self, source) -> np.ndarray:
        """``initial_states`` seeded resets of the source task (its s_0 distribution)."""
        env = make_env(source.env)
        try:
            return np.asarray(
                [env.reset(seed=10_000 * self.seed + j)[0] for j in range(self.sfm.initial_states)]
            )
        finally:
            env.close()

    def _collected(self, rollout: Rollout) -> torch.Tensor:
        return transition_rows(*rollout.transitions)

    # -- the reward update -------------------------------------------------------------------
    def _td_loss(self, psi, target, rows: torch.Tensor) -> torch.Tensor:
        s, _, s2, done = split_transitions(rows, self.obs_dim)
        s, s2 = self._tensor(s.numpy()), self._tensor(s2.numpy())
        with torch.no_grad():
            y = self._abstract(s2) + self.sfm.gamma * (1.0 - done.float())[:, None] * target(s2)
        return ((psi(s) - y) ** 2).sum(-1).mean()

    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """L_VAE, the successor features' TD updates, then w from their gap at s_0."""
        sfm = self.sfm
        stats = self._update_vae_on_rows()
        learner_rows = [torch.cat(list(b)) for b in self.learner_states]
        t_expert, t_learner = self.psi_targets
        loss = torch.zeros(())
        for _ in range(sfm.steps):
            loss = torch.zeros(())
            for i in range(len(self.sources)):
                e = self._sample(self.expert_rows[i], sfm.batch_size)
                lr = self._sample(learner_rows[i], sfm.batch_size)
                loss = loss + self._td_loss(self.psi_expert[i], t_expert[i], e)
                loss = loss + self._td_loss(self.psi_learner[i], t_learner[i], lr)
            self.sf_opt.zero_grad()
            loss.backward()
            self.sf_opt.step()
            with torch.no_grad():
                online = [*self.psi_expert.parameters(), *self.psi_learner.parameters()]
                for p, q in zip(self.psi_targets.parameters(), online, strict=True):
                    p.mul_(1 - sfm.polyak).add_(sfm.polyak * q)
        with torch.no_grad():
            gaps = [
                (self.psi_expert[i](s0) - self.psi_learner[i](s0)).mean(0)
                for i, s0 in enumerate(self.initial)
            ]
            w = torch.stack(gaps).mean(0)
            self.reward.net[-1].weight.copy_((w / w.norm().clamp_min(1e-8))[None])
            for i, gap in enumerate(gaps):
                stats[f"sf_gap/source{i}"] = float(gap.norm())
                ze = self._abstract(self.expert[i][: sfm.batch_size * 4])
                zl = self._abstract(
                    self._tensor(split_transitions(latest[i], self.obs_dim)[2].numpy())
                )
                stats[f"reward_expert_mean/source{i}"] = float(self.reward(ze).mean())
                stats[f"reward_learner_mean/source{i}"] = float(self.reward(zl).mean())
        stats["sf_td_loss"] = float(loss.detach())
        return stats

    # -- export and checkpoints ----------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """w . mu_phi(s) as a reward file with the encoder and a linear reward head."""
        training = {"method": "SFM (abstraction)", "sfm": asdict(self.sfm)}
        return self._abstract_reward_model(self.reward, training, expert_sample)

    def _torch_state(self) -> dict:
        return {
            **self._vae_state(),
            "psi_expert": self.psi_expert.state_dict(),
            "psi_learner": self.psi_learner.state_dict(),
            "psi_targets": self.psi_targets.state_dict(),
            "sf_opt": self.sf_opt.state_dict(),
            "reward": self.reward.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }

    def _load_torch_state(self, state: dict) -> None:
        self._load_vae_state(state)
        self.psi_expert.load_state_dict(state["psi_expert"])
        self.psi_learner.load_state_dict(state["psi_learner"])
        self.psi_targets.load_state_dict(state["psi_targets"])
        self.sf_opt.load_state_dict(state["sf_opt"])
        self.reward.load_state_dict(state["reward"])
        torch.set_rng_state(state["torch_rng"])
