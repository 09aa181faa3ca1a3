"""What each stage does: record the demonstrations, train a reward, transfer it, evaluate
the experts and random actions. Each function runs in a worker and returns its record."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from gym_trairl.atomic_files import write_bytes_atomic

from .methods import TRAINER_OPTIONS, config_fields, learner_settings, preset_config
from .suites import Suite

# -- the stages (run in worker processes; they return results, the driver writes them) ------


def _progress() -> bool:
    """Whether a stage shows its progress bar (``--no-progress`` turns them off)."""
    return os.environ.get("TRAIRL_STAGE_PROGRESS", "1") == "1"


def stage_demonstrations(work: str, suite: Suite) -> dict:
    from gym_trairl.experts.demonstrations import collect_demonstrations, dataset_id_for

    os.environ["MINARI_DATASETS_PATH"] = str(Path(work) / "datasets")
    out = {}
    for env_id in suite.sources:
        dataset = collect_demonstrations(
            env_id, episodes=suite.demonstrations, seed=0, overwrite=True
        )
        episodes = list(dataset.iterate_episodes())
        out[env_id] = {
            "dataset_id": dataset_id_for(env_id),
            "steps": int(dataset.total_steps),
            "episodes": len(episodes),
            # An episode that ended before the time limit (Ant: the torso left the healthy
            # height range); the demonstrations keep such episodes as they are.
            "ended_early": int(sum(bool(np.any(e.terminations)) for e in episodes)),
            "mean_return": float(np.mean([np.sum(e.rewards) for e in episodes])),
        }
    return {"result": out}


def demonstrations_present(work: str, suite: Suite) -> bool:
    """Whether the demonstration datasets of every source are in the work dir."""
    from gym_trairl.experts.demonstrations import dataset_id_for

    root = Path(work) / "datasets"
    return all((root / dataset_id_for(e)).is_dir() for e in suite.sources)


def _trainer(name: str | None, env_ids, config, run_dir: Path, seed: int, resume: bool, **opts):
    """The reward learner of a method: TraIRL (and f-IRL, a TraIRL ablation) or a baseline."""
    from gym_trairl.baselines import trainer_for

    if "source_model" in opts and not Path(opts["source_model"]).exists():
        raise FileNotFoundError(
            f"the source model {opts['source_model']} is not there: run its suite's TraIRL "
            "training of this seed first"
        )
    return trainer_for(name or "trairl", env_ids, config, run_dir, seed=seed, resume=resume, **opts)


def stage_train(work: str, run: str, suite: Suite, preset: str, overrides: dict, seed: int):
    os.environ["MINARI_DATASETS_PATH"] = str(Path(work) / "datasets")
    run_dir = Path(work) / run
    overrides = dict(overrides)
    trainer_name = overrides.pop("trainer", None)
    options = {k: overrides.pop(k) for k in TRAINER_OPTIONS if k in overrides}
    if "adaptation_wgan_weight" in options:
        options["wgan_weight"] = options.pop("adaptation_wgan_weight")
    config = preset_config(preset, overrides)
    resume = (run_dir / "checkpoint" / "latest.json").exists()
    # The learners in one worker process per core the stage holds (--learner-workers); the
    # same seed gives the same reward with any number.
    workers = int(os.environ.get("TRAIRL_LEARNER_WORKERS", "1"))
    trainer = _trainer(
        trainer_name, suite.sources, config, run_dir, seed, resume, workers=workers, **options
    )
    try:
        trainer.train(progress=_progress())
        env_steps = trainer.learners.call("env_steps")
    finally:
        trainer.close()
    evaluation = json.loads((run_dir / "source_evaluation.json").read_text())
    last = trainer.history[-1]
    result = {
        "sources": evaluation,
        "final_w1": [last.get(f"w1/source{i}") for i in range(len(suite.sources))],
        "iterations": trainer.iteration,
        "env_steps_per_source": env_steps,
        "irl_time_s": round(trainer.irl_time, 1),
        "learner_time_s": round(trainer.learner_time, 1),
        "wall_time_s": round(trainer.wall_time, 1),
        "learner_workers": workers,
    }
    files = {
        "reward.safetensors": (run_dir / "reward.safetensors").read_bytes(),
        "log.csv": (run_dir / "log.csv").read_bytes(),
    }
    source_model = run_dir / "source_model.safetensors"  # TraIRL runs: cross-domain transfer
    if source_model.exists():
        files["source_model.safetensors"] = source_model.read_bytes()
    return {"result": result, "files": files}


def stage_transfer(
    work: str, run: str, target: str, reward: bytes | None, preset: str, overrides: dict, seed
):
    from gym_trairl.irl.transfer import transfer

    run_dir = Path(work) / run
    run_dir.mkdir(parents=True, exist_ok=True)
    reward_path = None
    if reward is not None:
        reward_path = run_dir / "reward.safetensors"
        write_bytes_atomic(reward_path, reward)
    # Every reward goes through the same transfer: the reward learner's name is not used.
    # One learner per stage: the runner plans a stage per candidate (transfer_candidates).
    config = preset_config(preset, {**config_fields(overrides), "transfer_candidates": 1})
    resume = (run_dir / "checkpoint").exists() or (run_dir / "result.json").exists()
    _, record = transfer(
        target, reward_path, config, run_dir, seed=seed, resume=resume, progress=_progress()
    )
    monitor = run_dir / "learner" / "monitor.csv"
    curve = []
    if monitor.exists():
        rows = list(csv.reader(monitor.read_text().splitlines()[2:]))
        curve = [[round(float(r[0]), 1), int(r[1])] for r in rows]
    out = {
        **record,
        "training_episodes": curve,
        "learner_settings": learner_settings(config, target),
    }
    if reward_path is not None:
        episodes = min(5, config.eval_episodes)
        policy = run_dir / "policy.safetensors"
        out["pearson"] = _pearson(reward_path, target, policy, seed, episodes)
    return {"result": out}


def _pearson(reward_path: Path, target: str, policy_path: Path, seed: int, episodes: int = 5):
    """Pearson r of the learned and the true reward on the target states of the
    transferred policy and of the target's shipped expert (when there is one; rolled out
    for this figure only), and on both together."""
    from gym_trairl.analysis.abstraction import reward_correlation, rollout_states
    from gym_trairl.experts import load_expert, load_manifest
    from gym_trairl.rewards import RewardModel

    model = RewardModel.load(reward_path)
    policies = {"transferred": load_expert(policy_path)}
    if target in load_manifest():
        policies["expert"] = load_expert(target)
    rows, states, rewards = {}, [], []
    for name, policy in policies.items():
        s, r = rollout_states(target, policy, episodes, seed=10_000 + seed)
        rows[name] = reward_correlation(model, s, r)
        states.append(s)
        rewards.append(r)
    if len(states) > 1:
        rows["both"] = reward_correlation(model, np.concatenate(states), np.concatenate(rewards))
    return {"episodes": episodes, **rows}


def stage_evaluate(suite: Suite, policy: str, episodes: int) -> dict:
    from gym_trairl.evaluation import evaluate
    from gym_trairl.experts import load_expert, load_manifest

    out = {}
    shipped = load_manifest()
    for env_id in (*suite.sources, *suite.targets):
        if policy == "random":
            out[env_id] = evaluate(env_id, None, episodes=episodes).to_dict()
        elif env_id in shipped:  # a validation target has no expert
            out[env_id] = evaluate(env_id, load_expert(env_id), episodes=episodes).to_dict()
    return {"result": out}
