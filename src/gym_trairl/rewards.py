"""The TraIRL reward file: ``r(s') = R_theta(mu_phi(normalize(s')))`` as one safetensors file.

A learned TraIRL reward (paper, Section 4) is the reward net applied to the encoder's mean
abstract state of an observation. This module defines the file that holds both, reads and
writes it strictly, and evaluates it with numpy alone: applying a reward never imports torch
and never executes anything stored in the file. The format is documented in
``docs/reward_file.md``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from gym_trairl.safetensors_io import read_safetensors, write_safetensors

REWARD_FORMAT = "gym_trairl.reward"
#: Newest reward-file format this package reads and the one it writes.
REWARD_FORMAT_VERSION = 1
_WHAT = "a gym_trairl reward file"
_ACTIVATIONS = ("tanh",)
_OUTPUTS = ("tanh", "identity", "clip")


def _linear_names(prefix: str) -> tuple[str, str]:
    return f"{prefix}.weight", f"{prefix}.bias"


def expected_tensor_shapes(config: dict) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor a file with this ``config`` must hold, and no other."""
    n, latent = config["observation_size"], config["latent_size"]
    enc, rew = config["encoder"], config["reward"]
    g = enc["glu_size"]
    shapes: dict[str, tuple[int, ...]] = {}
    if config["observation_normalization"] is not None:
        shapes["obs_norm.mean"] = (n,)
        shapes["obs_norm.std"] = (n,)
    for part in ("gate", "linear"):
        w, b = _linear_names(f"encoder.glu.{part}")
        shapes[w], shapes[b] = (g, n), (g,)
    width = g
    for i, size in enumerate(enc["hidden_sizes"]):
        w, b = _linear_names(f"encoder.hidden.{i}")
        shapes[w], shapes[b] = (size, width), (size,)
        width = size
    w, b = _linear_names("encoder.mean")
    shapes[w], shapes[b] = (latent, width), (latent,)
    width = latent
    for i, size in enumerate(rew["hidden_sizes"]):
        w, b = _linear_names(f"reward.hidden.{i}")
        shapes[w], shapes[b] = (size, width), (size,)
        width = size
    w, b = _linear_names("reward.out")
    shapes[w], shapes[b] = (1, width), (1,)
    return shapes


def _check_config(config: dict, where: str) -> None:
    """Raise ValueError unless ``config`` describes a network this package can evaluate."""
    required = {
        "observation_size": int,
        "latent_size": int,
        "scored_observation": str,
        "encoder": dict,
        "reward": dict,
    }
    for key, kind in required.items():
        if not isinstance(config.get(key), kind):
            raise ValueError(
                f"{where}: config field {key!r} should be a {kind.__name__}, "
                f"found {config.get(key)!r}"
            )
    if "observation_normalization" not in config:
        raise ValueError(f"{where}: config lacks 'observation_normalization' (null or an object)")
    if config["scored_observation"] != "next":
        raise ValueError(
            f"{where}: scored_observation should be 'next' (the observation returned by "
            f"step), found {config['scored_observation']!r}"
        )
    enc, rew = config["encoder"], config["reward"]
    for name, part in (("encoder", enc), ("reward", rew)):
        sizes = part.get("hidden_sizes")
        if not (isinstance(sizes, list) and all(isinstance(s, int) and s > 0 for s in sizes)):
            raise ValueError(f"{where}: {name}.hidden_sizes should be a list of positive ints")
        if part.get("activation") not in _ACTIVATIONS:
            raise ValueError(
                f"{where}: {name}.activation should be one of {_ACTIVATIONS}, "
                f"found {part.get('activation')!r}"
            )
    if not isinstance(enc.get("glu_size"), int):
        raise ValueError(f"{where}: encoder.glu_size should be an int")
    if rew.get("output") not in _OUTPUTS:
        raise ValueError(
            f"{where}: reward.output should be one of {_OUTPUTS}, found {rew.get('output')!r}"
        )
    if rew["output"] == "clip" and not isinstance(rew.get("clip"), (int, float)):
        raise ValueError(f"{where}: reward.output 'clip' needs a numeric reward.clip bound")


class RewardModel:
    """A learned TraIRL reward, evaluated with numpy.

    ``model(observations)`` returns ``R_theta(mu_phi(normalize(s)))`` for a batch ``(n, d)``
    (an array ``(n,)``) or one observation ``(d,)`` (a float).

    Args:
        tensors: name -> array, exactly :func:`expected_tensor_shapes` (``config``).
        config: the network description stored in the file (see ``docs/reward_file.md``).
        where: a label for error messages (e.g. the file path).

    Raises:
        ValueError: a tensor is missing, extra, misshapen, not float32/float64 or not finite.
    """

    def __init__(self, tensors: dict[str, np.ndarray], config: dict, where: str = "reward"):
        _check_config(config, where)
        expected = expected_tensor_shapes(config)
        missing = sorted(set(expected) - set(tensors))
        extra = sorted(set(tensors) - set(expected))
        if missing or extra:
            raise ValueError(
                f"{where}: tensors do not match the config: missing {missing}, extra {extra}"
            )
        for name, shape in expected.items():
            t = tensors[name]
            if t.dtype not in (np.float32, np.float64):
                raise ValueError(
                    f"{where}: tensor {name!r} should be float32 or float64, found {t.dtype}"
                )
            if tuple(t.shape) != shape:
                raise ValueError(
                    f"{where}: tensor {name!r} should have shape {shape}, found {tuple(t.shape)}"
                )
            if not np.all(np.isfinite(t)):
                raise ValueError(f"{where}: tensor {name!r} holds non-finite values")
        std = tensors.get("obs_norm.std")
        if std is not None and np.any(std <= 0):
            raise ValueError(f"{where}: obs_norm.std must be positive")
        self.config = json.loads(json.dumps(config))
        self.tensors = {k: np.array(v, dtype=np.float64) for k, v in tensors.items()}
        self._compile()

    # -- properties ------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return int(self.config["observation_size"])

    @property
    def latent_size(self) -> int:
        return int(self.config["latent_size"])

    @property
    def source_env_ids(self) -> list[str]:
        return list(self.config.get("source_env_ids", []))

    # -- evaluation ------------------------------------------------------------------------
    def _compile(self) -> None:
        """Fold normalization, biases and the linear mean head into few matrices.

        Every layer becomes one ``[x, 1] @ A`` product (the bias is A's last row). The GLU's
        sigmoid is computed as ``0.5 * (tanh(u / 2) + 1)`` with the halves folded into its
        weights, the linear mean head mu is folded into the reward's first layer, and the
        GLU matrix gets one extra column of ones whose output, the sum of the observation,
        reveals a non-finite input at no extra cost.
        """
        t, n = self.tensors, self.observation_size
        mean = t.get("obs_norm.mean", np.zeros(n))
        inv_std = 1.0 / t.get("obs_norm.std", np.ones(n))

        def folded(prefix: str, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
            w, b = t[f"{prefix}.weight"].T * inv_std[:, None], t[f"{prefix}.bias"]
            return scale * w, scale * (b - mean @ w)

        gate_w, gate_b = folded("encoder.glu.gate", 0.5)
        lin_w, lin_b = folded("encoder.glu.linear", 0.5)
        ones = np.ones((n, 1))
        self._glu_size = gate_w.shape[1]
        self._glu = np.block([[gate_w, lin_w, ones], [gate_b, lin_b, 0.0]])

        def augmented(w: np.ndarray, b: np.ndarray) -> np.ndarray:
            return np.vstack([w, b[None, :]])

        enc_hidden = len(self.config["encoder"]["hidden_sizes"])
        rew_hidden = len(self.config["reward"]["hidden_sizes"])
        self._encoder_layers = [
            augmented(t[f"encoder.hidden.{i}.weight"].T, t[f"encoder.hidden.{i}.bias"])
            for i in range(enc_hidden)
        ]
        mu = augmented(t["encoder.mean.weight"].T, t["encoder.mean.bias"])
        self._mean_head = mu
        reward_layers = [
            augmented(t[f"reward.hidden.{i}.weight"].T, t[f"reward.hidden.{i}.bias"])
            for i in range(rew_hidden)
        ] + [augmented(t["reward.out.weight"].T, t["reward.out.bias"])]
        # mu is linear: [h, 1] @ mu @ A = [h, 1] @ (mu @ A) once the bias row is carried.
        first = reward_layers[0]
        fused = (
            mu @ first[:-1]
            + np.concatenate([np.zeros(mu.shape[0] - 1), [1.0]])[:, None] * first[-1]
        )
        self._reward_tanh_layers = [fused, *reward_layers[1:-1]] if rew_hidden else []
        self._reward_out = reward_layers[-1] if rew_hidden else fused
        out = self.config["reward"]
        self._output = out["output"]
        self._clip = float(out.get("clip") or 0.0)
        self._tanh_layers = [*self._encoder_layers, *self._reward_tanh_layers]
        # Work arrays of the single-observation path, whose last entry stays 1 (bias input).
        n = self.observation_size
        self._x1 = np.ones(n + 1)
        self._z1 = np.empty(self._glu.shape[1])
        widths = [self._glu_size] + [a.shape[1] for a in self._tanh_layers]
        self._h1 = [np.ones(w + 1) for w in widths]
        self._batch_cache: dict[int, tuple] = {}
        self._chain1 = [
            (a, src, dst[:-1])
            for a, src, dst in zip(self._tanh_layers, self._h1[:-1], self._h1[1:], strict=True)
        ]

    def _check_shape(self, x: np.ndarray) -> None:
        if x.ndim not in (1, 2) or x.shape[-1] != self.observation_size:
            raise ValueError(
                f"expected observations of shape ({self.observation_size},) or "
                f"(batch, {self.observation_size}), found shape {x.shape}"
            )

    def _non_finite(self, x: np.ndarray) -> ValueError:
        bad = np.argwhere(~np.isfinite(np.atleast_2d(x)))[0].tolist()
        return ValueError(
            f"observation holds non-finite values (first at [batch, feature] = {bad}); "
            "a TraIRL reward is only defined for finite observations"
        )

    def _output_of(self, r):
        if self._output == "tanh":
            return np.tanh(r)
        if self._output == "clip":
            return np.clip(r, -self._clip, self._clip)
        return r

    def _score_one(self, obs: np.ndarray) -> float:
        """The hot path of a single env's step: preallocated buffers, no temporaries."""
        x, z, h, g = self._x1, self._z1, self._h1, self._glu_size
        x[:-1] = obs
        np.matmul(x, self._glu, out=z)
        if not math.isfinite(z[-1]):  # z[-1] is the observation's sum
            raise self._non_finite(obs)
        gate = z[:g]
        np.tanh(gate, out=gate)
        np.add(gate, 1.0, out=gate)
        np.multiply(gate, z[g : 2 * g], out=h[0][:-1])
        for layer, src, dst in self._chain1:
            np.tanh(src @ layer, out=dst)
        return float(self._output_of(float(h[-1] @ self._reward_out[:, 0])))

    def _batch_buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Work arrays for a batch of ``n``, kept for the next call of the same size."""
        bufs = self._batch_cache.get(n)
        if bufs is None:
            widths = [self._glu_size] + [a.shape[1] for a in self._tanh_layers]
            bufs = (
                np.ones((n, self.observation_size + 1)),
                np.empty((n, self._glu.shape[1])),
                [np.ones((n, w + 1)) for w in widths],
            )
            if len(self._batch_cache) >= 4:
                self._batch_cache.clear()
            self._batch_cache[n] = bufs
        return bufs

    def _encode_batch(self, x: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Encoder up to its last hidden layer; returns the work arrays and that layer."""
        xa, z, h = self._batch_buffers(x.shape[0])
        xa[:, :-1] = x
        np.matmul(xa, self._glu, out=z)
        if not np.isfinite(z[:, -1]).all():  # the last column is each observation's sum
            raise self._non_finite(x)
        g = self._glu_size
        gate = z[:, :g]
        np.tanh(gate, out=gate)
        np.add(gate, 1.0, out=gate)
        np.multiply(gate, z[:, g : 2 * g], out=h[0][:, :-1])
        k = len(self._encoder_layers)
        for i in range(k):
            np.tanh(h[i] @ self._encoder_layers[i], out=h[i + 1][:, :-1])
        return h, h[k]

    def __call__(self, observations: np.ndarray) -> np.ndarray | float:
        """Reward of one observation ``(d,)`` (a float) or of a batch ``(n, d)`` (an array)."""
        x = np.asarray(observations)
        self._check_shape(x)
        if x.ndim == 1:
            return self._score_one(x)
        h, _ = self._encode_batch(x)
        k = len(self._encoder_layers)
        for i, layer in enumerate(self._reward_tanh_layers):
            np.tanh(h[k + i] @ layer, out=h[k + i + 1][:, :-1])
        return self._output_of(h[-1] @ self._reward_out[:, 0])

    def abstract_state(self, observations: np.ndarray) -> np.ndarray:
        """The encoder's mean abstract state ``mu_phi(s)``, shape ``(..., latent_size)``."""
        x = np.asarray(observations, dtype=np.float64)
        self._check_shape(x)
        _, last = self._encode_batch(np.atleast_2d(x))
        z = last @ self._mean_head
        return z[0] if x.ndim == 1 else z

    # -- files -----------------------------------------------------------------------------
    def metadata(self) -> dict[str, str]:
        return {
            "format": REWARD_FORMAT,
            "format_version": str(REWARD_FORMAT_VERSION),
            "config": json.dumps(self.config, sort_keys=True),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the reward file atomically (temporary file, then rename)."""
        tensors = {k: v.astype(np.float32) for k, v in self.tensors.items()}
        return write_safetensors(path, tensors, self.metadata())

    @classmethod
    def load(cls, path: str | os.PathLike) -> RewardModel:
        """Read and validate a reward file; never executes anything from it.

        Raises:
            FileNotFoundError: no such file.
            ValueError: not safetensors, truncated, wrong format or version, tensors that do
                not match the stored config, or non-finite weights.
        """
        tensors, meta = read_safetensors(path, _WHAT)
        where = str(path)
        if meta.get("format") != REWARD_FORMAT:
            raise ValueError(
                f"{where} is not {_WHAT}: metadata 'format' should be {REWARD_FORMAT!r}, "
                f"found {meta.get('format')!r}"
            )
        try:
            version = int(meta.get("format_version", ""))
        except ValueError:
            raise ValueError(
                f"{where}: format_version should be an integer, "
                f"found {meta.get('format_version')!r}"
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
        return cls(tensors, config, where=where)

    def check_observation_space(self, space, where: str = "environment") -> None:
        """Raise ValueError unless ``space`` is a Box of shape ``(observation_size,)``."""
        from gymnasium import spaces

        if not isinstance(space, spaces.Box) or space.shape != (self.observation_size,):
            sources = ", ".join(self.source_env_ids) or "unknown tasks"
            raise ValueError(
                f"the reward expects a Box observation space of shape ({self.observation_size},) "
                f"(it was learned on {sources}), but the {where}'s observation space is {space}"
            )

    def __repr__(self) -> str:
        return (
            f"RewardModel(observation_size={self.observation_size}, "
            f"latent_size={self.latent_size}, sources={self.source_env_ids})"
        )


def as_reward_model(reward: RewardModel | str | os.PathLike) -> RewardModel:
    """Accept a :class:`RewardModel` or a path to a reward file."""
    if isinstance(reward, RewardModel):
        return reward
    if isinstance(reward, (str, os.PathLike)):
        return RewardModel.load(reward)
    raise ValueError(f"reward should be a RewardModel or a path, found {type(reward).__name__}")
