"""The three terms of TraIRL's objective (paper, Section 4.3, equation for L).

* :func:`vae_loss`: L_VAE (Section 4.1), one reconstruction term per source task through
  that task's decoder, plus lambda_D times the KL to N(0, I).
* :func:`critic_value` and :func:`gradient_penalty`: L_WGAN (Section 4.2). The critic
  maximizes E_E[D] - E_L[D], its estimate of W1(rho_E(z), rho_L(z)), kept 1-Lipschitz.
* :func:`reward_covariance_loss`: L_F's gradient (Theorem 1 with expert-mixed samples,
  appendix, last equation of the proof), cov_{rho-hat}(D(z), grad R(z)).
"""

from __future__ import annotations

import torch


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
    mean, log_std = encoder(states)
    z = sample_latent(mean, log_std)
    reconstruction = 0.5 * (decoder(z) - states).pow(2).sum(-1).mean()
    kl = kl_to_standard_normal(mean, log_std).mean()
    return reconstruction + kl_weight * kl, reconstruction, kl, z


def critic_value(critic, z_expert: torch.Tensor, z_learner: torch.Tensor) -> torch.Tensor:
    """E_E[D(z)] - E_L[D(z)]: the critic's estimate of W1 (Eq. L_WGAN is its negative)."""
    return critic(z_expert).mean() - critic(z_learner).mean()


def gradient_penalty(critic, z_expert: torch.Tensor, z_learner: torch.Tensor) -> torch.Tensor:
    """E[(||grad D(z_hat)|| - 1)^2] on random interpolates (WGAN-GP's 1-Lipschitz penalty)."""
    n = min(len(z_expert), len(z_learner))
    alpha = torch.rand(n, 1)
    z_hat = (alpha * z_expert[:n] + (1 - alpha) * z_learner[:n]).requires_grad_(True)
    (grad,) = torch.autograd.grad(critic(z_hat).sum(), z_hat, create_graph=True)
    return (grad.norm(dim=-1) - 1.0).pow(2).mean()


def reward_covariance_loss(
    reward,
    critic_values: torch.Tensor,
    z_mixed: torch.Tensor,
    standardize: bool,
    variance_penalty: float = 0.0,
) -> torch.Tensor:
    """A surrogate whose gradient is -cov_{rho-hat}(D(z), grad_theta R(z)) (Theorem 1).

    Descending it raises the reward where the critic rates states expert-like: with a
    max-ent learner, that moves rho_L towards rho_E and lowers W1. ``z_mixed`` are abstract
    states from rho-hat = (rho_L + rho_E) / 2 and ``critic_values`` D(z_mixed), constant here.
    ``standardize`` divides D by its std, so the target does not scale with W1.
    ``variance_penalty`` (lambda_R) adds lambda_R Var(R): the minimizer is then
    ``R - E[R] = (D - E[D]) / (2 lambda_R)`` instead of an unbounded R.
    """
    d = critic_values.detach()
    d = d - d.mean()
    if standardize:
        d = d / (d.std() + 1e-8)
    r = reward(z_mixed)
    centered = r - r.mean()
    loss = -(d * centered).mean()
    if variance_penalty:
        loss = loss + variance_penalty * centered.pow(2).mean()
    return loss
