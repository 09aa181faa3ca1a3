"""Contact sheet of the 12 assistive tasks: one rendered frame each, in a 3 x 4 grid.

    MUJOCO_GL=egl python scripts/assistive_contact_sheet.py [--out docs/assistive_tasks.png]

Each frame is taken after 150 steps of ``scripted_reach_action`` from the seeded start (the
tool approaching its target), so the spoon, scratcher and cup are near the mouth or the
itch. Disabled joints are named in the titles.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_trairl
from gym_trairl.envs.assistive import scripted_reach_action


def frame(env_id: str, steps: int = 150) -> np.ndarray:
    env = gym.make(env_id, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step(scripted_reach_action(env.unwrapped, obs))
    image = env.render()
    env.close()
    return image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/assistive_tasks.png"))
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = [
        i
        for i in gym_trairl.ENV_IDS
        if i.startswith(("TraIRLFeeding-", "TraIRLScratchItch-", "TraIRLDrinking-"))
    ]
    fig, axes = plt.subplots(3, 4, figsize=(16, 9.6))
    for ax, env_id in zip(axes.ravel(), ids, strict=True):
        ax.imshow(frame(env_id))
        ax.set_title(env_id.removeprefix("TraIRL").removesuffix("-v0"), fontsize=11)
        ax.axis("off")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.stem + ".tmp.png")
    fig.savefig(tmp, dpi=80)
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
