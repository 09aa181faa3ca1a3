"""A learned reward ``r(s') = R_theta(mu_phi(normalize(s')))`` evaluated with numpy alone.

:class:`RewardModel` holds a reward file's network and scores observations with numpy, or
with the compiled kernel (``_reward_kernel.c``) where it is built: applying a reward never
imports torch and never executes anything stored in the file.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gym_trairl.rewards.file_format import (
    REWARD_FORMAT,
    REWARD_FORMAT_VERSION,
    check_config,
    expected_tensor_shapes,
    read_reward_file,
    reward_heads,
    write_reward_file,
)

try:  # the optional compiled forward pass (_reward_kernel.c, next to this module)
    from gym_trairl.rewards import _reward_kernel
except ImportError:  # not built (no C compiler at install time): numpy does the same
    _reward_kernel = None


class RewardModel:
    """A learned TraIRL reward, evaluated with numpy (or its compiled twin, see ``backend``).

    ``model(observations)`` returns ``R_theta(mu_phi(normalize(s)))`` for a batch ``(n, d)``
    (an array ``(n,)``) or one observation ``(d,)`` (a float). A file without an encoder
    (``config["encoder"] is None``) is a ground-state reward ``R_theta(normalize(s))``, as
    learned by f-IRL (``--abstraction none``).

    A model keeps work arrays between calls, so one instance must not be called from two
    threads at once (vector envs in subprocesses each load their own). It pickles and
    copies as its tensors and config (``copy.deepcopy``, ``SubprocVecEnv``'s env factories):
    the copy compiles its own kernel and work arrays.

    Args:
        tensors: name -> array, exactly :func:`expected_tensor_shapes` (``config``).
        config: the network description stored in the file (see ``docs/reward_file.md``).
        where: a label for error messages (e.g. the file path).

    Raises:
        ValueError: a tensor is missing, extra, misshapen, not float32/float64 or not finite.
    """

    def __init__(self, tensors: dict[str, np.ndarray], config: dict, where: str = "reward"):
        check_config(config, where)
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
        if "support.scale" in tensors and (
            np.any(tensors["support.scale"] <= 0)
            or np.any(tensors["support.low"] > tensors["support.high"])
        ):
            raise ValueError(f"{where}: support.scale must be positive and support.low <= high")
        self._where = where
        self.config = json.loads(json.dumps(config))
        self.tensors = {k: np.array(v, dtype=np.float64) for k, v in tensors.items()}
        self._compile()

    def __reduce__(self):
        # The compiled kernel and the work arrays are not picklable; rebuild them.
        return (type(self), (self.tensors, self.config, self._where))

    # -- properties ------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return int(self.config["observation_size"])

    @property
    def latent_size(self) -> int:
        return int(self.config["latent_size"])

    @property
    def has_encoder(self) -> bool:
        return self.config["encoder"] is not None

    @property
    def source_env_ids(self) -> list[str]:
        return list(self.config.get("source_env_ids", []))

    @property
    def expert_sample(self) -> dict[str, dict[str, np.ndarray]] | None:
        """The source experts' states stored with the reward (format 4; None when absent):
        task ID -> ``{"abstract": (n, k) mu_phi(s), "reward": (n,) r(s)}``."""
        sample = self.config.get("expert_sample")
        if sample is None:
            return None
        k = sample["per_task"]
        z, r = self.tensors["expert_sample.abstract"], self.tensors["expert_sample.reward"]
        return {
            task: {"abstract": z[i * k : (i + 1) * k], "reward": r[i * k : (i + 1) * k]}
            for i, task in enumerate(sample["tasks"])
        }

    def with_expert_sample(
        self, states: Mapping[str, np.ndarray], per_task: int | None = 256, seed: int = 0
    ) -> RewardModel:
        """This reward with ``per_task`` of each task's expert states stored beside it, as
        their abstract states and rewards (never the observations themselves), so that
        ``trairl check`` can compare a target's reachable states with the experts'.

        Args:
            states: task ID -> ``(n, d)`` expert states, ``n >= per_task``.
            per_task: rows kept per task, drawn without replacement (at most the fewest
                states of any task; None: that many).
            seed: the draw's seed.
        """
        if not states:
            raise ValueError("with_expert_sample needs the states of at least one task")
        fewest = min(len(x) for x in states.values())
        per_task = fewest if per_task is None else min(per_task, fewest)
        rng = np.random.default_rng(seed)
        abstract, rewards = [], []
        for task, x in states.items():
            x = np.asarray(x, dtype=np.float64)
            if x.ndim != 2 or x.shape[1] != self.observation_size or len(x) < 1:
                raise ValueError(
                    f"expert states of {task} should have shape (n >= 1, "
                    f"{self.observation_size}), found {x.shape}"
                )
            picked = x[np.sort(rng.choice(len(x), size=per_task, replace=False))]
            abstract.append(self.abstract_state(picked))
            rewards.append(np.asarray(self(picked), dtype=np.float64))
        config = {**self.config, "expert_sample": {"tasks": list(states), "per_task": per_task}}
        tensors = {k: v for k, v in self.tensors.items() if not k.startswith("expert_sample.")}
        tensors["expert_sample.abstract"] = np.concatenate(abstract)
        tensors["expert_sample.reward"] = np.concatenate(rewards)
        return RewardModel(tensors, config, where=self._where)

    # -- evaluation ------------------------------------------------------------------------
    def _augmented(self, prefix: str, scale: float = 1.0) -> np.ndarray:
        """Layer ``prefix`` as one ``[x, 1] @ A`` matrix: weights transposed, bias last."""
        t = self.tensors
        return scale * np.vstack([t[f"{prefix}.weight"].T, t[f"{prefix}.bias"][None, :]])

    def _compile(self) -> None:
        """Fold normalization, biases and the linear mean head into few matrices.

        Every layer becomes one ``[x, 1] @ A`` product (the bias is A's last row). The input
        layer (the GLU, or the reward's first layer for a ground-state reward) folds in the
        observation normalization and gets one extra column of ones whose output, the sum
        of the observation, reveals a non-finite input at no extra cost. The GLU's sigmoid
        is ``0.5 * (tanh(u / 2) + 1)`` with the halves folded into its weights, and the
        linear mean head mu is folded into the reward's first layer.
        """
        t, n = self.tensors, self.observation_size
        mean = t.get("obs_norm.mean", np.zeros(n))
        inv_std = 1.0 / t.get("obs_norm.std", np.ones(n))
        self._norm = (mean, inv_std)
        augmented = self._augmented

        def input_layer(prefixes: list[str], scale: float) -> np.ndarray:
            cols = []
            for prefix in prefixes:
                w = t[f"{prefix}.weight"].T * inv_std[:, None]
                b = t[f"{prefix}.bias"] - mean @ w
                cols.append(scale * np.vstack([w, b[None, :]]))
            sums = np.vstack([np.ones((n, 1)), np.zeros((1, 1))])
            return np.hstack([*cols, sums])

        rew_hidden = len(self.config["reward"]["hidden_sizes"])
        reward_layers = [augmented(f"reward.hidden.{i}") for i in range(rew_hidden)]
        reward_layers.append(augmented("reward.out"))
        if self.has_encoder:
            self._glu_size = t["encoder.glu.gate.weight"].shape[0]
            self._input = input_layer(["encoder.glu.gate", "encoder.glu.linear"], 0.5)
            enc_hidden = len(self.config["encoder"]["hidden_sizes"])
            self._encoder_layers = [augmented(f"encoder.hidden.{i}") for i in range(enc_hidden)]
            mu = augmented("encoder.mean")
            self._mean_head = mu
            # mu is linear: [h, 1] @ mu @ A[:-1] + A[-1] = [h, 1] @ F with the bias carried.
            carry_bias = np.zeros((mu.shape[0], 1))
            carry_bias[-1] = 1.0
            reward_layers[0] = mu @ reward_layers[0][:-1] + carry_bias * reward_layers[0][-1]
            self._input_width = self._glu_size
        else:
            # Ground-state reward: the reward's first layer reads the normalized observation.
            self._glu_size = 0
            first = reward_layers.pop(0)
            w = first[:-1] * inv_std[:, None]
            b = first[-1] - mean @ w
            self._input = np.hstack(
                [np.vstack([w, b[None, :]]), np.vstack([np.ones((n, 1)), np.zeros((1, 1))])]
            )
            self._encoder_layers = []
            self._mean_head = None
            self._input_width = self._input.shape[1] - 1
            if not reward_layers:  # no hidden layer: the input layer is the output
                raise ValueError("a ground-state reward needs at least one hidden layer")
        self._reward_tanh_layers = reward_layers[:-1]
        self._heads = reward_heads(self.config)
        # One head: a vector (one float per observation); several: a matrix whose columns
        # are the heads, combined by their minimum.
        self._reward_out = reward_layers[-1][:, 0] if self._heads == 1 else reward_layers[-1]
        self._tanh_layers = [*self._encoder_layers, *self._reward_tanh_layers]
        out = self.config["reward"]
        self._output = out["output"]
        self._clip = float(out.get("clip") or 0.0)
        # Work arrays whose last entry (column) stays 1: the bias input of the next layer.
        self._widths = [self._input_width] + [a.shape[1] for a in self._tanh_layers]
        self._single = self._make_buffers(None)
        self._batch_cache: dict[int, tuple] = {}
        support = self.config.get("support")
        self._support = None
        if support is not None:
            self._support = (
                t["support.low"],
                t["support.high"],
                1.0 / t["support.scale"],
                float(support["weight"]),
            )
        self._kernel = None
        # The kernel computes one head with the tanh, clip or identity output.
        kernel_fits = self._heads == 1 and self._output != "softplus"
        if (
            kernel_fits
            and _reward_kernel is not None
            and os.environ.get("GYM_TRAIRL_REWARD_BACKEND") != "numpy"
        ):
            self._kernel = self._make_kernel()

    def _make_kernel(self):
        """The compiled kernel's float32 matrices (see its header).

        The same chain as numpy's, except that the observation normalization is not folded
        into the input layer: the kernel normalizes in float64 and then rounds, so a large
        mean / std ratio cannot cost it float32 digits.
        """
        augmented = self._augmented
        if self.has_encoder:
            # sigmoid(u) v = (tanh(u / 2) + 1) (v / 2): both halves scaled, as in _compile.
            first = np.hstack(
                [augmented("encoder.glu.gate", 0.5), augmented("encoder.glu.linear", 0.5)]
            )
            width = self._glu_size
        else:
            first = augmented("reward.hidden.0")
            width = first.shape[1]
        packed = [first, *self._tanh_layers, self._reward_out]
        params = np.concatenate([np.asarray(a, dtype=np.float32).ravel() for a in packed])
        norm = np.ascontiguousarray(np.concatenate(self._norm), dtype=np.float64)
        layers = tuple((a.shape[0] - 1, a.shape[1]) for a in self._tanh_layers)
        mode = {"identity": 0, "tanh": 1, "clip": 2}[self._output]
        return _reward_kernel.Kernel(
            params,
            norm,
            self.observation_size,
            int(self.has_encoder),
            width,
            layers,
            mode,
            self._clip,
        )

    @property
    def backend(self) -> str:
        """``"c"`` (the compiled kernel) or ``"numpy"``; both give the same rewards.

        Set the environment variable ``GYM_TRAIRL_REWARD_BACKEND=numpy`` before loading a
        reward to use numpy even where the kernel is built. A reward with several heads
        (``reward.heads``) or the softplus output always uses numpy.
        """
        return "numpy" if self._kernel is None else "c"

    def _make_buffers(self, n: int | None) -> tuple:
        lead = () if n is None else (n,)
        x = np.ones((*lead, self.observation_size + 1))
        z = np.empty((*lead, self._input.shape[1]))
        h = [np.ones((*lead, w + 1)) for w in self._widths]
        chain = [
            (layer, src, dst[..., :-1])
            for layer, src, dst in zip(self._tanh_layers, h[:-1], h[1:], strict=True)
        ]
        return x, z, h, chain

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
        if self._heads > 1:
            r = r.min(axis=-1)
        if self._output == "tanh":
            return np.tanh(r)
        if self._output == "clip":
            return np.clip(r, -self._clip, self._clip)
        if self._output == "softplus":
            return np.logaddexp(0.0, r)
        return r

    def _forward(self, obs: np.ndarray, buffers: tuple, upto: int | None = None) -> np.ndarray:
        """Run the layers on ``obs`` into ``buffers``; return the last hidden activations."""
        x, z, h, chain = buffers
        x[..., :-1] = obs
        np.matmul(x, self._input, out=z)
        # The last column is each observation's sum: finite iff the observation is.
        if not (math.isfinite(z[-1]) if z.ndim == 1 else np.isfinite(z[:, -1]).all()):
            raise self._non_finite(obs)
        g = self._glu_size
        if g:
            gate = z[..., :g]
            np.tanh(gate, out=gate)
            np.add(gate, 1.0, out=gate)
            np.multiply(gate, z[..., g : 2 * g], out=h[0][..., :-1])
        else:
            np.tanh(z[..., :-1], out=h[0][..., :-1])
        for layer, src, dst in chain[:upto]:
            np.tanh(src @ layer, out=dst)
        return h[len(chain) if upto is None else upto]

    @property
    def has_support_penalty(self) -> bool:
        """Whether the reward subtracts a penalty outside the experts' states (``support``)."""
        return self._support is not None

    def support_penalty(self, observations: np.ndarray) -> np.ndarray | float:
        """``weight * sum_d max(low_d - s_d, s_d - high_d, 0) / scale_d``: how far outside
        the box of the source experts' states (widened by a margin) an observation lies;
        0 inside it, and 0 for a reward without ``support``."""
        x = np.asarray(observations, dtype=np.float64)
        self._check_shape(x)
        if self._support is None:
            return 0.0 if x.ndim == 1 else np.zeros(len(x))
        low, high, inv_scale, weight = self._support
        out = weight * ((np.maximum(low - x, 0.0) + np.maximum(x - high, 0.0)) @ inv_scale)
        return float(out) if x.ndim == 1 else out

    def score_one(self, obs: np.ndarray) -> float:
        """The reward of one observation ``(observation_size,)``: a single env's hot path.

        Unlike calling the model, the shape is not checked (a wrapper checks the
        observation space once, at construction); a non-finite observation still raises
        ``ValueError``. Preallocated work arrays, one float out.
        """
        r = self._score_net(obs)
        if self._support is not None:
            low, high, inv_scale, weight = self._support
            r -= weight * float(
                (np.maximum(low - obs, 0.0) + np.maximum(obs - high, 0.0)) @ inv_scale
            )
        return r

    def _score_net(self, obs: np.ndarray) -> float:
        """R_theta(mu_phi(normalize(s))) of one observation, without the support penalty."""
        if self._kernel is not None:
            try:
                r = self._kernel.score(obs)
            except (TypeError, ValueError, BufferError):  # not a contiguous float64 array
                r = self._kernel.score(np.ascontiguousarray(obs, dtype=np.float64))
            if r is None:  # the kernel's sign of a non-finite observation
                raise self._non_finite(obs)
            return r
        v = self._forward(obs, self._single) @ self._reward_out
        r = float(v) if self._heads == 1 else float(v.min())
        # Python's math on a float: numpy's ufuncs on a scalar cost microseconds here.
        if self._output == "tanh":
            return math.tanh(r)
        if self._output == "clip":
            return min(max(r, -self._clip), self._clip)
        if self._output == "softplus":
            return max(r, 0.0) + math.log1p(math.exp(-abs(r)))
        return r

    def _buffers_for(self, n: int) -> tuple:
        bufs = self._batch_cache.get(n)
        if bufs is None:
            if len(self._batch_cache) >= 4:
                self._batch_cache.clear()
            bufs = self._batch_cache[n] = self._make_buffers(n)
        return bufs

    def __call__(self, observations: np.ndarray) -> np.ndarray | float:
        """Reward of one observation ``(d,)`` (a float) or of a batch ``(n, d)`` (an array)."""
        x = np.asarray(observations)
        self._check_shape(x)
        if x.ndim == 1:
            return self.score_one(x)
        return self.score_batch(x)

    def score_batch(self, x: np.ndarray) -> np.ndarray:
        """The rewards of a batch ``(n, observation_size)``: a vector env's hot path.

        The shape is not checked (as for :meth:`score_one`); a new array comes back.
        """
        out = self._score_net_batch(x)
        if self._support is not None:
            low, high, inv_scale, weight = self._support
            out -= weight * ((np.maximum(low - x, 0.0) + np.maximum(x - high, 0.0)) @ inv_scale)
        return out

    def _score_net_batch(self, x: np.ndarray) -> np.ndarray:
        """The network's rewards of a batch, without the support penalty."""
        if self._kernel is not None:
            if x.dtype != np.float64 or not x.flags.c_contiguous:
                x = np.ascontiguousarray(x, dtype=np.float64)
            out = np.empty(x.shape[0])
            if self._kernel.score_batch(x, out) >= 0:
                raise self._non_finite(x)
            return out
        return self._output_of(self._forward(x, self._buffers_for(x.shape[0])) @ self._reward_out)

    def next_step_mask(
        self,
        rewards: np.ndarray,
        resetting: np.ndarray,
        terminations: np.ndarray,
        truncations: np.ndarray,
    ) -> bool:
        """The bookkeeping of a vector env in ``NEXT_STEP`` autoreset mode, after scoring.

        The sub-envs in ``resetting`` were only reset by this step: their ``rewards`` are
        set to 0 (in place). Then ``resetting`` becomes (in place) the sub-envs that end
        now, which the next step resets. Returns whether any does. Compiled with the
        kernel, numpy otherwise (also for non-bool flags).
        """
        if self._kernel is not None:
            try:
                return _reward_kernel.next_step_mask(rewards, resetting, terminations, truncations)
            except (TypeError, ValueError, BufferError):  # not float64 / bool arrays
                pass
        if np.count_nonzero(resetting):
            rewards[resetting] = 0.0
        np.logical_or(terminations, truncations, out=resetting)
        return np.count_nonzero(resetting) > 0

    def abstract_state(self, observations: np.ndarray) -> np.ndarray:
        """The abstract state ``mu_phi(s)``, shape ``(..., latent_size)``.

        For a ground-state reward this is the normalized observation.
        """
        x = np.asarray(observations, dtype=np.float64)
        self._check_shape(x)
        if not self.has_encoder:
            mean, inv_std = self._norm
            return (x - mean) * inv_std
        x2 = np.atleast_2d(x)
        last = self._forward(x2, self._buffers_for(x2.shape[0]), len(self._encoder_layers))
        z = last @ self._mean_head
        return z[0] if x.ndim == 1 else z

    # -- files -----------------------------------------------------------------------------
    def metadata(self) -> dict[str, str]:
        """The safetensors metadata this reward's file holds."""
        return {
            "format": REWARD_FORMAT,
            "format_version": str(REWARD_FORMAT_VERSION),
            "config": json.dumps(self.config, sort_keys=True),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the reward file atomically (temporary file, then rename)."""
        return write_reward_file(path, self.tensors, self.config)

    @classmethod
    def load(cls, path: str | os.PathLike) -> RewardModel:
        """Read and validate a reward file; never executes anything from it.

        Raises:
            FileNotFoundError: no such file.
            ValueError: not safetensors, truncated, wrong format or version, tensors that do
                not match the stored config, or non-finite weights.
        """
        tensors, config = read_reward_file(path)
        return cls(tensors, config, where=str(path))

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
