"""The three terms of TraIRL's objective (paper, Section 4.3, equation for L).

* L_VAE (Section 4.1): :func:`gym_trairl.irl.abstraction.vae_loss`.
* :func:`critic_value` and :func:`gradient_penalty`: L_WGAN (Section 4.2). The critic
  maximizes E_E[D] - E_L[D], its estimate of W1(rho_E(z), rho_L(z)), kept 1-Lipschitz.
* :func:`reward_covariance_loss`: L_F's gradient (Theorem 1 with expert-mixed samples,
  appendix, last equation of the proof), cov_{rho-hat}(D(z), grad R(z)).
"""

from __future__ import annotations

import torch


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
