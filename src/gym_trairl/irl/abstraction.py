"""The abstraction of TraIRL (paper, Section 4.1): the encoder, the decoders and L_VAE.

* :class:`Encoder` p_phi(z|s): a gated linear unit ``sigmoid(s V + b_v) * (s W + b_w)``,
  a Tanh MLP, then the mean and log-std of a diagonal Gaussian z; shared by the sources.
* :class:`Decoder` q_psi_i(s|z): one per source task (or one shared), a Tanh MLP to the
  state's mean.
* :func:`vae_loss`: L_VAE for one task, the reconstruction through that task's decoder plus
  lambda_D times the KL of p_phi(z|s) to N(0, I).

The critic and the reward on z are in :mod:`gym_trairl.irl.networks`, the other terms of
the objective in :mod:`gym_trairl.irl.objectives`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from gym_trairl.irl.networks import mlp


class GLU(nn.Module):
    """``sigmoid(x V + b_v) * (x W + b_w)``: the encoder's gated input layer (Section 4.1)."""

    def __init__(self, n_in: int, n_out: int):
        super().__init__()
        self.gate = nn.Linear(n_in, n_out)
        self.linear = nn.Linear(n_in, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.gate(x)) * self.linear(x)


class Encoder(nn.Module):
    """p_phi(z|s) = N(mu_phi(s), diag(sigma_phi(s)^2)), shared by all source tasks."""

    def __init__(
        self,
        observation_size: int,
        latent_size: int,
        hidden_sizes: Sequence[int] = (32, 32, 32),
        glu_size: int | None = None,
    ):
        super().__init__()
        self.observation_size, self.latent_size = observation_size, latent_size
        self.hidden_sizes = tuple(hidden_sizes)
        self.glu_size = glu_size or observation_size
        self.glu = GLU(observation_size, self.glu_size)
        self.body = mlp([self.glu_size, *self.hidden_sizes], activate_last=True)
        self.mean = nn.Linear(self.hidden_sizes[-1], latent_size)
        self.log_std = nn.Linear(self.hidden_sizes[-1], latent_size)

    def forward(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.body(self.glu(s))
        return self.mean(h), self.log_std(h).clamp(-10.0, 2.0)


class Decoder(nn.Module):
    """q_psi_i(s|z): a unit-variance Gaussian whose mean is a Tanh MLP of z."""

    def __init__(self, latent_size: int, observation_size: int, hidden_sizes=(64, 64, 64)):
        super().__init__()
        self.net = mlp([latent_size, *hidden_sizes, observation_size])

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)


def kl_to_standard_normal(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, std^2) || N(0, I)), summed over latent dimensions, per sample."""
    return 0.5 * (mean.pow(2) + torch.exp(2 * log_std) - 1.0 - 2 * log_std).sum(-1)


def sample_latent(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """z ~ p_phi(z|s) by reparameterization."""
    return mean + torch.exp(log_std) * torch.randn_like(mean)


def vae_loss(encoder, decoder, states: torch.Tensor, kl_weight: float):
    """-E[log q_psi(s|z)] + lambda_D KL(p_phi(z|s) || p(z)) for one task (Eq. L_VAE).

    The decoder is a unit-variance Gaussian, so -log q is half the squared error (up to a
    constant). Returns ``(loss, reconstruction, kl, z)``, ``z`` the reparameterized sample.
    """
    reconstruction, kl, z = vae_terms(encoder, decoder, states)
    reconstruction, kl = reconstruction.mean(), kl.mean()
    return reconstruction + kl_weight * kl, reconstruction, kl, z


def vae_terms(encoder, decoder, states: torch.Tensor):
    """L_VAE's two terms per state: ``(reconstruction (n,), kl (n,), z (n, latent))``, the
    reconstruction half the squared error of ``decoder(z)`` (any callable of the
    reparameterized sample ``z``) and the KL to the prior."""
    mean, log_std = encoder(states)
    z = sample_latent(mean, log_std)
    reconstruction = 0.5 * (decoder(z) - states).pow(2).sum(-1)
    return reconstruction, kl_to_standard_normal(mean, log_std), z
