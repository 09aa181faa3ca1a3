"""Expert policies as small safetensors files, evaluated with numpy (no SB3, no torch).

File layout (``format = "gym_trairl.expert"``, ``format_version = "1"``):

| tensor               | shape            | meaning                                         |
|----------------------|------------------|-------------------------------------------------|
| ``policy.{i}.weight`` | ``(out, in)``    | layer ``i`` of the deterministic actor MLP      |
| ``policy.{i}.bias``   | ``(out,)``       |                                                 |
| ``obs_norm.mean``     | ``(obs_dim,)``   | optional: running mean of VecNormalize          |
| ``obs_norm.var``      | ``(obs_dim,)``   | optional: running variance of VecNormalize      |
| ``action.low``/``high`` | ``(act_dim,)`` | the env's action bounds                         |

Metadata: ``env_id``, ``algorithm``, ``activations`` (JSON list, one per layer),
``output`` (``"clip"``: clip the last layer to the bounds, as SB3 does for PPO;
``"tanh"``: squash with tanh then rescale from [-1, 1] to the bounds, SAC's actor),
``obs_norm_epsilon``, ``obs_norm_clip`` and ``format_version``.
The action is ``output(mlp(clip((obs - mean) / sqrt(var + eps), -clip, clip)))``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from gym_trairl.numpy_mlp import NumpyMLP
from gym_trairl.rewards.safetensors_io import read_safetensors, write_safetensors

EXPERT_FORMAT = "gym_trairl.expert"
EXPERT_FORMAT_VERSION = 1


class ExpertPolicy:
    """A deterministic ``observation -> action`` policy stored as a safetensors file.

    Args:
        layers: ``(weight, bias)`` per layer, weights ``(out, in)``.
        activations: one activation name per layer (see :data:`gym_trairl.numpy_mlp.ACTIVATIONS`).
        output: ``"clip"`` or ``"tanh"``, how the last layer becomes an action.
        action_low, action_high: the action bounds.
        obs_mean, obs_var: optional observation normalization (SB3 ``VecNormalize``).
        obs_norm_epsilon, obs_norm_clip: that normalization's epsilon and clip range.
        metadata: free-form string metadata kept with the file (env ID, algorithm, ...).
    """

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        activations: list[str],
        output: str,
        action_low: np.ndarray,
        action_high: np.ndarray,
        obs_mean: np.ndarray | None = None,
        obs_var: np.ndarray | None = None,
        obs_norm_epsilon: float = 1e-8,
        obs_norm_clip: float = 10.0,
        metadata: dict[str, str] | None = None,
    ):
        if output not in ("clip", "tanh"):
            raise ValueError(f"output must be 'clip' or 'tanh', got {output!r}")
        self.layers = [(np.asarray(w), np.asarray(b)) for w, b in layers]
        self.activations = list(activations)
        self.output = output
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.obs_norm_epsilon = float(obs_norm_epsilon)
        self.obs_norm_clip = float(obs_norm_clip)
        self.metadata = dict(metadata or {})
        self._mlp = NumpyMLP([w for w, _ in layers], [b for _, b in layers], activations)
        self._obs_scale = (
            None if self.obs_var is None else 1.0 / np.sqrt(self.obs_var + self.obs_norm_epsilon)
        )

    @property
    def observation_size(self) -> int:
        return self._mlp.in_features

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation (or a batch), float32."""
        x = np.asarray(observation, dtype=np.float64)
        if x.shape[-1] != self.observation_size:
            raise ValueError(
                f"expected observations of size {self.observation_size}, got shape {x.shape}"
            )
        if self._obs_scale is not None:
            x = np.clip(
                (x - self.obs_mean) * self._obs_scale, -self.obs_norm_clip, self.obs_norm_clip
            )
        y = self._mlp(x)
        if self.output == "tanh":
            y = self.action_low + 0.5 * (np.tanh(y) + 1.0) * (self.action_high - self.action_low)
        return np.clip(y, self.action_low, self.action_high).astype(np.float32)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy as a safetensors file (atomically)."""
        tensors = {}
        for i, (w, b) in enumerate(self.layers):
            tensors[f"policy.{i}.weight"] = w.astype(np.float32)
            tensors[f"policy.{i}.bias"] = b.astype(np.float32)
        tensors["action.low"] = self.action_low.astype(np.float32)
        tensors["action.high"] = self.action_high.astype(np.float32)
        if self.obs_mean is not None:
            tensors["obs_norm.mean"] = self.obs_mean
            tensors["obs_norm.var"] = self.obs_var
        metadata = {
            **self.metadata,
            "format": EXPERT_FORMAT,
            "format_version": str(EXPERT_FORMAT_VERSION),
            "activations": json.dumps(self.activations),
            "output": self.output,
            "obs_norm_epsilon": repr(self.obs_norm_epsilon),
            "obs_norm_clip": repr(self.obs_norm_clip),
        }
        return write_safetensors(path, tensors, metadata)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ExpertPolicy:
        """Read a policy written by :meth:`save`; raises ValueError on a malformed file."""
        what = "a gym_trairl expert policy file"
        tensors, meta = read_safetensors(path, what)
        if meta.get("format") != EXPERT_FORMAT:
            raise ValueError(f"{path} is not {what}: metadata format is {meta.get('format')!r}")
        if int(meta.get("format_version", "0")) > EXPERT_FORMAT_VERSION:
            raise ValueError(
                f"{path} has expert format version {meta['format_version']}; this package "
                f"reads versions up to {EXPERT_FORMAT_VERSION}: upgrade gym_trairl"
            )
        activations = json.loads(meta["activations"])
        layers = [
            (tensors[f"policy.{i}.weight"], tensors[f"policy.{i}.bias"])
            for i in range(len(activations))
        ]
        return cls(
            layers,
            activations,
            meta["output"],
            tensors["action.low"],
            tensors["action.high"],
            tensors.get("obs_norm.mean"),
            tensors.get("obs_norm.var"),
            float(meta["obs_norm_epsilon"]),
            float(meta["obs_norm_clip"]),
            metadata={k: v for k, v in meta.items() if k not in _STRUCTURAL_KEYS},
        )


_STRUCTURAL_KEYS = {
    "format",
    "format_version",
    "activations",
    "output",
    "obs_norm_epsilon",
    "obs_norm_clip",
}


def _linear_layers(module) -> list:
    import torch.nn as nn

    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def _activation_name(fn) -> str:
    """``"tanh"`` or ``"relu"`` of an activation given as a torch class (``nn.ReLU``), a torch
    module (``nn.ReLU()``) or a function (flax's ``nn.relu``)."""
    name = getattr(fn, "__name__", type(fn).__name__).lower()
    if name not in ("tanh", "relu"):
        raise ValueError(f"cannot export activation {name!r}; expected Tanh or ReLU")
    return name


def _sbx_sac_actor(model) -> tuple[list, str]:
    """The deterministic actor of an SBX SAC model: its hidden layers and the mean head as
    ``(weight, bias)`` pairs (weights ``(out, in)``, as torch stores them; flax's kernels are
    ``(in, out)``), and the hidden activation's name. Its last Dense layer is the log std
    head, which the deterministic policy does not use."""
    params = model.policy.actor_state.params["params"]
    dense = sorted((k for k in params if k.startswith("Dense_")), key=lambda k: int(k[6:]))
    if len(dense) < 3 or len(dense) != len(params):
        raise ValueError(
            f"expected SBX's SquashedGaussianActor (hidden Dense layers, then mean and log std "
            f"heads), found the layers {sorted(params)}"
        )
    layers = [
        (
            np.asarray(params[k]["kernel"], dtype=np.float64).T,
            np.asarray(params[k]["bias"], dtype=np.float64),
        )
        for k in dense[:-1]
    ]
    return layers, _activation_name(model.policy.activation_fn)


def export_sb3_policy(model, vec_normalize=None, metadata: dict[str, str] | None = None):
    """Convert a trained SB3 PPO or SAC model, or an SBX SAC model, (and its VecNormalize)
    to an :class:`ExpertPolicy`."""
    from stable_baselines3 import PPO, SAC

    def to_numpy(linear):
        return (
            linear.weight.detach().cpu().numpy().astype(np.float64),
            linear.bias.detach().cpu().numpy().astype(np.float64),
        )

    layers, backend = None, {}
    if type(model).__module__.startswith("sbx.") and type(model).__name__ == "SAC":
        backend = {"backend": "sbx"}
        layers, act = _sbx_sac_actor(model)
        hidden = layers[:-1]
        output = "tanh"
    elif isinstance(model, PPO):
        hidden = _linear_layers(model.policy.mlp_extractor.policy_net)
        head = model.policy.action_net
        act = _activation_name(model.policy.activation_fn)
        output = "clip"
    elif isinstance(model, SAC):
        hidden = _linear_layers(model.actor.latent_pi)
        head = model.actor.mu
        act = _activation_name(model.actor.latent_pi[1])
        output = "tanh"
    else:
        raise ValueError(f"expected a PPO or SAC model, got {type(model).__name__}")
    if layers is None:
        layers = [to_numpy(m) for m in [*hidden, head]]
    activations = [act] * len(hidden) + ["identity"]
    space = model.action_space
    mean = var = None
    eps, clip = 1e-8, 10.0
    if vec_normalize is not None and vec_normalize.norm_obs:
        mean, var = vec_normalize.obs_rms.mean.copy(), vec_normalize.obs_rms.var.copy()
        eps, clip = vec_normalize.epsilon, vec_normalize.clip_obs
    return ExpertPolicy(
        layers,
        activations,
        output,
        space.low,
        space.high,
        mean,
        var,
        eps,
        clip,
        metadata={"algorithm": type(model).__name__, **backend, **(metadata or {})},
    )
