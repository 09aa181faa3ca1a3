"""Learned rewards: the reward file, its numpy (and compiled) evaluation, shipped rewards.

A TraIRL reward is ``r(s') = R_theta(mu_phi(normalize(s')))``: the reward net applied to the
encoder's mean abstract state of an observation (paper, Section 4), kept as one safetensors
file that is read strictly and never executes anything it holds.

* :mod:`~gym_trairl.rewards.file_format`: the file's metadata, config and tensors
  (``docs/reward_file.md``); :mod:`~gym_trairl.rewards.safetensors_io` reads and writes
  the safetensors container (with the ``safetensors`` package, numpy only: no torch).
* :mod:`~gym_trairl.rewards.model`: :class:`RewardModel`, the reward evaluated with numpy or
  with the compiled kernel (``_reward_kernel.c``). Its scoring API, which the wrappers use:
  ``model(obs)`` (checked), :meth:`RewardModel.score_one` and
  :meth:`RewardModel.score_batch` (hot paths after a one-time observation-space check),
  :meth:`RewardModel.next_step_mask` (a vector env's autoreset bookkeeping).
* :func:`shipped_reward`: the rewards that come with the package; :func:`ship_reward` (and
  ``trairl reward ship``) adds one.
"""

from __future__ import annotations

from pathlib import Path

from gym_trairl.rewards.file_format import (
    REWARD_FORMAT,
    REWARD_FORMAT_VERSION,
    expected_tensor_shapes,
    read_reward_file,
    write_reward_file,
)
from gym_trairl.rewards.model import RewardModel, as_reward_model

__all__ = [
    "REWARD_FORMAT",
    "REWARD_FORMAT_VERSION",
    "SHIPPED_REWARDS_DIR",
    "RewardModel",
    "as_reward_model",
    "expected_tensor_shapes",
    "read_reward_file",
    "ship_reward",
    "shipped_reward",
    "write_reward_file",
]

#: The folder of the rewards shipped with the package.
SHIPPED_REWARDS_DIR = Path(__file__).resolve().parent.parent / "data" / "rewards"


def shipped_reward(name: str = "halfcheetah") -> Path:
    """The path of a reward file shipped with the package (``"halfcheetah"``: learned on the
    HalfCheetah rear- and front-disabled tasks, for ``TraIRLHalfCheetah-NoDisability-v0``)."""
    path = SHIPPED_REWARDS_DIR / f"{name}.safetensors"
    if not path.exists():
        available = sorted(p.stem for p in SHIPPED_REWARDS_DIR.glob("*.safetensors"))
        raise FileNotFoundError(f"no shipped reward {name!r}; expected one of {available}")
    return path


def ship_reward(reward_file: str | Path, name: str) -> Path:
    """Copy a reward file into the package, as the shipped reward ``name`` (what
    :func:`shipped_reward` then returns). The file is read and checked as a reward file
    first, and written by a temporary file and a rename.

    Raises:
        ValueError: for a ``name`` that is not lower-case letters, digits and ``-``, or a
            file that is not a reward file.
        FileNotFoundError: for a missing file.
    """
    import re

    from gym_trairl.atomic_files import write_bytes_atomic

    if not re.fullmatch(r"[a-z0-9][a-z0-9-]*", name):
        raise ValueError(
            f"expected a shipped reward name like 'halfcheetah' or 'ant', got {name!r}"
        )
    path = Path(reward_file)
    if not path.is_file():
        raise FileNotFoundError(f"no reward file at {path}")
    RewardModel.load(path)  # raises for a file that is not a reward file
    target = SHIPPED_REWARDS_DIR / f"{name}.safetensors"
    write_bytes_atomic(target, path.read_bytes())
    return target
