"""The reward file's format: its metadata, its config and the tensors a config needs.

A reward file is a safetensors file (``safetensors_io``) whose metadata holds
``format = "gym_trairl.reward"``, a ``format_version`` and a JSON ``config`` describing the
network; the tensors must be exactly those :func:`expected_tensor_shapes` lists for that
config. ``docs/reward_file.md`` documents every field.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from gym_trairl.rewards.safetensors_io import read_safetensors, write_safetensors

REWARD_FORMAT = "gym_trairl.reward"
#: Newest reward-file format this package reads and the one it writes.
REWARD_FORMAT_VERSION = 4
WHAT = "a gym_trairl reward file"
_ACTIVATIONS = ("tanh",)
_OUTPUTS = ("tanh", "identity", "clip", "softplus")
_COMBINES = ("min",)


def _linear_names(prefix: str) -> tuple[str, str]:
    return f"{prefix}.weight", f"{prefix}.bias"


def expected_tensor_shapes(config: dict) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor a file with this ``config`` must hold, and no other."""
    n, latent = config["observation_size"], config["latent_size"]
    enc, rew = config["encoder"], config["reward"]
    shapes: dict[str, tuple[int, ...]] = {}

    def linear(prefix: str, n_out: int, n_in: int) -> None:
        w, b = _linear_names(prefix)
        shapes[w], shapes[b] = (n_out, n_in), (n_out,)

    if config["observation_normalization"] is not None:
        shapes["obs_norm.mean"] = (n,)
        shapes["obs_norm.std"] = (n,)
    width = latent
    if enc is not None:
        g = enc["glu_size"]
        linear("encoder.glu.gate", g, n)
        linear("encoder.glu.linear", g, n)
        width = g
        for i, size in enumerate(enc["hidden_sizes"]):
            linear(f"encoder.hidden.{i}", size, width)
            width = size
        linear("encoder.mean", latent, width)
        width = latent
    for i, size in enumerate(rew["hidden_sizes"]):
        linear(f"reward.hidden.{i}", size, width)
        width = size
    linear("reward.out", reward_heads(config), width)
    if config.get("support") is not None:
        for name in ("low", "high", "scale"):
            shapes[f"support.{name}"] = (n,)
    sample = config.get("expert_sample")
    if sample is not None:
        rows = len(sample["tasks"]) * sample["per_task"]
        shapes["expert_sample.abstract"] = (rows, latent)
        shapes["expert_sample.reward"] = (rows,)
    return shapes


def reward_heads(config: dict) -> int:
    """How many outputs the reward network has (``reward.heads``, 1 when absent); with more
    than one, the reward is their ``reward.combine`` (the minimum) before the output."""
    return int(config["reward"].get("heads", 1))


def check_config(config: dict, where: str) -> None:
    """Raise ValueError unless ``config`` describes a network this package can evaluate."""
    required = {
        "observation_size": int,
        "latent_size": int,
        "scored_observation": str,
        "reward": dict,
    }
    for key, kind in required.items():
        if not isinstance(config.get(key), kind):
            raise ValueError(
                f"{where}: config field {key!r} should be a {kind.__name__}, "
                f"found {config.get(key)!r}"
            )
    for key in ("observation_normalization", "encoder"):
        if key not in config:
            raise ValueError(f"{where}: config lacks {key!r} (null or an object)")
    if config["scored_observation"] != "next":
        raise ValueError(
            f"{where}: scored_observation should be 'next' (the observation returned by "
            f"step), found {config['scored_observation']!r}"
        )
    enc, rew = config["encoder"], config["reward"]
    if enc is None and config["latent_size"] != config["observation_size"]:
        raise ValueError(
            f"{where}: without an encoder (ground-state reward) latent_size should equal "
            f"observation_size {config['observation_size']}, found {config['latent_size']}"
        )
    parts = [("reward", rew)] if enc is None else [("encoder", enc), ("reward", rew)]
    for name, part in parts:
        if not isinstance(part, dict):
            raise ValueError(f"{where}: config field {name!r} should be an object")
        sizes = part.get("hidden_sizes")
        if not (isinstance(sizes, list) and all(isinstance(s, int) and s > 0 for s in sizes)):
            raise ValueError(f"{where}: {name}.hidden_sizes should be a list of positive ints")
        if part.get("activation") not in _ACTIVATIONS:
            raise ValueError(
                f"{where}: {name}.activation should be one of {_ACTIVATIONS}, "
                f"found {part.get('activation')!r}"
            )
    if enc is not None and not isinstance(enc.get("glu_size"), int):
        raise ValueError(f"{where}: encoder.glu_size should be an int")
    if rew.get("output") not in _OUTPUTS:
        raise ValueError(
            f"{where}: reward.output should be one of {_OUTPUTS}, found {rew.get('output')!r}"
        )
    heads = rew.get("heads", 1)
    if not (isinstance(heads, int) and not isinstance(heads, bool) and heads >= 1):
        raise ValueError(f"{where}: reward.heads should be a positive int, found {heads!r}")
    if heads > 1 and rew.get("combine") not in _COMBINES:
        raise ValueError(
            f"{where}: a reward with {heads} heads needs reward.combine, one of {_COMBINES}, "
            f"found {rew.get('combine')!r}"
        )
    if rew["output"] == "clip" and not isinstance(rew.get("clip"), (int, float)):
        raise ValueError(f"{where}: reward.output 'clip' needs a numeric reward.clip bound")
    _check_expert_sample(config.get("expert_sample"), where)
    support = config.get("support")
    if support is not None:
        weight = support.get("weight") if isinstance(support, dict) else None
        if not isinstance(weight, (int, float)) or not weight > 0:
            raise ValueError(
                f"{where}: support should be null or an object with a positive 'weight', "
                f"found {support!r}"
            )


def _check_expert_sample(sample, where: str) -> None:
    if sample is None:
        return
    tasks = sample.get("tasks") if isinstance(sample, dict) else None
    per_task = sample.get("per_task") if isinstance(sample, dict) else None
    if not (
        isinstance(tasks, list)
        and tasks
        and all(isinstance(t, str) for t in tasks)
        and isinstance(per_task, int)
        and not isinstance(per_task, bool)
        and per_task >= 1
    ):
        raise ValueError(
            f"{where}: expert_sample should be null or an object with a non-empty list of "
            f"task IDs 'tasks' and a positive int 'per_task', found {sample!r}"
        )


def read_reward_file(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """The tensors and config of a reward file, its metadata checked; nothing executed.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not safetensors, truncated, wrong format or version, or a config that
            is not a JSON object.
    """
    tensors, meta = read_safetensors(path, WHAT)
    where = str(path)
    if meta.get("format") != REWARD_FORMAT:
        raise ValueError(
            f"{where} is not {WHAT}: metadata 'format' should be {REWARD_FORMAT!r}, "
            f"found {meta.get('format')!r}"
        )
    try:
        version = int(meta.get("format_version", ""))
    except ValueError:
        raise ValueError(
            f"{where}: format_version should be an integer, found {meta.get('format_version')!r}"
        ) from None
    if version > REWARD_FORMAT_VERSION:
        raise ValueError(
            f"{where} uses reward format version {version}, newer than this package reads "
            f"(up to {REWARD_FORMAT_VERSION}); upgrade gym_trairl"
        )
    try:
        config = json.loads(meta.get("config", ""))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: metadata 'config' is not valid JSON ({exc})") from None
    if not isinstance(config, dict):
        raise ValueError(f"{where}: metadata 'config' should be a JSON object")
    return tensors, config


def write_reward_file(path: str | os.PathLike, tensors: dict[str, np.ndarray], config: dict):
    """Write a reward file atomically (temporary file, then rename); returns its path."""
    metadata = {
        "format": REWARD_FORMAT,
        "format_version": str(REWARD_FORMAT_VERSION),
        "config": json.dumps(config, sort_keys=True),
    }
    out = {k: np.asarray(v, dtype=np.float32) for k, v in tensors.items()}
    return Path(write_safetensors(path, out, metadata))
