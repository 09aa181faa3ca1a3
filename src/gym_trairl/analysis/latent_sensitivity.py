"""The paper's Algorithm 3 (appendix, "Latent Sensitivity Analysis of Abstracted States"):
which ground-state dimensions a learned abstraction is sensitive to.

For each dimension d, :func:`sensitivity_profile` is the mean cosine similarity of
``phi(s + eps e_d)`` and ``phi(s - eps e_d)`` over states s; a low similarity means the
abstraction keeps d. ``trairl analyze sensitivity`` runs it on the source experts' states.
(:mod:`gym_trairl.analysis.reward_sensitivity` is another analysis: how the whole reward
changes per dimension.)
"""

from __future__ import annotations

import numpy as np

from gym_trairl.rewards import RewardModel


def sensitivity_profile(
    model: RewardModel, states: np.ndarray, eps: float | np.ndarray = 0.1
) -> np.ndarray:
    """Algorithm 3: ``S_d = E_s[cos(phi(s + eps e_d), phi(s - eps e_d))]`` for every d.

    ``eps`` is in the observation's own units (the paper's 0.1), or one value per
    dimension. For a ground-state reward (no encoder) phi is the normalization.
    """
    s = np.asarray(states, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != model.observation_size or len(s) == 0:
        raise ValueError(
            f"states should have shape (n >= 1, {model.observation_size}), found {s.shape}"
        )
    eps = np.broadcast_to(np.asarray(eps, dtype=np.float64), (s.shape[1],))
    out = np.empty(s.shape[1])
    for d in range(s.shape[1]):
        step = np.zeros(s.shape[1])
        step[d] = eps[d]
        z_plus, z_minus = model.abstract_state(s + step), model.abstract_state(s - step)
        norms = np.linalg.norm(z_plus, axis=1) * np.linalg.norm(z_minus, axis=1)
        out[d] = float(np.mean(np.sum(z_plus * z_minus, axis=1) / np.maximum(norms, 1e-12)))
    return out
