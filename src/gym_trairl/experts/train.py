"""Train an expert with Stable-Baselines3, checkpointing so that a run can be resumed.

A run lives in one folder::

    runs/experts/<ENV_ID>/<preset>[+key=value...]-seed<k>/
        checkpoint/model.zip, vecnormalize.pkl, replay_buffer.pkl   # resumable state (SB3's own)
        state.json                                                  # steps done, wall-clock
        logs/segment<n>/progress.csv + TensorBoard events           # one segment per sitting
        best/expert.safetensors                                     # best on validation
        expert.safetensors                                          # the exported policy
        evaluation.json                                             # 25-episode true return

By default the exported expert is the policy at the end of the run. With
``validation_episodes=N`` (``--validation-episodes N``) every checkpoint's policy is also
scored on ``N`` validation episodes whose reset seeds are disjoint from the evaluation
episodes' (:data:`VALIDATION_SEED_SHIFT`), and the export is the checkpoint that scored best
there: model selection on held-out episodes, as rl-zoo's best-model saving does, so that the
25-episode evaluation of the chosen policy stays unbiased. The paper trains "until
convergence" and names no selection; this is an option of ours, off unless asked for, and
recorded in ``state.json``, the expert's metadata and the manifest.

The checkpoint files are SB3's (zip and pickle) and are only ever read back by the run that
wrote them; what is shipped and loaded from others is the safetensors export.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_trairl  # noqa: F401  (registers the tasks)
from gym_trairl.atomic_files import write_json_atomic
from gym_trairl.evaluation import Evaluation, evaluate
from gym_trairl.experts.policy import ExpertPolicy, export_sb3_policy
from gym_trairl.experts.presets import (
    ExpertPreset,
    domain_of,
    get_preset,
    overrides_slug,
    with_overrides,
)

DEFAULT_RUNS_DIR = Path("runs") / "experts"

#: Validation episode ``i`` of a run with seed ``s`` resets with seed
#: ``EVAL_SEED_OFFSET + VALIDATION_SEED_SHIFT + s + i`` (2,000,000 + s + i): never one of
#: the 25 evaluation episodes' seeds (1,000,000 + s + i), nor a training or demonstration seed.
VALIDATION_SEED_SHIFT = 1_000_000


@dataclass
class ExpertRunState:
    """What a run has done so far; written atomically after every checkpoint."""

    env_id: str
    preset: str
    seed: int
    total_timesteps: int
    timesteps_done: int = 0
    wall_clock_s: float = 0.0
    segments: int = 0
    completed: bool = False
    #: SB3 keyword arguments that replace the preset's (``--hyperparams``); empty for none.
    hyperparameter_overrides: dict = field(default_factory=dict)
    #: Validation episodes per checkpoint (``--validation-episodes``); 0: no selection, the
    #: export is the last checkpoint.
    validation_episodes: int = 0
    #: One ``{"env_steps", "mean", "std"}`` per validated checkpoint, in order.
    validation: list = field(default_factory=list)
    #: Env steps of the checkpoint that scored best on validation (``None`` before the first
    #: validation, or without validation).
    selected_env_steps: int | None = None


def default_run_dir(env_id: str, preset: str, seed: int, overrides: dict | None = None) -> Path:
    """``runs/experts/<ENV_ID>/<preset>[+key=value...]-seed<seed>``."""
    return DEFAULT_RUNS_DIR / env_id / f"{preset}{overrides_slug(overrides)}-seed{seed}"


def _make_vec_env(env_id: str, preset: ExpertPreset, seed: int, monitor_dir: Path):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(env_id, n_envs=preset.n_envs, seed=seed, monitor_dir=str(monitor_dir))
    if preset.normalize_observations:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=preset.algorithm == "PPO")
    return venv


def _new_model(preset: ExpertPreset, venv, seed: int):
    """The preset's SB3 model (the factory the IRL learners use too)."""
    from gym_trairl.learners.backends import build_model

    if preset.algorithm not in ("PPO", "SAC"):
        raise ValueError(f"preset {preset.name!r}: unknown algorithm {preset.algorithm!r}")
    return build_model(
        preset.algorithm,
        venv,
        seed,
        net_arch=preset.net_arch,
        activation=preset.activation,
        hyperparameters=preset.hyperparameters,
        backend=preset.backend,
        log_std_init=preset.log_std_init if preset.algorithm == "PPO" else None,
        action_noise_std=preset.action_noise_std if preset.algorithm == "SAC" else None,
    )


def _algorithm_class(preset: ExpertPreset):
    """The SB3 / SBX class that loads the preset's checkpoints."""
    from gym_trairl.learners.backends import algorithms

    return algorithms(preset.backend)[preset.algorithm]


def _atomic(save, path: Path) -> None:
    """Call ``save(tmp)`` then rename ``tmp`` over ``path``."""
    tmp = path.with_name(path.name + ".tmp")
    save(str(tmp))
    os.replace(tmp, path)


def _export(model, state: ExpertRunState) -> ExpertPolicy:
    """The model's current policy (with its observation statistics) as an ExpertPolicy."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = model.get_env()
    return export_sb3_policy(
        model,
        venv if isinstance(venv, VecNormalize) else None,
        metadata=_expert_metadata(state, int(model.num_timesteps)),
    )


def validation_evaluation(env_id: str, policy, episodes: int, seed: int) -> Evaluation:
    """Score ``policy`` on the validation episodes of a run with ``seed``.

    Their reset seeds (``2,000,000 + seed + i``) are disjoint from :func:`evaluate`'s
    evaluation episodes for any seed below 1,000,000, so choosing a checkpoint on them leaves
    the evaluation of the chosen one unbiased.
    """
    return evaluate(env_id, policy, episodes=episodes, seed=seed + VALIDATION_SEED_SHIFT)


class _Checkpointer:
    def __init__(self, run_dir: Path, state: ExpertRunState, started: float, wall_before: float):
        self.run_dir, self.state = run_dir, state
        self.started, self.wall_before = started, wall_before

    def __call__(self, model) -> None:
        ckpt = self.run_dir / "checkpoint"
        ckpt.mkdir(parents=True, exist_ok=True)
        _atomic(model.save, ckpt / "model.zip")
        venv = model.get_env()
        if hasattr(venv, "obs_rms"):
            _atomic(venv.save, ckpt / "vecnormalize.pkl")
        if hasattr(model, "replay_buffer"):
            _atomic(model.save_replay_buffer, ckpt / "replay_buffer.pkl")
        self.state.timesteps_done = int(model.num_timesteps)
        self.state.wall_clock_s = self.wall_before + time.monotonic() - self.started
        self._validate(model)
        write_json_atomic(self.run_dir / "state.json", asdict(self.state))

    def _validate(self, model) -> None:
        """Score this checkpoint on the validation episodes; keep it if it is the best."""
        state = self.state
        done = state.timesteps_done
        if state.validation_episodes <= 0 or (
            state.validation and state.validation[-1]["env_steps"] == done
        ):
            return
        policy = _export(model, state)
        result = validation_evaluation(state.env_id, policy, state.validation_episodes, state.seed)
        best = max((v["mean"] for v in state.validation), default=-np.inf)
        state.validation.append({"env_steps": done, "mean": result.mean, "std": result.std})
        model.logger.record("validation/mean_return", result.mean)
        if result.mean > best:
            # The file before state.json names it, so state.json never points at nothing.
            policy.save(self.run_dir / "best" / "expert.safetensors")
            state.selected_env_steps = done


def _callback(checkpointer: _Checkpointer, every: int, total: int, done: int, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressAndCheckpoint(BaseCallback):
        def _on_training_start(self) -> None:
            self.next_checkpoint = (done // every + 1) * every
            self.bar = None
            if progress:
                from tqdm.auto import tqdm

                self.bar = tqdm(
                    total=total, initial=done, unit="step", desc="expert", smoothing=0.05
                )

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.model.num_timesteps - self.bar.n)
            if self.model.num_timesteps >= self.next_checkpoint:
                checkpointer(self.model)
                self.next_checkpoint += every
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return ProgressAndCheckpoint()


def _expert_metadata(state: ExpertRunState, env_steps: int) -> dict[str, str]:
    """What an exported expert file records of its run (safetensors metadata: strings)."""
    meta = {
        "env_id": state.env_id,
        "preset": state.preset,
        "seed": str(state.seed),
        "env_steps": str(env_steps),
    }
    if state.hyperparameter_overrides:
        meta["hyperparameter_overrides"] = json.dumps(state.hyperparameter_overrides)
    return meta


def export_checkpoint(run_dir: str | os.PathLike) -> ExpertPolicy:
    """A run's latest checkpoint as an :class:`ExpertPolicy`, finished or still running.

    For looking at a run along the way (``trairl expert eval ENV_ID --expert RUN_DIR``):
    nothing in the run folder is written, so it is safe while the run trains (its checkpoint
    files are replaced atomically). What is shipped is still the run's own export.

    Raises:
        FileNotFoundError: when ``run_dir`` holds no ``state.json`` or no checkpoint.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint"
    if not (run_dir / "state.json").exists() or not (ckpt / "model.zip").exists():
        raise FileNotFoundError(
            f"{run_dir} is not an expert run with a checkpoint: expected state.json and "
            "checkpoint/model.zip (a run writes its first checkpoint after --checkpoint-every "
            "steps)"
        )
    state = ExpertRunState(**json.loads((run_dir / "state.json").read_text()))
    spec = with_overrides(get_preset(state.preset), state.hyperparameter_overrides)
    model = _algorithm_class(spec).load(str(ckpt / "model.zip"), device="cpu")
    norm = None
    if (ckpt / "vecnormalize.pkl").exists():
        dummy = DummyVecEnv([lambda: gym.make(state.env_id)])
        norm = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), dummy)
    policy = export_sb3_policy(
        model,
        norm,
        metadata={
            **_expert_metadata(state, int(model.num_timesteps)),
            "checkpoint_of": str(run_dir),
        },
    )
    if norm is not None:
        norm.close()  # only its statistics were needed
    return policy


def train_expert(
    env_id: str,
    preset: str = "cpu",
    seed: int = 0,
    total_timesteps: int | None = None,
    run_dir: str | os.PathLike | None = None,
    resume: bool = False,
    checkpoint_every: int = 25_000,
    progress: bool = True,
    threads: int | None = 1,
    hyperparameters: dict | None = None,
    validation_episodes: int | None = None,
) -> tuple[ExpertPolicy, Evaluation, ExpertRunState]:
    """Train (or resume) an expert for ``env_id``, export it and evaluate it.

    Args:
        env_id: a registered TraIRL ID (HalfCheetah, Ant or assistive).
        preset: ``"paper"``, ``"cpu"`` or ``"cpu-sac"`` (see :mod:`gym_trairl.experts.presets`).
        seed: seed of the algorithm and environments.
        total_timesteps: overrides the preset's step budget.
        run_dir: where checkpoints, logs and the export go; default
            ``runs/experts/<ENV_ID>/<preset>-seed<seed>``.
        resume: continue from the run folder's checkpoint. Without it an existing run
            folder is an error, so that no run is overwritten by accident.
        checkpoint_every: env steps between checkpoints.
        progress: show a progress bar.
        threads: torch CPU threads (``None``: torch's default).
        hyperparameters: SB3 keyword arguments or preset fields that replace the preset's
            (for example ``{"learning_rate": 1e-4}`` or ``{"normalize_observations": True}``,
            see :func:`~gym_trairl.experts.presets.with_overrides`): a deviation, recorded in
            ``state.json``, the exported expert's metadata and the manifest. A resumed run
            keeps the overrides it was started with; ``None`` means "the run's own".
        validation_episodes: score every checkpoint on this many validation episodes (seeds
            disjoint from the evaluation's) and export the best-scoring checkpoint instead
            of the last; 0 for none. Fixed when a run starts; ``None`` means "the run's
            own" (0 for a new run).

    Returns:
        ``(policy, evaluation, state)``; the policy is also written to
        ``run_dir/expert.safetensors`` and the evaluation to ``run_dir/evaluation.json``.
    """
    import torch
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    if threads is not None:
        torch.set_num_threads(threads)
    if env_id not in gym.registry:
        raise ValueError(f"unknown env ID {env_id!r}; expected one of gym_trairl.ENV_IDS")
    base = get_preset(preset)
    with_overrides(base, hyperparameters)  # an unknown name fails here, before any file I/O
    if validation_episodes is not None and (
        not isinstance(validation_episodes, int)
        or isinstance(validation_episodes, bool)
        or validation_episodes < 0
    ):
        raise ValueError(
            f"validation_episodes: expected an int >= 0 (0: no selection), "
            f"got {validation_episodes!r}"
        )
    budget = total_timesteps or base.total_timesteps[domain_of(env_id)]
    if run_dir is None:
        run_dir = default_run_dir(env_id, preset, seed, hyperparameters)
    run_dir = Path(run_dir)
    state_path = run_dir / "state.json"
    ckpt = run_dir / "checkpoint"

    if state_path.exists() and not resume:
        raise FileExistsError(
            f"{run_dir} already holds a run; pass resume=True (--resume) to continue it, "
            "or choose another run folder"
        )
    if resume and state_path.exists():
        state = ExpertRunState(**json.loads(state_path.read_text()))
        if (state.env_id, state.preset, state.seed) != (env_id, preset, seed):
            raise ValueError(
                f"{run_dir} holds a run of {state.env_id} / {state.preset} / seed {state.seed}, "
                f"not {env_id} / {preset} / seed {seed}"
            )
        # Compared as JSON, as state.json holds them (a tuple there is a list).
        asked = json.loads(json.dumps(hyperparameters))
        if hyperparameters is not None and asked != state.hyperparameter_overrides:
            raise ValueError(
                f"{run_dir} was started with hyperparameter overrides "
                f"{state.hyperparameter_overrides}, not {hyperparameters}; resume it with the "
                "same ones (or none), or start a new run"
            )
        if validation_episodes is not None and validation_episodes != state.validation_episodes:
            raise ValueError(
                f"{run_dir} was started with validation_episodes={state.validation_episodes}, "
                f"not {validation_episodes}; resume it with the same (or none), or start a new "
                "run"
            )
        state.total_timesteps = budget
        state.completed = False
    else:
        state = ExpertRunState(
            env_id=env_id,
            preset=preset,
            seed=seed,
            total_timesteps=budget,
            hyperparameter_overrides=dict(hyperparameters or {}),
            validation_episodes=validation_episodes or 0,
        )
    spec = with_overrides(base, state.hyperparameter_overrides)
    state.segments += 1
    segment = run_dir / "logs" / f"segment{state.segments}"
    venv = _make_vec_env(env_id, spec, seed + 1000 * state.segments, segment / "monitor")
    algo = _algorithm_class(spec)
    if resume and (ckpt / "model.zip").exists():
        if isinstance(venv, VecNormalize):
            venv = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv.venv)
        model = algo.load(str(ckpt / "model.zip"), env=venv)
        if (ckpt / "replay_buffer.pkl").exists():
            model.load_replay_buffer(str(ckpt / "replay_buffer.pkl"))
    else:
        model = _new_model(spec, venv, seed)
    model.set_logger(configure(str(segment), ["csv", "tensorboard"]))

    done = int(model.num_timesteps)
    started = time.monotonic()
    checkpointer = _Checkpointer(run_dir, state, started, state.wall_clock_s)
    if done < budget:
        model.learn(
            total_timesteps=budget - done,
            reset_num_timesteps=False,
            callback=_callback(checkpointer, checkpoint_every, budget, done, progress),
        )
    checkpointer(model)
    if state.validation_episodes > 0:
        policy = ExpertPolicy.load(run_dir / "best" / "expert.safetensors")
        policy.metadata["selected_on_validation"] = json.dumps(
            {"episodes": state.validation_episodes, "of_env_steps": state.timesteps_done}
        )
    else:
        policy = _export(model, state)
    venv.close()
    policy.save(run_dir / "expert.safetensors")
    evaluation = evaluate(env_id, policy, seed=seed)
    write_json_atomic(run_dir / "evaluation.json", evaluation.to_dict())
    state.completed = state.timesteps_done >= budget
    write_json_atomic(state_path, asdict(state))
    return policy, evaluation, state
