"""TraIRL configuration and its presets, each value defined once.

``paper`` is the paper's appendix table "Hyperparameter setting of TraIRL" with SAC learners
(table "Hyperparameter setting of SAC"). ``cpu`` is what works on a 2-core CPU within the
issue's budget, and ``smoke`` runs in seconds for the tests. Every field of ``cpu`` that
differs from ``paper`` is listed in :data:`CPU_DEVIATIONS` with the reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace


@dataclass(frozen=True)
class TraIRLConfig:
    """Hyperparameters of Algorithm 1 (training) and Algorithm 2 (transfer).

    Networks (Section 4, appendix table):
        latent_size: size of z (10 for HalfCheetah, 16 for Ant); ``None`` picks by domain.
        encoder_hidden: Tanh MLP after the GLU input layer.
        decoder_hidden: each source task's decoder.
        critic_hidden: the WGAN critic D_omega(z).
        reward_hidden: the reward R_theta(z).
        reward_output: ``"tanh"`` (paper) or ``"clip"`` (clamp to ``±reward_clip``).
        reward_clip: bound of the clipped reward.
        critic_spectral_norm: spectral normalization in the critic (Section 4.2 mentions it;
            the appendix proof uses a gradient penalty; both can be combined).

    Objective (the equation for L in Section 4.3):
        kl_weight: lambda_D, the KL weight inside L_VAE (appendix "Hyperparameter lambda_D").
        vae_weight, reward_weight: lambda_VAE, lambda_F.
        wgan_weight: lambda_WGAN on the critic's objective.
        encoder_wgan_weight: the weight of L_WGAN in the *encoder's* loss (the paper uses
            lambda_WGAN for both).
        gradient_penalty: lambda_GP of the critic (1-Lipschitz constraint).
        abstraction: ``"vae"`` (TraIRL) or ``"none"`` (ground-state f-IRL with the W1 critic:
            the identity replaces the encoder, no VAE).
        use_vae_loss, use_encoder_wgan: ablations of L_VAE and of L_WGAN on the encoder.
        standardize_critic: divide D by its std over the batch before the covariance, so the
            reward's target does not grow with the W1 estimate.
        reward_variance_penalty: lambda_R, adds ``lambda_R * Var_rho-hat(R)`` to the reward's
            loss. The covariance alone is linear in R's scale and grows it until the Tanh
            saturates; with the penalty its minimizer is the bounded
            ``R - E[R] = (D - E[D]) / (2 lambda_R)``, the critic distilled into R. 0 is the
            paper's objective.

    Optimization:
        lr, weight_decay, batch_size: Adam for VAE and critic.
        reward_lr: Adam learning rate of the reward.
        vae_steps, critic_steps, reward_steps: updates per iteration.
        learner_buffer_iterations: learner states from this many recent iterations feed the
            VAE and the critic (the reward uses only the latest, as Theorem 1 needs rho_L).

    Learners (line 10 of Algorithm 1):
        learner: ``"SAC"`` (paper) or ``"PPO"``.
        learner_steps_per_iteration: env steps per source task per iteration.
        iterations: number of iterations of Algorithm 1.
        learner_kwargs: SB3 keyword arguments; ``learner_net_arch`` the policy's layers.
        reward_scale: multiplies the learned reward seen by the learners.
        transfer_steps: env steps of Algorithm 2's fresh learner in the target.
    """

    name: str = "custom"
    # networks
    latent_size: int | None = None
    encoder_hidden: tuple[int, ...] = (32, 32, 32)
    decoder_hidden: tuple[int, ...] = (64, 64, 64)
    critic_hidden: tuple[int, ...] = (32, 32)
    reward_hidden: tuple[int, ...] = (16, 16)
    reward_output: str = "tanh"
    reward_clip: float = 10.0
    critic_spectral_norm: bool = False
    # objective
    kl_weight: float = 0.1
    vae_weight: float = 1.0
    wgan_weight: float = 1.0
    encoder_wgan_weight: float = 1.0
    reward_weight: float = 1.0
    gradient_penalty: float = 10.0
    abstraction: str = "vae"
    use_vae_loss: bool = True
    use_encoder_wgan: bool = True
    standardize_critic: bool = False
    reward_variance_penalty: float = 0.0
    # optimization
    lr: float = 3e-4
    reward_lr: float = 3e-4
    weight_decay: float = 1e-3
    batch_size: int = 2048
    vae_steps: int = 10
    critic_steps: int = 10
    reward_steps: int = 10
    learner_buffer_iterations: int = 5
    # learners
    learner: str = "SAC"
    learner_steps_per_iteration: int = 2048
    iterations: int = 500
    learner_net_arch: tuple[int, ...] = (400, 300)
    learner_kwargs: dict = field(default_factory=dict)
    reward_scale: float = 1.0
    transfer_steps: int = 1_000_000

    def __post_init__(self):
        choices = {
            "reward_output": ("tanh", "clip", "identity"),
            "abstraction": ("vae", "none"),
            "learner": ("SAC", "PPO"),
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key} must be one of {allowed}, got {getattr(self, key)!r}")
        for key in ("iterations", "learner_steps_per_iteration", "batch_size", "transfer_steps"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be positive, got {getattr(self, key)}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TraIRLConfig:
        tuples = {k for k, v in asdict(cls()).items() if isinstance(v, tuple)}
        return cls(**{k: tuple(v) if k in tuples else v for k, v in data.items()})

    def replace(self, **changes) -> TraIRLConfig:
        return replace(self, **changes)


#: SAC settings of the paper (appendix table "Hyperparameter setting of SAC").
PAPER_SAC = {"learning_rate": 3e-4, "gamma": 0.99, "batch_size": 1024, "buffer_size": 1_000_000}
#: rl-zoo's tuned HalfCheetah PPO (as for the cpu experts), without reward normalization:
#: the learned reward is relabelled after each reward update, see ``irl/learners.py``.
CPU_PPO = {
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

PAPER = TraIRLConfig(name="paper", learner="SAC", learner_kwargs=PAPER_SAC)

#: Each deviation of ``cpu`` from ``paper``, with the reason; see the benchmark notes.
CPU_DEVIATIONS: dict[str, str] = {
    "learner": "PPO: the paper's SAC runs at ~19 steps/s here, PPO at ~600",
    "learner_net_arch": "PPO's rl-zoo [256, 256] instead of SAC's [400, 300]",
    "learner_kwargs": "rl-zoo's tuned HalfCheetah PPO",
    "iterations": "a 2-core budget",
    "transfer_steps": "a 2-core budget",
    "encoder_wgan_weight": "1.0 lets the encoder push expert and learner apart without bound",
    "reward_steps": "f-IRL's single reward step per iteration",
    "reward_lr": "f-IRL's reward learning rate",
    "reward_output": "a Tanh output saturates at -1 on every learner state",
    "standardize_critic": "keeps the reward step independent of the W1 scale",
}

CPU = PAPER.replace(
    name="cpu",
    learner="PPO",
    learner_net_arch=(256, 256),
    learner_kwargs=CPU_PPO,
    iterations=75,
    transfer_steps=350_000,
    encoder_wgan_weight=0.1,
    reward_steps=1,
    reward_lr=1e-4,
    reward_output="clip",
    standardize_critic=True,
)

SMOKE = CPU.replace(
    name="smoke",
    iterations=4,
    learner_steps_per_iteration=256,
    learner_net_arch=(32, 32),
    learner_kwargs={**CPU_PPO, "n_steps": 256, "n_epochs": 1},
    batch_size=256,
    vae_steps=2,
    critic_steps=2,
    reward_steps=1,
    transfer_steps=512,
)

PRESETS: dict[str, TraIRLConfig] = {"paper": PAPER, "cpu": CPU, "smoke": SMOKE}


def get_config(preset: str, **overrides) -> TraIRLConfig:
    """A preset, with any field overridden (e.g. ``abstraction="none"``)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown TraIRL preset {preset!r}; expected one of {list(PRESETS)}")
    return PRESETS[preset].replace(**overrides)


def latent_size_for(config: TraIRLConfig, env_id: str) -> int:
    """The latent size: the config's, else the paper's per domain (HalfCheetah 10, Ant 16)."""
    if config.latent_size is not None:
        return config.latent_size
    return 16 if env_id.startswith("TraIRLAnt") else 10
