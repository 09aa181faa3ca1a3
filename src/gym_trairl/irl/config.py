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
        shared_decoder: one decoder for every source instead of one per source (the paper;
            ``cpu`` shares it, see :data:`CPU_DEVIATIONS`).
            A per-task decoder can reconstruct what is constant within its task (on
            HalfCheetah, the rear-disabled expert's ~1 rad pitch) without z holding it, so z
            may drop it; a shared decoder makes z keep whatever tells the tasks' states
            apart.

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
        background_share, background_scale, background_min, background_anchor: replace
            this share of the learner states seen by the VAE, the critic and the reward by
            background states (a learner state, or with ``background_anchor="expert"`` an
            expert state, with about two coordinates redrawn uniformly in
            ``background_min <= |x| <= background_scale`` expert stds), so that states no
            source policy visited are encoded apart from the expert's and rated like the
            learners' instead of by extrapolation. 0 is the paper (see
            ``TraIRLTrainer._with_background``).

        support_penalty, support_margin: subtract ``support_penalty`` per expert std that
            a state lies outside the box of all source experts' states, widened by
            ``support_margin`` expert stds on each side (summed over coordinates), from the
            learned reward, in training and in every use of the reward file. A learned
            reward is fitted where experts and learners go and extrapolates elsewhere (on
            HalfCheetah it rated an upside-down cheetah like an upright one); the penalty
            makes states no expert comes near worse than any the experts visit. 0 is the
            paper and ``cpu`` (measured in ``docs/training_notes.md``).

    Optimization:
        lr, weight_decay, batch_size: Adam for VAE and critic.
        reward_lr: Adam learning rate of the reward.
        vae_steps, critic_steps, reward_steps: updates per iteration.
        warmup_steps: VAE and critic updates in the first iteration, before the first
            reward update. Without them the gradient penalty dominates the young critic, its
            W1 estimate has a random sign for the first ~10 iterations, and the reward
            follows it the wrong way (0 is the paper: no warm-up).
        learner_buffer_iterations: learner states from this many recent iterations feed the
            VAE and the critic (the reward uses only the latest, as Theorem 1 needs rho_L);
            0: every iteration's, the states of all past learners (EvIL's buffer, Sapora et
            al. 2024), so that the critic keeps rating what earlier learners reached.
        learner_reinit_every: every this many iterations one source's learner (the sources
            in turn) is replaced by a fresh one on the current reward (EvIL's re-initialised
            learner), so that the reward keeps paying along a fresh policy's whole path to
            the expert; never in the last this many iterations, so every source's final
            learner has trained that long. 0 is the paper: the learners train throughout.
        reward_average_iterations: the reward file a finished run writes holds the encoder's
            and the reward's parameters averaged over its last this many iterations (a
            Polyak-Ruppert tail average, as GAN generators are averaged) instead of the last
            iteration's; the learners train on the current reward throughout. The last
            iterations' rewards each answer one learner distribution and move with it; the
            average answers several. 0 is the paper (the last iteration's reward) and
            ``cpu`` (15 transferred worse on a validation target, measured in
            ``docs/training_notes.md``); TraIRL's own reward only (a baseline with its own
            networks refuses it).

    Learners (line 10 of Algorithm 1):
        learner: ``"SAC"`` (paper) or ``"PPO"``.
        learner_backend: ``"sb3"`` (Stable-Baselines3, torch) or ``"sbx"`` (SBX, the same
            algorithms in JAX; ``pip install gym_trairl[jax]``). Both train the same
            algorithm with the same settings and the same rollout code; only the gradient
            updates differ in implementation (see ``docs/learner_speed.md``).
        learner_activation: the policy's and value function's hidden activation,
            ``"relu"`` or ``"tanh"``.
        learner_log_std_init: PPO only: initial log std of the Gaussian policy.
        learner_ortho_init: PPO only: orthogonal initialization of the policy (SB3's default).
        learner_steps_per_iteration: env steps per source task per iteration.
        iterations: number of iterations of Algorithm 1.
        learner_rollout_steps: PPO only: its ``n_steps``. An iteration's env steps are
            gathered in rollouts of this size and the policy is updated after each (the
            last one after the reward update); ``None``: one rollout per iteration.
        learner_kwargs: SB3 keyword arguments; ``learner_net_arch`` the policy's layers.
        reward_scale: multiplies the learned reward seen by the learners.
        learner_normalize_observations: the policy sees observations divided by their
            running std after subtracting their running mean (``VecNormalize``); the reward,
            the VAE and the critic always see raw states. ``None``: PPO normalizes (rl-zoo's
            setting), SAC does not (the paper's); ``True`` with SAC is the recipe that trained
            the ``-v2`` feeding experts (docs/assistive_experts.md). PPO refuses ``False``.
        learner_normalize_reward: PPO only: divide the (relabelled) rewards by the running
            std of discounted returns, as rl-zoo's VecNormalize does. Measured here: PPO on
            ``0.01 * x_velocity`` reached a return of 143 after 61k steps, on ``x_velocity``
            525; the learned reward's scale should not decide how fast the learner learns.
        transfer_steps: env steps of Algorithm 2's fresh learner in the target.
        learner_termination: ``"env"`` (the env's own terminations), ``"ignore"``: every
            learner (source, transfer and oracle) trains in an env whose episodes end only
            at the time limit, so a learned reward that is negative on most states cannot
            teach it to end episodes early (Ant's unhealthy torso height), or ``"offset"``:
            the env's terminations, and the learned reward shifted by minus its lower bound
            (``reward_output`` tanh: +1, clip: +reward_clip; a reward without one, as the
            identity output of AIRL-ME, I2L and SFM: minus its minimum on random actions'
            states, those of ``offset_quantile``) so that every step alive is worth at
            least as much as ending the episode (the oracle's true reward is left as it
            is), or ``"penalty"`` (PPO only): the same incentive as ``"offset"``'s shift c,
            as one penalty ``gamma * c / (1 - gamma)`` on the step that ends an episode by
            termination (not by the time limit) instead of +c on every step. Per
            episode the two returns differ by the constant ``c / (1 - gamma)`` alone, so the
            best policy is the same; the values the critic has to learn lose that constant,
            which with the clip bound (c = 10, gamma 0.98) is 500 against per-step
            differences of about 1. Evaluations use the unchanged env.
        offset_quantile: the shift c of ``learner_termination`` ``"offset"`` and
            ``"penalty"``: ``None`` is minus the reward's lower bound (above); ``q`` in
            (0, 1) is minus the ``q``-quantile of the learned reward over random actions'
            states in the learner's own task (``OFFSET_STATES_STEPS`` seeded steps, the same
            for every learner of that task; recomputed whenever the learner's reward
            changes; never negative), so that staying alive is worth at least ending in all
            but a share ``q`` of the states random actions reach, without a constant that
            dwarfs the reward's differences between states (a clipped reward's bound of 10
            against per-step differences of about 1).
        goal_bonus: c of the paper's goal shaping in the target (appendix "Fine-tuning with
            reward shaping"): Algorithm 2's learner on a learned reward sees
            ``R(phi(s')) + c * 1[info["goal_reached"]]``, for TraIRL and every baseline
            alike; never the oracle, never the source learners. 0: no shaping. The
            assistive domain sets it (``domain_values``); the env must report
            ``goal_reached``.
        transfer_center_reward: PPO only: Algorithm 2's learner on a learned reward
            subtracts the running mean of that reward (over every step it has seen) before
            ``learner_normalize_reward``; never the oracle, never the source learners. A
            reward that is nearly constant on the states a fresh learner reaches (a mean of
            -1.48 and a std of 0.07, the one-shot Ant reward on HalfCheetah) otherwise has
            its differences divided by the std of returns its constant builds up (about
            20 x the constant at gamma 0.99 in 1,000-step episodes). A constant shift keeps
            the optimal policy only where episodes end at the time limit alone, so it is for
            tasks without terminations (HalfCheetah), and ``learner_termination`` must not
            be ``"offset"`` or ``"penalty"``, whose shifts it would undo.
        transfer_candidates: K, the fresh learners Algorithm 2 trains in the target, each
            with the full ``transfer_steps`` and its own seed (``seed + 1000 k``); the one
            kept is the one whose trained (deterministic) policy has the highest mean return
            on the reward it trained on over ``CANDIDATE_SELECTION_EPISODES`` episodes of
            their own seeds (the learned reward, as the learner saw it: no true return of
            the target is read; the oracle: its true reward, so that it gets the same K and
            the same rule). 1 is the paper: one learner.
        eval_episodes: episodes of each true-return evaluation (paper, Section 5: 25).
        learner_demo_reset: source learners only: the share of their training episodes that
            start from a state of their expert's demonstrations instead of the task's start
            states (Swamy et al. 2023 use 0.5; :mod:`gym_trairl.irl.demonstration_resets`).
            Their evaluation starts from the task's own start states. A target has no
            demonstrations, so a transfer refuses it; 0 is the paper: no resets.

    Domains:
        domain_values: ``{domain: {field: value}}`` (domains of
            :data:`gym_trairl.experts.presets.DOMAIN_PREFIXES`): the values a task of that
            domain uses instead of the preset's (:meth:`for_task`); the trainer and the
            transfer apply them.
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
    shared_decoder: bool = False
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
    background_share: float = 0.0
    background_scale: float = 10.0
    background_min: float = 0.0
    background_anchor: str = "learner"
    support_penalty: float = 0.0
    support_margin: float = 1.0
    # optimization
    lr: float = 3e-4
    reward_lr: float = 3e-4
    weight_decay: float = 1e-3
    batch_size: int = 2048
    vae_steps: int = 10
    critic_steps: int = 10
    reward_steps: int = 10
    warmup_steps: int = 0
    learner_buffer_iterations: int = 5
    learner_reinit_every: int = 0
    reward_average_iterations: int = 0
    # learners
    learner: str = "SAC"
    learner_backend: str = "sb3"
    learner_activation: str = "relu"
    learner_log_std_init: float = -2.0
    learner_ortho_init: bool = False
    learner_steps_per_iteration: int = 2048
    learner_rollout_steps: int | None = None
    iterations: int = 500
    learner_net_arch: tuple[int, ...] = PAPER_SAC_NET_ARCH
    learner_kwargs: dict = field(default_factory=dict)
    reward_scale: float = 1.0
    learner_normalize_observations: bool | None = None
    learner_normalize_reward: bool = True
    transfer_steps: int = 1_000_000
    learner_termination: str = "env"
    offset_quantile: float | None = None
    goal_bonus: float = 0.0
    transfer_center_reward: bool = False
    transfer_candidates: int = 1
    eval_episodes: int = 25
    learner_demo_reset: float = 0.0
    domain_values: dict = field(default_factory=dict)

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
        if self.learner_buffer_iterations < 0 or self.learner_reinit_every < 0:
            raise ValueError(
                "learner_buffer_iterations and learner_reinit_every must be >= 0, got "
                f"{self.learner_buffer_iterations} and {self.learner_reinit_every}"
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
#: (its n_steps becomes the iteration's steps, see ``irl/learners.py``).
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

#: ``cpu``'s assistive values, chosen on the source tasks alone. The budget: the same PPO
#: reached the goal on Feeding-Static in 300k steps and on Feeding-Tremor in 600k
#: (docs/assistive_experts.md), so each source learner gets 150 iterations (307k steps) and
#: a target learner 600k steps. The VAE: the package's own sizes (latent 10, encoder
#: [32, 32, 32], decoder [64, 64, 64]) instead of the paper's FeedingSawyer ones (4, [16, 16],
#: [16, 16, 16]); with those the critic's W1 fell to ~0 within 40 iterations while the
#: source learners stayed at random actions' return, goal rate 0 / 0 (seed 0; with the
#: package's sizes 0.40 / 0, docs/training_notes.md, "Assistive").
ASSISTIVE_CPU = {
    **ASSISTIVE,
    "latent_size": 10,
    "encoder_hidden": (32, 32, 32),
    "decoder_hidden": (64, 64, 64),
    "iterations": 150,
    "transfer_steps": 600_000,
}

PAPER = TraIRLConfig(
    name="paper",
    learner="SAC",
    learner_kwargs=PAPER_SAC,
    domain_values={"Assistive": ASSISTIVE},
)

#: Each deviation of ``cpu`` from ``paper``, with the reason and what was measured
#: (``docs/training_notes.md`` has the measurements and their commands).
CPU_DEVIATIONS: dict[str, str] = {
    "learner": "PPO: the paper's SAC runs at ~13-19 steps/s on 2 cores, PPO at ~600 (SB3)",
    "learner_backend": "sbx: the same PPO (SB3's loss, clipping, minibatches and "
    "initialization) in JAX, 2.4x SB3's env steps/s alone on a core and about half the "
    "wall time of a transfer stage two at a time (benchmarks/results/learner_speed.md)",
    "learner_net_arch": "PPO's rl-zoo [256, 256] instead of SAC's [400, 300]",
    "learner_kwargs": "rl-zoo's tuned HalfCheetah PPO",
    "learner_rollout_steps": "rl-zoo's n_steps 512: four PPO rollouts and updates per "
    "iteration. One 2,048-step rollout per iteration learned far slower: the oracle PPO on "
    "the true reward had a return of 228 after 47k steps with it, 1,426 with 512 (seed 0)",
    "iterations": "a 2-core budget: 75 x 2,048 steps per source",
    "transfer_steps": "a 2-core budget: 350k steps (this PPO on the target's true reward "
    "reaches 3,755-5,562 there, seeds 0-2)",
    "encoder_wgan_weight": "0: with 1.0 or 0.1 the encoder pushed expert and learner apart, "
    "W1 rose to ~4 in 30 iterations and the learners' reward saturated; with 0 W1 stayed "
    "~0.9 and the learners' true returns rose",
    "reward_output": "clip at ±10: the Tanh saturated at -1 on learner states",
    "standardize_critic": "the reward's target does not grow with W1",
    "reward_variance_penalty": "1: bounds the reward (R - E[R] -> (D - E[D]) / 2) instead of "
    "letting the covariance grow it until it saturates (without it the rewards reached "
    "±5-7 per step and were clipped)",
    "background_share": "0.2 (scale 10 expert stds): a share of the learner states seen by "
    "the VAE, the critic and the reward are background states. Without them a transferred "
    "policy (seed 1) learned to lie on its back, a state no source policy visits, which its "
    "reward rated like the expert's (target 384); with them in the critic and reward only, "
    "still (163); with them in the VAE too, the encoder maps such states apart: 3,160 ± 86, "
    "upright",
    "shared_decoder": "one decoder for both sources instead of one per source: with per-task "
    "decoders the abstraction dropped what is constant within a task (the rear-disabled "
    "expert's ~1 rad pitch), the learned rewards rated an upside-down cheetah like an upright "
    "one and transferred policies flipped. On the validation targets (3 seeds each, the "
    "test split's sources): HalfCheetah-Strengthened 0.42 -> 0.81 of the oracle (flipped "
    "0.82/0.54/0 -> 0/0/0), HalfCheetah-Weakened 0.79 -> 0.73 (flipped <= 0.08); mean "
    "0.61 -> 0.77 (docs/training_notes.md)",
    "domain_values": "Ant: iterations 250 (512k steps per source, half the 1M the Ant "
    "experts trained for; HalfCheetah's 75 are 154k), transfer_steps 1M (this PPO reached "
    "1,744-3,041 on the Ant tasks in 1M steps as experts, docs/locomotion_experts.md), and "
    "learner_termination 'offset' (the env's terminations, the learned reward shifted by "
    "+reward_clip so that staying alive is never worse than ending; evaluation keeps the "
    "env). Chosen on the ant suite's sources and the validation target legs 0,1 (seed 0, "
    "docs/training_notes.md, 'Ant: termination'): with 'ignore' the source learners' "
    "evaluation episodes ended after 162 and 83 steps (0.05 and 0.03 of the experts); with "
    "'offset' they survive but barely walk (0.28 and 0.31), validation 750 against the "
    "oracle's 2,488 (0.30); smaller offsets gave less there: the bound of reward_clip 3, "
    "560 (0.23), offset_quantile 0.05, 499 (0.20); learner_termination 'penalty' (the "
    "offset's incentive as one penalty on termination) gave better source learners (0.47 and "
    "0.46 of their experts) but 570 (0.23) there, and a more exploratory learner "
    "(learner_log_std_init -1) worse source learners (0.23 and 0.15). "
    "Assistive (ASSISTIVE_CPU): the paper's FeedingSawyer critic, reward and learning "
    "rates, but the package's own VAE (latent 10, encoder [32, 32, 32], decoder [64, 64, 64]): "
    "with the paper's latent 4 and [16, 16] encoder the critic's W1 fell to ~0 and the source "
    "learners stayed at random actions' return (goal 0 / 0, seed 0), with these 0.40 / 0; "
    "goal_bonus ASSISTIVE_GOAL_BONUS, as in paper (which does not state its c); iterations "
    "150 (307k steps per source) and transfer_steps 600k: the budgets this PPO needed to "
    "train the source experts (Feeding-Static 300k, Feeding-Tremor 600k). All chosen on the "
    "sources alone",
    "warmup_steps": "500 VAE and critic steps before the first reward step: without them the "
    "young critic's W1 had a random sign for ~10 iterations and the reward learned the wrong "
    "direction",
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
        "Ant": {"iterations": 250, "transfer_steps": 1_000_000, "learner_termination": "offset"},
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
