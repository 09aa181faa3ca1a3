"""A trained TraIRL model of the source domain, beyond the reward file: the encoder with its
log-std head, the decoders, the critic and the reward net, with the normalization.

Cross-domain transfer (:mod:`gym_trairl.irl.cross_domain`) needs all of them (the paper's
one-shot transfer reuses R_theta, D_omega, p_phi and q_psi^i of the source domain), while
a reward file keeps only what applies the reward. One safetensors file (nothing executed
on load), format ``gym_trairl.source_model`` version 1:

* metadata ``config``: the :class:`~gym_trairl.irl.config.TraIRLConfig` that trained it
  (its sizes rebuild the networks), ``sources``, ``observation_size``, ``latent_size``,
  ``decoders`` (how many, one per source or one shared);
* tensors ``obs_norm.mean``, ``obs_norm.std`` and each network's ``state_dict`` under
  ``encoder.``, ``decoder{i}.``, ``critic.``, ``reward.``.

``trairl train`` writes it beside ``reward.safetensors`` (``source_model.safetensors``);
:meth:`SourceModel.from_checkpoint` builds it from any TraIRL run's checkpoint.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gym_trairl.irl.abstraction import Decoder, Encoder
from gym_trairl.irl.config import TraIRLConfig, latent_size_for
from gym_trairl.irl.networks import Critic, RewardEnsemble, RewardNet, reward_net_for
from gym_trairl.rewards.safetensors_io import read_safetensors, write_safetensors

SOURCE_MODEL_FORMAT = "gym_trairl.source_model"
SOURCE_MODEL_VERSION = 1
WHAT = "a gym_trairl source model"


@dataclass
class SourceModel:
    """The source domain's trained networks, frozen (``requires_grad`` off)."""

    encoder: Encoder
    decoders: list[Decoder]
    critic: Critic
    reward: RewardNet | RewardEnsemble
    obs_mean: np.ndarray
    obs_std: np.ndarray
    config: TraIRLConfig
    sources: list[str]

    def __post_init__(self):
        for module in (self.encoder, self.critic, self.reward, *self.decoders):
            module.eval()
            for p in module.parameters():
                p.requires_grad_(False)

    @property
    def observation_size(self) -> int:
        return int(len(self.obs_mean))

    @property
    def latent_size(self) -> int:
        return int(self.encoder.mean.out_features)

    # -- building ------------------------------------------------------------------------------
    @classmethod
    def _networks(cls, config: TraIRLConfig, sources, d: int, n_decoders: int):
        latent = latent_size_for(config, sources[0])
        return (
            Encoder(d, latent, config.encoder_hidden),
            [Decoder(latent, d, config.decoder_hidden) for _ in range(n_decoders)],
            Critic(latent, config.critic_hidden, config.critic_spectral_norm),
            reward_net_for(config, latent),
        )

    @classmethod
    def from_trainer(cls, trainer) -> SourceModel:
        """A copy of a :class:`~gym_trairl.irl.TraIRLTrainer`'s networks (it needs a VAE)."""
        import copy

        if trainer.encoder is None:
            raise ValueError("a source model needs TraIRL's abstraction (abstraction='vae')")
        unique = list({id(d): d for d in trainer.decoders}.values())
        return cls(
            copy.deepcopy(trainer.encoder),
            [copy.deepcopy(d) for d in unique],
            copy.deepcopy(trainer.critic),
            copy.deepcopy(trainer.reward),
            np.asarray(trainer.obs_mean, dtype=np.float64),
            np.asarray(trainer.obs_std, dtype=np.float64),
            trainer.config,
            [s.env_id for s in trainer.sources],
        )

    @classmethod
    def from_checkpoint(cls, run_dir: str | os.PathLike) -> SourceModel:
        """The networks of a TraIRL run's latest checkpoint (``run_dir/checkpoint``)."""
        root = Path(run_dir) / "checkpoint"
        latest = root / "latest.json"
        if not latest.exists():
            raise FileNotFoundError(f"{run_dir} holds no TraIRL checkpoint ({latest} missing)")
        folder = root / json.loads(latest.read_text())["dir"]
        meta = json.loads((folder / "state.json").read_text())
        config = TraIRLConfig.from_dict(meta["config"])
        if config.abstraction != "vae":
            raise ValueError(f"{run_dir} is a ground-state run: a source model needs a VAE")
        state = torch.load(folder / "trainer.pt", weights_only=False)
        arrays = np.load(folder / "buffers.npz")
        d = int(len(arrays["obs_mean"]))
        n_decoders = 1 if config.shared_decoder else len(meta["sources"])
        encoder, decoders, critic, reward = cls._networks(config, meta["sources"], d, n_decoders)
        encoder.load_state_dict(state["encoder"])
        dec = state["decoders"]
        step = len(meta["sources"]) // n_decoders
        for i, decoder in enumerate(decoders):
            prefix = f"{i * step}."
            decoder.load_state_dict(
                {k[len(prefix) :]: v for k, v in dec.items() if k.startswith(prefix)}
            )
        critic.load_state_dict(state["critic"])
        reward.load_state_dict(state["reward"])
        return cls(
            encoder,
            decoders,
            critic,
            reward,
            arrays["obs_mean"].astype(np.float64),
            arrays["obs_std"].astype(np.float64),
            config,
            list(meta["sources"]),
        )

    # -- the file ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the file atomically (temporary file, then rename)."""
        tensors = {
            "obs_norm.mean": np.asarray(self.obs_mean, np.float32),
            "obs_norm.std": np.asarray(self.obs_std, np.float32),
        }
        parts = {"encoder": self.encoder, "critic": self.critic, "reward": self.reward}
        parts.update({f"decoder{i}": d for i, d in enumerate(self.decoders)})
        for prefix, module in parts.items():
            for k, v in module.state_dict().items():
                tensors[f"{prefix}.{k}"] = v.detach().cpu().numpy().astype(np.float32)
        metadata = {
            "format": SOURCE_MODEL_FORMAT,
            "format_version": str(SOURCE_MODEL_VERSION),
            "config": json.dumps(self.config.to_dict()),
            "sources": json.dumps(self.sources),
            "observation_size": str(self.observation_size),
            "latent_size": str(self.latent_size),
            "decoders": str(len(self.decoders)),
        }
        return write_safetensors(path, tensors, metadata)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SourceModel:
        """Read a source model; a file of another format or with missing, extra or misshaped
        tensors is rejected with one ValueError naming what was expected."""
        tensors, meta = read_safetensors(path, WHAT)
        where = f"{path}"
        if meta.get("format") != SOURCE_MODEL_FORMAT:
            raise ValueError(
                f"{where}: expected a file of format {SOURCE_MODEL_FORMAT!r}, found "
                f"{meta.get('format')!r}"
            )
        if meta.get("format_version") != str(SOURCE_MODEL_VERSION):
            raise ValueError(
                f"{where}: expected format version {SOURCE_MODEL_VERSION}, found "
                f"{meta.get('format_version')!r}"
            )
        try:
            config = TraIRLConfig.from_dict(json.loads(meta["config"]))
            sources = list(json.loads(meta["sources"]))
            d, n = int(meta["observation_size"]), int(meta["decoders"])
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(f"{where}: malformed source-model metadata ({err})") from err
        encoder, decoders, critic, reward = cls._networks(config, sources, d, n)
        parts = {"encoder": encoder, "critic": critic, "reward": reward}
        parts.update({f"decoder{i}": dec for i, dec in enumerate(decoders)})
        expected = {"obs_norm.mean", "obs_norm.std"}
        for prefix, module in parts.items():
            own = module.state_dict()
            expected |= {f"{prefix}.{k}" for k in own}
            state = {}
            for k, v in own.items():
                name = f"{prefix}.{k}"
                if name in tensors:
                    if tuple(tensors[name].shape) != tuple(v.shape):
                        raise ValueError(
                            f"{where}: tensor {name} should have shape {tuple(v.shape)}, "
                            f"found {tuple(tensors[name].shape)}"
                        )
                    state[k] = torch.as_tensor(np.asarray(tensors[name]), dtype=v.dtype)
            if len(state) == len(own):
                module.load_state_dict(state)
        if set(tensors) != expected:
            missing, extra = sorted(expected - set(tensors)), sorted(set(tensors) - expected)
            raise ValueError(f"{where}: missing tensors {missing}, unexpected tensors {extra}")
        return cls(
            encoder,
            decoders,
            critic,
            reward,
            np.asarray(tensors["obs_norm.mean"], np.float64),
            np.asarray(tensors["obs_norm.std"], np.float64),
            config,
            sources,
        )
