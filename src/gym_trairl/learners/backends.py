"""Learner backends: what the RL learners of :mod:`gym_trairl.learners.learner` need of SB3 / SBX.

Every use of a Stable-Baselines3 or SBX internal is here, so a new SB3 release has one
file to check:

* :func:`algorithms` and :func:`activation_fn`: PPO and SAC of the ``"sb3"`` (torch) or
  ``"sbx"`` (JAX) backend, and their activation functions.
* :class:`GaussianActorCritic`: a numpy snapshot of a PPO policy for the per-step forward
  pass of the rollout (the framework's own call costs ~10x more on one observation).
* :class:`ScannedPPO`: SBX's PPO updated as SB3's PPO (one loss, one gradient clip over
  actor and critic), all epochs and minibatches of an update in one compiled
  ``jax.lax.scan``; :func:`torch_initialized_ppo_networks`: its networks initialized as
  torch initializes SB3's. With both, the two backends train the same algorithm.
* :class:`LeanDummyVecEnv` and :class:`LeanVecNormalize`: SB3's ``DummyVecEnv`` and
  ``VecNormalize`` without a deep copy of every step's infos and observation.

``docs/learner_speed.md`` has the profile that each of these answers.
"""

from __future__ import annotations

from copy import deepcopy

import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from gym_trairl.numpy_mlp import NumpyMLP


def algorithms(backend: str) -> dict:
    """``{"PPO": cls, "SAC": cls}`` of a learner backend: ``"sb3"`` or ``"sbx"`` (JAX)."""
    if backend == "sb3":
        from stable_baselines3 import PPO, SAC
    else:
        try:
            from sbx import SAC
        except ImportError as error:
            raise ImportError(
                "learner_backend='sbx' needs SBX and JAX: pip install 'gym_trairl[jax]'"
            ) from error
        PPO = ScannedPPO()  # noqa: N806
    return {"PPO": PPO, "SAC": SAC}


def activation_fn(backend: str, name: str):
    """The activation ``name`` as the backend's policy_kwargs expect it."""
    if backend == "sb3":
        return {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[name]
    import flax.linen as nn

    return {"relu": nn.relu, "tanh": nn.tanh}[name]


def build_model(
    algorithm: str,
    venv,
    seed: int,
    *,
    net_arch,
    activation: str = "relu",
    hyperparameters: dict | None = None,
    backend: str = "sb3",
    ortho_init: bool = False,
    log_std_init: float | None = None,
    action_noise_std: float | None = None,
    replay_buffer_class=None,
):
    """The one factory of SB3 / SBX models, for the experts and for the IRL learners.

    Args:
        algorithm: ``"PPO"`` or ``"SAC"``.
        venv: the vectorized env.
        seed: the model's seed.
        net_arch: hidden layers (PPO: the same for policy and value function).
        activation: ``"relu"`` or ``"tanh"``.
        hyperparameters: the algorithm's keyword arguments (``n_steps``, ``batch_size``, ...).
        backend: ``"sb3"`` (torch, on the CPU) or ``"sbx"`` (JAX).
        ortho_init, log_std_init: PPO's policy initialization (``None``: SB3's default
            log std).
        action_noise_std: SAC: Gaussian action noise of this std (``None``: none).
        replay_buffer_class: SAC: the replay buffer's class.
    """
    classes = algorithms(backend)
    kwargs = dict(hyperparameters or {})
    if backend == "sb3":
        kwargs.setdefault("device", "cpu")
    arch = list(net_arch)
    policy_kwargs: dict = {"activation_fn": activation_fn(backend, activation)}
    if algorithm == "PPO":
        policy_kwargs.update(net_arch={"pi": arch, "vf": arch}, ortho_init=ortho_init)
        if log_std_init is not None:
            policy_kwargs["log_std_init"] = log_std_init
        if backend == "sbx" and not ortho_init:
            # SB3's initialization without ortho_init is torch's default; so is SBX's here.
            policy_kwargs.update(torch_initialized_ppo_networks())
        return classes["PPO"]("MlpPolicy", venv, seed=seed, policy_kwargs=policy_kwargs, **kwargs)
    if algorithm == "SAC":
        from stable_baselines3.common.noise import NormalActionNoise

        policy_kwargs["net_arch"] = arch
        noise = None
        if action_noise_std is not None:
            dim = venv.action_space.shape[0]
            noise = NormalActionNoise(np.zeros(dim), action_noise_std * np.ones(dim))
        if replay_buffer_class is not None:
            kwargs["replay_buffer_class"] = replay_buffer_class
        return classes["SAC"](
            "MlpPolicy", venv, seed=seed, action_noise=noise, policy_kwargs=policy_kwargs, **kwargs
        )
    raise ValueError(f"algorithm must be 'PPO' or 'SAC', got {algorithm!r}")


class GaussianActorCritic:
    """A numpy snapshot of a PPO policy: the Gaussian actor's mean and std, and the value.

    Built from an SB3 (torch) or SBX (JAX) PPO model with :meth:`from_model`; evaluates
    one observation in tens of microseconds, where a framework call costs hundreds.
    """

    def __init__(self, actor: NumpyMLP, critic: NumpyMLP, log_std: np.ndarray):
        self.actor, self.critic = actor, critic
        self.log_std = np.asarray(log_std, dtype=np.float64)
        self.std = np.exp(self.log_std)

    @classmethod
    def from_model(cls, model) -> GaussianActorCritic:
        """The snapshot of ``model.policy`` (SB3 ``ActorCriticPolicy`` or SBX ``PPOPolicy``)."""
        policy = model.policy
        if hasattr(policy, "actor_state"):  # SBX: flax Dense kernels are (in, out)
            return cls(
                _flax_mlp(policy.actor_state.params["params"], policy.activation_fn),
                _flax_mlp(policy.vf_state.params["params"], policy.activation_fn),
                np.asarray(policy.actor_state.params["params"]["log_std"]),
            )
        activation = type(policy.mlp_extractor.policy_net[1]).__name__.lower()
        extractor = policy.mlp_extractor

        def mlp(hidden, head) -> NumpyMLP:
            linears = [m for m in hidden if isinstance(m, torch.nn.Linear)] + [head]
            return NumpyMLP(
                [m.weight.detach().numpy() for m in linears],
                [m.bias.detach().numpy() for m in linears],
                [activation] * (len(linears) - 1) + ["identity"],
                dtype=np.float32,
            )

        return cls(
            mlp(extractor.policy_net, policy.action_net),
            mlp(extractor.value_net, policy.value_net),
            policy.log_std.detach().numpy(),
        )

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(action mean (n, a), value (n,))`` of a batch of (normalized) observations."""
        obs = np.asarray(obs, dtype=np.float32)
        return self.actor(obs), self.critic(obs)[:, 0]

    def sample(self, obs: np.ndarray, rng: np.random.Generator):
        """Sampled actions, their log-probabilities and the values, as float32 arrays."""
        mean, value = self(obs)
        noise = rng.standard_normal(mean.shape)
        actions = mean.astype(np.float64) + self.std * noise
        log_prob = (-0.5 * noise**2 - self.log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        return actions.astype(np.float32), log_prob.astype(np.float32), value.astype(np.float32)


#: Minibatch size and Adam learning rate of :func:`clone_behaviour`.
BC_BATCH_SIZE = 256
BC_LEARNING_RATE = 1e-3


def clone_behaviour(
    model, observations: np.ndarray, actions: np.ndarray, steps: int, seed: int
) -> float:
    """Behaviour cloning: fit a PPO model's action mean (SB3 or SBX) to ``actions`` at the
    (normalized) ``observations`` with ``steps`` Adam steps on the mean squared error, on
    minibatches of :data:`BC_BATCH_SIZE` drawn with ``seed``. The log std and the value
    network are left as they are. Returns the last minibatch's loss."""
    rng = np.random.default_rng(seed)
    obs = np.asarray(observations, dtype=np.float32)
    act = np.asarray(actions, dtype=np.float32)
    if len(obs) != len(act) or len(obs) == 0:
        raise ValueError(
            f"clone_behaviour needs as many observations as actions (at least one), found "
            f"{len(obs)} and {len(act)}"
        )
    batches = (rng.integers(0, len(obs), size=BC_BATCH_SIZE) for _ in range(steps))
    policy, loss = model.policy, float("nan")
    if hasattr(policy, "actor_state"):  # SBX
        import jax
        import jax.numpy as jnp
        import optax

        state = policy.actor_state
        optimizer = optax.adam(BC_LEARNING_RATE)

        @jax.jit
        def step(params, opt_state, o, a):
            def mse(p):
                return jnp.mean((state.apply_fn(p, o).mean() - a) ** 2)

            value, grads = jax.value_and_grad(mse)(params)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return optax.apply_updates(params, updates), opt_state, value

        params, opt_state = state.params, optimizer.init(state.params)
        for idx in batches:
            params, opt_state, value = step(params, opt_state, obs[idx], act[idx])
            loss = float(value)
        policy.actor_state = state.replace(params=params)
        return loss
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    optimizer = torch.optim.Adam(params, lr=BC_LEARNING_RATE)
    for idx in batches:
        features = policy.pi_features_extractor(torch.as_tensor(obs[idx]))
        mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        mse = ((mean - torch.as_tensor(act[idx])) ** 2).mean()
        optimizer.zero_grad()
        mse.backward()
        optimizer.step()
        loss = float(mse.detach())
    return loss


def torch_initialized_ppo_networks() -> dict:
    """``actor_class`` and ``critic_class`` for SBX's PPO that initialize like torch.

    ``torch.nn.Linear`` draws weights and biases from U(-1/sqrt(fan_in), 1/sqrt(fan_in))
    (what SB3's PPO uses with ``ortho_init=False``); Flax's ``Dense`` draws LeCun-normal
    weights (three times the variance) and zero biases. Continuous actions only.
    """
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
    from sbx.ppo.policies import Actor, Critic, tfd

    def dense(n_out: int, fan_in: int):
        bound = 1.0 / np.sqrt(fan_in)

        def init(key, shape, dtype=jnp.float32):
            return jax.random.uniform(key, shape, dtype, -bound, bound)

        return nn.Dense(n_out, kernel_init=init, bias_init=init)

    def mlp(x, sizes, activation):
        x = x.reshape((x.shape[0], -1))
        for n in sizes:
            x = activation(dense(n, x.shape[-1])(x))
        return x

    class TorchInitActor(Actor):
        @nn.compact
        def __call__(self, x):
            if self.num_discrete_choices is not None or self.features_extractor is not None:
                raise ValueError("torch-initialized actors are for continuous actions")
            x = mlp(x, self.net_arch, self.activation_fn)
            mean = dense(self.action_dim, x.shape[-1])(x)
            log_std = self.param(
                "log_std", nn.initializers.constant(self.log_std_init), (self.action_dim,)
            )
            return tfd.MultivariateNormalDiag(loc=mean, scale_diag=jnp.exp(log_std))

    class TorchInitCritic(Critic):
        @nn.compact
        def __call__(self, x):
            x = mlp(x, self.net_arch, self.activation_fn)
            return dense(1, x.shape[-1])(x)

    return {"actor_class": TorchInitActor, "critic_class": TorchInitCritic}


def _flax_mlp(params: dict, activation_fn) -> NumpyMLP:
    layers = sorted((k for k in params if k.startswith("Dense_")), key=lambda k: int(k[6:]))
    name = getattr(activation_fn, "__name__", "relu")
    if name not in ("relu", "tanh"):
        raise ValueError(f"cannot snapshot activation {name!r}; expected relu or tanh")
    return NumpyMLP(
        [np.asarray(params[k]["kernel"]).T for k in layers],
        [np.asarray(params[k]["bias"]) for k in layers],
        [name] * (len(layers) - 1) + ["identity"],
        dtype=np.float32,
    )


class LeanDummyVecEnv(DummyVecEnv):
    """``DummyVecEnv`` without deep copies of every step's observation and infos.

    Gymnasium envs return a fresh info dict each step, so a shallow copy of the list is as
    safe; the observation buffer of a ``Box`` space is copied with ``np.copy``.
    """

    def step_wait(self):
        for i in range(self.num_envs):
            obs, self.buf_rews[i], terminated, truncated, info = self.envs[i].step(self.actions[i])
            self.buf_dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.envs[i].reset()
            self.buf_infos[i] = info
            self._save_obs(i, obs)
        return (
            self._obs_from_buf(),
            np.copy(self.buf_rews),
            np.copy(self.buf_dones),
            list(self.buf_infos),
        )

    def _obs_from_buf(self):
        if list(self.buf_obs) == [None]:
            return np.copy(self.buf_obs[None])
        return super()._obs_from_buf()


class LeanVecNormalize(VecNormalize):
    """``VecNormalize`` of ``Box`` observations alone, without its per-step overheads.

    Observations are normalized without a deep copy, a batch of one observation updates
    the running statistics without ``np.mean`` / ``np.var`` (the same moments), and the
    statistics of returns, which nothing reads without reward normalization, are not kept.
    """

    def normalize_obs(self, obs):
        if self.norm_obs and isinstance(obs, np.ndarray):
            return self._normalize_obs(obs, self.obs_rms).astype(np.float32)
        return super().normalize_obs(deepcopy(obs))

    def __init__(self, venv, norm_obs: bool = True, norm_reward: bool = False, **kwargs):
        from gymnasium import spaces

        if norm_reward or not isinstance(venv.observation_space, spaces.Box):
            raise ValueError(
                "LeanVecNormalize normalizes Box observations only (norm_reward=False); got "
                f"norm_reward={norm_reward} and {venv.observation_space}: use VecNormalize"
            )
        super().__init__(venv, norm_obs=norm_obs, norm_reward=False, **kwargs)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.old_obs, self.old_reward = obs, rewards
        if self.training and self.norm_obs:
            if len(obs) == 1:
                self.obs_rms.update_from_moments(obs[0], np.zeros_like(obs[0]), 1)
            else:
                self.obs_rms.update(obs)
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                terminal = infos[i]["terminal_observation"]
                infos[i]["terminal_observation"] = self.normalize_obs(terminal)
        self.returns[dones] = 0
        return self.normalize_obs(obs), rewards, dones, infos


def ScannedPPO():  # noqa: N802 (a class factory: sbx is an optional dependency)
    """SBX's PPO trained as SB3's PPO is, with every epoch and minibatch in one ``jax.lax.scan``.

    The minibatches are the ones SB3 draws (a fresh permutation of the rollout per epoch
    from numpy's global generator, ``RolloutBuffer.get``), and each update is SB3's: one
    loss ``policy + ent_coef * entropy + vf_coef * value`` (advantages normalized per
    minibatch) whose gradient over actor *and* critic together is clipped to
    ``max_grad_norm`` before their Adam steps. (SBX's own update clips the two gradients
    separately, so there a large value gradient does not slow the policy's.) Only the Python loop
    over minibatches, and its per-minibatch host synchronization, are gone. Falls back to
    SBX's ``train`` for the adaptive learning rate (``target_kl``) or a rollout that is not
    a multiple of the minibatch size.
    """
    global _SCANNED_PPO
    if _SCANNED_PPO is not None:
        return _SCANNED_PPO
    from functools import partial

    import jax
    import jax.numpy as jnp
    import optax
    from sbx import PPO
    from stable_baselines3.common.utils import explained_variance

    @partial(jax.jit, static_argnames=["normalize_advantage"])
    def scan_updates(
        actor_state,
        vf_state,
        batches,
        clip_range,
        ent_coef,
        vf_coef,
        max_grad_norm,
        normalize_advantage,
    ):
        def loss(params, obs, actions, advantages, returns, old_log_prob):
            if normalize_advantage:
                # torch's std, as SB3 uses, is the unbiased one
                advantages = (advantages - advantages.mean()) / (advantages.std(ddof=1) + 1e-8)
            dist = actor_state.apply_fn(params[0], obs)
            ratio = jnp.exp(dist.log_prob(actions) - old_log_prob)
            policy_loss = -jnp.minimum(
                advantages * ratio, advantages * jnp.clip(ratio, 1 - clip_range, 1 + clip_range)
            ).mean()
            entropy_loss = -jnp.mean(dist.entropy())
            values = vf_state.apply_fn(params[1], obs).flatten()
            value_loss = ((returns - values) ** 2).mean()
            total = policy_loss + ent_coef * entropy_loss + vf_coef * value_loss
            return total, (policy_loss, entropy_loss, value_loss, ratio)

        def one(carry, batch):
            actor, vf = carry
            (total, (policy_loss, entropy_loss, value_loss, ratio)), grads = jax.value_and_grad(
                loss, has_aux=True
            )((actor.params, vf.params), *batch)
            # One clip over both networks' gradients, as SB3's PPO.
            scale = jnp.minimum(1.0, max_grad_norm / (optax.global_norm(grads) + 1e-6))
            grads = jax.tree_util.tree_map(lambda g: g * scale, grads)
            actor = actor.apply_gradients(grads=grads[0])
            vf = vf.apply_gradients(grads=grads[1])
            eps = 1e-7
            approx_kl = jnp.mean((ratio - 1.0 + eps) - jnp.log(ratio + eps))
            clip_fraction = jnp.mean(jnp.abs(ratio - 1) > clip_range)
            return (actor, vf), (
                total,
                policy_loss,
                entropy_loss,
                value_loss,
                approx_kl,
                clip_fraction,
            )

        return jax.lax.scan(one, (actor_state, vf_state), batches)

    class _ScannedPPO(PPO):
        def train(self) -> None:
            buffer = self.rollout_buffer
            n = buffer.buffer_size * buffer.n_envs
            if self.target_kl is not None or n % self.batch_size:
                return super().train()
            policy = self.policy
            self._update_learning_rate(
                [policy.actor_state.opt_state[1], policy.vf_state.opt_state[1]],
                learning_rate=self.lr_schedule(self._current_progress_remaining),
            )
            clip_range = self.clip_range_schedule(self._current_progress_remaining)
            flat = {
                k: buffer.swap_and_flatten(getattr(buffer, k))
                for k in ("observations", "actions", "advantages", "returns", "log_probs")
            }
            per_epoch = n // self.batch_size
            order = np.stack([np.random.permutation(n) for _ in range(self.n_epochs)])
            order = order.reshape(self.n_epochs * per_epoch, self.batch_size)
            batches = (
                flat["observations"][order],
                flat["actions"][order],
                flat["advantages"][order].reshape(order.shape),
                flat["returns"][order].reshape(order.shape),
                flat["log_probs"][order].reshape(order.shape),
            )
            (policy.actor_state, policy.vf_state), metrics = scan_updates(
                policy.actor_state,
                policy.vf_state,
                batches,
                clip_range,
                self.ent_coef,
                self.vf_coef,
                self.max_grad_norm,
                self.normalize_advantage,
            )
            pg_loss, policy_loss, entropy_loss, vf_loss, approx_kl, clip_fraction = (
                np.asarray(m) for m in metrics
            )
            self._n_updates += self.n_epochs
            values = buffer.swap_and_flatten(buffer.values).flatten()
            returns = flat["returns"].flatten()
            record = self.logger.record
            record("train/entropy_loss", float(entropy_loss[-1]))
            record("train/policy_gradient_loss", float(policy_loss[-1]))
            record("train/value_loss", float(vf_loss[-1]))
            record("train/approx_kl", float(approx_kl.mean()))
            record("train/clip_fraction", float(clip_fraction.mean()))
            record("train/loss", float(pg_loss[-1]))
            record("train/explained_variance", explained_variance(values, returns))
            record("train/n_updates", self._n_updates, exclude="tensorboard")
            record("train/clip_range", clip_range)

    _SCANNED_PPO = _ScannedPPO
    return _SCANNED_PPO


_SCANNED_PPO = None
