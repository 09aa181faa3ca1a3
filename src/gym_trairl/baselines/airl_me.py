"""AIRL with multiple experts (AIRL-ME), the TraIRL paper's first baseline.

A shared state-only reward g(s) and one shaping term h_i(s) per source task form each
source's AIRL discriminator (Fu et al., 2018, with the multi-expert sharing of g used by
the environment-design IRL work the paper compares with):

    f_i(s, s') = g(s) + gamma * (1 - done) * h_i(s') - h_i(s)
    D_i(s, a, s') = exp(f_i) / (exp(f_i) + pi_i(a | s))  =  sigmoid(f_i - log pi_i(a | s))

trained to tell the expert's transitions of source i (label 1) from its learner's (label
0). Each source's PPO learner trains on g of the states it reaches; g is the reward that
transfers, written as a ground-state reward file (no encoder). Hyperparameters: the paper's
table "Hyperparameter setting of AIRL-ME" (:data:`AIRL_ME`); the learners, their budget and
the iterations are the TraIRL preset's, so rows of a transfer table differ in the reward
learner only, but for the learners' initial log std.

Where this differs from the environment-design authors' code (Ojig/Environment-Design-for-IRL,
``ed_airl/irl/discriminator.py``, its multi-expert AIRL):

* the learners start from log std 0 (:attr:`AIRLMEConfig.learner_log_std_init`), the
  Gaussian policy an RLlib PPO starts with, not the ``cpu`` preset's -2. Under a policy of
  std 0.135, an expert's action has a log-density near -150 in HalfCheetah's six
  dimensions: the discriminator then tells the expert from the learner by ``log pi``
  alone, saturates on the expert's transitions, and g learns only to be low where the
  learner goes (``docs/training_notes.md``, "The baselines' direction");
* g and each h_i are [64, 64, 64] Tanh networks (the paper's table; the authors': [32, 32]
  ReLU with linear heads), trained with Adam 3e-4 and weight decay (the authors' class
  default: 1e-3, no decay);
* the learner batch is drawn from the last ``learner_buffer_iterations`` iterations (the
  authors mix the latest rollouts with a queue of earlier ones, half and half);
* the states are on fixed expert-state normalization (the authors' discriminator has a
  running normalizer, switched off in its reward);
* g reads the state s of each transition, as the authors' ``compute_reward(states)`` does;
  the learners and the reward file apply it to the state reached.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch

from gym_trairl.baselines.common import (
    ground_reward_model,
    require_ppo,
    split_transitions,
    transition_rows,
    with_learner_log_std,
)
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.loop import IRLLoop, SourceTask
from gym_trairl.irl.networks import RewardNet, mlp
from gym_trairl.learners.learner import Rollout
from gym_trairl.rewards import RewardModel

#: Where AIRLMEConfig.gradient_penalty is taken.
PENALTY_POINTS = ("expert", "interpolates")


@dataclass(frozen=True)
class AIRLMEConfig:
    """The AIRL-ME discriminator's settings (paper, table "Hyperparameter setting of AIRL-ME").

    Attributes:
        reward_hidden: g's Tanh layers.
        shaping_hidden: each h_i's Tanh layers.
        lr, weight_decay, batch_size: Adam on g and every h_i; the batch is per source,
            half expert and half learner transitions.
        discriminator_steps: discriminator updates per iteration.
        gamma: the discount in the shaping term.
        learner_log_std_init: the initial log std of the source learners' PPO policy
            (``None``: the preset's; see the module docstring).
        gradient_penalty: weight of a penalty on the gradient of the discriminator's
            logit ``f`` with respect to its inputs ``(s, s')``; 0: none, as the paper's
            table. Where, by ``gradient_penalty_at``.
        gradient_penalty_at: ``"expert"``: zero-centred, at the expert's transitions (R1,
            Mescheder et al. 2018), which keeps the discriminator from separating expert
            and learner with a step where the expert is; ``"interpolates"``: one-centred,
            ``(||grad f|| - 1)^2`` at random points between an expert's and a learner's
            transition (WGAN-GP's penalty, which Kostrikov et al. 2019, "Discriminator-
            Actor-Critic", put on the GAIL discriminator), so that ``g`` climbs at a bounded
            slope from where the learner is to where the expert is instead of a plateau.
    """

    reward_hidden: tuple[int, ...] = (64, 64, 64)
    shaping_hidden: tuple[int, ...] = (64, 64, 64)
    lr: float = 3e-4
    weight_decay: float = 1e-3
    batch_size: int = 2048
    discriminator_steps: int = 10
    gamma: float = 0.99
    learner_log_std_init: float | None = 0.0
    gradient_penalty: float = 0.0
    gradient_penalty_at: str = "expert"

    def __post_init__(self):
        if self.gradient_penalty_at not in PENALTY_POINTS:
            raise ValueError(
                f"gradient_penalty_at should be one of {PENALTY_POINTS}, got "
                f"{self.gradient_penalty_at!r}"
            )
        if not self.gradient_penalty >= 0:
            raise ValueError(f"gradient_penalty should be >= 0, got {self.gradient_penalty}")


#: The paper's AIRL-ME settings.
AIRL_ME = AIRLMEConfig()


@dataclass(frozen=True)
class AIRLMESource:
    """A source task with its expert's transitions (AIRL needs the expert's actions).

    Args:
        env_id: a registered env ID, or the name of the task ``make_env`` makes.
        states, actions, next_states, terminated: the expert's transitions, ``(n, d)``,
            ``(n, a)``, ``(n, d)`` and ``(n,)``.
        make_env: a callable returning a new env, for an unregistered task.
    """

    env_id: str
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    terminated: np.ndarray
    make_env: Callable[[], gym.Env] | None = None

    @classmethod
    def from_demonstrations(cls, env_id: str, dataset_id: str | None = None) -> AIRLMESource:
        """The task's local Minari demonstrations; their env must be ``env_id``."""
        from gym_trairl.experts.demonstrations import (
            demonstration_transitions,
            load_source_demonstrations,
        )

        dataset = load_source_demonstrations(env_id, dataset_id)
        return cls(env_id, *demonstration_transitions(dataset))

    def as_source_task(self) -> SourceTask:
        """The states-only view the TraIRL trainer's checks and normalization use."""
        return SourceTask(
            self.env_id,
            np.concatenate([self.states, self.next_states[-1:]]),
            self.make_env,
            expert_state_actions=(self.states, self.actions),
        )


class AIRLMETrainer(IRLLoop):
    """Learn a shared state-only reward g with AIRL discriminators in several source tasks.

    The loop, the learners (PPO only: the discriminator needs log pi), checkpoints, logs and
    the source evaluation are :class:`~gym_trairl.irl.loop.IRLLoop`'s; the reward update is
    AIRL's. The buffer of each source keeps its learner's transitions of the last
    ``config.learner_buffer_iterations`` iterations.

    Args:
        sources: the source tasks with their experts' transitions.
        config: the learners and their budget (a TraIRL preset; its reward-learner fields
            are not used, and the learners' initial log std is ``airl``'s).
        run_dir, seed, resume, **loop_options: as for :class:`~gym_trairl.irl.loop.IRLLoop`
            (``workers``, ``ray_address``).
        airl: the discriminator's settings (default: the paper's).
    """

    PROGRESS_KEYS = ("expert_accuracy",)

    def __init__(
        self,
        sources: Sequence[AIRLMESource],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        airl: AIRLMEConfig = AIRL_ME,
        **loop_options,
    ):
        require_ppo("AIRL-ME", config)
        config = with_learner_log_std("AIRL-ME", config, airl.learner_log_std_init)
        for s in sources:
            n = len(s.states)
            shapes = [a.shape[0] for a in (s.actions, s.next_states, s.terminated)]
            if any(k != n for k in shapes):
                raise ValueError(
                    f"source {s.env_id!r}: states, actions, next states and terminations "
                    f"should have one length, found {[n, *shapes]}"
                )
        self.airl = airl
        self.transitions = list(sources)
        super().__init__(
            [s.as_source_task() for s in sources], config, run_dir, seed, resume, **loop_options
        )

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        airl = self.airl
        self._build_buffers()  # the reward file of g carries no support penalty (export)
        self.encoder = None
        d = self.obs_dim
        self.g = RewardNet(d, airl.reward_hidden, output="identity")
        self.h = torch.nn.ModuleList([mlp([d, *airl.shaping_hidden, 1]) for _ in self.sources])
        params = [*self.g.parameters(), *self.h.parameters()]
        self.opt = torch.optim.Adam(params, lr=airl.lr, weight_decay=airl.weight_decay)
        self.expert_transitions = [self._transition_tensor(s) for s in self.transitions]
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    def _transition_tensor(self, s) -> torch.Tensor:
        """One row per transition: raw ``[s, a, s', done]`` (normalized when scored)."""
        if isinstance(s, AIRLMESource):
            return transition_rows(s.states, s.actions, s.next_states, s.terminated)
        return transition_rows(*s)

    def _collected(self, rollout: Rollout) -> torch.Tensor:
        return self._transition_tensor(rollout.transitions)

    def _split(self, rows: torch.Tensor):
        return split_transitions(rows, self.obs_dim)

    # -- the reward update -------------------------------------------------------------------
    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """The discriminators' updates; returns their loss and accuracies per source.

        Each step draws, per source, ``batch_size / 2`` expert and as many learner
        transitions; log pi(a | s) is the current policy's (fixed during the update).
        """
        airl, steps = self.airl, self.airl.discriminator_steps
        half = airl.batch_size // 2
        labels = torch.cat([torch.ones(half), torch.zeros(half)])
        batches = []
        for i, learner in enumerate(self.learners):
            buffer = torch.cat(list(self.learner_states[i]))
            rows = torch.cat(
                [
                    self._sample(self.expert_transitions[i], half * steps).reshape(steps, half, -1),
                    self._sample(buffer, half * steps).reshape(steps, half, -1),
                ],
                dim=1,
            ).reshape(steps * 2 * half, -1)
            s, a, s2, done = self._split(rows)
            logp = torch.as_tensor(learner.log_prob(s.numpy(), a.numpy()), dtype=torch.float32)
            batch = (self._tensor(s.numpy()), self._tensor(s2.numpy()), done.float(), logp)
            batches.append([t.reshape(steps, 2 * half, *t.shape[1:]) for t in batch])
        stats: dict[str, float] = {}
        for step in range(steps):
            loss = torch.zeros(())
            for i, (s, s2, done, logp) in enumerate(batches):
                logits = self._logits(i, s[step], s2[step], done[step], logp[step])
                task_loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels)
                loss = loss + task_loss
                if airl.gradient_penalty:
                    penalty = self._gradient_penalty(i, s[step], s2[step], done[step], half)
                    loss = loss + airl.gradient_penalty * penalty
                if step == steps - 1:
                    correct = (logits > 0).float() == labels
                    stats[f"discriminator_loss/source{i}"] = task_loss.item()
                    stats[f"expert_accuracy/source{i}"] = float(correct[:half].float().mean())
                    stats[f"learner_accuracy/source{i}"] = float(correct[half:].float().mean())
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        with torch.no_grad():
            for i in range(len(self.sources)):
                expert, learner = self._reward_means(i, latest[i])
                stats[f"reward_expert_mean/source{i}"] = expert
                stats[f"reward_learner_mean/source{i}"] = learner
        return stats

    def _reward_means(self, i: int, latest: torch.Tensor) -> tuple[float, float]:
        """The mean of g on source ``i``'s expert next states and on its latest learner's."""
        expert = self._tensor(self.transitions[i].next_states[: self.airl.batch_size])
        learner = self._tensor(self._split(latest)[2].numpy())
        return float(self.g(expert).mean()), float(self.g(learner).mean())

    def _gradient_penalty(self, i, s, s2, done, half: int) -> torch.Tensor:
        """The ``gradient_penalty``'s term on a batch whose first ``half`` rows are the
        expert's and the rest the learner's (``gradient_penalty_at``)."""
        if self.airl.gradient_penalty_at == "expert":
            return self._input_gradient_norm(i, s[:half], s2[:half], done[:half]).mean()
        # One mixing weight per pair, shared by s and s' so that the pair stays a transition;
        # done is the expert's (HalfCheetah's are all 0; on a mix it has no truer value).
        alpha = torch.rand(half, 1)
        mix = alpha * s[:half] + (1 - alpha) * s[half:]
        mix2 = alpha * s2[:half] + (1 - alpha) * s2[half:]
        norm = self._input_gradient_norm(i, mix, mix2, done[:half]).sqrt()
        return (norm - 1).pow(2).mean()

    def _input_gradient_norm(self, i, s, s2, done) -> torch.Tensor:
        """||grad_(s, s') f_i||^2 per row (log pi does not depend on the discriminator)."""
        s = s.detach().requires_grad_(True)
        s2 = s2.detach().requires_grad_(True)
        f = self._logits(i, s, s2, done, torch.zeros(len(s)))
        grads = torch.autograd.grad(f.sum(), (s, s2), create_graph=True)
        return sum(g.pow(2).sum(-1) for g in grads)

    def _logits(self, i, s, s2, done, logp) -> torch.Tensor:
        """f_i(s, s') - log pi(a | s): the logit of D_i."""
        h = self.h[i]
        f = self.g(s) + self.airl.gamma * (1.0 - done) * h(s2).squeeze(-1) - h(s).squeeze(-1)
        return f - logp

    # -- export and checkpoints ----------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """g as a ground-state reward file (no encoder), on the experts' normalization."""
        return ground_reward_model(
            self, self.g, {"method": "AIRL-ME", "airl": asdict(self.airl)}, expert_sample
        )

    def _torch_state(self) -> dict:
        return {
            "g": self.g.state_dict(),
            "h": self.h.state_dict(),
            "opt": self.opt.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }

    def _load_torch_state(self, state: dict) -> None:
        self.g.load_state_dict(state["g"])
        self.h.load_state_dict(state["h"])
        self.opt.load_state_dict(state["opt"])
        torch.set_rng_state(state["torch_rng"])
