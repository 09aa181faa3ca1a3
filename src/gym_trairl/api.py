"""Learn a transferable reward from your own tasks, and train a policy on it: two calls.

    import functools, gymnasium as gym, gym_trairl

    sources = {
        "hopper": functools.partial(gym.make, "Hopper-v5"),
        "heavy-hopper": lambda: heavy_hopper(),          # any callable returning an env
    }
    reward = gym_trairl.train(sources, [hopper_states, "my-org/heavy-hopper-expert-v0"],
                              run_dir="runs/hopper", preset="cpu")
    evaluation, record = gym_trairl.transfer("Hopper-v5", "runs/hopper/reward.safetensors",
                                             run_dir="runs/hopper-transfer")

Tasks are registered env IDs or env factories (:mod:`gym_trairl.irl.tasks`); demonstrations
are local Minari dataset IDs, ``MinariDataset`` objects, or arrays of expert states (one
``(n, d)`` array, or a list of per-episode arrays). Both calls are the package's own
Algorithm 1 (:class:`~gym_trairl.irl.TraIRLTrainer`) and Algorithm 2
(:func:`~gym_trairl.irl.transfer.transfer`) with a preset and any field overridden.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

from gym_trairl.irl.tasks import EnvLike, task_name


def _expert_states(demonstration, where: str) -> np.ndarray:
    """One ``(n, d)`` array of expert states from any accepted demonstration form."""
    from gym_trairl.experts.demonstrations import demonstration_states

    if isinstance(demonstration, str):
        from gym_trairl.experts.demonstrations import load_demonstrations

        demonstration = load_demonstrations(demonstration)
    if hasattr(demonstration, "iterate_episodes"):  # a MinariDataset
        return np.concatenate(demonstration_states(demonstration))
    if isinstance(demonstration, np.ndarray):
        states = demonstration
    elif isinstance(demonstration, Sequence) and all(
        isinstance(e, np.ndarray) for e in demonstration
    ):
        states = np.concatenate(list(demonstration)) if len(demonstration) else np.empty(0)
    else:
        raise TypeError(
            f"{where}: demonstrations are a Minari dataset ID, a MinariDataset, an (n, d) "
            f"array of states or a list of such arrays; got {type(demonstration).__name__}"
        )
    if states.ndim != 2 or len(states) < 2 or not np.isfinite(states).all():
        raise ValueError(
            f"{where}: expert states should be a finite (n >= 2, d) array, found shape "
            f"{states.shape}"
        )
    return np.asarray(states, dtype=np.float64)


def train(
    sources: Sequence[EnvLike] | Mapping[str, EnvLike],
    demonstrations: Sequence,
    run_dir: str | os.PathLike,
    preset: str = "cpu",
    seed: int = 0,
    resume: bool = False,
    progress: bool = True,
    workers: int | None = 1,
    ray_address: str | None = None,
    **overrides,
):
    """Learn a transferable reward from expert demonstrations in several source tasks.

    Args:
        sources: the source tasks: env IDs or env factories, or a mapping of names to
            either (the names are recorded in the reward file).
        demonstrations: one per source, in the same order: a local Minari dataset ID, a
            ``MinariDataset``, an ``(n, d)`` array of expert states, or a list of
            per-episode arrays.
        run_dir: where checkpoints, logs and ``reward.safetensors`` go.
        preset: ``"cpu"``, ``"paper"`` or ``"smoke"`` (:data:`gym_trairl.irl.PRESETS`).
        seed: seed of networks, sampling and learners.
        resume: continue the run in ``run_dir``.
        progress: show a progress bar.
        workers: processes for the source learners, each on a core of its own (1: in this
            process; None: one per usable core, capped at the number of sources). The same
            seed gives the same reward with any number. Env factories must then be
            picklable (module-level functions).
        ray_address: run the learners as Ray actors (``"local"``, ``"auto"`` or
            ``HOST:PORT``; the ``distributed`` extra).
        **overrides: any :class:`~gym_trairl.irl.TraIRLConfig` field
            (``iterations=200``, ``latent_size=8``, ...).

    Returns:
        The learned reward (a :class:`~gym_trairl.rewards.RewardModel`), also written to
        ``run_dir/reward.safetensors``.
    """
    from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config

    named = dict(sources) if isinstance(sources, Mapping) else None
    tasks = list(named.values()) if named is not None else list(sources)
    names = list(named) if named is not None else [task_name(t) for t in tasks]
    if len(demonstrations) != len(tasks):
        raise ValueError(
            f"one demonstration set per source task: {len(tasks)} sources, "
            f"{len(demonstrations)} demonstration sets"
        )
    source_tasks = [
        SourceTask(
            name,
            _expert_states(demo, f"source {name!r}"),
            make_env=None if isinstance(task, str) and task == name else _factory(task),
        )
        for name, task, demo in zip(names, tasks, demonstrations, strict=True)
    ]
    config = get_config(preset, **overrides)
    trainer = TraIRLTrainer(
        source_tasks,
        config,
        run_dir,
        seed=seed,
        resume=resume,
        workers=workers,
        ray_address=ray_address,
    )
    try:
        return trainer.train(progress=progress)
    finally:
        trainer.close()


def _factory(task: EnvLike):
    if isinstance(task, str):
        import functools

        import gymnasium as gym

        return functools.partial(gym.make, task)  # picklable, for learners in workers
    return task


def transfer(
    target: EnvLike,
    reward,
    run_dir: str | os.PathLike,
    preset: str = "cpu",
    seed: int = 0,
    resume: bool = False,
    progress: bool = True,
    **overrides,
):
    """Train a fresh policy in a target task on a learned reward alone; evaluate it.

    Args:
        target: an env ID or an env factory (its observations must be the reward's).
        reward: a reward file path or a :class:`~gym_trairl.rewards.RewardModel`; ``None``
            trains on the target's true reward (the oracle).
        run_dir: where checkpoints, the learner's logs and ``result.json`` go.
        preset, seed, resume, progress, **overrides: as for :func:`train`; the learner and
            its budget (``transfer_steps``) come from the preset.

    Returns:
        ``(evaluation, record)``: the policy's true return over ``eval_episodes`` episodes
        (:class:`~gym_trairl.evaluation.Evaluation`) and the run's record.
    """
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer as run_transfer

    config = get_config(preset, **overrides)
    return run_transfer(
        target, reward, config, run_dir, seed=seed, resume=resume, progress=progress
    )
