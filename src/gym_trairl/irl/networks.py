"""TraIRL's networks in torch (paper, Section 4; appendix table "Hyperparameter setting of TraIRL").

The encoder and the decoders (the abstraction) are in :mod:`gym_trairl.irl.abstraction`.

* :class:`Critic` D_omega(z): the WGAN critic, a Tanh MLP to a scalar.
* :class:`RewardNet` R_theta(z): a Tanh MLP to a scalar with a Tanh output (or a clip).
* :class:`RewardEnsemble`: several RewardNets averaged (``reward_ensemble``).
* :class:`MinRewardNet`: the minimum of several Tanh MLP heads (RIME's robust reward).

:func:`mlp` is the one MLP builder. :func:`to_reward_model` turns a trained encoder and
reward into a :class:`gym_trairl.rewards.RewardModel` (a reward file).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

import gym_trairl
from gym_trairl.rewards import RewardModel

if TYPE_CHECKING:
    from gym_trairl.irl.abstraction import Encoder


class _TanhFunction(torch.autograd.Function):
    """tanh, computed by numpy on CPU float tensors, its gradient from its output with
    torch's operations (so twice differentiable, as the critic's gradient penalty needs)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        if x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64):
            y = torch.from_numpy(np.tanh(x.detach().contiguous().numpy()))
        else:
            y = torch.tanh(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return torch.addcmul(grad, grad, y * y, value=-1.0)  # grad (1 - y^2), in 2 passes


class Tanh(nn.Module):
    """``nn.Tanh``, faster on the CPU: on the dev VM's CPU torch's tanh kernel took over ten
    times numpy's on the reward side's batches (``benchmarks/profile_reward_side.py``
    measures both), and those networks are Tanh MLPs. It holds no parameters: state dicts
    are those of an ``nn.Tanh`` network."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _TanhFunction.apply(x)


def adam(params, lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    """Adam with its fused CPU kernel: one pass over each parameter instead of several."""
    return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)


def mlp(sizes: Sequence[int], activate_last: bool = False) -> nn.Sequential:
    """Linear layers of the given sizes with Tanh between them (and after the last if asked)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2 or activate_last:
            layers.append(Tanh())
    return nn.Sequential(*layers)


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    return [m for m in seq if isinstance(m, nn.Linear)]


class Critic(nn.Module):
    """D_omega(z): the Wasserstein critic on abstract states."""

    def __init__(self, latent_size: int, hidden_sizes=(32, 32), spectral_norm: bool = False):
        super().__init__()
        self.net = mlp([latent_size, *hidden_sizes, 1])
        if spectral_norm:
            for i, m in enumerate(self.net):
                if isinstance(m, nn.Linear):
                    self.net[i] = nn.utils.parametrizations.spectral_norm(m)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z).squeeze(-1)


class RewardNet(nn.Module):
    """R_theta(z): a Tanh MLP with a Tanh output (paper) or a clipped linear output.

    Args:
        output: ``"tanh"`` (the paper), ``"clip"`` (clamp to ``[-clip, clip]``) or
            ``"identity"``.
    """

    def __init__(
        self, latent_size: int, hidden_sizes=(16, 16), output: str = "tanh", clip: float = 10.0
    ):
        super().__init__()
        if output not in ("tanh", "clip", "identity"):
            raise ValueError(f"output must be 'tanh', 'clip' or 'identity', got {output!r}")
        self.hidden_sizes, self.output, self.clip = tuple(hidden_sizes), output, float(clip)
        self.net = mlp([latent_size, *hidden_sizes, 1])

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        r = self.net(z).squeeze(-1)
        if self.output == "tanh":
            return torch.tanh(r)
        if self.output == "clip":
            return r.clamp(-self.clip, self.clip)
        return r


class RewardEnsemble(nn.Module):
    """Several :class:`RewardNet` of one shape trained side by side (``reward_ensemble``):
    each member learns from the same samples from its own initialization, and the reward
    is their mean, taken before the shared output (Tanh or clip), so that it is one MLP
    again (:func:`to_reward_model` stacks the members block-diagonally and averages their
    last layers). Where no member's output is clipped the two means agree."""

    def __init__(self, members: Sequence[RewardNet]):
        super().__init__()
        members = list(members)
        if not members:
            raise ValueError("a RewardEnsemble needs at least one member")
        shapes = {(m.hidden_sizes, m.output, m.clip) for m in members}
        if len(shapes) != 1:
            raise ValueError(f"the members of a RewardEnsemble must share one shape, got {shapes}")
        self.members = nn.ModuleList(members)
        self.hidden_sizes, self.output, self.clip = (
            members[0].hidden_sizes,
            members[0].output,
            members[0].clip,
        )

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        r = torch.stack([m.net(z).squeeze(-1) for m in self.members]).mean(0)
        if self.output == "tanh":
            return torch.tanh(r)
        if self.output == "clip":
            return r.clamp(-self.clip, self.clip)
        return r


def reward_net_for(config, latent_size: int) -> RewardNet | RewardEnsemble:
    """TraIRL's R_theta for ``config``: one :class:`RewardNet`, or a
    :class:`RewardEnsemble` of ``config.reward_ensemble`` of them."""

    def one() -> RewardNet:
        return RewardNet(
            latent_size, config.reward_hidden, config.reward_output, config.reward_clip
        )

    if config.reward_ensemble == 1:
        return one()
    return RewardEnsemble([one() for _ in range(config.reward_ensemble)])


class MinRewardNet(nn.Module):
    """The minimum of several Tanh MLP heads on one input, then a softplus (or identity).

    RIME's robust reward ``min_k softplus(D_k(s))``: ``logits`` gives every head's value
    ``(n, heads)``, ``forward`` the combined reward. Exported as one reward file with
    ``reward.heads`` (the heads stacked block-diagonally, :func:`to_reward_model`).
    """

    def __init__(
        self, input_size: int, heads: int, hidden_sizes=(100, 100), output: str = "softplus"
    ):
        super().__init__()
        if heads < 1:
            raise ValueError(f"a MinRewardNet needs at least one head, got {heads}")
        if output not in ("softplus", "identity"):
            raise ValueError(f"output must be 'softplus' or 'identity', got {output!r}")
        if not hidden_sizes:
            raise ValueError("a MinRewardNet needs at least one hidden layer")
        self.hidden_sizes, self.output = tuple(hidden_sizes), output
        self.heads = nn.ModuleList([mlp([input_size, *hidden_sizes, 1]) for _ in range(heads)])

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([head(x) for head in self.heads], dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        r = self.logits(x).min(dim=-1).values
        return nn.functional.softplus(r) if self.output == "softplus" else r


def _stacked_layers(nets: Sequence[nn.Sequential]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Several MLPs of one shape on one input as one MLP with one output per net.

    The first layers are stacked (every head reads the input), the later ones placed on the
    block diagonal, so the wide network's outputs are exactly the heads' outputs.
    """
    per_net = [[(_np(x.weight), _np(x.bias)) for x in _linears(net)] for net in nets]
    layers = []
    for depth in range(len(per_net[0])):
        ws = [layers_[depth][0] for layers_ in per_net]
        bs = [layers_[depth][1] for layers_ in per_net]
        if depth == 0:
            w = np.vstack(ws)
        else:
            rows, cols = sum(x.shape[0] for x in ws), sum(x.shape[1] for x in ws)
            w = np.zeros((rows, cols), dtype=np.float32)
            r = c = 0
            for x in ws:
                w[r : r + x.shape[0], c : c + x.shape[1]] = x
                r, c = r + x.shape[0], c + x.shape[1]
        layers.append((w, np.concatenate(bs)))
    return layers


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def to_reward_model(
    encoder: Encoder | None,
    reward: RewardNet | RewardEnsemble | MinRewardNet,
    obs_mean: np.ndarray | None = None,
    obs_std: np.ndarray | None = None,
    source_env_ids: Sequence[str] = (),
    training: dict | None = None,
    observation_size: int | None = None,
    support: dict | None = None,
) -> RewardModel:
    """Package a trained encoder and reward (and the normalization before the encoder).

    ``encoder=None`` packages a ground-state reward R_theta(normalize(s)) (f-IRL); then
    ``observation_size`` must be given. ``support`` (``{"low", "high", "scale"}`` arrays
    and a ``"weight"``) adds the penalty outside the experts' states
    (:meth:`RewardModel.support_penalty`).
    """
    tensors: dict[str, np.ndarray] = {}
    if obs_mean is not None:
        tensors["obs_norm.mean"] = np.asarray(obs_mean, dtype=np.float32)
        tensors["obs_norm.std"] = np.asarray(obs_std, dtype=np.float32)

    def put(prefix: str, layer: nn.Linear) -> None:
        tensors[f"{prefix}.weight"], tensors[f"{prefix}.bias"] = _np(layer.weight), _np(layer.bias)

    encoder_config = None
    if encoder is not None:
        put("encoder.glu.gate", encoder.glu.gate)
        put("encoder.glu.linear", encoder.glu.linear)
        for i, layer in enumerate(_linears(encoder.body)):
            put(f"encoder.hidden.{i}", layer)
        put("encoder.mean", encoder.mean)
        observation_size, latent_size = encoder.observation_size, encoder.latent_size
        encoder_config = {
            "glu_size": encoder.glu_size,
            "hidden_sizes": list(encoder.hidden_sizes),
            "activation": "tanh",
        }
    elif observation_size is None:
        raise ValueError("a ground-state reward (encoder=None) needs observation_size")
    else:
        latent_size = observation_size
    if isinstance(reward, MinRewardNet):
        stacked = _stacked_layers(list(reward.heads))
        heads = len(reward.heads)
        hidden_sizes = [heads * size for size in reward.hidden_sizes]
        reward_config = {"heads": heads, "combine": "min", "output": reward.output}
    elif isinstance(reward, RewardEnsemble):
        k = len(reward.members)
        stacked = _stacked_layers([m.net for m in reward.members])
        w, b = stacked[-1]  # (k, k * h) block-diagonal: the members' outputs; their mean
        stacked[-1] = (w.sum(0, keepdims=True) / k, np.asarray([b.mean()], dtype=np.float32))
        hidden_sizes = [k * size for size in reward.hidden_sizes]
        reward_config = {
            "output": reward.output,
            "clip": reward.clip if reward.output == "clip" else None,
            "ensemble": k,
        }
    else:
        stacked = [(_np(x.weight), _np(x.bias)) for x in _linears(reward.net)]
        hidden_sizes = list(reward.hidden_sizes)
        reward_config = {
            "output": reward.output,
            "clip": reward.clip if reward.output == "clip" else None,
        }
    for i, (w, b) in enumerate(stacked[:-1]):
        tensors[f"reward.hidden.{i}.weight"], tensors[f"reward.hidden.{i}.bias"] = w, b
    tensors["reward.out.weight"], tensors["reward.out.bias"] = stacked[-1]
    if support is not None:
        for name in ("low", "high", "scale"):
            tensors[f"support.{name}"] = np.asarray(support[name], dtype=np.float32)
    config = {
        "observation_size": observation_size,
        "latent_size": latent_size,
        "scored_observation": "next",
        "observation_normalization": None
        if obs_mean is None
        else {"type": "standardize", "formula": "(s - mean) / std"},
        "encoder": encoder_config,
        "reward": {"hidden_sizes": hidden_sizes, "activation": "tanh", **reward_config},
        "support": None
        if support is None
        else {
            "weight": float(support["weight"]),
            "formula": "r - weight * sum(max(low - s, s - high, 0) / scale)",
        },
        "source_env_ids": list(source_env_ids),
        "training": training or {},
        "package_version": gym_trairl.__version__,
    }
    return RewardModel(tensors, config)
