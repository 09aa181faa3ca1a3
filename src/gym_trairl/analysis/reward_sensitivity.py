"""Which state dimensions a learned reward responds to.

A finite-difference version of the paper's abstraction sensitivity analysis (appendix,
"Latent Sensitivity Analysis of Abstracted States"), applied to the whole reward: the mean
change of R per step of ``step`` standard deviations in each state dimension, at the given
states. Run on a training run's checkpoint::

    python -m gym_trairl.analysis.reward_sensitivity RUN_DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gym_trairl.rewards import RewardModel


def reward_sensitivity(
    model: RewardModel, states: np.ndarray, scale: np.ndarray, step: float = 0.1
) -> np.ndarray:
    """Mean of ``(R(s + h e_j) - R(s - h e_j)) / (2 step)`` with ``h = step * scale_j``.

    Returns one value per state dimension: the reward's change per ``scale_j`` unit.
    """
    states = np.asarray(states, dtype=np.float64)
    out = np.empty(states.shape[1])
    for j in range(states.shape[1]):
        delta = np.zeros(states.shape[1])
        delta[j] = step * scale[j]
        out[j] = np.mean((model(states + delta) - model(states - delta)) / (2 * step))
    return out


def run_learner_states(run_dir: Path) -> tuple[list[np.ndarray], np.ndarray]:
    """The learners' buffered states (per source) and the expert-state std of a run."""
    latest = json.loads((run_dir / "checkpoint" / "latest.json").read_text())["dir"]
    arrays = np.load(run_dir / "checkpoint" / latest / "buffers.npz")
    mean, std = arrays["obs_mean"], arrays["obs_std"]
    sources = []
    i = 0
    while f"learner{i}_0" in arrays:
        keys = sorted(k for k in arrays.files if k.startswith(f"learner{i}_"))
        sources.append(np.concatenate([arrays[k] for k in keys]) * std + mean)
        i += 1
    return sources, std


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--top", type=int, default=4)
    parser.add_argument("--velocity-index", type=int, default=8, help="HalfCheetah: 8")
    args = parser.parse_args(argv)
    model = RewardModel.load(args.run_dir / "reward_latest.safetensors")
    sources, scale = run_learner_states(args.run_dir)
    for i, states in enumerate(sources):
        sens = reward_sensitivity(model, states, scale)
        corr = np.corrcoef(model(states), states[:, args.velocity_index])[0, 1]
        top = np.argsort(-np.abs(sens))[: args.top]
        dims = ", ".join(f"{j}: {sens[j]:+.2f}" for j in top)
        print(f"source {i}: corr(R, dim {args.velocity_index}) = {corr:.2f}; most sensitive {dims}")


if __name__ == "__main__":
    main()
