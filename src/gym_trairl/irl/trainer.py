"""Algorithm 1 of the paper: TraIRL training from expert demonstrations in source tasks.

Per iteration (appendix, Algorithm 1):

* line 5-6: each source task's learner collects state-only trajectories into the buffer
  (a PPO learner in rollouts of ``learner_rollout_steps``, its ``n_steps``, updating its
  policy after each but the last on the reward in force, as PPO does);
* line 8-9: the encoder and decoders (L_VAE, plus L_WGAN on the encoder), the critic (L_WGAN
  with a gradient penalty) and, with the encoder frozen, the reward (Theorem 1's covariance
  on expert-mixed samples) are updated;
* line 10: each learner is updated on R_theta(mu_phi(s')) of the states it reached (its
  last rollout, relabelled with the reward just updated).

The trainer only ever reads the demonstrations of its source tasks: it has no notion of a
target task, so no target demonstration can reach it. Everything a run needs to continue is
checkpointed atomically after every iteration; a killed run resumes from the last one.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import gym_trairl
from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
from gym_trairl.irl.abstraction import Decoder, Encoder, sample_latent, vae_loss
from gym_trairl.irl.config import TraIRLConfig, latent_size_for
from gym_trairl.irl.networks import Critic, RewardNet, to_reward_model
from gym_trairl.irl.objectives import critic_value, gradient_penalty, reward_covariance_loss
from gym_trairl.irl.tasks import EnvLike, make_env
from gym_trairl.learners.learner import Learner
from gym_trairl.rewards import RewardModel

#: Columns of the per-iteration log, in order (CSV header and TensorBoard tags).
LOG_FIELDS = (
    "iteration",
    "env_steps",
    "wall_time_s",
    "irl_time_s",
    "learner_time_s",
    "vae_reconstruction",
    "vae_kl",
)


@dataclass(frozen=True)
class SourceTask:
    """A source task of Algorithm 1: its env ID and its expert's states.

    Args:
        env_id: a registered env ID, or the name of the task that ``make_env`` makes.
        expert_states: ``(n, d)`` states of the expert's demonstrations (observations,
            including each episode's first).
        make_env: a callable returning a new env of the task, for an env that is not
            registered (``None``: ``gym.make(env_id)``).
    """

    env_id: str
    expert_states: np.ndarray
    make_env: Callable[[], gym.Env] | None = None

    @property
    def env(self) -> EnvLike:
        """What the task's learner makes its env from."""
        return self.make_env if self.make_env is not None else self.env_id

    @classmethod
    def from_demonstrations(cls, env_id: str, dataset_id: str | None = None) -> SourceTask:
        """Load the task's local Minari demonstrations; their env must be ``env_id``."""
        from gym_trairl.experts.demonstrations import demonstration_states, load_demonstrations

        dataset = load_demonstrations(dataset_id or env_id)
        recorded = dataset.spec.env_spec.id if dataset.spec.env_spec is not None else None
        if recorded != env_id:
            raise ValueError(
                f"demonstrations {dataset.spec.dataset_id!r} were recorded in {recorded!r}, "
                f"not in the source task {env_id!r}"
            )
        return cls(env_id, np.concatenate(demonstration_states(dataset)))


def check_expert_states(sources: Sequence[SourceTask]) -> None:
    """Each source's expert states against its task's observation space, before any work.

    Raises:
        ValueError: naming the source, the shape its observation space implies and the
            shape found (say, 5-dimensional states for an 11-dimensional Hopper).
    """
    for s in sources:
        env = make_env(s.env)
        try:
            shape = env.observation_space.shape
        finally:
            env.close()
        found = np.asarray(s.expert_states).shape
        if shape is None or found[1:] != tuple(shape):
            dims = ", ".join(map(str, shape or ()))
            raise ValueError(
                f"source {s.env_id!r}: expert states of shape (n, {dims}) expected (its "
                f"observation space), found {found}"
            )


class TraIRLTrainer:
    """Learn a transferable reward from expert demonstrations in several source tasks.

    Args:
        sources: the source tasks (two or more for transfer; one is the single-source
            ablation). Their observation spaces must agree.
        config: hyperparameters (see :mod:`gym_trairl.irl.config`).
        run_dir: where checkpoints, logs and ``reward.safetensors`` are written.
        seed: seed of networks, sampling and learners.
        resume: continue the checkpoint in ``run_dir``; without it an existing run is an
            error, so no run is overwritten by accident.
    """

    def __init__(
        self,
        sources: Sequence[SourceTask],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
    ):
        if not sources:
            raise ValueError("TraIRL needs at least one source task")
        sizes = {s.env_id: np.asarray(s.expert_states).shape for s in sources}
        dims = {shape[1] for shape in sizes.values() if len(shape) == 2}
        if len(dims) != 1 or any(len(shape) != 2 or shape[0] < 2 for shape in sizes.values()):
            raise ValueError(
                f"every source needs expert states of shape (n >= 2, d) with one d for all; "
                f"found {sizes}"
            )
        ids = [s.env_id for s in sources]
        if len(set(ids)) != len(ids):
            raise ValueError(f"source tasks must be distinct, got {ids}")
        check_expert_states(sources)
        # The values of the sources' domain (config.domain_values) replace the preset's.
        config = config.for_task(sources[0].env_id)
        self.sources, self.config, self.seed = list(sources), config, seed
        self.run_dir = Path(run_dir)
        self.obs_dim = dims.pop()
        latest = self.run_dir / "checkpoint" / "latest.json"
        if latest.exists() and not resume:
            raise FileExistsError(
                f"{self.run_dir} already holds a TraIRL run; pass resume=True (--resume) to "
                "continue it, or choose another run folder"
            )
        if config.reward_average_iterations and type(self).export is not TraIRLTrainer.export:
            raise ValueError(
                f"reward_average_iterations averages TraIRL's encoder and reward; "
                f"{type(self).__name__} exports networks of its own, so it must be 0, got "
                f"{config.reward_average_iterations}"
            )
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.iteration = 0
        # reward_average_iterations: the running mean of the encoder's and the reward's
        # parameters over the last iterations, and how many iterations it holds.
        self.averaged: dict[str, dict[str, torch.Tensor]] | None = None
        self.averaged_count = 0
        self.history: list[dict] = []
        self.wall_time = self.irl_time = self.learner_time = 0.0
        self._build()
        if resume and latest.exists():
            self._load_checkpoint(json.loads(latest.read_text())["dir"])

    # -- construction ------------------------------------------------------------------------
    def _build_buffers(self) -> None:
        """The normalization fixed from the expert states of all sources, the support box
        (with ``support_penalty``) and an empty learner buffer per source."""
        cfg = self.config
        expert = np.concatenate([s.expert_states for s in self.sources])
        self.obs_mean = expert.mean(0)
        self.obs_std = expert.std(0) + 1e-6
        self.support = None
        if cfg.support_penalty > 0:
            margin = cfg.support_margin * self.obs_std
            self.support = {
                "low": expert.min(0) - margin,
                "high": expert.max(0) + margin,
                "scale": self.obs_std,
                "weight": cfg.support_penalty,
            }
        self.learner_states: list[deque] = [
            deque(maxlen=cfg.learner_buffer_iterations or None) for _ in self.sources
        ]

    def _build(self) -> None:
        cfg = self.config
        self._build_buffers()
        self.expert = [self._tensor(s.expert_states) for s in self.sources]
        if cfg.abstraction == "vae":
            self._build_vae()
            latent = self.latent
        else:  # ground-state f-IRL: z is the normalized state
            latent = self.latent = self.obs_dim
            self.encoder, self.decoders, self.vae_opt = None, None, None
        self.critic = Critic(latent, cfg.critic_hidden, cfg.critic_spectral_norm)
        self.reward = RewardNet(latent, cfg.reward_hidden, cfg.reward_output, cfg.reward_clip)
        self.critic_opt = torch.optim.Adam(
            self.critic.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )
        self.reward_opt = torch.optim.Adam(
            self.reward.parameters(), lr=cfg.reward_lr, weight_decay=cfg.weight_decay
        )
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    def _build_vae(self) -> None:
        """The encoder, the decoders (one per source, or one module at every source's index
        with ``shared_decoder``) and their optimizer; ``self.latent`` their latent size."""
        cfg, d = self.config, self.obs_dim
        self.latent = latent = latent_size_for(cfg, self.sources[0].env_id)
        self.encoder = Encoder(d, latent, cfg.encoder_hidden)
        if cfg.shared_decoder:
            shared = Decoder(latent, d, cfg.decoder_hidden)
            self.decoders = torch.nn.ModuleList([shared for _ in self.sources])
        else:
            self.decoders = torch.nn.ModuleList(
                [Decoder(latent, d, cfg.decoder_hidden) for _ in self.sources]
            )
        params = [*self.encoder.parameters(), *self.decoders.parameters()]
        self.vae_opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

    def _make_learners(self) -> list[Learner]:
        """One learner per source, on the current reward (line 10 of Algorithm 1)."""
        return [self._make_learner(i) for i in range(len(self.sources))]

    def _make_learner(self, i: int, generation: int = 0) -> Learner:
        """The learner of source ``i``; ``generation`` counts its re-initialisations
        (``learner_reinit_every``), each with a seed of its own."""
        s = self.sources[i]
        return Learner(
            s.env,
            self.config,
            seed=1000 * self.seed + i + 100 * generation,
            reward_fn=self.learner_reward(i),
            log_dir=self.run_dir / "learners" / f"source{i}",
            reset_states=s.expert_states if self.config.learner_demo_reset > 0 else None,
        )

    def _reinitialize_learner(self) -> None:
        """``learner_reinit_every``: after every this many iterations but in the last ones,
        the next source in turn gets a fresh learner on the current reward."""
        cfg, every = self.config, self.config.learner_reinit_every
        if not every or self.iteration % every or self.iteration > cfg.iterations - every:
            return
        turn = self.iteration // every - 1  # 0 for the first re-initialisation of the run
        i = turn % len(self.sources)
        self.learners[i].close()
        self.learners[i] = self._make_learner(i, generation=turn // len(self.sources) + 1)

    def learner_reward(self, i: int) -> RewardModel:
        """The reward the learner of source ``i`` trains on: the exported reward (TraIRL's
        R(phi(s)) for every source; a method whose learners train on a per-source reward
        overrides this)."""
        return self.reward_model

    #: Per-source diagnostics shown on the progress bar.
    PROGRESS_KEYS: tuple[str, ...] = ("w1",)
    #: Whether a finished run also writes ``source_model.safetensors`` (the encoder with its
    #: log-std head, decoders, critic and reward: what cross-domain transfer reuses);
    #: TraIRL's own runs with a VAE do, the baselines do not.
    WRITES_SOURCE_MODEL = True

    def _collected(self, learner: Learner, states: np.ndarray) -> torch.Tensor:
        """What the buffer keeps of one rollout: its normalized states."""
        return self._tensor(states)

    def _tensor(self, states: np.ndarray) -> torch.Tensor:
        """Normalized states as a float32 tensor."""
        return torch.as_tensor((states - self.obs_mean) / self.obs_std, dtype=torch.float32)

    def _sample(self, states: torch.Tensor, n: int) -> torch.Tensor:
        return states[torch.as_tensor(self.rng.integers(0, len(states), size=n))]

    def _with_background(self, states: torch.Tensor, task: int) -> torch.Tensor:
        """Replace ``background_share`` of these learner states of source ``task`` by
        background states.

        A background state is a state with one or more coordinates (two on average) redrawn
        uniformly in ``background_min <= |x| <= background_scale`` expert standard
        deviations: states no policy in the sources visited (a HalfCheetah on its back,
        say). The state it starts from is a learner state (``background_anchor="learner"``)
        or an expert state of the same source (``"expert"``: the expert's pose and speed
        with one or two coordinates where no expert goes, so the reward learns that such a
        coordinate alone makes a state unlike the expert's). They reach all three updates as
        learner states: the VAE, so the encoder maps them away from the expert's abstract
        states (far enough for a 1-Lipschitz critic to tell them apart), and the critic and
        the reward, which then rate them with the learners'.
        """
        cfg = self.config
        k = int(round(cfg.background_share * len(states)))
        if k == 0:
            return states
        n, d = states.shape
        rows = self.rng.choice(n, size=k, replace=False)
        mask = self.rng.random((k, d)) < 2.0 / d
        mask[np.arange(k), self.rng.integers(0, d, size=k)] = True
        if cfg.background_min == 0.0:
            values = self.rng.uniform(-cfg.background_scale, cfg.background_scale, size=(k, d))
        else:
            sign = np.where(self.rng.random((k, d)) < 0.5, -1.0, 1.0)
            values = sign * self.rng.uniform(cfg.background_min, cfg.background_scale, (k, d))
        out = states.clone()
        if cfg.background_anchor == "expert":
            picked = self._sample(self.expert[task], k)
        else:
            picked = out[torch.as_tensor(rows)]
        out[torch.as_tensor(rows)] = torch.where(
            torch.as_tensor(mask), torch.as_tensor(values, dtype=states.dtype), picked
        )
        return out

    def _encode(self, states: torch.Tensor, sample: bool) -> torch.Tensor:
        if self.encoder is None:
            return states
        mean, log_std = self.encoder(states)
        return sample_latent(mean, log_std) if sample else mean

    # -- Algorithm 1, line 9 -------------------------------------------------------------------
    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """Line 9 of Algorithm 1: encoder and decoders, critic, then the reward; diagnostics.

        Args:
            latest: per source, the normalized states its learner reached this iteration.
        """
        cfg = self.config
        buffers = [torch.cat(list(b)) for b in self.learner_states]
        first = self.iteration == 0
        vae_steps = max(cfg.vae_steps, cfg.warmup_steps) if first else cfg.vae_steps
        critic_steps = max(cfg.critic_steps, cfg.warmup_steps) if first else cfg.critic_steps
        stats = self._update_vae(buffers, vae_steps)
        self._update_critic(buffers, critic_steps)
        self._update_reward(latest)
        stats.update(self._diagnostics(latest))
        return stats

    def _update_vae(self, buffers: list[torch.Tensor], steps: int) -> dict:
        """Encoder and decoders: L_VAE over expert and learner states of every task, plus
        L_WGAN through the (fixed) critic, which pushes expert and learner apart in z."""
        cfg, n = self.config, self.config.batch_size
        if self.encoder is None or steps == 0 or not (cfg.use_vae_loss or cfg.use_encoder_wgan):
            return {}
        k = len(self.sources)
        for _ in range(steps):
            loss = torch.zeros(())
            recon_total = kl_total = 0.0
            for i in range(k):
                # Background states go through the VAE too, so the encoder represents them
                # apart from the expert's instead of mapping them next to it.
                e = self._sample(self.expert[i], n // 2)
                lrn = self._with_background(self._sample(buffers[i], n // 2), i)
                states = torch.cat([e, lrn])
                task_loss, recon, kl, z = vae_loss(
                    self.encoder, self.decoders[i], states, cfg.kl_weight
                )
                if cfg.use_vae_loss:
                    loss = loss + cfg.vae_weight * task_loss
                if cfg.use_encoder_wgan:
                    # min over phi of E_L[D] - E_E[D] (Eq. L_WGAN).
                    loss = loss - cfg.encoder_wgan_weight * critic_value(
                        self.critic, z[: n // 2], z[n // 2 :]
                    )
                recon_total += recon.item()
                kl_total += kl.item()
            self.vae_opt.zero_grad()
            loss.backward()
            self.vae_opt.step()
        return {"vae_reconstruction": recon_total / k, "vae_kl": kl_total / k}

    def _update_critic(self, buffers: list[torch.Tensor], steps: int) -> None:
        """Critic: maximize E_E[D] - E_L[D] under the gradient penalty (Eq. L_WGAN)."""
        cfg, n = self.config, self.config.batch_size
        for _ in range(steps):
            loss = torch.zeros(())
            for i in range(len(self.sources)):
                with torch.no_grad():
                    ze = self._encode(self._sample(self.expert[i], n), sample=True)
                    zl = self._encode(
                        self._with_background(self._sample(buffers[i], n), i), sample=True
                    )
                loss = loss - cfg.wgan_weight * critic_value(self.critic, ze, zl)
                loss = loss + cfg.gradient_penalty * gradient_penalty(self.critic, ze, zl)
            self.critic_opt.zero_grad()
            loss.backward()
            self.critic_opt.step()

    def _update_reward(self, latest: list[torch.Tensor]) -> None:
        """Reward, encoder frozen: Theorem 1 on rho-hat = (rho_L + rho_E) / 2, with the
        latest learner states (Theorem 1 needs the current policy's density)."""
        cfg, n = self.config, self.config.batch_size
        with torch.no_grad():
            mixed = []
            for i in range(len(self.sources)):
                states = torch.cat(
                    [
                        self._with_background(self._sample(latest[i], n // 2), i),
                        self._sample(self.expert[i], n // 2),
                    ]
                )
                z = self._encode(states, sample=False)
                mixed.append((z, self.critic(z)))
        for _ in range(cfg.reward_steps):
            loss = sum(
                reward_covariance_loss(
                    self.reward, d, z, cfg.standardize_critic, cfg.reward_variance_penalty
                )
                for z, d in mixed
            )
            self.reward_opt.zero_grad()
            (cfg.reward_weight * loss).backward()
            self.reward_opt.step()

    def _diagnostics(self, latest: list[torch.Tensor]) -> dict:
        """On fresh samples: W1 per task, the reward on expert and learner states, and the
        share of learner states whose reward is saturated at its bound."""
        cfg, n = self.config, self.config.batch_size
        bound = 1.0 if cfg.reward_output == "tanh" else cfg.reward_clip
        stats: dict[str, float] = {}
        with torch.no_grad():
            for i in range(len(self.sources)):
                ze = self._encode(self._sample(self.expert[i], n), sample=False)
                zl = self._encode(latest[i], sample=False)
                stats[f"w1/source{i}"] = float(critic_value(self.critic, ze, zl))
                re, rl = self.reward(ze), self.reward(zl)
                stats[f"reward_expert_mean/source{i}"] = float(re.mean())
                stats[f"reward_learner_mean/source{i}"] = float(rl.mean())
                stats[f"reward_learner_std/source{i}"] = float(rl.std())
                if cfg.reward_output == "identity":
                    stats[f"reward_saturated_share/source{i}"] = 0.0
                else:
                    saturated = (rl.abs() >= 0.99 * bound).float().mean()
                    stats[f"reward_saturated_share/source{i}"] = float(saturated)
        return stats

    # -- the loop ----------------------------------------------------------------------------
    def export(self, expert_sample: bool = True) -> RewardModel:
        """The current reward as a :class:`RewardModel` (what the reward file holds).

        ``expert_sample``: with a sample of the sources' expert states as abstract states
        and rewards (:meth:`RewardModel.with_expert_sample`), what ``trairl check`` reads;
        the learners' per-iteration reward goes without. The file's reward (with the
        sample) holds the averaged encoder and reward once ``reward_average_iterations``'
        average has begun; the learners' is always the current one. (The source model a
        finished run also writes keeps the last iteration's networks, which its decoders
        and critic belong with.)
        """
        steps = [lrn.env_steps for lrn in getattr(self, "learners", [])]
        encoder, reward, training = self.encoder, self.reward, {"env_steps_per_source": steps}
        if expert_sample and self.averaged is not None:
            encoder, reward = self._averaged_modules()
            training["averaged_iterations"] = self.averaged_count
        return self._reward_file(encoder, reward, training, expert_sample, support=self.support)

    def _average_parameters(self) -> None:
        """Fold this iteration's encoder and reward into their running mean
        (``reward_average_iterations``: the last that many iterations of the run)."""
        modules = {"reward": self.reward}
        if self.encoder is not None:
            modules["encoder"] = self.encoder
        current = {
            k: {n: t.detach().clone() for n, t in m.state_dict().items()}
            for k, m in modules.items()
        }
        if self.averaged is None:
            self.averaged, self.averaged_count = current, 1
            return
        self.averaged_count += 1
        for key, tensors in current.items():
            for name, value in tensors.items():
                mean = self.averaged[key][name]
                if mean.is_floating_point():
                    mean += (value - mean) / self.averaged_count
                else:
                    self.averaged[key][name] = value

    def _averaged_modules(self):
        """Copies of the encoder (None for ground-state f-IRL) and the reward holding the
        averaged parameters."""
        import copy

        reward = copy.deepcopy(self.reward)
        reward.load_state_dict(self.averaged["reward"])
        encoder = None
        if self.encoder is not None:
            encoder = copy.deepcopy(self.encoder)
            encoder.load_state_dict(self.averaged["encoder"])
        return encoder, reward

    def _reward_file(
        self, encoder, net, training: dict, expert_sample: bool, support=None
    ) -> RewardModel:
        """``net`` (on ``encoder``'s mu_phi, or on the normalized state when None) as a
        reward file on this run's expert normalization, with the config, seed and
        iterations beside ``training``; ``expert_sample`` stores a sample of the sources'
        expert states as abstract states and rewards (what ``trairl check`` reads)."""
        model = to_reward_model(
            encoder,
            net,
            self.obs_mean,
            self.obs_std,
            source_env_ids=[s.env_id for s in self.sources],
            training={
                **training,
                "config": self.config.to_dict(),
                "seed": self.seed,
                "iterations_done": self.iteration,
            },
            observation_size=self.obs_dim,
            support=support,
        )
        if expert_sample:
            model = model.with_expert_sample({s.env_id: s.expert_states for s in self.sources})
        return model

    def train(self, progress: bool = True, stop_after: int | None = None) -> RewardModel:
        """Run the remaining iterations of Algorithm 1; write ``reward.safetensors``; return
        the reward.

        Args:
            progress: show a progress bar.
            stop_after: stop (checkpointed, resumable) after this many iterations in total.
        """
        cfg = self.config
        end = cfg.iterations if stop_after is None else min(cfg.iterations, stop_after)
        log = _IterationLog(self, progress)
        while self.iteration < end:
            started = time.monotonic()
            states = self.collect_states()  # lines 4-7: state-only trajectories
            collected = time.monotonic()
            stats = self.update_reward(states)  # line 9
            stats.update(self.hand_reward_to_learners())
            irl_done = time.monotonic()
            for learner in self.learners:  # line 10: the last rollout, on the updated reward
                learner.update()
            self._count_time(started, collected, irl_done, time.monotonic())
            self.iteration += 1
            if self.iteration > cfg.iterations - cfg.reward_average_iterations:
                self._average_parameters()
            self._reinitialize_learner()
            log.write(self._log_row(stats))
            self.save_checkpoint()
        log.close()
        return self._finish()

    def collect_states(self) -> list[torch.Tensor]:
        """One iteration's learner states per source, kept in the state buffers. PPO trains
        after each of its rollouts but the last (line 10, on the current reward)."""
        latest = []
        for i, learner in enumerate(self.learners):
            rollouts = []
            for j in range(learner.rollouts_per_iteration):
                if j:
                    learner.update()
                rollouts.append(self._collected(learner, learner.collect_rollout()))
            samples = torch.cat(rollouts)
            self.learner_states[i].append(samples)
            latest.append(samples)
        return latest

    def hand_reward_to_learners(self) -> dict[str, float]:
        """Export the updated reward and give it to every learner; the learners' termination
        offsets or penalties, for the log."""
        self.reward_model = self.export(expert_sample=False)
        stats = {}
        for i, learner in enumerate(self.learners):
            learner.set_reward(self.learner_reward(i))
            if self.config.learner_termination == "offset":
                stats[f"alive_offset/source{i}"] = learner.alive_offset
            elif self.config.learner_termination == "penalty":
                stats[f"termination_penalty/source{i}"] = learner.termination_penalty
        return stats

    def _count_time(self, started: float, collected: float, irl_done: float, finished: float):
        # Relabelling happens inside update(); it is cheap and counted with the learner.
        self.irl_time += irl_done - collected
        self.learner_time += (collected - started) + (finished - irl_done)
        self.wall_time += finished - started

    def _log_row(self, stats: dict) -> dict:
        row = {
            "iteration": self.iteration,
            "env_steps": sum(lrn.env_steps for lrn in self.learners),
            "wall_time_s": round(self.wall_time, 2),
            "irl_time_s": round(self.irl_time, 2),
            "learner_time_s": round(self.learner_time, 2),
            **{k: round(v, 6) for k, v in stats.items()},
        }
        for i, learner in enumerate(self.learners):
            returns = learner.recent_true_returns()[-5:]
            row[f"true_return/source{i}"] = round(float(np.mean(returns)), 2) if returns else ""
        self.history.append(row)
        return row

    def _finish(self) -> RewardModel:
        """The reward; after the last iteration, the learners' evaluation and the run's
        reward (and source model) files too."""
        model = self.export()
        if self.iteration >= self.config.iterations:
            self.evaluate_learners()
            model.save(self.run_dir / "reward.safetensors")
            if self.WRITES_SOURCE_MODEL and self.encoder is not None:
                from gym_trairl.irl.source_model import SourceModel

                SourceModel.from_trainer(self).save(self.run_dir / "source_model.safetensors")
        return model

    def evaluate_learners(self) -> dict[str, dict]:
        """Evaluate each source learner's policy with the env's true reward.

        For monitoring and the benchmark's source columns only; written to
        ``run_dir/source_evaluation.json``.
        """
        from gym_trairl.evaluation import evaluate

        results = {}
        for s, learner in zip(self.sources, self.learners, strict=True):
            env = make_env(s.env)
            try:
                results[s.env_id] = evaluate(
                    env, learner.act, episodes=self.config.eval_episodes, seed=self.seed
                ).to_dict()
            finally:
                env.close()
        write_json_atomic(self.run_dir / "source_evaluation.json", results)
        return results

    def _tensorboard(self):
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.iteration + 1)

    # -- checkpoints -------------------------------------------------------------------------
    def _torch_state(self) -> dict:
        state = {
            "critic": self.critic.state_dict(),
            "reward": self.reward.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "reward_opt": self.reward_opt.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }
        if self.encoder is not None:
            state["encoder"] = self.encoder.state_dict()
            state["decoders"] = self.decoders.state_dict()
            state["vae_opt"] = self.vae_opt.state_dict()
        if self.averaged is not None:
            state["averaged"] = self.averaged
            state["averaged_count"] = self.averaged_count
        return state

    def _load_torch_state(self, state: dict) -> None:
        self.critic.load_state_dict(state["critic"])
        self.reward.load_state_dict(state["reward"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.reward_opt.load_state_dict(state["reward_opt"])
        torch.set_rng_state(state["torch_rng"])
        if self.encoder is not None:
            self.encoder.load_state_dict(state["encoder"])
            self.decoders.load_state_dict(state["decoders"])
            self.vae_opt.load_state_dict(state["vae_opt"])
        if "averaged" in state:
            self.averaged, self.averaged_count = state["averaged"], state["averaged_count"]

    def save_checkpoint(self) -> None:
        """Write everything needed to resume into a new folder, then point ``latest`` at it."""
        root = self.run_dir / "checkpoint"
        name = f"iter{self.iteration:05d}"
        tmp = root / f"{name}.tmp"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        buffer = io.BytesIO()
        torch.save(self._torch_state(), buffer)
        (tmp / "trainer.pt").write_bytes(buffer.getvalue())
        for i, learner in enumerate(self.learners):
            learner.save(tmp / f"learner{i}")
        np.savez(
            tmp / "buffers.npz",
            obs_mean=self.obs_mean,
            obs_std=self.obs_std,
            **{
                f"learner{i}_{j}": t.numpy()
                for i, buf in enumerate(self.learner_states)
                for j, t in enumerate(buf)
            },
        )
        meta = {
            "iteration": self.iteration,
            "seed": self.seed,
            "config": self.config.to_dict(),
            "sources": [s.env_id for s in self.sources],
            "rng": self.rng.bit_generator.state,
            "wall_time": self.wall_time,
            "irl_time": self.irl_time,
            "learner_time": self.learner_time,
            "history": self.history,
            "package_version": gym_trairl.__version__,
        }
        write_json_atomic(tmp / "state.json", meta)
        final = root / name
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        write_json_atomic(root / "latest.json", {"dir": name, "iteration": self.iteration})
        for old in root.iterdir():
            if old.is_dir() and old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        self._write_csv()
        self.reward_model.save(self.run_dir / "reward_latest.safetensors")

    def _write_csv(self) -> None:
        """The log CSV, rewritten from the checkpointed history (so it never disagrees)."""
        fields = list(LOG_FIELDS)
        for row in self.history:
            fields += [k for k in row if k not in fields]
        out = io.StringIO()
        w = csv.DictWriter(out, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(self.history)
        write_bytes_atomic(self.run_dir / "log.csv", out.getvalue().encode())

    def _load_checkpoint(self, name: str) -> None:
        folder = self.run_dir / "checkpoint" / name
        meta = json.loads((folder / "state.json").read_text())
        sources = [s.env_id for s in self.sources]
        if meta["sources"] != sources or meta["seed"] != self.seed:
            raise ValueError(
                f"{self.run_dir} holds a run on {meta['sources']} with seed {meta['seed']}, "
                f"not {sources} with seed {self.seed}"
            )
        saved = TraIRLConfig.from_dict(meta["config"])
        if saved.replace(iterations=self.config.iterations) != self.config:
            raise ValueError(
                f"{self.run_dir} was trained with another configuration ({saved.name}); only "
                "the number of iterations may change on resume"
            )
        self._load_torch_state(torch.load(folder / "trainer.pt", weights_only=False))
        arrays = np.load(folder / "buffers.npz")
        self.obs_mean, self.obs_std = arrays["obs_mean"], arrays["obs_std"]
        for i, buf in enumerate(self.learner_states):
            buf.clear()
            j = 0
            while f"learner{i}_{j}" in arrays:
                buf.append(torch.as_tensor(arrays[f"learner{i}_{j}"]))
                j += 1
        self.rng.bit_generator.state = meta["rng"]
        self.iteration = meta["iteration"]
        self.history = meta["history"]
        self.wall_time, self.irl_time = meta["wall_time"], meta["irl_time"]
        self.learner_time = meta["learner_time"]
        self.reward_model = self.export(expert_sample=False)
        for i, learner in enumerate(self.learners):
            learner.load(folder / f"learner{i}")
            learner.set_reward(self.learner_reward(i))


class _IterationLog:
    """A training's progress bar and TensorBoard writer: one :meth:`write` per iteration."""

    def __init__(self, trainer: TraIRLTrainer, progress: bool):
        from tqdm.auto import tqdm

        self.trainer = trainer
        self.bar = tqdm(
            total=trainer.config.iterations,
            initial=trainer.iteration,
            desc="TraIRL",
            unit="it",
            disable=not progress,
        )
        self.writer = trainer._tensorboard()

    def write(self, row: dict) -> None:
        for key, value in row.items():
            if key != "iteration" and value != "":
                self.writer.add_scalar(key, value, row["iteration"])
        self.writer.flush()
        n = len(self.trainer.sources)
        self.bar.update(1)
        self.bar.set_postfix(
            **{
                key: " ".join(f"{row[f'{key}/source{i}']:.2f}" for i in range(n))
                for key in self.trainer.PROGRESS_KEYS
            },
            ret=" ".join(str(row[f"true_return/source{i}"]) for i in range(n)),
        )

    def close(self) -> None:
        self.bar.close()
        self.writer.close()
