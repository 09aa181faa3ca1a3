"""The loop of Algorithm 1 that every reward learner here shares (TraIRL and the baselines).

:class:`IRLLoop` owns what does not depend on how the reward is learned: one RL learner
per source task, the states they collect (line 5-7), the reward handed to them after each
update (line 10), the per-iteration log (CSV, TensorBoard, progress bar), and checkpoints
written atomically after every iteration, from which a killed run resumes. A reward
learner subclasses it and defines its networks (``_build``), its reward update
(``update_reward``, line 9), its reward file (``export``) and its checkpointed state
(``_torch_state``); :class:`~gym_trairl.irl.trainer.TraIRLTrainer` is TraIRL's.

The learners run in the training's process, in worker processes or as Ray actors
(``workers``, ``ray_address``; :mod:`gym_trairl.learners.workers`); the same seed gives the
same reward file in each.

The loop only ever reads the demonstrations of its source tasks: it has no notion of a
target task, so no target demonstration can reach it.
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
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import gym_trairl
from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.networks import to_reward_model
from gym_trairl.irl.tasks import EnvLike, make_env
from gym_trairl.learners.learner import Rollout
from gym_trairl.learners.workers import LearnerGroup, LearnerSpec, check_workers, learner_group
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
        expert_state_actions: ``(states (m, d), actions (m, a))`` of the demonstrations,
            each action beside the observation it was taken at: what
            ``learner_bc_steps`` clones (``None``: states only).
    """

    env_id: str
    expert_states: np.ndarray
    make_env: Callable[[], gym.Env] | None = None
    expert_state_actions: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def env(self) -> EnvLike:
        """What the task's learner makes its env from."""
        return self.make_env if self.make_env is not None else self.env_id

    @classmethod
    def from_demonstrations(cls, env_id: str, dataset_id: str | None = None) -> SourceTask:
        """Load the task's local Minari demonstrations (their states, and their state-action
        pairs); their env must be ``env_id``."""
        from gym_trairl.experts.demonstrations import (
            demonstration_states,
            demonstration_transitions,
            load_source_demonstrations,
        )

        dataset = load_source_demonstrations(env_id, dataset_id)
        states, actions, _, _ = demonstration_transitions(dataset)
        return cls(
            env_id,
            np.concatenate(demonstration_states(dataset)),
            expert_state_actions=(states, actions),
        )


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


class IRLLoop:
    """Algorithm 1's loop for a reward learner: the subclass learns the reward, the loop
    runs the learners, logs and checkpoints (:mod:`gym_trairl.irl.loop`).

    Args:
        sources: the source tasks (two or more for transfer; one is the single-source
            ablation). Their observation spaces must agree.
        config: hyperparameters (see :mod:`gym_trairl.irl.config`).
        run_dir: where checkpoints, logs and ``reward.safetensors`` are written.
        seed: seed of networks, sampling and learners.
        resume: continue the checkpoint in ``run_dir``; without it an existing run is an
            error, so no run is overwritten by accident.
        workers: worker processes for the source learners (1: all in this process; None:
            one per core this process may use, capped at the number of sources). Each is
            pinned to a core; the reward update stays in this process. The same seed gives
            the same reward file with any number.
        ray_address: run the learners as ``workers`` Ray actors instead: ``"local"`` for a
            new local Ray instance, ``"auto"`` or ``HOST:PORT`` for a cluster (the
            ``distributed`` extra).
    """

    def __init__(
        self,
        sources: Sequence[SourceTask],
        config: TraIRLConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        resume: bool = False,
        workers: int | None = 1,
        ray_address: str | None = None,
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
        if config.learner_bc_steps:
            missing = [s.env_id for s in sources if s.expert_state_actions is None]
            if missing:
                raise ValueError(
                    f"learner_bc_steps={config.learner_bc_steps} clones the experts' actions, "
                    f"but the sources {missing} have expert states only: give each an "
                    "expert_state_actions (SourceTask.from_demonstrations loads them)"
                )
        self.sources, self.config, self.seed = list(sources), config, seed
        self.run_dir = Path(run_dir)
        self.obs_dim = dims.pop()
        latest = self.run_dir / "checkpoint" / "latest.json"
        if latest.exists() and not resume:
            raise FileExistsError(
                f"{self.run_dir} already holds a TraIRL run; pass resume=True (--resume) to "
                "continue it, or choose another run folder"
            )
        self._check_config(config)
        check_workers(workers)
        if workers is None or workers > 1 or ray_address is not None:
            unpicklable = [s.env_id for s in sources if not _picklable(s.env)]
            if unpicklable:
                raise ValueError(
                    f"learners in worker processes make their envs there, but the env "
                    f"factories of {unpicklable} cannot be pickled (a lambda or a local "
                    "function): register the env, pass a module-level function, or use "
                    "workers=1"
                )
        self.workers, self.ray_address = workers, ray_address
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.iteration = 0
        self.history: list[dict] = []
        # Seconds spent in the iterations (wall = irl + learner) and, apart from them, in
        # writing the checkpoints.
        self.wall_time = self.irl_time = self.learner_time = 0.0
        self.checkpoint_time = 0.0
        # reward_keep_best_every: the ratings so far and the best-rated iteration's reward.
        self.reward_ratings: list[dict] = []
        self.kept_reward: RewardModel | None = None
        self._build()
        if resume and latest.exists():
            self._load_checkpoint(json.loads(latest.read_text())["dir"])

    # -- construction --------------------------------------------------------------------------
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

    def _make_learners(self) -> LearnerGroup:
        """One learner per source, on the current reward (line 10 of Algorithm 1), and with
        ``learner_fresh_every`` a fresh one per source after them (learner ``n + i`` beside
        source ``i``'s), where ``workers`` and ``ray_address`` put them."""
        n = len(self.sources)
        specs = [self._learner_spec(i) for i in range(n)]
        if self.config.learner_fresh_every:
            specs += [self._fresh_spec(i) for i in range(n)]
        return learner_group(specs, self.workers, self.ray_address)

    def _fresh_spec(self, i: int, generation: int = 0) -> LearnerSpec:
        """What builds the fresh learner beside source ``i``'s (``learner_fresh_every``):
        the source's task, config and reward, neither cloned nor reset to demonstration
        states, with a seed of its own per ``generation``: the source learner's spec
        (:meth:`_learner_spec`) with these changes."""
        env_id = self.sources[i].env_id
        return replace(
            self._learner_spec(i),
            config=self.config.replace(learner_demo_reset=0.0, learner_bc_steps=0),
            seed=1000 * self.seed + 500 + i + 10 * generation,
            log_dir=self.run_dir / "learners" / f"fresh{i}",
            reset_states=None,
            clone=None,
            label=f"the fresh learner beside source {i} ({env_id})",
        )

    @property
    def fresh_learners(self) -> int:
        """How many fresh learners train beside the sources' (``learner_fresh_every``)."""
        return len(self.sources) if self.config.learner_fresh_every else 0

    def _learner_spec(self, i: int, generation: int = 0) -> LearnerSpec:
        """What builds the learner of source ``i``; ``generation`` counts its
        re-initialisations (``learner_reinit_every``), each with a seed of its own. The first
        generation starts from the expert's actions cloned (``learner_bc_steps``); a
        re-initialised learner starts afresh, as re-initialisation means it to."""
        s, cfg = self.sources[i], self.config
        clone = None
        if cfg.learner_bc_steps and generation == 0:
            clone = (*s.expert_state_actions, cfg.learner_bc_steps)
        return LearnerSpec(
            source=s.env_id,
            env=s.env,
            config=cfg,
            seed=1000 * self.seed + i + 100 * generation,
            reward_fn=self.learner_reward(i),
            log_dir=self.run_dir / "learners" / f"source{i}",
            reset_states=s.expert_states if cfg.learner_demo_reset > 0 else None,
            clone=clone,
        )

    def _reinitialize_learner(self) -> None:
        """``learner_reinit_every``: after every this many iterations but in the last ones,
        the next source in turn gets a fresh learner on the current reward.
        ``learner_fresh_every``: after every this many iterations but the last, every fresh
        learner starts afresh on the current reward."""
        cfg, n = self.config, len(self.sources)
        fresh = cfg.learner_fresh_every
        if fresh and not self.iteration % fresh and self.iteration < cfg.iterations:
            for i in range(n):
                spec = self._fresh_spec(i, generation=self.iteration // fresh)
                self.learners.replace(n + i, spec)
        every = cfg.learner_reinit_every
        if not every or self.iteration % every or self.iteration > cfg.iterations - every:
            return
        turn = self.iteration // every - 1  # 0 for the first re-initialisation of the run
        i = turn % len(self.sources)
        self.learners.replace(i, self._learner_spec(i, generation=turn // len(self.sources) + 1))

    def learner_reward(self, i: int) -> RewardModel:
        """The reward the learner of source ``i`` trains on: the exported reward (TraIRL's
        R(phi(s)) for every source; a method whose learners train on a per-source reward
        overrides this)."""
        return self.reward_model

    #: Per-source diagnostics shown on the progress bar.
    PROGRESS_KEYS: tuple[str, ...] = ()

    def _collected(self, rollout: Rollout) -> torch.Tensor:
        """What the buffer keeps of one rollout: the normalized states it reached."""
        return self._tensor(rollout.next_states)

    def _tensor(self, states: np.ndarray) -> torch.Tensor:
        """Normalized states as a float32 tensor."""
        return torch.as_tensor((states - self.obs_mean) / self.obs_std, dtype=torch.float32)

    def _sample(self, states: torch.Tensor, n: int) -> torch.Tensor:
        return states[torch.as_tensor(self.rng.integers(0, len(states), size=n))]

    # -- what a reward learner defines ---------------------------------------------------------
    def _check_config(self, config: TraIRLConfig) -> None:
        """Refuse, before anything is built, a config this method cannot run: by default
        ``reward_average_iterations`` and ``reward_ensemble``, which shape TraIRL's own
        reward network, and ``learner_fresh_every``, whose states TraIRL's reward reads
        without telling the learners apart."""
        if config.reward_average_iterations:
            raise ValueError(
                f"reward_average_iterations averages TraIRL's encoder and reward; "
                f"{type(self).__name__} exports networks of its own, so it must be 0, got "
                f"{config.reward_average_iterations}"
            )
        if config.reward_ensemble != 1:
            raise ValueError(
                f"reward_ensemble averages TraIRL's reward nets; {type(self).__name__} "
                f"exports networks of its own, so it must be 1, got {config.reward_ensemble}"
            )
        if config.learner_fresh_every:
            raise ValueError(
                "learner_fresh_every mixes a fresh learner's states into each source's, "
                f"which TraIRL's reward reads as states alone; {type(self).__name__} reads "
                "each learner's own transitions (its policy, its episodes), so it must be 0, "
                f"got {config.learner_fresh_every}"
            )

    def _build(self) -> None:
        """Build the networks and optimizers, then ``self.reward_model`` (:meth:`export`)
        and ``self.learners`` (:meth:`_make_learners`); :meth:`_build_buffers` gives the
        normalization and the state buffers."""
        raise NotImplementedError

    def update_reward(self, latest: list[torch.Tensor]) -> dict:
        """Line 9 of Algorithm 1 for this method: update the reward from the buffers
        (``self.learner_states``) and ``latest``, each source's rows of this iteration
        (:meth:`_collected`); return the diagnostics to log."""
        raise NotImplementedError

    def export(self, expert_sample: bool = True) -> RewardModel:
        """The current reward as a :class:`RewardModel` (:meth:`_reward_file`)."""
        raise NotImplementedError

    def _torch_state(self) -> dict:
        """Everything of the method's own to checkpoint (networks, optimizers, RNG)."""
        raise NotImplementedError

    def _load_torch_state(self, state: dict) -> None:
        raise NotImplementedError

    def end_iteration(self) -> None:
        """Called after each iteration's learner updates, before the checkpoint."""

    def _write_run_files(self) -> None:
        """Files a finished run writes beside ``reward.safetensors`` (none by default)."""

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

    # -- the loop ------------------------------------------------------------------------------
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
        try:
            while self.iteration < end:
                started = time.monotonic()
                states = self.collect_states()  # lines 4-7: state-only trajectories
                collected = time.monotonic()
                stats = self.update_reward(states)  # line 9
                stats.update(self.hand_reward_to_learners())
                irl_done = time.monotonic()
                self.learners.call("update")  # line 10: the last rollout, on the new reward
                self._count_time(started, collected, irl_done, time.monotonic())
                self.iteration += 1
                self.end_iteration()
                stats.update(self._rate_reward())
                self._reinitialize_learner()
                log.write(self._log_row(stats))
                saving = time.monotonic()
                self.save_checkpoint()
                self.checkpoint_time += time.monotonic() - saving
        except BaseException:
            self.close()  # a stopped run stops its workers; it resumes from its checkpoint
            raise
        finally:
            log.close()
        return self._finish()

    #: Episodes per source of each ``reward_keep_best_every`` rating; they reset with seeds
    #: from ``KEEP_BEST_SEED_OFFSET`` + the run's seed on, which no evaluation uses.
    KEEP_BEST_EPISODES = 5
    KEEP_BEST_SEED_OFFSET = 3_000_000

    def _rate_reward(self) -> dict[str, float]:
        """``reward_keep_best_every``: on every such iteration and the last, rate the source
        learners' deterministic policies by their sources' true return (the mean over the
        sources of :attr:`KEEP_BEST_EPISODES` episodes each) and keep this iteration's
        reward file if no earlier rating is higher (the later one on a tie): f-IRL's choice
        of the reward whose in-loop policy did best in the source. Only the sources' true
        rewards are read. Returns the rating for the log (empty when none is due)."""
        cfg, every = self.config, self.config.reward_keep_best_every
        if not every or (self.iteration % every and self.iteration < cfg.iterations):
            return {}
        started = time.monotonic()
        seed = self.KEEP_BEST_SEED_OFFSET + self.seed
        rated = self.learners.call(  # the sources' learners; any fresh ones are not rated
            "evaluate", [(self.KEEP_BEST_EPISODES, seed)] * len(self.sources)
        )
        score = round(float(np.mean([r["mean"] for r in rated])), 2)
        if not self.reward_ratings or score >= max(r["rating"] for r in self.reward_ratings):
            self.kept_reward = self.export()
        self.reward_ratings.append(
            {
                "iteration": self.iteration,
                "rating": score,
                "per_source": {
                    s.env_id: round(r["mean"], 2) for s, r in zip(self.sources, rated, strict=True)
                },
            }
        )
        spent = time.monotonic() - started  # learner work: counted with the learners
        self.learner_time += spent
        self.wall_time += spent
        return {"source_rating": score}

    @property
    def kept_iteration(self) -> int | None:
        """The iteration of :attr:`kept_reward`: the best-rated one, the later on a tie
        (``None`` before the first rating)."""
        best = None
        for rating in self.reward_ratings:
            if best is None or rating["rating"] >= best["rating"]:
                best = rating
        return None if best is None else best["iteration"]

    def close(self) -> None:
        """Close the learners' envs and stop their worker processes or actors."""
        if getattr(self, "learners", None) is not None:
            self.learners.close()

    def collect_states(self) -> list[torch.Tensor]:
        """One iteration's learner states per source, kept in the state buffers. PPO trains
        after each of its rollouts but the last (line 10, on the current reward)."""
        n, latest = len(self.sources), []
        collected = self.learners.call("collect_iteration")
        for i, rollouts in enumerate(collected[:n]):
            if self.fresh_learners:  # the fresh learner's rows after the source learner's
                rollouts = [*rollouts, *collected[n + i]]
            samples = torch.cat([self._collected(r) for r in rollouts])
            self.learner_states[i].append(samples)
            latest.append(samples)
        return latest

    def hand_reward_to_learners(self) -> dict[str, float]:
        """Export the updated reward and give it to every learner; the learners' termination
        offsets or penalties, for the log."""
        self.reward_model = self.export(expert_sample=False)
        self._set_learner_rewards()
        name = {"offset": "alive_offset", "penalty": "termination_penalty"}.get(
            self.config.learner_termination
        )
        if name is None:
            return {}
        return dict(zip(self._learner_names(name), self.learners.call(name), strict=True))

    def _learner_names(self, prefix: str) -> list[str]:
        """A log column per learner: ``prefix/source{i}``, then ``prefix/fresh{i}``."""
        n = len(self.sources)
        return [f"{prefix}/source{i}" for i in range(n)] + [
            f"{prefix}/fresh{i}" for i in range(self.fresh_learners)
        ]

    def _set_learner_rewards(self) -> None:
        n = len(self.sources)
        self.learners.call(
            "set_reward", [(self.learner_reward(i % n),) for i in range(len(self.learners))]
        )

    def _count_time(self, started: float, collected: float, irl_done: float, finished: float):
        # Relabelling happens inside update(); it is cheap and counted with the learner.
        self.irl_time += irl_done - collected
        self.learner_time += (collected - started) + (finished - irl_done)
        self.wall_time += finished - started

    def _log_row(self, stats: dict) -> dict:
        row = {
            "iteration": self.iteration,
            "env_steps": sum(self.learners.call("env_steps")),
            "wall_time_s": round(self.wall_time, 2),
            "irl_time_s": round(self.irl_time, 2),
            "learner_time_s": round(self.learner_time, 2),
            **{k: round(v, 6) for k, v in stats.items()},
        }
        names = self._learner_names("true_return")
        for name, returns in zip(names, self.learners.call("recent_true_returns"), strict=True):
            returns = returns[-5:]
            row[name] = round(float(np.mean(returns)), 2) if returns else ""
        self.history.append(row)
        return row

    def _finish(self) -> RewardModel:
        """The reward; after the last iteration, the learners' evaluation and the run's
        reward file (and :meth:`_write_run_files`') too."""
        model = self.export()
        if self.iteration >= self.config.iterations:
            self.evaluate_learners()
            if self.kept_reward is not None:  # reward_keep_best_every
                model = self.kept_reward
                write_json_atomic(
                    self.run_dir / "kept_reward.json",
                    {"iteration": self.kept_iteration, "ratings": self.reward_ratings},
                )
            model.save(self.run_dir / "reward.safetensors")
            self._write_run_files()
        return model

    def evaluate_learners(self) -> dict[str, dict]:
        """Evaluate each source learner's policy with the env's true reward.

        For monitoring and the benchmark's source columns only; written to
        ``run_dir/source_evaluation.json``.
        """
        n, episodes = len(self.sources), self.config.eval_episodes
        evaluations = self.learners.call("evaluate", [(episodes, self.seed)] * len(self.learners))
        results = {s.env_id: e for s, e in zip(self.sources, evaluations[:n], strict=True)}
        write_json_atomic(self.run_dir / "source_evaluation.json", results)
        if self.fresh_learners:
            # The fresh learners beside the sources', on each source's true reward.
            fresh = {s.env_id: e for s, e in zip(self.sources, evaluations[n:], strict=True)}
            write_json_atomic(self.run_dir / "fresh_evaluation.json", fresh)
        return results

    def _tensorboard(self):
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.iteration + 1)

    # -- checkpoints ---------------------------------------------------------------------------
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
        self.learners.save(self._learner_prefixes(tmp))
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
            "checkpoint_time": self.checkpoint_time,
            "history": self.history,
            "reward_ratings": self.reward_ratings,
            "package_version": gym_trairl.__version__,
        }
        if self.kept_reward is not None:
            self.kept_reward.save(tmp / "kept_reward.safetensors")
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
        self.checkpoint_time = meta.get("checkpoint_time", 0.0)
        self.reward_ratings = meta.get("reward_ratings", [])
        if (folder / "kept_reward.safetensors").exists():
            self.kept_reward = RewardModel.load(folder / "kept_reward.safetensors")
        self.reward_model = self.export(expert_sample=False)
        self.learners.load(self._learner_prefixes(folder))
        self._set_learner_rewards()

    def _learner_prefixes(self, folder: Path) -> list[Path]:
        """Each learner's checkpoint prefix: ``learner{i}``, then ``fresh{i}``."""
        return [folder / f"learner{i}" for i in range(len(self.sources))] + [
            folder / f"fresh{i}" for i in range(self.fresh_learners)
        ]


def _picklable(obj) -> bool:
    import pickle

    try:
        pickle.dumps(obj)
    except Exception:
        return False
    return True


class _IterationLog:
    """A training's progress bar and TensorBoard writer: one :meth:`write` per iteration."""

    def __init__(self, trainer: IRLLoop, progress: bool):
        from tqdm.auto import tqdm

        self.trainer = trainer
        self.bar = tqdm(
            total=trainer.config.iterations,
            initial=trainer.iteration,
            desc=type(trainer).__name__.removesuffix("Trainer"),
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
