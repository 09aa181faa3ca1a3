"""How a learned HalfCheetah reward rates an upside-down cheetah: a check on the sources.

For each reward file, in each source task (never a target): the mean learned reward per
step of the source's expert, of random actions from the usual start, and of random actions
from a start turned upside down (root angle pi; the cheetah stays on its back), and the
expert's states with the root angle swept from -pi to pi. A reward that rates the flipped
cheetah like the upright random one, or that keeps rising with the angle past pi / 2, gives
a fully actuated target no reason to stay upright.

    python scripts/flip_probe.py REWARD.safetensors [...] [--datasets DIR]

The expert states come from the sources' local Minari demonstrations (``--datasets``,
default ``runs/benchmarks/halfcheetah-cpu/datasets``, where the suite runner collects them).
"""

from __future__ import annotations

import argparse
import os

import gymnasium as gym
import numpy as np

SOURCES = ("TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0")
ANGLES = np.linspace(-np.pi, np.pi, 9)


def random_states(env_id: str, flipped: bool, seeds=(0, 1, 2), steps: int = 300) -> np.ndarray:
    out = []
    for seed in seeds:
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        sim = env.unwrapped
        if flipped:
            qpos = sim.data.qpos.copy()
            qpos[2] = np.pi  # the root angle: upside down
            sim.set_state(qpos, np.zeros_like(sim.data.qvel))
        env.action_space.seed(seed)
        for _ in range(steps):
            obs, *_ = env.step(env.action_space.sample())
            out.append(obs)
        env.close()
    return np.asarray(out)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rewards", nargs="+")
    parser.add_argument("--datasets", default="runs/benchmarks/halfcheetah-cpu/datasets")
    args = parser.parse_args(argv)
    os.environ["MINARI_DATASETS_PATH"] = args.datasets
    import gym_trairl  # noqa: F401  (registers the tasks)
    from gym_trairl.experts.demonstrations import demonstration_states, load_demonstrations
    from gym_trairl.rewards import RewardModel

    data = {
        env_id: {
            "expert": np.concatenate(demonstration_states(load_demonstrations(env_id))),
            "random": random_states(env_id, flipped=False),
            "flipped": random_states(env_id, flipped=True),
        }
        for env_id in SOURCES
    }
    angles = " | ".join(f"{a:+.2f}" for a in ANGLES)
    print(
        "| reward | source | expert | random | random, upside down | "
        f"expert states, root angle {angles} |"
    )
    print("|---|---|---:|---:|---:|" + "---:|" * len(ANGLES))
    for path in args.rewards:
        model = RewardModel.load(path)
        for env_id in SOURCES:
            d = data[env_id]
            sweep = []
            for angle in ANGLES:
                states = d["expert"][::10].copy()
                states[:, 1] = angle
                sweep.append(model(states).mean())
            cells = [model(d[k]).mean() for k in ("expert", "random", "flipped")]
            print(
                f"| {path} | {env_id.split('-')[1]} | "
                + " | ".join(f"{c:.2f}" for c in cells)
                + " | "
                + " | ".join(f"{s:.2f}" for s in sweep)
                + " |"
            )


if __name__ == "__main__":
    main()
