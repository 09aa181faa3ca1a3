"""t-SNE pictures of abstract vs ground states (paper, "Analysis of Abstracted States"), and
a number to read beside them.

A picture of two t-SNE embeddings is easy to over-read, so :func:`neighbour_mixing` gives
the figure it is meant to show: among each expert state's ``k`` nearest neighbours (in the
space itself, before any embedding), the share that are expert states of *another* task,
divided by the share a space that ignored the task would give (the other tasks' share of
the expert states). 1: the experts of different tasks are interleaved, as an abstraction
shared by the tasks should make them; 0: each task's experts sit apart.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gym_trairl.rewards import RewardModel


def ground_space(model: RewardModel):
    """The normalized observation under the reward's own normalization (the ground space
    that :func:`gym_trairl.analysis.abstraction.w1_table` also uses)."""
    mean = model.tensors.get("obs_norm.mean", np.zeros(model.observation_size))
    std = model.tensors.get("obs_norm.std", np.ones(model.observation_size))
    return lambda s: (np.asarray(s, dtype=np.float64) - mean) / std


def neighbour_mixing(points: np.ndarray, tasks: np.ndarray, k: int = 10) -> float:
    """Share of other-task neighbours among each point's ``k`` nearest, over chance.

    Args:
        points: ``(n, m)`` states of one space.
        tasks: ``(n,)`` task label of each point (at least two labels).
        k: neighbours per point (``1 <= k < n``).
    """
    from scipy.spatial import cKDTree

    points, tasks = np.asarray(points, dtype=np.float64), np.asarray(tasks)
    if points.ndim != 2 or len(points) != len(tasks):
        raise ValueError(
            f"points should be (n, m) with one task label each, found {points.shape} and "
            f"{tasks.shape}"
        )
    labels, counts = np.unique(tasks, return_counts=True)
    if len(labels) < 2 or not 1 <= k < len(points):
        raise ValueError(
            f"neighbour_mixing needs two or more tasks and 1 <= k < n, found {len(labels)} "
            f"tasks, k {k}, n {len(points)}"
        )
    _, idx = cKDTree(points).query(points, k=k + 1)
    other = tasks[idx[:, 1:]] != tasks[:, None]
    share = {label: c / len(tasks) for label, c in zip(labels, counts, strict=True)}
    chance = np.array([(len(tasks) - share[t] * len(tasks)) / (len(tasks) - 1) for t in tasks])
    return float(np.mean(other.mean(axis=1)) / np.mean(chance))


def tsne_embeddings(
    model: RewardModel,
    expert_states: Mapping[str, np.ndarray],
    other_states: Mapping[str, np.ndarray] | None = None,
    per_set: int = 500,
    perplexity: float = 30.0,
    k: int = 10,
    seed: int = 0,
) -> dict:
    """2-D t-SNE embeddings of the same states in the abstract and the ground space.

    Args:
        model: the learned reward (its ``mu_phi`` is the abstract space).
        expert_states: task ID -> expert states.
        other_states: task ID -> non-expert states (a random policy, a learner), drawn in
            the same embedding and told apart by marker; optional.
        per_set: rows drawn (without replacement, at most all) from each set.
        perplexity, seed: scikit-learn's t-SNE settings.
        k: neighbours of :func:`neighbour_mixing`, computed on the expert states.

    Returns:
        ``{"points": {space: (n, 2)}, "task": (n,), "kind": (n,) "expert"/"other",
        "mixing": {space: float}, ...}``.
    """
    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    rows, task_of, kind_of = [], [], []
    for kind, sets in (("expert", expert_states), ("other", other_states or {})):
        for task, x in sets.items():
            x = np.asarray(x, dtype=np.float64)
            pick = rng.choice(len(x), size=min(per_set, len(x)), replace=False)
            rows.append(x[np.sort(pick)])
            task_of += [task] * len(pick)
            kind_of += [kind] * len(pick)
    states = np.concatenate(rows)
    task_of, kind_of = np.asarray(task_of), np.asarray(kind_of)
    if len(states) <= 3 * perplexity:
        raise ValueError(
            f"t-SNE with perplexity {perplexity} needs more than {3 * perplexity:.0f} states, "
            f"found {len(states)}"
        )
    spaces = {"abstract": model.abstract_state, "ground": ground_space(model)}
    experts = kind_of == "expert"
    out: dict = {"points": {}, "mixing": {}, "task": task_of, "kind": kind_of}
    for space, f in spaces.items():
        z = f(states)
        out["mixing"][space] = (
            neighbour_mixing(z[experts], task_of[experts], k)
            if len(set(task_of[experts])) > 1
            else None
        )
        tsne = TSNE(2, perplexity=perplexity, init="pca", random_state=seed)
        out["points"][space] = tsne.fit_transform(z)
    out.update(per_set=per_set, perplexity=perplexity, k=k, seed=seed, rows=len(states))
    return out
