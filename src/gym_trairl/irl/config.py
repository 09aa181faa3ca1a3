"""TraIRL configuration and its presets, each value defined once.

``paper`` is the paper's appendix table "Hyperparameter setting of TraIRL" with SAC learners
(table "Hyperparameter setting of SAC"). ``cpu`` fits a 2-core CPU (a training and a
transfer of tens of minutes each), and ``smoke`` runs in seconds for the tests. Every field
of ``cpu`` that differs from ``paper`` is listed in :data:`CPU_DEVIATIONS` with the reason.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

from gym_trairl.experts.presets import PAPER_SAC as PAPER_SAC_SETTINGS
from gym_trairl.experts.presets import PAPER_SAC_NET_ARCH, RL_ZOO_HALFCHEETAH_PPO

#: Episodes of a trained transfer policy (deterministic) whose mean return on the learner's
#: own reward ranks the candidates of ``TraIRLConfig.transfer_candidates``.
CANDIDATE_SELECTION_EPISODES = 5
#: Selection episode ``i`` of a transfer with seed ``s`` resets with seed ``this + s + i``:
#: disjoint from the evaluation episodes (``gym_trairl.evaluation.EVAL_SEED_OFFSET``).
CANDIDATE_SELECTION_SEED_OFFSET = 2_000_000
#: Candidate ``k`` of a transfer with seed ``s`` trains with seed ``s + k * this``.
CANDIDATE_SEED_STRIDE = 1000


@dataclass(frozen=True)
class TraIRLConfig:
    """Hyperparameters of Algorithm 1 (training) and Algorithm 2 (transfer).

    Each field has a one-line docstring; docs/configuration.md says what each does in full,
    and docs/training_notes.md what was measured. :func:`get_config` gives a preset with
    fields overridden; :meth:`for_task` applies a domain's ``domain_values``.
    """

    name: str = "custom"
    """the preset's name (recorded in every run)."""
    # networks
    latent_size: int | None = None
    """size of z; None: the paper's per domain (HalfCheetah 10, Ant 16)."""
    encoder_hidden: tuple[int, ...] = (32, 32, 32)
    """the encoder's Tanh layers after its GLU input layer."""
    decoder_hidden: tuple[int, ...] = (64, 64, 64)
    """each decoder's layers."""
    critic_hidden: tuple[int, ...] = (32, 32)
    """the WGAN critic D(z)'s layers."""
    reward_hidden: tuple[int, ...] = (16, 16)
    """the reward R(z)'s layers."""
    reward_output: str = "tanh"
    """the reward's output: "tanh" (paper), "clip" (to ±reward_clip) or "identity"."""
    reward_ensemble: int = 1
    """reward nets trained side by side and averaged into the one reward (1: paper)."""
    reward_clip: float = 10.0
    """the bound of the clipped reward."""
    critic_spectral_norm: bool = False
    """spectral normalization in the critic (Section 4.2)."""
    shared_decoder: bool = False
    """True: one decoder for every source; False (the paper): one per source."""
    # objective
    kl_weight: float = 0.1
    """lambda_D: the KL weight inside L_VAE."""
    vae_weight: float = 1.0
    """lambda_VAE."""
    wgan_weight: float = 1.0
    """lambda_WGAN on the critic's objective."""
    encoder_wgan_weight: float = 1.0
    """the weight of L_WGAN in the encoder's loss (the paper: lambda_WGAN)."""
    reward_weight: float = 1.0
    """lambda_F: the reward's covariance objective."""
    gradient_penalty: float = 10.0
    """lambda_GP: the critic's 1-Lipschitz gradient penalty."""
    abstraction: str = "vae"
    """"vae" (TraIRL) or "none" (ground-state f-IRL with the W1 critic)."""
    use_vae_loss: bool = True
    """ablation: False drops L_VAE."""
    use_encoder_wgan: bool = True
    """ablation: False drops L_WGAN from the encoder's loss."""
    standardize_critic: bool = False
    """divide D by its batch std before the covariance."""
    reward_variance_penalty: float = 0.0
    """lambda_R: adds lambda_R * Var(R) to the reward's loss (0: paper)."""
    background_share: float = 0.0
    """share of learner states replaced by background states (0: paper)."""
    background_scale: float = 10.0
    """background coordinates lie within this many expert stds."""
    background_min: float = 0.0
    """and at least this many expert stds away."""
    background_anchor: str = "learner"
    """a background state starts from a "learner" or an "expert" state."""
    support_penalty: float = 0.0
    """subtracted from R per expert std outside the experts' box (0: paper)."""
    support_margin: float = 1.0
    """the experts' box widened by this many expert stds on each side."""
    # optimization
    lr: float = 3e-4
    """Adam learning rate of the VAE and the critic."""
    reward_lr: float = 3e-4
    """Adam learning rate of the reward."""
    weight_decay: float = 1e-3
    """Adam weight decay of the VAE and the critic."""
    batch_size: int = 2048
    """states per batch of the VAE, critic and reward updates."""
    vae_steps: int = 10
    """VAE updates per iteration."""
    critic_steps: int = 10
    """critic updates per iteration."""
    reward_steps: int = 10
    """reward updates per iteration."""
    warmup_steps: int = 0
    """VAE and critic updates before the first reward update (0: paper)."""
    learner_buffer_iterations: int = 5
    """learner states from this many recent iterations feed the VAE and critic; 0: all."""
    learner_reinit_every: int = 0
    """every this many iterations one source's learner starts afresh (0: paper)."""
    learner_fresh_every: int = 0
    """a second learner per source, fresh (no cloning, no demonstration resets), trains
    beside the source's own and starts afresh every this many iterations; its states join
    the source's learner states (0: paper, none)."""
    reward_average_iterations: int = 0
    """the reward file averages the last this many iterations' parameters (0: paper)."""
    reward_keep_best_every: int = 0
    """every this many iterations (and at the last) the source learners' policies are rated
    on their sources' true rewards, and the best-rated iteration's reward is the run's
    reward file (f-IRL's selection; 0: the last iteration's)."""
    # learners
    learner: str = "SAC"
    """"SAC" (paper) or "PPO"."""
    learner_backend: str = "sb3"
    """"sb3" (torch) or "sbx" (JAX): the same algorithms."""
    learner_activation: str = "relu"
    """the policy's and value function's hidden activation, "relu" or "tanh"."""
    learner_log_std_init: float = -2.0
    """PPO: initial log std of the Gaussian policy."""
    learner_ortho_init: bool = False
    """PPO: orthogonal initialization (SB3's default)."""
    learner_steps_per_iteration: int = 2048
    """env steps per source task per iteration."""
    learner_rollout_steps: int | None = None
    """PPO: its n_steps (an update after each rollout); None: one per iteration."""
    iterations: int = 500
    """iterations of Algorithm 1."""
    learner_net_arch: tuple[int, ...] = PAPER_SAC_NET_ARCH
    """the policy's (and value function's) layers."""
    learner_kwargs: dict = field(default_factory=dict)
    """SB3 keyword arguments of the learner."""
    reward_scale: float = 1.0
    """multiplies the learned reward the learners see."""
    learner_normalize_observations: bool | None = None
    """VecNormalize the policy's observations; None: PPO yes, SAC no."""
    learner_normalize_reward: bool = True
    """PPO: divide rewards by the running std of returns (rl-zoo)."""
    transfer_steps: int = 1_000_000
    """env steps of Algorithm 2's fresh learner in the target."""
    learner_termination: str = "env"
    """"env", "ignore", "offset" or "penalty": how learners treat terminations."""
    offset_quantile: float | None = None
    """the shift of "offset"/"penalty": None: the reward's bound; q: a quantile."""
    goal_bonus: float = 0.0
    """c of the goal shaping c * 1[goal] in a target transfer (0: none)."""
    transfer_center_reward: bool = False
    """PPO: a transfer's learner subtracts the reward's running mean."""
    transfer_candidates: int = 1
    """K fresh learners per transfer; the one its own reward rates best is kept."""
    transfer_keep_best_every: int = 0
    """every this many iterations a transfer's policy is rated on its own reward and the
    best one is kept (0: the final policy)."""
    eval_episodes: int = 25
    """episodes of each true-return evaluation (paper: 25)."""
    learner_demo_reset: float = 0.0
    """share of a source learner's episodes that start from expert states."""
    learner_bc_steps: int = 0
    """behaviour-cloning steps of each source learner on its expert's actions (0: none)."""
    domain_values: dict = field(default_factory=dict)
    """{domain: {field: value}}: a domain's own values (for_task)."""

    def __post_init__(self):
        choices = {
            "reward_output": ("tanh", "clip", "identity"),
            "abstraction": ("vae", "none"),
            "learner": ("SAC", "PPO"),
            "learner_backend": ("sb3", "sbx"),
            "learner_activation": ("relu", "tanh"),
            "background_anchor": ("learner", "expert"),
            "learner_termination": ("env", "ignore", "offset", "penalty"),
        }
        for f in fields(self):
            if f.type == "bool" and not isinstance(getattr(self, f.name), bool):
                raise ValueError(f"{f.name} must be True or False, got {getattr(self, f.name)!r}")
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key} must be one of {allowed}, got {getattr(self, key)!r}")
        if not (math.isfinite(self.goal_bonus) and self.goal_bonus >= 0):
            raise ValueError(f"goal_bonus must be a finite number >= 0, got {self.goal_bonus}")
        if self.learner_normalize_observations not in (None, True, False):
            raise ValueError(
                "learner_normalize_observations must be None, True or False, got "
                f"{self.learner_normalize_observations!r}"
            )
        if self.learner == "PPO" and self.learner_normalize_observations is False:
            raise ValueError(
                "learner_normalize_observations=False needs learner='SAC': the PPO learner "
                "always normalizes its observations (its rollout and exported policy read "
                "the running statistics)"
            )
        if self.learner_termination == "penalty" and self.learner != "PPO":
            raise ValueError(
                "learner_termination='penalty' needs learner='PPO' (SAC relabels its replay "
                f"buffer from states alone, without the terminations), got {self.learner!r}"
            )
        if self.transfer_center_reward and (
            self.learner != "PPO" or self.learner_termination in ("offset", "penalty")
        ):
            raise ValueError(
                "transfer_center_reward needs learner='PPO' and a learner_termination of "
                f"'env' or 'ignore', got {self.learner!r} and {self.learner_termination!r}"
            )
        if self.offset_quantile is not None and not 0.0 < self.offset_quantile < 1.0:
            raise ValueError(
                f"offset_quantile must be None or in (0, 1), got {self.offset_quantile!r}"
            )
        if self.transfer_keep_best_every < 0:
            raise ValueError(
                "transfer_keep_best_every must be >= 0 (0: keep the final policy), got "
                f"{self.transfer_keep_best_every}"
            )
        if self.learner_buffer_iterations < 0 or self.learner_reinit_every < 0:
            raise ValueError(
                "learner_buffer_iterations and learner_reinit_every must be >= 0, got "
                f"{self.learner_buffer_iterations} and {self.learner_reinit_every}"
            )
        if self.learner_fresh_every < 0:
            raise ValueError(
                f"learner_fresh_every must be >= 0 (0: no fresh learners), got "
                f"{self.learner_fresh_every}"
            )
        if self.learner_fresh_every and self.learner_reinit_every:
            raise ValueError(
                "learner_fresh_every puts a fresh learner beside each source's learner, "
                "learner_reinit_every replaces the source's learner with one: set one of "
                f"them to 0, got {self.learner_fresh_every} and {self.learner_reinit_every}"
            )
        if self.reward_keep_best_every < 0:
            raise ValueError(
                "reward_keep_best_every must be >= 0 (0: the last iteration's reward), got "
                f"{self.reward_keep_best_every}"
            )
        if self.reward_keep_best_every and self.reward_average_iterations:
            raise ValueError(
                "reward_keep_best_every and reward_average_iterations each choose the run's "
                "reward file: set one of them to 0"
            )
        if self.reward_ensemble < 1:
            raise ValueError(f"reward_ensemble must be >= 1, got {self.reward_ensemble}")
        if self.learner_bc_steps < 0:
            raise ValueError(f"learner_bc_steps must be >= 0, got {self.learner_bc_steps}")
        if self.learner_bc_steps and self.learner != "PPO":
            raise ValueError(
                "learner_bc_steps clones the expert's actions into a PPO policy's mean: it "
                f"needs learner='PPO', got {self.learner!r}"
            )
        if not 0.0 <= self.learner_demo_reset <= 1.0:
            raise ValueError(
                f"learner_demo_reset must be in [0, 1], got {self.learner_demo_reset!r}"
            )
        if not 0.0 <= self.background_share < 1.0:
            raise ValueError(f"background_share must be in [0, 1), got {self.background_share}")
        if self.support_penalty < 0 or self.support_margin < 0:
            raise ValueError(
                "support_penalty and support_margin must be non-negative, got "
                f"{self.support_penalty} and {self.support_margin}"
            )
        if not 0.0 <= self.background_min < self.background_scale:
            raise ValueError(
                "background_min must be in [0, background_scale), got "
                f"{self.background_min} and {self.background_scale}"
            )
        if not 0 <= self.reward_average_iterations <= self.iterations:
            raise ValueError(
                "reward_average_iterations must be in [0, iterations], got "
                f"{self.reward_average_iterations} with iterations={self.iterations}"
            )
        for key in (
            "iterations",
            "learner_steps_per_iteration",
            "batch_size",
            "transfer_steps",
            "transfer_candidates",
        ):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be positive, got {getattr(self, key)}")

        known = {f for f in asdict(self) if f not in ("name", "domain_values")}
        for domain, values in self.domain_values.items():
            unknown = sorted(set(values) - known)
            if unknown:
                raise ValueError(
                    f"domain_values[{domain!r}] names fields that are not TraIRLConfig "
                    f"fields (or cannot vary by domain): {unknown}"
                )

    def for_task(self, env_id: str) -> TraIRLConfig:
        """This config with the values of ``env_id``'s domain (``domain_values``) applied;
        the config itself for a task of no listed domain (or no TraIRL domain)."""
        from gym_trairl.experts.presets import DOMAIN_PREFIXES

        tuples = {k for k, v in asdict(self).items() if isinstance(v, tuple)}
        for domain, values in self.domain_values.items():
            if str(env_id).startswith(DOMAIN_PREFIXES.get(domain, (domain,))):
                return self.replace(
                    **{k: tuple(v) if k in tuples else v for k, v in values.items()}
                )
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TraIRLConfig:
        tuples = {k for k, v in asdict(cls()).items() if isinstance(v, tuple)}

        def restore(values: dict) -> dict:  # JSON turned the tuples into lists
            return {k: tuple(v) if k in tuples else v for k, v in values.items()}

        data = restore(data)
        if "domain_values" in data:
            data["domain_values"] = {d: restore(v) for d, v in data["domain_values"].items()}
        return cls(**data)

    def replace(self, **changes) -> TraIRLConfig:
        return replace(self, **changes)


#: The learners' SB3 settings: the paper's SAC, and rl-zoo's HalfCheetah PPO for ``cpu``
#: (its n_steps becomes the iteration's steps, see ``learners/learner.py``).
PAPER_SAC = PAPER_SAC_SETTINGS
CPU_PPO = RL_ZOO_HALFCHEETAH_PPO

#: The paper's FeedingSawyer column (appendix table "Hyperparameter setting of TraIRL"): the
#: assistive domain's smaller networks and learning rates.
ASSISTIVE_PAPER: dict = {
    "latent_size": 4,
    "encoder_hidden": (16, 16),
    "decoder_hidden": (16, 16, 16),
    "critic_hidden": (16, 16),
    "lr": 5e-4,
    "reward_lr": 5e-4,
}

#: c of the goal shaping in the assistive targets. The paper shapes every method's reward
#: there but does not state c; 1 is the per-step scale of the cpu preset's learned reward
#: (its variance penalty keeps R - E[R] near (D - E[D]) / 2, about +-1 on the sources),
#: fixed before any assistive transfer ran, so that reaching the goal is worth as much per
#: step as the reward's whole spread between learner and expert.
ASSISTIVE_GOAL_BONUS = 1.0
ASSISTIVE = {**ASSISTIVE_PAPER, "goal_bonus": ASSISTIVE_GOAL_BONUS}

#: ``cpu``'s assistive values, chosen on the source tasks alone: each source learner gets the
#: budget this PPO needed to train the source experts, and the package's own VAE sizes
#: instead of the paper's FeedingSawyer ones (docs/training_notes.md, "Assistive").
ASSISTIVE_CPU = {
    **ASSISTIVE,
    "latent_size": 10,
    "encoder_hidden": (32, 32, 32),
    "decoder_hidden": (64, 64, 64),
    "iterations": 150,
    "transfer_steps": 600_000,
}

#: ``cpu``'s Ant learner: the cpu PPO with gamma 0.99, chosen over the preset's 0.98 on the
#: validation target TraIRLAnt-Legs01Disabled-v0 (docs/training_notes.md, "Ant: the
#: learner, on a validation target's true reward").
ANT_CPU_PPO = {**CPU_PPO, "gamma": 0.99}
#: ``cpu``'s Ant transfers rate their policy every this many iterations (51k steps) and keep
#: the best (``transfer_keep_best_every``), chosen with the 2M-step budget on the same target.
ANT_KEEP_BEST_EVERY = 25

PAPER = TraIRLConfig(
    name="paper",
    learner="SAC",
    learner_kwargs=PAPER_SAC,
    domain_values={"Assistive": ASSISTIVE},
)

#: Each deviation of ``cpu`` from ``paper``, with its reason in one line; the measurements
#: behind each, and their commands, are in docs/training_notes.md ("The deviations").
NOTES = "docs/training_notes.md"
CPU_DEVIATIONS: dict[str, str] = {
    "learner": f"PPO: the paper's SAC is too slow for 2 cores ({NOTES}#the-deviations)",
    "learner_backend": f"sbx: the same PPO in JAX, ~2x SB3's steps/s ({NOTES}#the-learner-backend)",
    "learner_net_arch": f"rl-zoo's PPO [256, 256] ({NOTES}#the-deviations)",
    "learner_kwargs": f"rl-zoo's tuned HalfCheetah PPO ({NOTES}#the-deviations)",
    "learner_rollout_steps": f"rl-zoo's n_steps 512: one rollout per iteration learned far slower "
    f"({NOTES}#the-deviations)",
    "iterations": f"a 2-core budget: 75 x 2,048 steps per source ({NOTES}#the-deviations)",
    "transfer_steps": f"a 2-core budget: 350k steps ({NOTES}#the-deviations)",
    "encoder_wgan_weight": f"0: the encoder's WGAN term pushed expert and learner apart "
    f"({NOTES}#the-deviations)",
    "reward_output": f"clip at ±10: the Tanh saturated on learner states ({NOTES}#the-deviations)",
    "standardize_critic": f"the reward's target does not grow with W1 ({NOTES}#the-deviations)",
    "reward_variance_penalty": f"1: bounds the reward, which the covariance objective grows "
    f"({NOTES}#the-deviations)",
    "background_share": f"0.2: the encoder maps states no source visits apart "
    f"({NOTES}#the-deviations)",
    "shared_decoder": f"one decoder: per-task ones dropped what is constant within a task "
    f"({NOTES}#validation-targets-with-all-six-actuators)",
    "domain_values": f"Ant's budget and termination handling ({NOTES}#ant-termination), its "
    f"learner's gamma 0.99 and its transfers' 2M steps, keeping the best policy "
    f"({NOTES}#ant-the-learner-on-a-validation-targets-true-reward), "
    f"the assistive VAE and budget ({NOTES}#assistive-the-vaes-size-and-what-transfers)",
    "warmup_steps": f"500: a young critic's W1 had a random sign ({NOTES}#the-deviations)",
}

CPU = PAPER.replace(
    name="cpu",
    learner="PPO",
    learner_backend="sbx",
    learner_net_arch=(256, 256),
    learner_kwargs=CPU_PPO,
    learner_rollout_steps=512,
    iterations=75,
    transfer_steps=350_000,
    encoder_wgan_weight=0.0,
    reward_output="clip",
    standardize_critic=True,
    reward_variance_penalty=1.0,
    background_share=0.2,
    warmup_steps=500,
    shared_decoder=True,
    domain_values={
        "Ant": {
            "iterations": 250,
            # 2M steps, keeping the best-rated policy: chosen on the validation target
            # (docs/training_notes.md, "Ant: the learner, on a validation target's true
            # reward").
            "transfer_steps": 2_000_000,
            "transfer_keep_best_every": ANT_KEEP_BEST_EVERY,
            "learner_termination": "offset",
            "learner_kwargs": ANT_CPU_PPO,
        },
        "Assistive": ASSISTIVE_CPU,
    },
)

SMOKE = CPU.replace(
    name="smoke",
    # JAX compiles every new network shape (seconds); the tests of the sbx backend are in
    # tests/test_learner_backends.py.
    learner_backend="sb3",
    iterations=4,
    learner_steps_per_iteration=256,
    learner_rollout_steps=128,
    learner_net_arch=(32, 32),
    learner_kwargs={**CPU_PPO, "n_epochs": 1},
    batch_size=256,
    vae_steps=2,
    critic_steps=2,
    reward_steps=1,
    warmup_steps=2,
    transfer_steps=512,
    eval_episodes=2,
    # cpu's, without its budget
    domain_values={"Ant": {"learner_termination": "offset"}, "Assistive": ASSISTIVE},
)

PRESETS: dict[str, TraIRLConfig] = {"paper": PAPER, "cpu": CPU, "smoke": SMOKE}


def parse_config_overrides(items: list[str] | None, extra_fields: tuple[str, ...] = ()) -> dict:
    """``["shared_decoder=true", "kl_weight=0.01", "background_anchor=expert"]`` -> the fields of
    :class:`TraIRLConfig` they name, with their values: ``true`` / ``false`` (any case) as
    booleans, Python literals (numbers, tuples, dicts such as
    ``learner_kwargs={'learning_starts': 10000}``) as themselves, anything else as a string.

    Raises:
        ValueError: for an item that is not FIELD=VALUE, or a FIELD that is not a
            TraIRLConfig field.
    """
    from gym_trairl.experts.presets import literal_value

    known = ({f.name for f in fields(TraIRLConfig)} - {"name"}) | set(extra_fields)
    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key or not raw:
            raise ValueError(f"expected FIELD=VALUE (kl_weight=0.01), got {item!r}")
        if key not in known:
            import difflib

            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"expected one of {sorted(known)}"
            raise ValueError(f"{key!r} is not a TraIRLConfig field; {hint}")
        out[key] = raw.lower() == "true" if raw.lower() in ("true", "false") else literal_value(raw)
    return out


def get_config(preset: str, **overrides) -> TraIRLConfig:
    """A preset, with any field overridden (e.g. ``abstraction="none"``).

    An overridden field holds in every domain: it replaces the preset's own per-domain
    value too (``get_config("cpu", learner_termination="env")`` is "env" on Ant as well),
    unless ``domain_values`` itself is given.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown TraIRL preset {preset!r}; expected one of {list(PRESETS)}")
    base = PRESETS[preset]
    unknown = sorted(set(overrides) - {f.name for f in fields(TraIRLConfig)})
    if unknown:
        raise ValueError(f"{unknown} are not TraIRLConfig fields")
    if "domain_values" not in overrides:
        overrides["domain_values"] = {
            domain: {k: v for k, v in values.items() if k not in overrides}
            for domain, values in base.domain_values.items()
        }
    return base.replace(**overrides)


def latent_size_for(config: TraIRLConfig, env_id: str) -> int:
    """The latent size: the config's, else the paper's per domain (HalfCheetah 10, Ant 16)."""
    if config.latent_size is not None:
        return config.latent_size
    from gym_trairl.experts.presets import DOMAIN_PREFIXES

    return 16 if env_id.startswith(DOMAIN_PREFIXES["Ant"]) else 10
