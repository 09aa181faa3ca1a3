"""Analyses of a learned abstraction: how close it brings tasks, and its reward's direction.

The paper's Algorithm 3 (which state dimensions the abstraction keeps) is
:mod:`gym_trairl.analysis.latent_sensitivity`.

* :func:`exact_w1` and :func:`critic_w1`: the 1-Wasserstein distance between two sample
  sets, exactly (optimal transport on equal-size samples, Euclidean cost) and as the paper
  estimates it (a WGAN critic with a gradient penalty trained on the two sets).
* :func:`w1_table`: the paper's W1 table (Table 1b and the appendix table): W1 between the
  expert state densities of pairs of tasks in the abstract space and in the ground space,
  each normalized by the W1 of the expert against a random policy in that space.
* :func:`reward_correlation`: Pearson's r between a learned reward and the true reward on
  the states of some policies in a task.

Target experts are rolled out here for analysis only; no training reads them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from gym_trairl.rewards import RewardModel

if TYPE_CHECKING:
    import gymnasium as gym

Policy = Callable[[np.ndarray], np.ndarray] | None


def _subsample(x: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return x[rng.choice(len(x), size=n, replace=False)] if len(x) > n else x


def exact_w1(x: np.ndarray, y: np.ndarray, sample_size: int = 1000, seed: int = 0) -> float:
    """W1 between the uniform distributions on ``sample_size`` rows drawn from each set.

    With equal-size uniform samples optimal transport is an assignment problem, solved
    exactly (``scipy.optimize.linear_sum_assignment`` on Euclidean distances): the same
    value as POT's ``ot.emd2`` on these samples.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"two sample sets (n, d) of one d expected, found {x.shape}, {y.shape}")
    rng = np.random.default_rng(seed)
    n = min(sample_size, len(x), len(y))
    xs, ys = _subsample(x, n, rng), _subsample(y, n, rng)
    xs, ys = xs[:n], ys[:n]
    cost = cdist(xs, ys)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def critic_w1(
    x: np.ndarray,
    y: np.ndarray,
    steps: int = 2000,
    batch_size: int = 256,
    gradient_penalty: float = 10.0,
    hidden: Sequence[int] = (64, 64),
    seed: int = 0,
) -> float:
    """W1 as a WGAN critic estimates it: ``max_f E_x f - E_y f`` over a Tanh MLP kept
    near 1-Lipschitz by a gradient penalty (the paper's estimate; Adam 1e-3), evaluated on
    all samples after ``steps`` updates.

    On one-dimensional samples the two-sided penalty can hold the critic's slope at the
    sign it had at initialization (turning it round means passing through slope 0), so the
    estimate may come out negative there; with two or more dimensions the slope's direction
    turns freely.
    """
    import torch

    from gym_trairl.irl.networks import Critic
    from gym_trairl.irl.objectives import gradient_penalty as penalty

    gen = torch.Generator().manual_seed(seed)
    tx = torch.as_tensor(np.asarray(x), dtype=torch.float32)
    ty = torch.as_tensor(np.asarray(y), dtype=torch.float32)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        critic = Critic(tx.shape[1], tuple(hidden))
        opt = torch.optim.Adam(critic.parameters(), lr=1e-3)
        for _ in range(steps):
            bx = tx[torch.randint(len(tx), (batch_size,), generator=gen)]
            by = ty[torch.randint(len(ty), (batch_size,), generator=gen)]
            gap = critic(bx).mean() - critic(by).mean()
            loss = -gap + gradient_penalty * penalty(critic, bx, by)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            return float(critic(tx).mean() - critic(ty).mean())


def rollout_states(
    env_id: str,
    policy: Policy,
    episodes: int = 5,
    seed: int = 0,
    max_steps: int = 1000,
    on_reset: Callable[[gym.Env], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The next states ``s'`` and true rewards of ``episodes`` seeded episodes (``policy``
    None: uniform random actions); ``on_reset(env)``, if given, changes each episode's start
    state after the reset (the analyses' one way to roll out)."""
    import gymnasium as gym

    states, rewards = [], []
    env = gym.make(env_id)
    try:
        env.action_space.seed(seed)
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            if on_reset is not None:
                on_reset(env)
                obs = env.unwrapped._get_obs()
            for _ in range(max_steps):
                action = env.action_space.sample() if policy is None else policy(obs)
                obs, reward, terminated, truncated, _ = env.step(action)
                states.append(np.asarray(obs, dtype=np.float64))
                rewards.append(float(reward))
                if terminated or truncated:
                    break
    finally:
        env.close()
    return np.asarray(states), np.asarray(rewards)


def w1_table(
    model: RewardModel,
    expert_states: Mapping[str, np.ndarray],
    random_states: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    sample_size: int = 1000,
    critic_steps: int = 2000,
    seed: int = 0,
) -> dict:
    """W1 between the expert state densities of each pair, in both spaces, two ways.

    The abstract space is ``model``'s ``mu_phi``; the ground space is the normalized
    observation under the same normalization (so both read the same inputs). Each value is
    also given normalized by that space's scale: the mean over the tasks of the W1
    (exact) between the task's expert and a random policy in that space.
    """
    mean = model.tensors.get("obs_norm.mean", np.zeros(model.observation_size))
    std = model.tensors.get("obs_norm.std", np.ones(model.observation_size))
    spaces = {
        "abstract": model.abstract_state,
        "ground": lambda s: (np.asarray(s) - mean) / std,
    }
    out: dict = {"pairs": [], "scale": {}, "sample_size": sample_size, "distance": "euclidean"}
    for space, f in spaces.items():
        scales = [
            exact_w1(f(expert_states[t]), f(random_states[t]), sample_size, seed)
            for t in random_states
        ]
        out["scale"][space] = float(np.mean(scales))
    for a, b in pairs:
        row = {"tasks": [a, b]}
        for space, f in spaces.items():
            za, zb = f(expert_states[a]), f(expert_states[b])
            exact = exact_w1(za, zb, sample_size, seed)
            critic = critic_w1(za, zb, steps=critic_steps, seed=seed)
            scale = out["scale"][space]
            row[space] = {
                "exact": exact,
                "critic": critic,
                "exact_normalized": exact / scale,
                "critic_normalized": critic / scale,
            }
        out["pairs"].append(row)
    return out


def reward_correlation(model: RewardModel, states: np.ndarray, true_rewards: np.ndarray) -> dict:
    """Pearson's r (and its two-sided p-value) between ``model(s')`` and the true reward."""
    from scipy.stats import pearsonr

    learned = np.asarray(model(np.asarray(states)), dtype=np.float64)
    true = np.asarray(true_rewards, dtype=np.float64)
    if learned.shape != true.shape or len(true) < 3:
        raise ValueError(
            f"one true reward per state (at least 3) expected, found {len(true)} rewards for "
            f"{len(learned)} states"
        )
    result = pearsonr(learned, true)
    return {"r": float(result.statistic), "p": float(result.pvalue), "n": len(true)}
