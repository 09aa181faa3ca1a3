"""Expert training presets, each value defined once.

* ``paper``: the paper's SAC (appendix table "Hyperparameter setting of SAC": learning rate
  3e-4, gamma 0.99, batch 1024, net [400, 300], buffer 1e6, action noise N(0, 0.2), the rest
  SB3's defaults). The paper trains "until convergence"; we name 1M steps. About 19 env
  steps/s on a 2-core CPU, so about 15 hours per expert.
* ``cpu``: PPO with rl-zoo's tuned HalfCheetah settings and VecNormalize, a deviation from
  the paper chosen for CPU budgets. The same settings serve every domain; on Ant they are
  hit or miss (docs/locomotion_experts.md).
* ``cpu-sac``: SB3's default SAC (256x256, batch 256) with rl-zoo's 10k warm-up steps:
  slower than PPO, but it reaches higher returns where PPO plateaus (the disabled-leg tasks,
  some assistive ones); ``normalize_observations=True`` (an override) helps it on some tasks
  and not on others (docs/assistive_experts.md, docs/locomotion_experts.md).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
from dataclasses import dataclass, field

#: The paper's SAC (appendix table "Hyperparameter setting of SAC"); TraIRL's learners use
#: the same settings (appendix: "the SAC in TraIRL adopts the same hyperparameters").
PAPER_SAC: dict = {
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "batch_size": 1024,
    "buffer_size": 1_000_000,
}
PAPER_SAC_NET_ARCH = (400, 300)
PAPER_SAC_ACTION_NOISE = 0.2

#: rl-zoo's tuned HalfCheetah PPO (used with VecNormalize and a [256, 256] ReLU policy).
RL_ZOO_HALFCHEETAH_PPO: dict = {
    "n_steps": 512,
    "batch_size": 64,
    "gamma": 0.98,
    "learning_rate": 2.0633e-05,
    "ent_coef": 0.000401762,
    "clip_range": 0.1,
    "n_epochs": 20,
    "gae_lambda": 0.92,
    "max_grad_norm": 0.8,
    "vf_coef": 0.58096,
}


@dataclass(frozen=True)
class ExpertPreset:
    """How to train one expert with Stable-Baselines3.

    Attributes:
        name: preset name.
        algorithm: ``"PPO"`` or ``"SAC"``.
        total_timesteps: env steps per domain (``"HalfCheetah"``, ``"Ant"``, ``"Assistive"``).
        n_envs: parallel environments (``DummyVecEnv``).
        normalize_observations: wrap in ``VecNormalize`` (observations only; rewards are
            normalized for PPO's value targets but the exported policy needs only the
            observation statistics).
        hyperparameters: keyword arguments of the SB3 algorithm.
        net_arch: hidden layer sizes of actor and critic.
        activation: ``"tanh"`` or ``"relu"``.
        action_noise_std: std of Gaussian action noise (SAC only; ``None`` for none).
        log_std_init: initial log std of PPO's Gaussian policy (``None``: SB3's default).
        backend: ``"sb3"`` (Stable-Baselines3, torch) or ``"sbx"`` (SBX, the same SAC in
            JAX: on Ant 93 env steps/s against SB3's 48 here, benchmarks/results/
            learner_speed.md). SAC only: the experts' PPO is SB3's.
    """

    name: str
    algorithm: str
    total_timesteps: dict[str, int]
    n_envs: int = 1
    normalize_observations: bool = False
    hyperparameters: dict = field(default_factory=dict)
    net_arch: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    action_noise_std: float | None = None
    log_std_init: float | None = None
    backend: str = "sb3"


EXPERT_PRESETS: dict[str, ExpertPreset] = {
    "paper": ExpertPreset(
        name="paper",
        algorithm="SAC",
        total_timesteps={"HalfCheetah": 1_000_000, "Ant": 1_000_000, "Assistive": 1_000_000},
        hyperparameters=PAPER_SAC,
        net_arch=PAPER_SAC_NET_ARCH,
        activation="relu",
        action_noise_std=PAPER_SAC_ACTION_NOISE,
    ),
    "cpu": ExpertPreset(
        name="cpu",
        algorithm="PPO",
        # Assistive: 600k steps reached the goal in 100% of 25 episodes for Feeding-Tremor
        # and Drinking-Static (300k: Feeding-Static 92%, ScratchItch-Static 0%). Some
        # scratch-itch and drinking tasks need more (ScratchItch-StaticWristDisabled: 20% at
        # 600k, 92% at 1.2M with --timesteps 1200000); docs/assistive_experts.md lists each.
        total_timesteps={"HalfCheetah": 1_000_000, "Ant": 1_000_000, "Assistive": 600_000},
        n_envs=1,
        normalize_observations=True,
        hyperparameters=RL_ZOO_HALFCHEETAH_PPO,
        net_arch=(256, 256),
        activation="relu",
        log_std_init=-2.0,
    ),
    "cpu-sac": ExpertPreset(
        name="cpu-sac",
        algorithm="SAC",
        total_timesteps={"HalfCheetah": 600_000, "Ant": 600_000, "Assistive": 300_000},
        hyperparameters={"learning_starts": 10_000},
        net_arch=(256, 256),
        activation="relu",
    ),
}


#: The env-ID prefixes of each domain.
DOMAIN_PREFIXES = {
    "HalfCheetah": ("TraIRLHalfCheetah-",),
    "Ant": ("TraIRLAnt-",),
    "Assistive": ("TraIRLFeeding-", "TraIRLScratchItch-", "TraIRLDrinking-"),
}


def domain_of(env_id: str) -> str:
    """``"HalfCheetah"``, ``"Ant"`` or ``"Assistive"`` for a TraIRL env ID."""
    for domain, prefixes in DOMAIN_PREFIXES.items():
        if env_id.startswith(prefixes):
            return domain
    raise ValueError(
        "expected a TraIRLHalfCheetah-*, TraIRLAnt-*, TraIRLFeeding-*, TraIRLScratchItch-* "
        f"or TraIRLDrinking-* env ID, got {env_id!r}"
    )


def get_preset(name: str) -> ExpertPreset:
    """Look up a preset by name, with a clear error for unknown names."""
    if name not in EXPERT_PRESETS:
        raise ValueError(f"unknown expert preset {name!r}; expected one of {list(EXPERT_PRESETS)}")
    return EXPERT_PRESETS[name]


#: Keyword arguments of the SB3 algorithms that a preset sets itself or that are not
#: hyperparameters; an override may not name them.
_NOT_OVERRIDABLE = {
    "policy",
    "env",
    "seed",
    "policy_kwargs",
    "action_noise",
    "device",
    "verbose",
    "tensorboard_log",  # the trainer configures its own CSV and TensorBoard logger
}


def _algorithm_keywords(algorithm: str) -> set[str]:
    from stable_baselines3 import PPO, SAC

    cls = {"PPO": PPO, "SAC": SAC}[algorithm]
    params = inspect.signature(cls.__init__).parameters
    return {k for k in params if k != "self" and not k.startswith("_")} - _NOT_OVERRIDABLE


#: Preset fields that an override may replace besides the SB3 arguments, each with a check
#: of its value and what that check expects.
_FIELD_CHECKS = {
    "n_envs": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1, "an int >= 1"),
    "normalize_observations": (lambda v: isinstance(v, bool), "True or False"),
    "net_arch": (
        lambda v: (
            isinstance(v, (tuple, list))
            and len(v) > 0
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in v)
        ),
        "a tuple of layer sizes such as (256, 256)",
    ),
    "activation": (lambda v: v in ("tanh", "relu"), "'tanh' or 'relu'"),
    "backend": (lambda v: v in ("sb3", "sbx"), "'sb3' or 'sbx'"),
}


def with_overrides(preset: ExpertPreset, overrides: dict | None) -> ExpertPreset:
    """``preset`` with some settings replaced (a documented deviation).

    Args:
        preset: the preset to start from.
        overrides: SB3 keyword arguments of the preset's algorithm (``{"learning_rate":
            1e-4}``) or preset fields (``n_envs``, ``normalize_observations``, ``net_arch``,
            ``activation``, ``backend``); ``None`` or ``{}`` returns ``preset`` itself.

    Raises:
        ValueError: for a name that is neither, or a preset field given a wrong value.
    """
    if not overrides:
        return preset
    allowed = _algorithm_keywords(preset.algorithm)
    unknown = sorted(set(overrides) - allowed - set(_FIELD_CHECKS))
    if unknown:
        raise ValueError(
            f"preset {preset.name!r} ({preset.algorithm}): cannot override {unknown}; "
            f"expected preset fields {sorted(_FIELD_CHECKS)} or hyperparameters of "
            f"{preset.algorithm}: {sorted(allowed)}"
        )
    fields = {}
    for key in sorted(set(overrides) & set(_FIELD_CHECKS)):
        check, expected = _FIELD_CHECKS[key]
        if not check(overrides[key]):
            raise ValueError(f"override {key}: expected {expected}, got {overrides[key]!r}")
        fields[key] = tuple(overrides[key]) if key == "net_arch" else overrides[key]
    if fields.get("backend") == "sbx" and preset.algorithm != "SAC":
        raise ValueError(
            f"override backend='sbx': SBX trains the SAC experts only, and preset "
            f"{preset.name!r} is {preset.algorithm}; use a SAC preset (cpu-sac, paper)"
        )
    sb3 = {k: v for k, v in overrides.items() if k not in _FIELD_CHECKS}
    return dataclasses.replace(preset, hyperparameters={**preset.hyperparameters, **sb3}, **fields)


def parse_overrides(items: list[str] | None) -> dict:
    """``["learning_rate=1e-4", "n_epochs=10"]`` -> ``{"learning_rate": 0.0001, "n_epochs": 10}``.

    Values are Python literals (numbers, booleans, quoted strings, tuples); a value that is not
    one is kept as a string (``ent_coef=auto``).
    """
    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key or not raw:
            raise ValueError(
                f"expected a hyperparameter as KEY=VALUE (learning_rate=1e-4), got {item!r}"
            )
        out[key] = literal_value(raw)
    return out


def literal_value(raw: str):
    """``raw`` as a Python literal (``"1e-4"`` -> 0.0001, ``"(64, 64)"`` -> a tuple), or the
    string itself where it is not one (``"auto"``)."""
    try:
        return ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        return raw


def overrides_slug(overrides: dict | None) -> str:
    """A folder-name fragment for a run with overrides: ``"+learning_rate=0.0001"``."""
    text = "".join(f"+{k}={overrides[k]}" for k in sorted(overrides or {}))
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", text)
