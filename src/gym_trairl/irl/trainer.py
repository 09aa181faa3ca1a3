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

The loop itself (the learners, line 5-7 and 10, the logs, and the checkpoints a killed run
resumes from) is :class:`~gym_trairl.irl.loop.IRLLoop`'s, which the baselines share; this
module is TraIRL's line 9. It only ever reads the demonstrations of its source tasks: no
target demonstration can reach it.
"""

from __future__ import annotations

import numpy as np
import torch

from gym_trairl.irl.abstraction import Decoder, Encoder, sample_latent, vae_terms
from gym_trairl.irl.config import TraIRLConfig, latent_size_for
from gym_trairl.irl.loop import LOG_FIELDS, IRLLoop, SourceTask, check_expert_states
from gym_trairl.irl.networks import Critic, RewardEnsemble, adam, reward_net_for
from gym_trairl.irl.objectives import critic_value, gradient_penalty, reward_covariance_loss
from gym_trairl.rewards import RewardModel

__all__ = ["LOG_FIELDS", "SourceTask", "TraIRLTrainer", "VAEUpdates", "check_expert_states"]


class VAEUpdates:
    """The encoder and decoders of Algorithm 1, their update (L_VAE, plus L_WGAN through
    the critic) and the background states: TraIRL's, and those of the baselines that learn
    on TraIRL's abstraction (mixed into an :class:`~gym_trairl.irl.loop.IRLLoop`)."""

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
        self.vae_opt = adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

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

    def _update_vae(self, buffers: list[torch.Tensor], steps: int) -> dict:
        """Encoder and decoders: L_VAE over expert and learner states of every task, plus
        L_WGAN through the (fixed) critic, which pushes expert and learner apart in z.

        Every task's batch goes through the encoder (and a shared decoder) as one batch:
        the sum of the tasks' per-task means is that of one mean per task of the rows."""
        cfg, h = self.config, self.config.batch_size // 2
        wgan = cfg.use_encoder_wgan and cfg.encoder_wgan_weight != 0
        if self.encoder is None or steps == 0 or not (cfg.use_vae_loss or wgan):
            return {}
        k = len(self.sources)
        decoders = self.decoders
        if all(d is decoders[0] for d in decoders):  # one shared decoder: one batch
            decoder = decoders[0]
        else:

            def decoder(z):
                return torch.cat([decoders[i](part) for i, part in enumerate(z.split(2 * h))])

        for _ in range(steps):
            # Background states go through the VAE too, so the encoder represents them
            # apart from the expert's instead of mapping them next to it.
            batches = []
            for i in range(k):
                batches.append(self._sample(self.expert[i], h))
                batches.append(self._with_background(self._sample(buffers[i], h), i))
            states = torch.cat(batches)  # per task: h expert rows, then h learner rows
            recon, kl, z = vae_terms(self.encoder, decoder, states)
            recon, kl = recon.view(k, 2 * h).mean(1), kl.view(k, 2 * h).mean(1)
            loss = torch.zeros(())
            if cfg.use_vae_loss:
                loss = loss + cfg.vae_weight * (recon + cfg.kl_weight * kl).sum()
            if wgan:
                # min over phi of E_L[D] - E_E[D] (Eq. L_WGAN), per task.
                d = self.critic(z).view(k, 2 * h)
                loss = loss - cfg.encoder_wgan_weight * (d[:, :h].mean(1) - d[:, h:].mean(1)).sum()
            self.vae_opt.zero_grad()
            loss.backward()
            self.vae_opt.step()
        return {
            "vae_reconstruction": float(recon.detach().mean()),
            "vae_kl": float(kl.detach().mean()),
        }


class TraIRLTrainer(VAEUpdates, IRLLoop):
    """Learn a transferable reward from expert demonstrations in several source tasks: the
    VAE, the WGAN critic and the reward of Algorithm 1 on :class:`IRLLoop`'s loop.

    Args:
        sources: the source tasks (two or more for transfer; one is the single-source
            ablation). Their observation spaces must agree.
        config: hyperparameters (see :mod:`gym_trairl.irl.config`).
        run_dir: where checkpoints, logs and ``reward.safetensors`` are written.
        seed: seed of networks, sampling and learners.
        resume: continue the checkpoint in ``run_dir``; without it an existing run is an
            error, so no run is overwritten by accident.
    """

    #: reward_average_iterations: the running mean of the encoder's and the reward's
    #: parameters over the last iterations, and how many iterations it holds.
    averaged: dict[str, dict[str, torch.Tensor]] | None = None
    averaged_count = 0

    def _check_config(self, config: TraIRLConfig) -> None:
        """``reward_average_iterations`` and ``reward_ensemble`` hold for TraIRL's own export
        alone."""
        if type(self).export is not TraIRLTrainer.export:
            super()._check_config(config)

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
        self.reward = reward_net_for(cfg, latent)
        self.critic_opt = adam(self.critic.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.reward_opt = adam(
            self.reward.parameters(), lr=cfg.reward_lr, weight_decay=cfg.weight_decay
        )
        self.reward_model = self.export(expert_sample=False)
        self.learners = self._make_learners()

    #: Per-source diagnostics shown on the progress bar.
    PROGRESS_KEYS: tuple[str, ...] = ("w1",)

    #: Whether a finished run also writes ``source_model.safetensors`` (the encoder with its
    #: log-std head, decoders, critic and reward: what cross-domain transfer reuses);
    #: TraIRL's own runs with a VAE do (the baselines, on IRLLoop, write none).
    WRITES_SOURCE_MODEL = True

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

    #: Critic steps whose abstract states are encoded in one batch (the encoder is fixed
    #: while the critic learns).
    CRITIC_CHUNK = 10

    def _update_critic(self, buffers: list[torch.Tensor], steps: int) -> None:
        """Critic: maximize E_E[D] - E_L[D] under the gradient penalty (Eq. L_WGAN), summed
        over the tasks.

        Each step's tasks are one batch: with ``batch_size`` rows per task, the sum of the
        tasks' means is ``k`` times the mean of their rows, and the penalty's interpolates
        pair expert and learner states of the same task."""
        cfg, n, k = self.config, self.config.batch_size, len(self.sources)
        done = 0
        while done < steps:
            m = min(self.CRITIC_CHUNK, steps - done)
            with torch.no_grad():
                rows = []
                for _ in range(m):
                    rows += [self._sample(self.expert[i], n) for i in range(k)]
                    rows += [
                        self._with_background(self._sample(buffers[i], n), i) for i in range(k)
                    ]
                z = self._encode(torch.cat(rows), sample=True).view(m, 2, k * n, -1)
            for step in range(m):
                ze, zl = z[step, 0], z[step, 1]
                loss = -cfg.wgan_weight * k * critic_value(self.critic, ze, zl)
                loss = loss + cfg.gradient_penalty * k * gradient_penalty(self.critic, ze, zl)
                self.critic_opt.zero_grad()
                loss.backward()
                self.critic_opt.step()
            done += m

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
        # An ensemble's members each follow L_F's gradient on the same samples.
        members = self.reward.members if isinstance(self.reward, RewardEnsemble) else [self.reward]
        for _ in range(cfg.reward_steps):
            loss = sum(
                reward_covariance_loss(
                    member, d, z, cfg.standardize_critic, cfg.reward_variance_penalty
                )
                for z, d in mixed
                for member in members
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

    # -- the reward file -----------------------------------------------------------------------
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
        learners = getattr(self, "learners", None)
        steps = learners.call("env_steps") if learners is not None else []
        encoder, reward, training = self.encoder, self.reward, {"env_steps_per_source": steps}
        if expert_sample and self.averaged is not None:
            encoder, reward = self._averaged_modules()
            training["averaged_iterations"] = self.averaged_count
        return self._reward_file(encoder, reward, training, expert_sample, support=self.support)

    def end_iteration(self) -> None:
        """``reward_average_iterations``: average the last that many iterations."""
        if self.iteration > self.config.iterations - self.config.reward_average_iterations:
            self._average_parameters()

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

    def _write_run_files(self) -> None:
        """``source_model.safetensors`` (what cross-domain transfer reuses), for a run with
        an encoder of a class that writes one (``WRITES_SOURCE_MODEL``)."""
        if self.WRITES_SOURCE_MODEL and self.encoder is not None:
            from gym_trairl.irl.source_model import SourceModel

            SourceModel.from_trainer(self).save(self.run_dir / "source_model.safetensors")

    # -- checkpoints ---------------------------------------------------------------------------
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
