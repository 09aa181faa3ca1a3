"""Expert demonstrations as local Minari datasets.

``collect_demonstrations`` rolls out an expert, seeded, and stores every episode
(observations including the first, actions, true rewards, terminations, truncations) as a
Minari dataset under ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``), readable with
``minari.load_dataset(dataset_id)`` and no network. Episode ``i`` resets with seed
``seed + i`` and the expert acts deterministically, so a seed fixes the dataset.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import gym_trairl  # noqa: F401  (registers the tasks)
from gym_trairl.experts.policy import ExpertPolicy

#: Demonstrations per source task (paper, Section 5: "50 trajectories").
DEMO_EPISODES = 50


def _absolute_datasets_path() -> None:
    """Minari mishandles a relative ``MINARI_DATASETS_PATH``; make it absolute."""
    path = os.environ.get("MINARI_DATASETS_PATH")
    if path and not os.path.isabs(path):
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(path)


def dataset_id_for(env_id: str) -> str:
    """The default dataset ID of an env's expert demonstrations, e.g.
    ``trairl/halfcheetah-reardisabled-expert-v0`` for ``TraIRLHalfCheetah-RearDisabled-v0``.
    A task version other than ``v0`` is part of the name
    (``trairl/feeding-static-v2-expert-v0`` for ``TraIRLFeeding-Static-v2``), so that the
    demonstrations of two versions of one task never share an ID."""
    name, _, version = env_id.removeprefix("TraIRL").rpartition("-v")
    if not name:
        name, version = env_id.removeprefix("TraIRL"), "0"
    suffix = "" if version == "0" else f"-v{version}"
    return f"trairl/{name.lower()}{suffix}-expert-v0"


def _dataset_env_id(dataset) -> str | None:
    """The env ID a dataset was recorded in, where its metadata names one."""
    spec = getattr(dataset, "spec", None)
    env_spec = getattr(spec, "env_spec", None)
    return getattr(env_spec, "id", None)


def _resolve_expert(env_id: str, expert) -> Callable[[np.ndarray], np.ndarray]:
    from gym_trairl.experts import load_expert

    if expert is None:
        return load_expert(env_id)
    if isinstance(expert, (str, os.PathLike)):
        return ExpertPolicy.load(expert)
    if callable(expert):
        return expert
    raise ValueError(f"expert should be None, a path or a callable, found {type(expert).__name__}")


def collect_demonstrations(
    env_id: str,
    episodes: int = DEMO_EPISODES,
    seed: int = 0,
    expert=None,
    dataset_id: str | None = None,
    overwrite: bool = False,
):
    """Roll out an expert into a Minari dataset and return it.

    Args:
        env_id: a registered task.
        episodes: number of episodes.
        seed: episode ``i`` resets with ``seed + i``.
        expert: ``None`` (the shipped expert), an expert file, or any
            ``observation -> action`` callable.
        dataset_id: default :func:`dataset_id_for` ``(env_id)``.
        overwrite: replace an existing dataset of that ID (otherwise FileExistsError).
    """
    import minari

    _absolute_datasets_path()
    if episodes < 1:
        raise ValueError(f"episodes should be at least 1, got {episodes}")
    policy = _resolve_expert(env_id, expert)
    dataset_id = dataset_id or dataset_id_for(env_id)
    if dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise FileExistsError(
                f"a local Minari dataset {dataset_id!r} exists; pass overwrite=True "
                "(--overwrite) to replace it"
            )
        minari.delete_dataset(dataset_id)
    from minari.data_collector import EpisodeBuffer

    # The one rollout loop records what Minari stores; minari's DataCollector would need jax.
    env = gym.make(env_id)
    buffers, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        done = False
        while not done:
            action = policy(obs)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(float(reward))
            terms.append(bool(terminated))
            truncs.append(bool(truncated))
            done = terminated or truncated
        returns.append(sum(rewards))
        buffers.append(
            EpisodeBuffer(
                id=episode,
                seed=seed + episode,
                observations=np.asarray(observations),
                actions=np.asarray(actions, dtype=np.float32),
                rewards=rewards,
                terminations=terms,
                truncations=truncs,
            )
        )
    meta = getattr(policy, "metadata", {}) or {}
    with warnings.catch_warnings():
        # Minari asks for a permalink and an e-mail address we do not have.
        warnings.filterwarnings("ignore", category=UserWarning, module="minari")
        dataset = minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env_id,
            algorithm_name=f"gym_trairl expert ({meta.get('algorithm', 'custom')}, "
            f"preset {meta.get('preset', 'n/a')})",
            author="gym_trairl",
            description=(
                f"{episodes} deterministic expert episodes in {env_id}, episode i reset with "
                f"seed {seed} + i; mean true return {np.mean(returns):.1f} "
                f"± {np.std(returns):.1f}."
            ),
        )
    env.close()
    return dataset


def load_demonstrations(env_id_or_dataset_id: str):
    """Load a local demonstration dataset by env ID or dataset ID (never downloads)."""
    import minari

    _absolute_datasets_path()
    dataset_id = env_id_or_dataset_id
    env_id = dataset_id if dataset_id.startswith("TraIRL") else None
    if env_id is not None:
        dataset_id = dataset_id_for(env_id)
    if dataset_id not in minari.list_local_datasets():
        raise FileNotFoundError(
            f"no local Minari dataset {dataset_id!r} (in $MINARI_DATASETS_PATH or "
            "~/.minari/datasets); collect it with `trairl expert collect ENV_ID`"
        )
    dataset = minari.load_dataset(dataset_id)
    recorded = _dataset_env_id(dataset)
    if env_id is not None and recorded is not None and recorded != env_id:
        raise ValueError(
            f"the local dataset {dataset_id!r} was recorded in {recorded}, not in {env_id}; "
            f"collect {env_id}'s with `trairl expert collect {env_id} --overwrite`"
        )
    return dataset


def load_source_demonstrations(env_id: str, dataset_id: str | None = None):
    """A source task's local demonstrations (``dataset_id``, default the task's own), which
    must have been recorded in ``env_id``."""
    dataset = load_demonstrations(dataset_id or env_id)
    recorded = dataset.spec.env_spec.id if dataset.spec.env_spec is not None else None
    if recorded != env_id:
        raise ValueError(
            f"demonstrations {dataset.spec.dataset_id!r} were recorded in {recorded!r}, "
            f"not in the source task {env_id!r}"
        )
    return dataset


def demonstration_states(dataset) -> list[np.ndarray]:
    """The state-only trajectories of a dataset: one ``(T + 1, d)`` array per episode."""
    return [np.asarray(episode.observations) for episode in dataset.iterate_episodes()]


def demonstration_transitions(dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(states, actions, next_states, terminated)`` of every step of a dataset's episodes
    (for reward learners that need the expert's actions, such as AIRL)."""
    parts = [
        (
            np.asarray(e.observations[:-1]),
            np.asarray(e.actions),
            np.asarray(e.observations[1:]),
            np.asarray(e.terminations, dtype=bool),
        )
        for e in dataset.iterate_episodes()
    ]
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(4))
