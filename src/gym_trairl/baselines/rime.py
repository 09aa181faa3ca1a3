"""RIME, robust imitation from several experts under dynamics mismatch (Chae et al., 2022),
the TraIRL paper's second baseline, with state-only discriminators as the paper runs it.

For every pair of a source learner j (RIME's "sampling environment") and an expert i, a
discriminator ``D_ji(s)`` tells expert i's states (label 1) from learner j's (label 0):

    L_ji = BCE(D_ji(s_E^i), 1) + BCE(D_ji(s_j), 0) + lambda_GP * E[(||grad D_ji(s_hat)|| - 1)^2]

with ``s_hat`` uniform on the segment between an expert and a learner state (the gradient
penalty of the authors' code, WGAN-GP's, as TraIRL's critic has it). Learner j trains on
the robust reward

    r_j(s') = min_i softplus(D_ji(s'))  =  min_i -log(1 - sigmoid(D_ji(s')))

RIME's minimum over the experts of the GAIL reward. The reward that transfers takes the
minimum over every discriminator, ``min_ji softplus(D_ji(s'))``: the robust reward of all
sampling environments at once, since a target is none of them. It is written as one
ground-state reward file whose network has ``reward.heads = K^2`` heads combined by their
minimum (``docs/reward_file.md``).

Settings: the paper's table "Hyperparameter setting of RIME" (:data:`RIME`): discriminators
[100, 100] Tanh, gradient penalty 10, 5 discriminator steps, batch 2048; Adam at torch's
default learning rate 1e-3, as in the authors' code (the table gives none). Where this
differs from the authors' code, for rows that differ from TraIRL's in the reward learner only:

* one learner per source (the trainer's), where RIME trains one policy on the rollouts of
  every sampling environment;
* states normalized with the experts' fixed mean and std (TraIRL's), not a running mean;
* the learners' reward scaling is the preset's (``learner_normalize_reward``; RIME divides
  by the running std of discounted returns, the same scaling), and no discriminator warm-up.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import torch

from gym_trairl.baselines.common import ground_reward_model
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.loop import IRLLoop, SourceTask
from gym_trairl.irl.networks import MinRewardNet
from gym_trairl.irl.objectives import gradient_penalty
from gym_trairl.rewards import RewardModel


@dataclass(frozen=True)
class RIMEConfig:
    """The RIME discriminators' settings (paper, table "Hyperparameter setting of RIME").

    Attributes:
        discriminator_hidden: each D_ji's Tanh layers.
        gradient_penalty: lambda_GP.
        discriminator_steps: updates of every discriminator per iteration.
        batch_size: expert states and as many learner states per discriminator and step.
        lr: Adam's learning rate (torch's default, as in the authors' code).
    """

    discriminator_hidden: tuple[int, ...] = (100, 100)
    gradient_penalty: float = 10.0
    discriminator_steps: int = 5
    batch_size: int = 2048
    lr: float = 1e-3


#: The paper's RIME settings.
RIME = RIMEConfig()


class RIMETrainer(IRLLoop):
    """Learn RIME's robust state-only reward from experts in several source tasks.

    The loop, the learners, checkpoints, logs and the source evaluation are
    :class:`~gym_trairl.irl.loop.IRLLoop`'s; the reward update and the learners' rewards
    are RIME's (module docstring).

    Args:
        sources: the source tasks with their experts' states.
        config: the learners and their budget (a TraIRL preset; its reward-learner fields
            are not used).
        run_dir, seed, resume, **loop_options: as for :class:`~gym_trairl.irl.loop.IRLLoop`
            (``workers``, ``ray_address``).
        rime: the discriminators' settings (default: the paper's).
    """

    PROGRESS_KEYS = ("expert_accuracy",)

    def __init__(
        self,
        sources: Sequence[SourceTask],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        rime: RIMEConfig = RIME,
        **loop_options,
    ):
        if rime.batch_size < 1 or rime.discriminator_steps < 1:
            raise ValueError(
                f"RIME needs a positive batch size and number of discriminator steps, found "
                f"{rime.batch_size} and {rime.discriminator_steps}"
            )
        self.rime = rime
        super().__init__(sources, config, run_dir, seed, resume, **loop_options)

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        self._build_buffers()  # RIME's reward file carries no support penalty
        self.encoder = None
        k, hidden = len(self.sources), self.rime.discriminator_hidden
        # discriminators[j].heads[i] is D_ji: learner j's states against expert i's.
        self.discriminators = torch.nn.ModuleList(
            [MinRewardNet(self.obs_dim, k, hidden) for _ in range(k)]
        )
        self.opt = torch.optim.Adam(self.discriminators.parameters(), lr=self.rime.lr)
        # All K^2 discriminators as one minimum, sharing their parameters (the export).
        self.every_discriminator = MinRewardNet(self.obs_dim, 1, hidden)
        self.every_discriminator.heads = torch.nn.ModuleList(
            [head for d in self.discriminators for head in d.heads]
        )
        self.expert = [self._tensor(s.expert_states) for s in self.sources]
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    # -- the reward update -------------------------------------------------------------------
    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """Every discriminator's steps; returns losses, accuracies and reward means."""
        rime, n, k = self.rime, self.rime.batch_size, len(self.sources)
        buffers = [torch.cat(list(b)) for b in self.learner_states]
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        ones, zeros = torch.ones(n), torch.zeros(n)
        stats: dict[str, float] = {}
        for step in range(rime.discriminator_steps):
            expert = [self._sample(e, n) for e in self.expert]
            learner = [self._sample(b, n) for b in buffers]
            loss = torch.zeros(())
            for j in range(k):
                for i, head in enumerate(self.discriminators[j].heads):
                    d_expert = head(expert[i]).squeeze(-1)
                    d_learner = head(learner[j]).squeeze(-1)
                    gp = gradient_penalty(head, expert[i], learner[j])
                    pair = bce(d_expert, ones) + bce(d_learner, zeros)
                    loss = loss + pair + rime.gradient_penalty * gp
                    if step == rime.discriminator_steps - 1 and i == j:
                        stats[f"discriminator_loss/source{j}"] = pair.item()
                        stats[f"expert_accuracy/source{j}"] = float((d_expert > 0).float().mean())
                        stats[f"learner_accuracy/source{j}"] = float((d_learner < 0).float().mean())
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        with torch.no_grad():
            for j, d in enumerate(self.discriminators):
                stats[f"reward_expert_mean/source{j}"] = float(d(self.expert[j][:n]).mean())
                stats[f"reward_learner_mean/source{j}"] = float(d(latest[j]).mean())
        return stats

    # -- rewards, export and checkpoints ---------------------------------------------------------
    def _model(self, net: MinRewardNet, what: str, expert_sample: bool = False) -> RewardModel:
        training = {"method": "RIME", "reward": what, "rime": asdict(self.rime)}
        return ground_reward_model(self, net, training, expert_sample)

    def learner_reward(self, i: int) -> RewardModel:
        """Learner ``i``'s robust reward: the minimum over the experts e of
        ``softplus(D_ie(s'))``."""
        return self._model(self.discriminators[i], f"min over the experts, learner {i}")

    def export(self, expert_sample: bool = True) -> RewardModel:
        """``min_ji softplus(D_ji(s'))`` as a ground-state reward file with K^2 heads."""
        return self._model(self.every_discriminator, "min over every discriminator", expert_sample)

    def _torch_state(self) -> dict:
        return {
            "discriminators": self.discriminators.state_dict(),
            "opt": self.opt.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }

    def _load_torch_state(self, state: dict) -> None:
        self.discriminators.load_state_dict(state["discriminators"])
        self.opt.load_state_dict(state["opt"])
        torch.set_rng_state(state["torch_rng"])
