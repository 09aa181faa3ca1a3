"""Episodes that start from the expert's states: a source learner's use of its
demonstrations (``TraIRLConfig.learner_demo_reset``).

Swamy et al. (2023, "Inverse Reinforcement Learning without Reinforcement Learning") reset
the learner of an IRL loop to states of the expert's demonstrations with probability 0.5,
so that it need not find the expert's states by exploration alone. A MuJoCo state is
``(qpos, qvel)``; the locomotion tasks observe it whole but for the root's horizontal
position (HalfCheetah drops x, Ant x and y), which no reward reads, so an observed state is
enough to reset to. A task whose observation is not its MuJoCo state (the assistive arm's
holds target positions) is refused when the wrapper is built.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def _mujoco_env(env: gym.Env):
    base = env.unwrapped
    if not (hasattr(base, "set_state") and hasattr(base, "_get_obs") and hasattr(base, "model")):
        raise ValueError(
            "learner_demo_reset needs a MuJoCo task whose observation is its state (qpos "
            f"without the root position, then qvel); {type(base).__name__} is not a MuJoCo env"
        )
    return base


class DemonstrationResets(gym.Wrapper):
    """With probability ``probability``, start an episode from one of ``states`` instead of
    the task's own start states.

    Args:
        env: a MuJoCo locomotion task (HalfCheetah, Ant).
        states: ``(n, d)`` observations of the expert's demonstrations.
        probability: the share of episodes that start from a demonstration state.
        seed: seed of which episodes reset there, and to which state.

    Raises:
        ValueError: for a probability outside ``(0, 1]``, states of the wrong shape, or a
            task whose observation is not ``qpos`` (less the root position) then ``qvel``.
    """

    def __init__(self, env: gym.Env, states: np.ndarray, probability: float, seed: int = 0):
        super().__init__(env)
        if not (0.0 < probability <= 1.0):
            raise ValueError(
                f"a demonstration reset probability in (0, 1] expected, got {probability}"
            )
        states = np.asarray(states, dtype=np.float64)
        d = env.observation_space.shape
        if states.ndim != 2 or len(states) == 0 or states.shape[1:] != d:
            raise ValueError(
                f"demonstration states of shape (n >= 1, {d[0]}) expected, found {states.shape}"
            )
        base = _mujoco_env(env)
        nq, nv = base.model.nq, base.model.nv
        self._skip = nq + nv - d[0]  # root coordinates the observation leaves out
        if not 0 <= self._skip < nq:
            raise ValueError(
                f"learner_demo_reset: {type(base).__name__}'s observation ({d[0]} values) is not "
                f"its MuJoCo state less the root position (nq {nq}, nv {nv})"
            )
        self.states, self.probability = states, float(probability)
        self.rng = np.random.default_rng(seed)
        self._checked = False

    def _state_of(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nq = self.env.unwrapped.model.nq
        keep = nq - self._skip
        return np.concatenate([np.zeros(self._skip), obs[:keep]]), obs[keep:].copy()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if self.rng.random() >= self.probability:
            return obs, {**info, "demonstration_reset": False}
        target = self.states[self.rng.integers(len(self.states))]
        base = self.env.unwrapped
        base.set_state(*self._state_of(target))
        obs = np.asarray(base._get_obs(), dtype=np.asarray(obs).dtype)
        if not self._checked:
            if not np.allclose(obs, target, atol=1e-6):
                raise ValueError(
                    f"learner_demo_reset: {type(base).__name__} does not observe the state it was "
                    "reset to (its observation is not qpos less the root position, then qvel)"
                )
            self._checked = True
        return obs, {**info, "demonstration_reset": True}
