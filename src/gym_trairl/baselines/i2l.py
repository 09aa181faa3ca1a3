"""I2L, indirect imitation from state-only demonstrations (Gangwani & Peng, 2020), the TraIRL
paper's third baseline, with a state-only reward so that it transfers like the others.

Per source task i, a Wasserstein critic ``W_i(s)`` tells expert i's states from the states
of a priority buffer ``B_i`` that holds the learner's best trajectories so far:

    L_W = E_{B_i}[W_i] - E_{E_i}[W_i] + 2 (E_{B_i}[max(-W_i, 0)] + E_{E_i}[max(-W_i, 0)])

with every weight clipped to ``[-c, c]`` after each step (the authors' Lipschitz constraint;
``c = 0.05``) and the second term keeping W non-negative. A finished episode of learner i is
scored by the sum of ``W_i`` over its states and enters ``B_i`` when it beats the buffer's
worst (capacity 5 episodes; every entry rescored every 5 iterations): the buffer is the
learner's own data closest to the expert, the "indirect" expert of a task whose expert
acted in other dynamics. An AIRL-style discriminator then tells the buffers' transitions
(label 1) from the learners' latest ones (label 0):

    D(s, a, s') = sigmoid(f(s') - log pi_i(a | s) / |A| - log Z)

with ``log Z`` learned, plus ``2 E[max(-f, 0)]``; each learner trains on ``f(s')``, the reward
that transfers (a ground-state reward file, identity output).

Settings: the paper's table "Hyperparameter setting of I2L" (:data:`I2L`): critic and
discriminator [64, 64, 64] Tanh, critic Adam 5e-5 with 20 steps (the first 5 iterations:
more, as in the authors' warm-up), discriminator Adam 3e-4 with 5 steps, batch 256. Where
this differs from the authors' code, for rows that differ from TraIRL's in the reward
learner only:

* the discriminator's network reads the state reached ``s'`` alone (the authors' reads
  ``(s, a)``): a reward file is state-only, as for every method in the tables;
* one discriminator shared by the sources (the buffers and rollouts of every source), one
  critic and one buffer per source; the authors' I2L has one task;
* Adam for the critic, as the paper's table says (the authors' code: RMSprop);
* an episode's priority is its mean critic score (the authors' order compares the sum and
  the length; with HalfCheetah's fixed 1,000-step episodes the two agree);
* the learners are the preset's (one PPO per source) but for their initial log std, which
  is the authors' (``policy_logstd_init``: 0, and -1 on Ant as their config advises); the
  states are on fixed expert-state normalization (the authors' discriminator keeps running
  statistics of the learner's and the buffer's inputs);
* no tanh squashing of the actions (the authors' policy squashes; SB3's PPO clips);
* the critic and the discriminator make as many updates in a training as in the authors'
  5M-step runs (:attr:`I2LConfig.authors_iterations`): the table's steps per iteration,
  times ``ceil(2,441 / iterations)``, 33 in a 75-iteration ``cpu`` HalfCheetah training.
  With the table's steps alone, 75 iterations gave the discriminator 375 updates, and f
  stayed within 0.06 of zero on learner and expert states alike.

Why the initial log std is the authors': f never sees an expert state. It learns to tell
the buffer from the latest rollouts, both the learner's own, and rates the experts' states
by extrapolation. A learner that explores too little (the ``cpu`` preset's std 0.135)
fills the buffer with episodes no closer to the expert than the rest, and the balance of
the two classes then lifts f wherever the learner goes: a reward for staying put, the true
reward upside down. The measurements are in ``docs/training_notes.md``, "The baselines'
direction"; ``tests/test_direction.py`` checks the direction of every reward learner.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass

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


@dataclass(frozen=True)
class I2LConfig:
    """I2L's settings (paper, table "Hyperparameter setting of I2L"; the authors' defaults
    for what the table does not give).

    Attributes:
        critic_hidden, critic_lr, critic_steps, critic_clip: each W_i (weights clipped to
            ``±critic_clip``), and its warm-up: ``critic_steps * (warmup + 1 - it)`` steps in
            iterations ``it <= critic_warmup``.
        discriminator_hidden, discriminator_lr, discriminator_steps: f and log Z.
        batch_size: expert, buffer and learner samples per step.
        buffer_capacity: episodes per source's priority buffer; ``refresh_every``:
            iterations between rescoring its entries with the current critic.
        learner_log_std_init, ant_learner_log_std_init: the initial log std of the source
            learners' PPO policy (the authors' ``policy_logstd_init``) outside Ant and on
            Ant; ``None``: the preset's.
        authors_iterations: the iterations of the authors' runs (5M steps in rollouts of
            2,048: 2,441). A training of fewer iterations multiplies ``critic_steps`` and
            ``discriminator_steps`` by ``ceil(authors_iterations / iterations)``, so that its
            critic and discriminator make as many updates as theirs; ``None``: the table's
            steps per iteration, whatever the budget.
    """

    critic_hidden: tuple[int, ...] = (64, 64, 64)
    critic_lr: float = 5e-5
    critic_steps: int = 20
    critic_clip: float = 0.05
    critic_warmup: int = 5
    discriminator_hidden: tuple[int, ...] = (64, 64, 64)
    discriminator_lr: float = 3e-4
    discriminator_steps: int = 5
    batch_size: int = 256
    buffer_capacity: int = 5
    refresh_every: int = 5
    learner_log_std_init: float | None = 0.0
    ant_learner_log_std_init: float | None = -1.0
    authors_iterations: int | None = 5_000_000 // 2048

    def steps_scale(self, iterations: int) -> int:
        """The factor on the critic's and the discriminator's steps per iteration."""
        if self.authors_iterations is None or iterations >= self.authors_iterations:
            return 1
        return math.ceil(self.authors_iterations / iterations)

    def log_std_for(self, env_id: str) -> float | None:
        """The source learners' initial log std in task ``env_id``."""
        from gym_trairl.experts.presets import DOMAIN_PREFIXES

        if str(env_id).startswith(DOMAIN_PREFIXES["Ant"]):
            return self.ant_learner_log_std_init
        return self.learner_log_std_init


#: The paper's I2L settings.
I2L = I2LConfig()


class PriorityBuffer:
    """The ``capacity`` best episodes by score; each entry ``(score, rows)``."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"a priority buffer needs a positive capacity, got {capacity}")
        self.capacity = capacity
        self.entries: list[tuple[float, torch.Tensor]] = []

    def offer(self, score: float, rows: torch.Tensor) -> bool:
        """Keep the episode if the buffer has room or it beats the worst; return whether."""
        if len(self.entries) >= self.capacity:
            worst = min(range(len(self.entries)), key=lambda k: self.entries[k][0])
            if score <= self.entries[worst][0]:
                return False
            self.entries.pop(worst)
        self.entries.append((float(score), rows))
        return True

    def rescore(self, score_fn) -> None:
        self.entries = [(float(score_fn(rows)), rows) for _, rows in self.entries]

    def rows(self) -> torch.Tensor:
        return torch.cat([rows for _, rows in self.entries])

    def __len__(self) -> int:
        return len(self.entries)


class I2LTrainer(IRLLoop):
    """Learn I2L's state-only reward f(s') from experts in several source tasks.

    The loop, the learners (PPO only: the discriminator reads log pi), checkpoints, logs and
    the source evaluation are :class:`~gym_trairl.irl.loop.IRLLoop`'s; the critics, the
    priority buffers and the discriminator are I2L's (module docstring).

    Args:
        sources: the source tasks with their experts' states.
        config: the learners and their budget (a TraIRL preset); the learners' initial log
            std is ``i2l``'s.
        run_dir, seed, resume, **loop_options: as for :class:`~gym_trairl.irl.loop.IRLLoop`
            (``workers``, ``ray_address``).
        i2l: I2L's settings (default: the paper's).
    """

    PROGRESS_KEYS = ("buffer_score",)

    def __init__(
        self,
        sources: Sequence[SourceTask],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        i2l: I2LConfig = I2L,
        **loop_options,
    ):
        require_ppo("I2L", config)
        if sources:
            config = with_learner_log_std("I2L", config, i2l.log_std_for(sources[0].env_id))
        self.i2l = i2l
        #: The factor on the critic's and the discriminator's steps per iteration.
        self.steps_scale = i2l.steps_scale(
            config.for_task(sources[0].env_id).iterations if sources else 1
        )
        super().__init__(sources, config, run_dir, seed, resume, **loop_options)

    # -- construction ------------------------------------------------------------------------
    def _build(self) -> None:
        i2l, d = self.i2l, self.obs_dim
        self._build_buffers()  # the reward file carries no support penalty
        self.encoder = None
        self.critics = torch.nn.ModuleList([mlp([d, *i2l.critic_hidden, 1]) for _ in self.sources])
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=i2l.critic_lr)
        self.f = RewardNet(d, i2l.discriminator_hidden, output="identity")
        self.log_z = torch.nn.Parameter(torch.ones(()))
        self.disc_opt = torch.optim.Adam(
            [*self.f.parameters(), self.log_z], lr=i2l.discriminator_lr
        )
        self.expert = [self._tensor(s.expert_states) for s in self.sources]
        self.buffers = [PriorityBuffer(i2l.buffer_capacity) for _ in self.sources]
        self.partial: list[torch.Tensor | None] = [None for _ in self.sources]
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    # -- data --------------------------------------------------------------------------------
    def _collected(self, rollout: Rollout) -> torch.Tensor:
        """One row per transition: raw ``[s, a, s', episode ended]``."""
        return transition_rows(
            rollout.states, rollout.actions, rollout.next_states, rollout.episode_ends
        )

    def _split(self, rows: torch.Tensor):
        return split_transitions(rows, self.obs_dim)

    def _episodes(self, i: int, rows: torch.Tensor) -> list[torch.Tensor]:
        """The episodes of source ``i`` that end in ``rows`` (with the part of the one that
        began in an earlier iteration); the unfinished tail is kept for the next."""
        if self.partial[i] is not None:
            rows = torch.cat([self.partial[i], rows])
        ends = torch.nonzero(rows[:, -1] > 0.5).flatten().tolist()
        out, start = [], 0
        for end in ends:
            out.append(rows[start : end + 1])
            start = end + 1
        self.partial[i] = rows[start:] if start < len(rows) else None
        return out

    def _score(self, i: int, rows: torch.Tensor) -> float:
        """An episode's priority: the mean of ``W_i`` over the states it reached."""
        with torch.no_grad():
            return float(self.critics[i](self._tensor(self._split(rows)[2].numpy())).mean())

    # -- the reward update -------------------------------------------------------------------
    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """Critics, then buffers, then the discriminator; returns their diagnostics."""
        i2l, n = self.i2l, self.i2l.batch_size
        stats: dict[str, float] = {}
        for i in range(len(self.sources)):
            if len(self.buffers[i]):
                stats[f"critic_loss/source{i}"] = self._update_critic(i)
            for episode in self._episodes(i, latest[i]):
                self.buffers[i].offer(self._score(i, episode), episode)
            if self.iteration and self.iteration % i2l.refresh_every == 0:
                self.buffers[i].rescore(lambda rows, i=i: self._score(i, rows))
            scores = [score for score, _ in self.buffers[i].entries]
            stats[f"buffer_score/source{i}"] = float(np.mean(scores)) if scores else 0.0
        if all(len(b) for b in self.buffers):
            stats.update(self._update_discriminator(latest, n))
        with torch.no_grad():
            for i, rows in enumerate(latest):
                states = self._tensor(self._split(rows)[2].numpy())
                stats[f"reward_learner_mean/source{i}"] = float(self.f(states).mean())
                stats[f"reward_expert_mean/source{i}"] = float(self.f(self.expert[i][:n]).mean())
        return stats

    def _update_critic(self, i: int) -> float:
        i2l, n = self.i2l, self.i2l.batch_size
        critic = self.critics[i]
        buffer_states = self._tensor(self._split(self.buffers[i].rows())[2].numpy())
        steps = i2l.critic_steps * self.steps_scale
        if self.iteration + 1 <= i2l.critic_warmup:
            steps *= i2l.critic_warmup + 1 - (self.iteration + 1)
        for _ in range(steps):
            w_buffer = critic(self._sample(buffer_states, n))
            w_expert = critic(self._sample(self.expert[i], n))
            bias = -w_buffer.clamp(max=0).mean() - w_expert.clamp(max=0).mean()
            loss = w_buffer.mean() - w_expert.mean() + 2.0 * bias
            self.critic_opt.zero_grad()
            loss.backward()
            self.critic_opt.step()
            with torch.no_grad():
                for p in critic.parameters():
                    p.clamp_(-i2l.critic_clip, i2l.critic_clip)
        return loss.item()

    def _logits(self, i: int, rows: torch.Tensor):
        """``f(s') - log pi_i(a | s) / |A| - log Z`` and ``f(s')`` of transition rows."""
        s, a, s2, _ = self._split(rows)
        logp = self.learners[i].log_prob(s.numpy(), a.numpy()) / a.shape[1]
        f = self.f(self._tensor(s2.numpy()))
        return f - torch.as_tensor(logp, dtype=torch.float32) - self.log_z, f

    def _update_discriminator(self, latest: list[torch.Tensor], n: int) -> dict:
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        stats = {}
        buffers = [b.rows() for b in self.buffers]  # fixed during the update
        for _ in range(self.i2l.discriminator_steps * self.steps_scale):
            loss = torch.zeros(())
            for i in range(len(self.sources)):
                buffer_logits, f_buffer = self._logits(i, self._sample(buffers[i], n))
                learner_logits, f_learner = self._logits(i, self._sample(latest[i], n))
                task = bce(buffer_logits, torch.ones(n)) + bce(learner_logits, torch.zeros(n))
                bias = torch.cat([f_buffer, f_learner]).neg().clamp(min=0).mean()
                loss = loss + task + 2.0 * bias
                stats[f"discriminator_loss/source{i}"] = task.item()
            self.disc_opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_([*self.f.parameters(), self.log_z], max_norm=10.0)
            self.disc_opt.step()
        return stats

    # -- export and checkpoints ----------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """f as a ground-state reward file (no encoder), on the experts' normalization."""
        return ground_reward_model(
            self, self.f, {"method": "I2L", "i2l": asdict(self.i2l)}, expert_sample
        )

    def _torch_state(self) -> dict:
        return {
            "critics": self.critics.state_dict(),
            "f": self.f.state_dict(),
            "log_z": self.log_z.detach().clone(),
            "critic_opt": self.critic_opt.state_dict(),
            "disc_opt": self.disc_opt.state_dict(),
            "buffers": [b.entries for b in self.buffers],
            "partial": self.partial,
            "torch_rng": torch.get_rng_state(),
        }

    def _load_torch_state(self, state: dict) -> None:
        self.critics.load_state_dict(state["critics"])
        self.f.load_state_dict(state["f"])
        with torch.no_grad():
            self.log_z.copy_(state["log_z"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.disc_opt.load_state_dict(state["disc_opt"])
        for buffer, entries in zip(self.buffers, state["buffers"], strict=True):
            buffer.entries = list(entries)
        self.partial = list(state["partial"])
        torch.set_rng_state(state["torch_rng"])
