"""The methods (a table's rows), the ``--set`` fields each stage reads, and the names
of rows, stages and tables."""

from __future__ import annotations

import json

from gym_trairl.irl.config import (
    parse_config_overrides,
)

#: Reward learners: preset fields each changes (TraIRL is the preset itself); ``trainer``
#: names a baseline's trainer (``gym_trairl.baselines.REWARD_LEARNERS``), the learners and
#: budget staying the preset's.
METHODS: dict[str, dict] = {
    "TraIRL": {},
    "f-IRL (ground)": {"abstraction": "none"},
    "AIRL-ME": {"trainer": "airl-me"},
    "AIRL (abstraction)": {"trainer": "airl-abstraction"},
    "SFM (abstraction)": {"trainer": "sfm-abstraction"},
    "RIME": {"trainer": "rime"},
    "I2L": {"trainer": "i2l"},
    # Cross-domain (suites with a source_model_suite): one-shot adaptation of the source
    # domain's reward, with and without the cycle loss.
    "One-shot (TraIRL)": {"trainer": "one-shot"},
    "One-shot (no cycle)": {"trainer": "one-shot", "cycle_weight": 0.0},
    "Zero-shot (TraIRL)": {"trainer": "zero-shot"},
    # A longer adaptation (docs/guide.md, "Another domain").
    "One-shot (250 iterations)": {"trainer": "one-shot", "iterations": 250},
    # The comparison the paper makes, at the same length.
    "One-shot (250 iterations, no cycle)": {
        "trainer": "one-shot",
        "iterations": 250,
        "cycle_weight": 0.0,
    },
    # Zero-shot at the same length.
    "Zero-shot (250 iterations)": {"trainer": "zero-shot", "iterations": 250},
    # A larger lambda_WGAN in the adaptation (the paper gives no value; 1 above; measured in
    # docs/guide.md, "Another domain").
    "One-shot (250 iterations, lambda_WGAN 10)": {
        "trainer": "one-shot",
        "iterations": 250,
        "adaptation_wgan_weight": 10.0,
    },
    # The appendix's ablations ("Ablation study") and sweeps ("Hyperparameter sensitivity"):
    # TraIRL with one term removed or one coefficient changed (the preset's value is the
    # TraIRL row itself: lambda_D 0.1, lambda_GP 10). Under ``cpu`` "no encoder WGAN" is the
    # preset itself (its encoder_wgan_weight is 0).
    "TraIRL (no L_VAE)": {"use_vae_loss": False},
    "TraIRL (no L_WGAN)": {"wgan_weight": 0.0},  # the critic gets no signal, nor the reward
    "TraIRL (no L_F)": {"reward_weight": 0.0},  # the reward is never updated
    "TraIRL (no background)": {"background_share": 0.0},
    "TraIRL (no encoder WGAN)": {"use_encoder_wgan": False},  # last: under cpu, TraIRL's recipe
    **{f"TraIRL (lambda_D {v})": {"kl_weight": v} for v in (0.05, 0.25, 0.5)},
    **{f"TraIRL (lambda_GP {v})": {"gradient_penalty": float(v)} for v in (1, 100)},
}

#: Named groups of methods for ``--methods``: the ablation table and the two sweeps.
METHOD_GROUPS: dict[str, tuple[str, ...]] = {
    "ablations": tuple(m for m in METHODS if m.startswith("TraIRL (no ")),
    "lambda_D": tuple(m for m in METHODS if m.startswith("TraIRL (lambda_D")),
    "lambda_GP": tuple(m for m in METHODS if m.startswith("TraIRL (lambda_GP")),
    "backbones": ("AIRL (abstraction)", "SFM (abstraction)"),
}

#: The config fields that the oracle, which learns from the true reward, depends on.
LEARNER_FIELDS = (
    "learner",
    "learner_backend",
    "learner_activation",
    "learner_log_std_init",
    "learner_ortho_init",
    "learner_steps_per_iteration",
    "learner_rollout_steps",
    "learner_net_arch",
    "learner_kwargs",
    "learner_normalize_observations",
    "learner_normalize_reward",
    "transfer_steps",
    "transfer_keep_best_every",
    "learner_termination",
    "eval_episodes",
)


#: The fields of :data:`LEARNER_FIELDS` that configure the RL learner itself (not the
#: transfer's budget or evaluation): with ``--transfer-learner preset`` they hold for the
#: source learners alone.
SOURCE_LEARNER_FIELDS = tuple(
    f
    for f in LEARNER_FIELDS
    if f not in ("transfer_steps", "transfer_keep_best_every", "eval_episodes")
)


#: Fields of the source learners' use of the demonstrations, which no transfer has.
DEMONSTRATION_FIELDS = ("learner_demo_reset", "learner_bc_steps")


def transfer_overrides(overrides: dict, transfer_learner: str) -> dict:
    """The ``--set`` fields a transfer or oracle stage reads: all of them (``"recipe"``), or
    all but :data:`SOURCE_LEARNER_FIELDS` (``"preset"``: the target learner is the preset's,
    so the untagged oracle stages serve, while the recipe's learner trains the sources)."""
    if transfer_learner not in ("recipe", "preset"):
        raise ValueError(f"transfer_learner must be 'recipe' or 'preset', got {transfer_learner!r}")
    # A target has no demonstrations: their use in the source learners never reaches it.
    overrides = {k: v for k, v in overrides.items() if k not in DEMONSTRATION_FIELDS}
    if transfer_learner == "recipe":
        return dict(overrides)
    return {k: v for k, v in overrides.items() if k not in SOURCE_LEARNER_FIELDS}


def expand_methods(names) -> list[str]:
    """Method names with each group of :data:`METHOD_GROUPS` replaced by its methods."""
    return [m for n in names for m in METHOD_GROUPS.get(n, (n,))]


def table_name(suite_name: str, tag, preset: str) -> str:
    """The results' file stem of a suite and ``--tag``: one table holds all their rows."""
    return f"{suite_name}_transfer" + (f"-{tag}" if tag else "") + f"_{preset}"


def slug(name: str) -> str:
    """A row's name in file names: ``"One-shot (250 iterations, lambda_WGAN 10)"`` ->
    ``"one-shot-250iterations-lambda_wgan10"``."""
    return name.lower().replace(", ", "-").replace(" ", "").replace("(", "-").replace(")", "")


#: Rows whose recipe is TraIRL's under this invocation's preset and ``--set`` (filled by
#: :func:`plan`): their stages are TraIRL's, not trained again.
SAME_AS_TRAIRL: set[str] = set()


def stage_slug(method: str) -> str:
    """The slug of the stages that serve ``method``'s row (TraIRL's for a row with its
    recipe, :data:`SAME_AS_TRAIRL`)."""
    return slug("TraIRL" if method in SAME_AS_TRAIRL else method)


def _effective_recipe(config) -> dict:
    """A config's training fields with switches that do nothing set alike: the encoder's
    WGAN term is off whether ``use_encoder_wgan`` is False or its weight is 0."""
    d = config.to_dict()
    off = not d["use_encoder_wgan"] or d["encoder_wgan_weight"] == 0
    d["use_encoder_wgan"], d["encoder_wgan_weight"] = (
        (False, 0.0) if off else (True, d["encoder_wgan_weight"])
    )
    return {k: v for k, v in d.items() if k != "name"}


def same_recipe_as_trairl(method: str, preset: str, overrides: dict) -> bool:
    """Whether ``method`` (a ``TraIRL (...)`` row) trains exactly TraIRL's reward under
    ``preset`` and ``overrides`` (under ``cpu`` "TraIRL (no encoder WGAN)" does: its
    encoder_wgan_weight is 0)."""
    m_over = METHODS[method]
    if method == "TraIRL" or "trainer" in m_over or not method.startswith("TraIRL"):
        return False
    ours = preset_config(preset, {**overrides, **m_over})
    return _effective_recipe(ours) == _effective_recipe(preset_config(preset, overrides))


def short(env_id: str) -> str:
    return env_id.removeprefix("TraIRL").rsplit("-v", 1)[0]


def preset_config(preset: str, overrides: dict):
    from gym_trairl.irl import get_config

    return get_config(preset, **overrides)


#: Method fields that are a trainer's options, not config fields (one-shot transfer's).
#: ``adaptation_wgan_weight`` is the one-shot encoder's lambda_WGAN (``OneShotTrainer``'s
#: ``wgan_weight``; the config's own ``wgan_weight`` is the source critic's).
TRAINER_OPTIONS = (
    "source_model",
    "cycle_weight",
    "adaptation_wgan_weight",
    "relabel",
    "baseline_log_std_init",  # AIRL-ME's and I2L's own learners (baselines.trainer_for)
    "airl_discriminator_steps",  # AIRL-ME's discriminator updates per iteration
    "airl_gradient_penalty",  # AIRL-ME's discriminator gradient penalty (R1)
    "airl_penalty_at",  # where: "expert" (R1) or "interpolates" (WGAN-GP, as DAC)
    "i2l_authors_iterations",  # I2L's update counts scaled to the authors' (I2LConfig)
)


def config_fields(row: dict) -> dict:
    """A method row's config fields: its fields less the trainer's name and options."""
    return {k: v for k, v in row.items() if k not in ("trainer", *TRAINER_OPTIONS)}


def parse_set(items: list[str] | None) -> dict:
    """``--set`` items as config fields (``gym_trairl.irl.config.parse_config_overrides``)."""
    try:
        return parse_config_overrides(items, extra_fields=("trainer", *TRAINER_OPTIONS))
    except ValueError as err:
        raise SystemExit(f"--set: {err}") from None


def learner_settings(config, target: str) -> dict:
    """``config``'s ``LEARNER_FIELDS`` in ``target``'s domain, as its stage file holds them."""
    values = config.for_task(target).to_dict()
    return json.loads(json.dumps({k: values[k] for k in LEARNER_FIELDS}))
