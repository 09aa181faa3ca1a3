"""Why an Ant expert's evaluation episodes end: truncation, or which health limit.

    MUJOCO_GL=egl python scripts/ant_episode_ends.py TraIRLAnt-Legs03Disabled-v0 \
        [--expert FILE_OR_RUN_DIR] [--episodes 25] [--seed 0]

Rolls out the expert (the shipped one by default; a run folder means its latest checkpoint)
on the same seeded episodes as ``trairl expert eval`` and prints, per episode, its length,
true return, highest torso z, and how it ended: ``truncated`` (the 1,000-step limit),
``above ceiling`` (torso z over the top of ``healthy_z_range``, a jump), ``below floor``
(z under the bottom, a fall) or ``non-finite state``. A summary line counts each.
"""

from __future__ import annotations

import argparse
from collections import Counter

import gymnasium as gym
import numpy as np

import gym_trairl  # noqa: F401  (registers the tasks)
from gym_trairl.evaluation import evaluate
from gym_trairl.experts import load_expert_or_checkpoint


def episode_end(env: gym.Env, terminated: bool) -> str:
    """How an Ant episode ended, from the env's state at its last step."""
    if not terminated:
        return "truncated"
    base = env.unwrapped
    state = base.state_vector()
    if not np.isfinite(state).all():
        return "non-finite state"
    low, high = base._healthy_z_range
    z = float(state[2])
    if z > high:
        return "above ceiling"
    if z < low:
        return "below floor"
    return "terminated (other)"


class EndRecorder(gym.Wrapper):
    """Records, per finished episode, how it ended and the torso's highest z."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.ends: list[str] = []
        self.tops: list[float] = []
        self._top = 0.0

    def reset(self, **kwargs):
        self._top = 0.0
        return self.env.reset(**kwargs)

    def step(self, action):
        out = self.env.step(action)
        self._top = max(self._top, float(self.env.unwrapped.data.qpos[2]))
        terminated, truncated = out[2], out[3]
        if terminated or truncated:
            self.ends.append(episode_end(self.env, terminated))
            self.tops.append(self._top)
        return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id", help="a TraIRLAnt-* task ID")
    parser.add_argument("--expert", default=None, help="expert file or run folder")
    parser.add_argument("--episodes", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not args.env_id.startswith("TraIRLAnt-"):
        parser.error(f"expected a TraIRLAnt-* task ID, got {args.env_id!r}")

    policy = load_expert_or_checkpoint(args.env_id, args.expert)
    steps = policy.metadata.get("env_steps", "?")
    print(f"{args.env_id}: expert of {steps} steps, {args.episodes} episodes")
    env = EndRecorder(gym.make(args.env_id))
    result = evaluate(env, policy, args.episodes, args.seed)  # the seeds `expert eval` uses
    env.close()
    rows = zip(result.lengths, result.returns, env.tops, env.ends, strict=True)
    for i, (length, total, top, end) in enumerate(rows):
        print(f"  episode {i:2d}: {length:4d} steps, return {total:7.1f}, max z {top:.2f}, {end}")
    summary = ", ".join(f"{n} {end}" for end, n in Counter(env.ends).most_common())
    print(f"mean return {result}; {summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
