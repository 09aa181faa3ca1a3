"""The transfer benchmark of every domain: a suite's methods, trained on its sources, moved
to its targets, side by side with the oracle, a random policy and the experts.

    python benchmarks/transfer.py SUITE [--preset cpu] [--seeds 3] [--workers 2]
        [--methods TraIRL ...] [--set FIELD=VALUE ... --tag NAME]

A suite (``SUITES``) is data: its source tasks, target tasks and methods. A method
(``METHODS``) is a reward learner that trains from the sources' expert demonstrations and
writes a reward file; every method's reward goes through the same transfer (Algorithm 2:
a fresh learner on the reward alone, ``transfer_steps`` env steps) and the same evaluation
(``eval_episodes`` episodes of the target's true reward), so rows differ only in the
reward. The oracle is the same learner and budget on the target's true reward.

Every finished stage writes its small result (returns, the per-iteration log, the reward
file, wall-clock, commit, machine) under ``benchmarks/results/<suite>-<preset>[-<tag>]/
stages/``, meant to be committed: a rerun, on this machine or a fresh clone, skips every
stage found there. Checkpoints and datasets stay under ``--work-dir`` (default
``runs/benchmarks``), so an interrupted stage resumes where it stopped. Only this driver
writes stage files; the stages run in ``--workers`` processes.
Two invocations may share a results folder (side by side on one machine's cores, or on
machines that share the folder): a stage that starts leaves a claim file
(``<stage>.claim``, its invocation's host and process id) beside its record, and another
invocation leaves a claimed stage to its owner and waits for it where a stage of its own
needs it. A claim whose process is gone on this host is stale and taken over; one of
another host stays until that invocation ends (delete it by hand if that host is gone).

``--set FIELD=VALUE`` changes a field of the preset for every method (a recipe being tried;
``--tag`` names its result folder). The oracle, random and expert stages of a suite do not
depend on the reward recipe and live in the untagged folder, shared by every tag; a recipe
that changes the learner, its budget or the evaluation (``LEARNER_FIELDS``) gets oracle
stages of its own in its tagged folder (each oracle stage records its learner settings, and
one whose settings differ from the run's is refused).

No stage reads a target's demonstrations, and nothing here is chosen on a target's return:
the reward a suite would ship is the seed whose source learners came closest to their
experts (mean over sources of learner / expert true return), recorded in the JSON.

``--train-only`` runs the trainings alone and prints the source learners' returns (and goal
rates), each seed scaled to 0 at random actions' and 1 at the expert's: a recipe is judged
there before any of its transfers runs.

Writes ``benchmarks/results/<suite>_transfer[-<tag>][-<rows>]_<preset>.{json,md,png}``, where
``<rows>`` names the ``--methods`` (groups or methods) that are not among the suite's own rows,
so that a table of extra rows (``--methods TraIRL ablations``) never replaces the suite's table.
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import json
import os
import signal
import socket
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, machine_line, one_core  # noqa: E402
from results_index import write_index  # noqa: E402

from gym_trairl.analysis.uncertainty import describe, interval  # noqa: E402
from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic  # noqa: E402
from gym_trairl.experts import PAPER_EXPERT_RETURNS  # noqa: E402
from gym_trairl.irl.config import (  # noqa: E402
    CANDIDATE_SELECTION_EPISODES,
    parse_config_overrides,
)
from gym_trairl.irl.transfer import candidate_seed, choose_candidate  # noqa: E402

REAR, FRONT, NONE, WEAKENED, STRENGTHENED = (
    "TraIRLHalfCheetah-RearDisabled-v0",
    "TraIRLHalfCheetah-FrontDisabled-v0",
    "TraIRLHalfCheetah-NoDisability-v0",
    "TraIRLHalfCheetah-Weakened-v0",
    "TraIRLHalfCheetah-Strengthened-v0",
)


@dataclass(frozen=True)
class Suite:
    """Source tasks, target tasks and reward learners of one transfer table.

    Attributes:
        description: what the table is (the paper's table, or what a split is for).
        sources, targets: env IDs.
        methods: names in :data:`METHODS`.
        role: ``"test"`` (a table of the paper) or ``"validation"`` (a split whose targets
            are not a test target: values are chosen here, then run once on the test).
        demonstrations: expert episodes per source.
        preset: the preset this suite is meant for when it is not the command line's
            (``smoke``).
        paper: the paper's returns per row and column, for scale.
        train_suite: a suite with the same sources whose training stages (demonstrations
            and reward learners) this one reuses: a validation target for a test suite's
            own rewards. Training never sees a target, so the rewards are the same whichever
            suite asks for them; only the transfers and oracles are this suite's.
        source_model_suite: cross-domain suites: the suite whose TraIRL training stage of
            the same seed gives the source model (``train-trairl-seedN.source_model.
            safetensors``); the suite's one source is then the target domain's task whose
            one demonstration the one-shot methods adapt to.
        goal_features: cross-domain suites: zero-shot's goal criterion, ``{observation
            index: expert-level value}`` (relabelled into the learner's states).
        oracle_suites: ``{target env ID: suite}``: the suite whose oracle stages of that
            target serve this one. The oracle trains on the target's true reward alone, so
            its stages of one target, seed and learner are the same in every suite; they
            are trained (and resumed) once, in that suite's folders.
    """

    description: str
    sources: tuple[str, ...]
    targets: tuple[str, ...]
    methods: tuple[str, ...] = ("TraIRL", "f-IRL (ground)", "AIRL-ME", "RIME", "I2L")
    role: str = "test"
    demonstrations: int = 50
    preset: str | None = None
    paper: dict = field(default_factory=dict)
    train_suite: str | None = None
    source_model_suite: str | None = None
    goal_features: dict = field(default_factory=dict)
    oracle_suites: dict = field(default_factory=dict)


ANT12, ANT03, ANT13, ANT02, ANT01, ANT123 = (
    f"TraIRLAnt-Legs{legs}Disabled-v0" for legs in ("12", "03", "13", "02", "01", "123")
)

#: The appendix's extended assistive experiment, in the order of its tables' columns
#: (sources 1-8, targets 1-4).
ASSISTIVE_EXTENDED_SOURCES = tuple(
    f"TraIRL{task}-{variant}-v0"
    for task in ("Feeding", "ScratchItch")
    for variant in ("Static", "Tremor", "StaticWristDisabled", "TremorWristDisabled")
)
ASSISTIVE_EXTENDED_TARGETS = tuple(
    f"TraIRLDrinking-{variant}-v0"
    for variant in ("Static", "Tremor", "StaticElbowDisabled", "TremorElbowDisabled")
)

SUITES: dict[str, Suite] = {
    "halfcheetah": Suite(
        "paper Table 1a: rear or front leg disabled -> no disability",
        (REAR, FRONT),
        (NONE,),
        paper={
            "TraIRL": {REAR: 4404.07, FRONT: 4359.35, NONE: 5835.11},
            "f-IRL (ground)": {REAR: 3252.72, FRONT: 3523.01, NONE: 3582.10},
            "AIRL-ME": {REAR: 4014.52, FRONT: 3905.38, NONE: 3725.63},
            "RIME": {REAR: 4271.67, FRONT: 4129.19, NONE: 4061.22},
            "I2L": {REAR: 4396.43, FRONT: 4518.66, NONE: 4512.71},
            "Expert": {e: PAPER_EXPERT_RETURNS[e] for e in (REAR, FRONT, NONE)},
        },
    ),
    "ant": Suite(
        "paper Table 2: legs 1, 2 or legs 0, 3 disabled -> legs 1, 3 and legs 0, 2 disabled",
        (ANT12, ANT03),
        (ANT13, ANT02),
        paper={
            "TraIRL": {ANT13: 2918.0, ANT02: 3157.0},
            "f-IRL (ground)": {ANT13: 1598.0, ANT02: 1653.0},
            "AIRL-ME": {ANT13: 2098.11, ANT02: 2190.12},
            "RIME": {ANT13: 2190.71, ANT02: 2188.00},
            "I2L": {ANT13: 2585.32, ANT02: 2618.32},
            "Expert": {e: PAPER_EXPERT_RETURNS[e] for e in (ANT12, ANT03, ANT13, ANT02)},
        },
    ),
    "ant-val": Suite(
        "validation split: the ant suite's sources and rewards -> legs 0, 1 disabled (not a "
        "test target)",
        (ANT12, ANT03),
        (ANT01,),
        methods=("TraIRL",),
        role="validation",
        train_suite="ant",
    ),
    "assistive": Suite(
        "paper Table 3: feeding a static and a tremoring patient -> scratching an itch",
        ("TraIRLFeeding-Static-v0", "TraIRLFeeding-Tremor-v0"),
        ("TraIRLScratchItch-Static-v0",),
        paper={
            "TraIRL": {"TraIRLScratchItch-Static-v0": -3.82},
            "f-IRL (ground)": {"TraIRLScratchItch-Static-v0": -21.35},
            "AIRL-ME": {"TraIRLScratchItch-Static-v0": -17.32},
            "RIME": {"TraIRLScratchItch-Static-v0": -11.64},
            "I2L": {"TraIRLScratchItch-Static-v0": -10.07},
            "Expert": {"TraIRLScratchItch-Static-v0": -1.18},
        },
    ),
    "assistive-v1": Suite(
        "paper Table 3 on the -v1 tasks, whose robot is placed anew in every episode (the "
        "goal lies elsewhere in the robot's frame each time, as in Assistive Gym): feeding a "
        "static and a tremoring patient -> scratching an itch. Needs shipped -v1 experts",
        ("TraIRLFeeding-Static-v1", "TraIRLFeeding-Tremor-v1"),
        ("TraIRLScratchItch-Static-v1",),
        paper={
            "TraIRL": {"TraIRLScratchItch-Static-v1": -3.82},
            "f-IRL (ground)": {"TraIRLScratchItch-Static-v1": -21.35},
            "Expert": {"TraIRLScratchItch-Static-v1": -1.18},
        },
    ),
    "assistive-v2": Suite(
        "paper Table 3 with -v2 sources, whose robot is placed anew per episode over +-20 cm "
        "(the feeding goal's place in the robot's frame then spans as much as the way from "
        "it to the itch, so where the tool is no longer tells where the goal is): feeding a "
        "static and a tremoring patient -> the assistive suite's target, scratching an itch "
        "(-v0; its oracle stages are the assistive suite's). Needs shipped -v2 feeding experts",
        ("TraIRLFeeding-Static-v2", "TraIRLFeeding-Tremor-v2"),
        ("TraIRLScratchItch-Static-v0",),
        oracle_suites={"TraIRLScratchItch-Static-v0": "assistive"},
        paper={
            "TraIRL": {"TraIRLScratchItch-Static-v0": -3.82},
            "f-IRL (ground)": {"TraIRLScratchItch-Static-v0": -21.35},
            "Expert": {"TraIRLScratchItch-Static-v0": -1.18},
        },
    ),
    "assistive-extended": Suite(
        "appendix's extended assistive experiment: the eight feeding and scratch-itch tasks "
        "(static or tremoring patient, wrist working or disabled) -> the four drinking tasks "
        "(static or tremoring, elbow working or disabled). The sources' goals lie in two "
        "places (the mouth, the arm), so a reward keyed on where one task's tool goes cannot "
        "serve them all. Eight source learners: about 4x the assistive suite's training time",
        ASSISTIVE_EXTENDED_SOURCES,
        ASSISTIVE_EXTENDED_TARGETS,
        paper={
            "TraIRL": dict(
                zip(
                    ASSISTIVE_EXTENDED_SOURCES + ASSISTIVE_EXTENDED_TARGETS,
                    (9.3, 11.1, 8.7, 9.0, -2.0, -2.7, -3.0, -2.8, 29.8, 27.2, 26.7, 25.0),
                    strict=True,
                )
            ),
            "Expert": dict(
                zip(
                    ASSISTIVE_EXTENDED_SOURCES + ASSISTIVE_EXTENDED_TARGETS,
                    (11.2, 12.7, 9.54, 10.2, -1.1, -2.3, -3.1, -2.9, 35.7, 30.5, 28.2, 25.7),
                    strict=True,
                )
            ),
        },
    ),
    "ant-to-halfcheetah": Suite(
        "paper Table 2's last column: the ant suite's reward -> HalfCheetah, one-shot from one "
        "HalfCheetah expert trajectory (sources column: the adapted learner; targets column: "
        "a fresh learner on the adapted reward)",
        (NONE,),
        (NONE,),
        methods=("One-shot (TraIRL)", "One-shot (no cycle)", "Zero-shot (TraIRL)"),
        demonstrations=1,
        source_model_suite="ant",
        # Zero-shot's goal: a forward velocity of 6 m/s, about the paper's HalfCheetah expert
        # (5,835 per 1,000 steps, plus its control cost); no target demonstration is read.
        goal_features={8: 6.0},
        paper={"One-shot (TraIRL)": {NONE: 5379.0}},
    ),
    "ant-to-halfcheetah-val": Suite(
        "validation split of ant-to-halfcheetah: the ant suite's reward -> HalfCheetah with "
        "its front leg disabled (not the cross-domain table's target), one-shot from one of "
        "its expert trajectories; for choosing the adaptation's settings",
        (FRONT,),
        (FRONT,),
        methods=(
            "One-shot (TraIRL)",
            "One-shot (250 iterations)",
            "One-shot (250 iterations, lambda_WGAN 10)",
        ),
        role="validation",
        demonstrations=1,
        source_model_suite="ant",
        oracle_suites={FRONT: "halfcheetah-val-front"},
    ),
    "ant-failure": Suite(
        "appendix 'Violation of the structural alignment assumption': legs 0, 1 or legs 0, 3 "
        "disabled -> legs 1, 2, 3 disabled (only leg 0 works; no source shows its use). "
        "Needs shipped experts for legs 0, 1 and legs 1, 2, 3",
        (ANT01, ANT03),
        (ANT123,),
        methods=("TraIRL",),
        # The appendix's failure-case table (sources 1, 2; target).
        paper={
            "TraIRL": {ANT01: 2815.93, ANT03: 2936.52, ANT123: 152.17},
            "AIRL-ME": {ANT01: 2399.66, ANT03: 2231.09, ANT123: 169.00},
            "RIME": {ANT01: 2471.90, ANT03: 2308.14, ANT123: 130.61},
            "I2L": {ANT01: 2853.80, ANT03: 2786.90, ANT123: 149.52},
            "Expert": {ANT01: 3391.57, ANT03: 3303.99, ANT123: 1655.42},
        },
    ),
    "ant-failure-one-shot": Suite(
        "the failure case after one-shot adaptation: ant-failure's source model adapted to "
        "one legs 1, 2, 3 demonstration",
        (ANT123,),
        (ANT123,),
        methods=("One-shot (TraIRL)",),
        demonstrations=1,
        source_model_suite="ant-failure",
        oracle_suites={ANT123: "ant-failure"},
    ),
    "halfcheetah-val-front-one-shot": Suite(
        "a check of the one-shot pipeline on a reward that transfers without it: "
        "halfcheetah-val-front's reward (rear leg disabled and no disability) adapted through "
        "a new encoder learned from one front-leg-disabled trajectory. Same observations, so "
        "what it measures is the adaptation alone, apart from how good the Ant reward is "
        "(halfcheetah-val-front's target; nothing is chosen on it)",
        (FRONT,),
        (FRONT,),
        methods=("One-shot (TraIRL)", "One-shot (no cycle)"),
        role="validation",
        demonstrations=1,
        source_model_suite="halfcheetah-val-front",
        oracle_suites={FRONT: "halfcheetah-val-front"},
    ),
    "halfcheetah-val-weakened": Suite(
        "validation split: the test split's sources and rewards -> a cheetah with every "
        "actuator at 75% (not a test target; all six actuators, as in the test target)",
        (REAR, FRONT),
        (WEAKENED,),
        methods=("TraIRL",),
        role="validation",
        train_suite="halfcheetah",
    ),
    "halfcheetah-val-strengthened": Suite(
        "validation split: the test split's sources and rewards -> a cheetah with every "
        "actuator at 125% (not a test target; it flips itself at least as easily)",
        (REAR, FRONT),
        (STRENGTHENED,),
        methods=("TraIRL",),
        role="validation",
        train_suite="halfcheetah",
    ),
    "halfcheetah-val-front": Suite(
        "validation split: rear leg disabled and no disability -> front leg disabled",
        (REAR, NONE),
        (FRONT,),
        methods=("TraIRL",),
        role="validation",
    ),
    "halfcheetah-val-rear": Suite(
        "validation split: front leg disabled and no disability -> rear leg disabled",
        (FRONT, NONE),
        (REAR,),
        methods=("TraIRL",),
        role="validation",
    ),
    # The appendix's single-source table: each HalfCheetah task alone as the source, its
    # reward transferred to all three tasks (its own task included). The oracles are those
    # of the suites that already target each task.
    **{
        f"halfcheetah-single-{name}": Suite(
            f"appendix single-source table: {name} alone -> all three HalfCheetah tasks",
            (source,),
            (REAR, FRONT, NONE),
            methods=("TraIRL",),
            oracle_suites={
                REAR: "halfcheetah-val-rear",
                FRONT: "halfcheetah-val-front",
                NONE: "halfcheetah",
            },
        )
        for name, source in (("rear", REAR), ("front", FRONT), ("none", NONE))
    },
    "smoke": Suite(
        "seconds, for the tests: the HalfCheetah split with the smoke preset",
        (REAR, FRONT),
        (NONE,),
        demonstrations=2,
        preset="smoke",
    ),
    "smoke-one-shot": Suite(
        "seconds, for the tests: one- and zero-shot transfer of the smoke suite's reward",
        (NONE,),
        (NONE,),
        methods=("One-shot (TraIRL)", "Zero-shot (TraIRL)"),
        demonstrations=1,
        preset="smoke",
        source_model_suite="smoke",
        goal_features={8: 6.0},
    ),
    "smoke-weakened": Suite(
        "seconds, for the tests: the smoke suite's rewards on a validation target",
        (REAR, FRONT),
        (WEAKENED,),
        methods=("TraIRL",),
        role="validation",
        demonstrations=2,
        preset="smoke",
        train_suite="smoke",
    ),
}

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
    # A longer adaptation: the encoder's W1 was still rising at 75 iterations, HalfCheetah's.
    # On ant-to-halfcheetah-val (3 seeds) its adapted learner ran (2,029, -91, 903 against
    # 75 iterations' -5 on average); a fresh learner on its final reward did not (-13).
    "One-shot (250 iterations)": {"trainer": "one-shot", "iterations": 250},
    # The comparison the paper makes, at the same length.
    "One-shot (250 iterations, no cycle)": {
        "trainer": "one-shot",
        "iterations": 250,
        "cycle_weight": 0.0,
    },
    # Zero-shot at the same length.
    "Zero-shot (250 iterations)": {"trainer": "zero-shot", "iterations": 250},
    # lambda_WGAN (the paper gives no value; 1 above): in one seed of three the encoder never
    # rated the one trajectory's abstract states above the learner's (W1 < 0 for all 250
    # iterations, on both the validation and the test target) while L_VAE (about 9) and
    # L_Cycle (about 1) outweighed L_WGAN (about 0.1). A larger weight, tried on
    # ant-to-halfcheetah-val: W1 rose in every seed (7.3, 7.1, 6.8 against 0.68, 0.05, 3.04)
    # but the adapted learners did worse (840, 187, -18 against 2,029, -91, 903); not taken.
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
    "learner_termination",
    "eval_episodes",
)


#: The fields of :data:`LEARNER_FIELDS` that configure the RL learner itself (not the
#: transfer's budget or evaluation): with ``--transfer-learner preset`` they hold for the
#: source learners alone.
SOURCE_LEARNER_FIELDS = tuple(
    f for f in LEARNER_FIELDS if f not in ("transfer_steps", "eval_episodes")
)


#: Fields of the source learners' use of the demonstrations, which no transfer has.
DEMONSTRATION_FIELDS = ("learner_demo_reset",)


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


def table_name(suite_name: str, tag, requested, preset: str) -> str:
    """The results' file stem: suite, ``--tag`` and the requested rows beyond the suite's own.

    ``requested`` is what ``--methods`` named (groups unexpanded), or None for the suite's rows.
    """
    own = SUITES[suite_name].methods
    extra = [slug(n) for n in requested or () if n not in own]
    return (
        f"{suite_name}_transfer"
        + (f"-{tag}" if tag else "")
        + (f"-{'-'.join(extra)}" if extra else "")
        + f"_{preset}"
    )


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
    ours = _config(preset, {**overrides, **m_over})
    return _effective_recipe(ours) == _effective_recipe(_config(preset, overrides))


def short(env_id: str) -> str:
    return env_id.removeprefix("TraIRL").rsplit("-v", 1)[0]


# -- the stages (run in worker processes; they return results, the driver writes them) ------


def _progress() -> bool:
    """Whether a stage shows its progress bar (``--no-progress`` turns them off)."""
    return os.environ.get("TRAIRL_STAGE_PROGRESS", "1") == "1"


def _config(preset: str, overrides: dict):
    from gym_trairl.irl import get_config

    return get_config(preset, **overrides)


def stage_demonstrations(work: str, suite: Suite) -> dict:
    from gym_trairl.experts.demonstrations import collect_demonstrations, dataset_id_for

    os.environ["MINARI_DATASETS_PATH"] = str(Path(work) / "datasets")
    out = {}
    for env_id in suite.sources:
        dataset = collect_demonstrations(
            env_id, episodes=suite.demonstrations, seed=0, overwrite=True
        )
        episodes = list(dataset.iterate_episodes())
        out[env_id] = {
            "dataset_id": dataset_id_for(env_id),
            "steps": int(dataset.total_steps),
            "episodes": len(episodes),
            # An episode that ended before the time limit (Ant: the torso left the healthy
            # height range); the demonstrations keep such episodes as they are.
            "ended_early": int(sum(bool(np.any(e.terminations)) for e in episodes)),
            "mean_return": float(np.mean([np.sum(e.rewards) for e in episodes])),
        }
    return {"result": out}


def demonstrations_present(work: str, suite: Suite) -> bool:
    """Whether the demonstration datasets of every source are in the work dir."""
    from gym_trairl.experts.demonstrations import dataset_id_for

    root = Path(work) / "datasets"
    return all((root / dataset_id_for(e)).is_dir() for e in suite.sources)


#: Method fields that are a trainer's options, not config fields (one-shot transfer's).
#: ``adaptation_wgan_weight`` is the one-shot encoder's lambda_WGAN (``OneShotTrainer``'s
#: ``wgan_weight``; the config's own ``wgan_weight`` is the source critic's).
TRAINER_OPTIONS = ("source_model", "cycle_weight", "adaptation_wgan_weight", "relabel")


def config_fields(row: dict) -> dict:
    """A method row's config fields: its fields less the trainer's name and options."""
    return {k: v for k, v in row.items() if k not in ("trainer", *TRAINER_OPTIONS)}


def _trainer(name: str | None, env_ids, config, run_dir: Path, seed: int, resume: bool, **opts):
    """The reward learner of a method: TraIRL (and f-IRL, a TraIRL ablation) or a baseline."""
    from gym_trairl.baselines import trainer_for

    if "source_model" in opts and not Path(opts["source_model"]).exists():
        raise FileNotFoundError(
            f"the source model {opts['source_model']} is not there: run its suite's TraIRL "
            "training of this seed first"
        )
    return trainer_for(name or "trairl", env_ids, config, run_dir, seed=seed, resume=resume, **opts)


def stage_train(work: str, run: str, suite: Suite, preset: str, overrides: dict, seed: int):
    os.environ["MINARI_DATASETS_PATH"] = str(Path(work) / "datasets")
    run_dir = Path(work) / run
    overrides = dict(overrides)
    trainer_name = overrides.pop("trainer", None)
    options = {k: overrides.pop(k) for k in TRAINER_OPTIONS if k in overrides}
    if "adaptation_wgan_weight" in options:
        options["wgan_weight"] = options.pop("adaptation_wgan_weight")
    config = _config(preset, overrides)
    resume = (run_dir / "checkpoint" / "latest.json").exists()
    trainer = _trainer(trainer_name, suite.sources, config, run_dir, seed, resume, **options)
    trainer.train(progress=_progress())
    evaluation = json.loads((run_dir / "source_evaluation.json").read_text())
    last = trainer.history[-1]
    result = {
        "sources": evaluation,
        "final_w1": [last.get(f"w1/source{i}") for i in range(len(suite.sources))],
        "iterations": trainer.iteration,
        "env_steps_per_source": [lrn.env_steps for lrn in trainer.learners],
        "irl_time_s": round(trainer.irl_time, 1),
        "learner_time_s": round(trainer.learner_time, 1),
        "wall_time_s": round(trainer.wall_time, 1),
    }
    files = {
        "reward.safetensors": (run_dir / "reward.safetensors").read_bytes(),
        "log.csv": (run_dir / "log.csv").read_bytes(),
    }
    source_model = run_dir / "source_model.safetensors"  # TraIRL runs: cross-domain transfer
    if source_model.exists():
        files["source_model.safetensors"] = source_model.read_bytes()
    return {"result": result, "files": files}


def stage_transfer(
    work: str, run: str, target: str, reward: bytes | None, preset: str, overrides: dict, seed
):
    from gym_trairl.irl.transfer import transfer

    run_dir = Path(work) / run
    run_dir.mkdir(parents=True, exist_ok=True)
    reward_path = None
    if reward is not None:
        reward_path = run_dir / "reward.safetensors"
        write_bytes_atomic(reward_path, reward)
    # Every reward goes through the same transfer: the reward learner's name is not used.
    # One learner per stage: the runner plans a stage per candidate (transfer_candidates).
    config = _config(preset, {**config_fields(overrides), "transfer_candidates": 1})
    resume = (run_dir / "checkpoint").exists() or (run_dir / "result.json").exists()
    _, record = transfer(
        target, reward_path, config, run_dir, seed=seed, resume=resume, progress=_progress()
    )
    monitor = run_dir / "learner" / "monitor.csv"
    curve = []
    if monitor.exists():
        rows = list(csv.reader(monitor.read_text().splitlines()[2:]))
        curve = [[round(float(r[0]), 1), int(r[1])] for r in rows]
    out = {
        **record,
        "training_episodes": curve,
        "learner_settings": learner_settings(config, target),
    }
    if reward_path is not None:
        episodes = min(5, config.eval_episodes)
        policy = run_dir / "policy.safetensors"
        out["pearson"] = _pearson(reward_path, target, policy, seed, episodes)
    return {"result": out}


def _pearson(reward_path: Path, target: str, policy_path: Path, seed: int, episodes: int = 5):
    """Pearson r of the learned and the true reward on the target states of the
    transferred policy and of the target's shipped expert (when there is one; rolled out
    for this figure only), and on both together."""
    from gym_trairl.analysis.abstraction import reward_correlation, rollout_states
    from gym_trairl.experts import load_expert, load_manifest
    from gym_trairl.rewards import RewardModel

    model = RewardModel.load(reward_path)
    policies = {"transferred": load_expert(policy_path)}
    if target in load_manifest():
        policies["expert"] = load_expert(target)
    rows, states, rewards = {}, [], []
    for name, policy in policies.items():
        s, r = rollout_states(target, policy, episodes, seed=10_000 + seed)
        rows[name] = reward_correlation(model, s, r)
        states.append(s)
        rewards.append(r)
    if len(states) > 1:
        rows["both"] = reward_correlation(model, np.concatenate(states), np.concatenate(rewards))
    return {"episodes": episodes, **rows}


def stage_evaluate(suite: Suite, policy: str, episodes: int) -> dict:
    from gym_trairl.evaluation import evaluate
    from gym_trairl.experts import load_expert, load_manifest

    out = {}
    shipped = load_manifest()
    for env_id in (*suite.sources, *suite.targets):
        if policy == "random":
            out[env_id] = evaluate(env_id, None, episodes=episodes).to_dict()
        elif env_id in shipped:  # a validation target has no expert
            out[env_id] = evaluate(env_id, load_expert(env_id), episodes=episodes).to_dict()
    return {"result": out}


# -- the driver ---------------------------------------------------------------------------


class Stage:
    def __init__(
        self, name: str, folder: Path, fn, args: tuple, needs=(), budget: str = "", present=None
    ):
        self.name, self.folder, self.fn, self.args = name, folder, fn, args
        self.needs, self.budget = tuple(needs), budget
        # ``present()``: whether what the stage left in the work dir (not committed, e.g.
        # the demonstration datasets) is still there; a stage whose record exists but whose
        # work-dir output is gone (a fresh machine) runs again.
        self.present = present

    @property
    def path(self) -> Path:
        return self.folder / f"{self.name}.json"

    def done(self) -> bool:
        return self.path.exists() and (self.present is None or self.present())

    def load(self) -> dict:
        return json.loads(self.path.read_text())

    # -- claims: one invocation runs a stage, another one beside it waits ----------------
    @property
    def claim_path(self) -> Path:
        return self.folder / f"{self.name}.claim"

    def claim(self) -> bool:
        """Claim the stage for this invocation (its host and process id, written
        atomically); False where a live invocation holds it. A claim of a process that no
        longer runs on this host is taken over; one of another host is taken as live."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.claim_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self.claim_owner_alive():
                    return False
                # Stale: move it aside first, so that of two invocations taking it over at
                # once only one succeeds (the other's rename finds nothing).
                aside = self.claim_path.with_name(f"{self.claim_path.name}.stale-{os.getpid()}")
                try:
                    os.rename(self.claim_path, aside)
                except FileNotFoundError:
                    return False
                aside.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump({"host": socket.gethostname(), "pid": os.getpid()}, f)
            return True
        return False

    def claim_owner(self) -> dict | None:
        """The claim's ``{"host", "pid"}``; None where there is none (or it is being
        written: an empty file reads as held by an unknown owner, ``{}``)."""
        try:
            text = self.claim_path.read_text()
        except FileNotFoundError:
            return None
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return {}

    @staticmethod
    def _this_process(owner: dict) -> bool:
        return owner.get("host") == socket.gethostname() and owner.get("pid") == os.getpid()

    def claim_owner_alive(self) -> bool:
        owner = self.claim_owner()
        if owner is None:
            return False
        if not owner or owner.get("host") != socket.gethostname():
            return True
        if self._this_process(owner):
            return False  # this very invocation, interrupted before: its claim is stale
        try:
            os.kill(int(owner["pid"]), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def release(self) -> None:
        """Remove this invocation's claim (never another's)."""
        owner = self.claim_owner()
        if owner and self._this_process(owner):
            self.claim_path.unlink(missing_ok=True)

    def save(self, output: dict, elapsed: float, meta: dict) -> None:
        """Write the stage's files and record; the record's machine fields are those the
        stage ran at (``output["ran_at"]``) where known, else ``meta`` (the invocation's:
        a Ray node outside the repository knows no commit)."""
        ran_at = {k: v for k, v in output.get("ran_at", {}).items() if v}
        for fname, data in output.get("files", {}).items():
            write_bytes_atomic(self.folder / f"{self.name}.{fname}", data)
        # A stage resumed from a checkpoint ran partly in an earlier process: its own
        # cumulative wall time (trainings and transfers record it) counts that part too.
        elapsed = max(elapsed, float(output["result"].get("wall_time_s") or 0.0))
        record = {
            "stage": self.name,
            "result": output["result"],
            "wall_clock_s": round(elapsed, 1),
            "files": sorted(f"{self.name}.{f}" for f in output.get("files", {})),
            **meta,
            **ran_at,
        }
        write_json_atomic(self.path, record)


def _timed(fn, *args):
    """Run a stage in the worker, timed; its output's ``"ran_at"`` is :func:`machine` in the
    worker's process at the stage's start: the commit and date of the code the stage ran,
    not those of the invocation that planned it."""
    ran_at = machine()
    started = time.monotonic()
    output = fn(*args)
    return {**output, "ran_at": ran_at}, time.monotonic() - started


def _on_core(slot: int, core: int, fn, *args):
    """A local stage in its own process: pinned to ``core`` with one torch thread, its
    progress bar on line ``slot`` (refreshed at most twice a minute), timed."""
    one_core(core)
    os.environ.setdefault("TQDM_POSITION", str(slot))
    os.environ.setdefault("TQDM_MININTERVAL", "30")
    return _timed(fn, *args)


def _on_one_thread(fn, *args):
    """A Ray task: one torch thread; Ray's CPU accounting keeps the cores apart."""
    one_core(None)
    return fn(*args)


class RayExecutor:
    """Stages as Ray tasks, one CPU each, on the cluster at ``address`` (``"auto"``, or
    ``HOST:PORT``; ``None`` starts a local Ray instance). ``submit`` returns a
    ``concurrent.futures.Future``, so the driver schedules them as it does local workers;
    results come back to the driver, which alone writes the stage files.
    """

    def __init__(self, address: str | None = None, **init_kwargs):
        try:
            import ray
        except ImportError as error:
            raise SystemExit(
                "--ray-address needs Ray: pip install 'gym_trairl[distributed]'"
            ) from error
        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=address, **init_kwargs)
        # The cluster's workers need not have this script on their path: send the stage
        # functions by value (gym_trairl itself must be installed there).
        for name in (__name__, "common"):
            if name != "__main__":
                ray.cloudpickle.register_pickle_by_value(sys.modules[name])
        self._remote = ray.remote(num_cpus=1)(_on_one_thread)

    def submit(self, fn, *args):
        return self._remote.remote(fn, *args).future()

    def shutdown(self, cancel_futures: bool = False) -> None:
        """Leave the cluster running: it is not ours to stop."""


#: Seconds between looks at the stages another invocation runs.
CLAIM_POLL_S = 30.0


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _kind(name: str) -> str:
    return name.rsplit("-seed", 1)[0]


def run_stages(
    stages: list[Stage], workers: int, meta: dict, executor=None, first_core: int = 0
) -> None:
    """Run every stage not yet done, ``workers`` at a time, each after the ones it needs.

    A stage another live invocation has claimed (:meth:`Stage.claim`) is left to it: this
    one runs what does not need it meanwhile and returns once its record is there too (or
    runs it itself if that invocation stops first)."""
    todo = {s.name: s for s in stages if not s.done()}
    if not todo:
        return
    by_name = {s.name: s for s in stages}
    elsewhere: set[str] = set()  # claimed by another invocation, not yet done
    print(f"[benchmark] {len(todo)} stages to run, {workers} at a time", flush=True)
    own = executor is None
    if own:
        # A fresh process per stage (max_tasks_per_child=1): a stage runs the code as it is
        # when the stage starts, never a mix of modules imported at different times.
        executor = ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), max_tasks_per_child=1
        )
    free_slots = list(range(workers))  # each running local stage holds one slot (a core)
    slot_of: dict = {}
    running: dict = {}
    if own:
        # Stopped (Ctrl-C, SIGTERM): stop the workers too; their stages resume from their
        # checkpoints on the next invocation.
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    # Wall-clock of finished stages of each kind (the name without its seed): the ETA.
    durations: dict[str, list[float]] = {}
    for stage in stages:
        if stage.done():
            durations.setdefault(_kind(stage.name), []).append(stage.load()["wall_clock_s"])
    try:
        while todo or running or elsewhere:
            for name in list(elsewhere):
                if by_name[name].done():
                    elsewhere.discard(name)
                    print(f"[stage] {name} done by another invocation", flush=True)
                elif not by_name[name].claim_owner_alive():
                    elsewhere.discard(name)  # its owner stopped: this invocation may run it
                    todo[name] = by_name[name]
            for name, stage in list(todo.items()):
                if len(running) >= workers:
                    break
                busy = running.values()
                if all(n not in todo and n not in busy and n not in elsewhere for n in stage.needs):
                    if stage.done():  # finished meanwhile by an invocation beside this one
                        del todo[name]
                        continue
                    if not stage.claim():
                        owner = stage.claim_owner() or {}
                        print(
                            f"[stage] {name} is running in another invocation (host "
                            f"{owner.get('host', '?')}, pid {owner.get('pid', '?')}): left to it",
                            flush=True,
                        )
                        elsewhere.add(name)
                        del todo[name]
                        continue
                    args = tuple(a() if callable(a) else a for a in stage.args)
                    if own:
                        slot = free_slots.pop(0)
                        future = executor.submit(_on_core, slot, first_core + slot, stage.fn, *args)
                        slot_of[future] = slot
                    else:
                        future = executor.submit(_timed, stage.fn, *args)
                    running[future] = name
                    del todo[name]
                    seen = durations.get(_kind(name))
                    eta = f", ETA {np.mean(seen) / 60:.0f} min" if seen else ""
                    print(f"[stage] {name} started ({stage.budget}{eta})", flush=True)
            if not running:
                if not todo and not elsewhere:
                    break  # the last stages were another invocation's, and are done
                if not elsewhere:
                    # Nothing runs and nothing is awaited elsewhere, yet no stage could
                    # start: they need each other (a planning error, not a wait).
                    raise RuntimeError(f"stages that need each other: {sorted(todo)}")
                time.sleep(CLAIM_POLL_S)
                continue
            timeout = CLAIM_POLL_S if elsewhere else None
            finished, _ = wait(list(running), timeout=timeout, return_when=FIRST_COMPLETED)
            for future in finished:
                name = running.pop(future)
                if future in slot_of:
                    free_slots.append(slot_of.pop(future))
                stage = by_name[name]
                try:
                    output, elapsed = future.result()
                    stage.save(output, elapsed, meta)
                finally:
                    stage.release()
                durations.setdefault(_kind(name), []).append(elapsed)
                print(f"[stage] {name} done in {elapsed / 60:.1f} min", flush=True)
    except KeyboardInterrupt:
        if own:
            for process in list(getattr(executor, "_processes", {}).values()):
                process.terminate()
        print("[benchmark] interrupted: the unfinished stages resume next time", flush=True)
        raise
    finally:
        for name in running.values():
            by_name[name].release()
        if own:
            executor.shutdown(cancel_futures=True)
            signal.signal(signal.SIGTERM, previous)


def method_stage_names(stages: list[Stage], methods, targets, sources=()) -> set[str]:
    """The names of the stages that train or transfer one of ``methods`` to ``targets``
    or re-train it in ``sources`` (exactly: TraIRL's are not those of a ``TraIRL (...)``
    row)."""
    prefixes = tuple(
        prefix
        for m in methods
        for prefix in (
            f"train-{stage_slug(m)}-seed",
            *(f"transfer-{stage_slug(m)}-{short(t).lower()}-seed" for t in targets),
            *(f"retrain-{stage_slug(m)}-{short(t).lower()}-seed" for t in sources),
        )
    )
    return {s.name for s in stages if s.name.startswith(prefixes)}


def finished_rows(stages: list[Stage], methods, suite: Suite):
    """For ``--table-only``: the stages and methods of the rows whose every stage (of
    :func:`plan`'s ``stages``) has finished, and the methods left out.

    Raises:
        SystemExit: when a stage no method owns (demonstrations, oracle, random, expert) has
            not finished: no row can be read against it.
    """
    owned = {m: method_stage_names(stages, (m,), suite.targets, suite.sources) for m in methods}
    everyone = set().union(*owned.values()) if owned else set()
    # A stage's result file is what the table reads (not what it left in the work dir).
    finished = {s.name for s in stages if s.path.exists()}
    unfinished = [s.name for s in stages if s.name not in everyone | finished]
    if unfinished:
        raise SystemExit(f"--table-only: shared stages not finished: {unfinished}")
    done = tuple(m for m in methods if owned[m] <= finished)
    keep = (set(finished) - everyone) | set().union(*(owned[m] for m in done))
    left_out = tuple(m for m in methods if m not in done)
    return [s for s in stages if s.name in keep], done, left_out


def source_report(suite: Suite, methods, seeds: int, stages: list[Stage]) -> tuple[dict, str]:
    """For ``--train-only``: each finished training's source learners, as data and Markdown.

    Per method and seed: each source's mean true return (and goal rate where the task
    reports one) and, where the random and expert evaluations have finished, the return
    scaled to 0 at random actions' and 1 at the expert's, with their mean over the sources
    (the score by which a suite's reward is chosen); the training's final critic W1.
    Nothing here reads a target.
    """
    by = {s.name: s.load() for s in stages if s.path.exists()}
    refs = {k: by[k]["result"] for k in ("evaluate-random", "evaluate-experts") if k in by}

    def scaled(env_id: str, value: float) -> float | None:
        if len(refs) < 2 or env_id not in refs["evaluate-random"]:
            return None
        low = refs["evaluate-random"][env_id]["mean"]
        high = refs["evaluate-experts"][env_id]["mean"]
        return expert_scaled(low, high, value) if high != low else None

    data: dict = {}
    lines = [
        "| method | seed | "
        + " | ".join(short(e) for e in suite.sources)
        + " | score (random 0, expert 1) | final W1 |",
        "|---|---:|" + "---:|" * len(suite.sources) + "---:|---|",
    ]
    for method in methods:
        data[method] = {}
        for seed in range(seeds):
            record = by.get(f"train-{stage_slug(method)}-seed{seed}")
            if record is None:
                continue
            result = record["result"]
            cells, scores, row = [], [], {"sources": {}, "final_w1": result.get("final_w1")}
            for env_id in suite.sources:
                ev = result["sources"][env_id]
                entry = {"mean": ev["mean"], "goal_share": ev.get("goal_share")}
                entry["scaled"] = scaled(env_id, ev["mean"])
                row["sources"][env_id] = entry
                goal = "" if ev.get("goal_share") is None else f" (goal {ev['goal_share']:.2f})"
                cells.append(f"{ev['mean']:,.1f}{goal}")
                scores.append(entry["scaled"])
            score = None if None in scores else float(np.mean(scores))
            row["score"] = score
            data[method][seed] = row
            w1 = row["final_w1"]
            w1_text = (
                ", ".join("-" if v is None else f"{v:.2f}" for v in w1)
                if isinstance(w1, list)
                else str(w1)
            )
            score_text = "" if score is None else f"{score:.2f}"
            lines.append(
                f"| {method} | {seed} | " + " | ".join(cells) + f" | {score_text} | {w1_text} |"
            )
    return data, "\n".join(lines) + "\n"


def parse_set(items: list[str] | None) -> dict:
    """``--set`` items as config fields (``gym_trairl.irl.config.parse_config_overrides``)."""
    try:
        return parse_config_overrides(items, extra_fields=("trainer", *TRAINER_OPTIONS))
    except ValueError as err:
        raise SystemExit(f"--set: {err}") from None


def _try(k: int) -> str:
    """The suffix of candidate ``k``'s stage and run folder (none for candidate 0, so a
    suite with one candidate per transfer keeps its names)."""
    return f"-try{k}" if k else ""


def transfer_stage_name(method: str, target: str, seed: int, k: int = 0) -> str:
    """The stage of candidate ``k`` of ``method``'s transfer to ``target`` (``"oracle"``
    for the oracle's)."""
    return f"transfer-{stage_slug(method)}-{short(target).lower()}-seed{seed}" + _try(k)


def plan(
    suite_name: str,
    preset: str,
    seeds: int,
    methods,
    overrides: dict,
    tag,
    work,
    results,
    *,
    transfer_learner: str = "recipe",
    retrain_check: bool = False,
):
    """The stages of one suite invocation, and the folders they write (``transfer_learner``:
    see :func:`transfer_overrides`; ``retrain_check``: also the source re-training check,
    :func:`retrain_stage_name`)."""
    suite = SUITES[suite_name]
    if retrain_check and suite.source_model_suite is not None:
        raise SystemExit(
            "--retrain-check re-trains on a suite's sources; a cross-domain suite's source is "
            "its target"
        )
    # --set may name a trainer's options too (cycle_weight=0); the config reads the rest.
    config = _config(preset, config_fields(overrides))  # raises early on an unknown field
    if suite.train_suite is not None and SUITES[suite.train_suite].sources != suite.sources:
        raise ValueError(f"suite {suite_name!r} reuses the training of a suite with other sources")
    for target, other in suite.oracle_suites.items():
        if target not in SUITES[other].targets:
            raise ValueError(
                f"suite {suite_name!r} takes its {short(target)} oracle from {other!r}, "
                f"whose targets are {[short(t) for t in SUITES[other].targets]}"
            )

    def folders(name: str) -> tuple[Path, Path, str]:
        base = results / f"{name}-{preset}" / "stages"
        own = results / f"{name}-{preset}-{tag}" / "stages" if tag else base
        for folder in {base, own}:
            folder.mkdir(parents=True, exist_ok=True)
        return base, own, str(work / f"{name}-{preset}")

    base, own, work_dir = folders(suite_name)
    train_base, train_own, train_work = folders(suite.train_suite or suite_name)
    prefix = train_prefix = f"{tag}/" if tag else ""
    if not any(k not in NOT_TRAINING_FIELDS for k in overrides):
        # A recipe of the transfer alone (e.g. goal_bonus=0): the untagged trainings serve.
        train_own, train_prefix = train_base, ""
    if suite.source_model_suite is not None:
        # The source suite's training under the same recipe, chosen as train_own above: its
        # tagged stages, or the untagged ones for a recipe of the transfer alone.
        source_base, source_own, _ = folders(suite.source_model_suite)
        source_stages = source_own if train_prefix else source_base
    stages = [
        Stage(
            "demonstrations",
            train_base,
            stage_demonstrations,
            (train_work, suite),
            present=lambda: demonstrations_present(train_work, suite),
        )
    ]
    domain = config.for_task(suite.sources[0])  # the suite's domain values (domain_values)
    transfer_budget = f"{domain.transfer_steps:,} steps"
    SAME_AS_TRAIRL.clear()
    SAME_AS_TRAIRL.update(
        m for m in methods if same_recipe_as_trairl(m, preset, config_fields(overrides))
    )
    # A row with TraIRL's recipe reads TraIRL's stages (planned once).
    for method in dict.fromkeys("TraIRL" if m in SAME_AS_TRAIRL else m for m in methods):
        m_over = {**METHODS[method], **overrides}
        if m_over.get("trainer") in ("one-shot", "zero-shot") and suite.source_model_suite is None:
            raise SystemExit(f"{method!r} needs a cross-domain suite (source_model_suite)")
        row = _config(preset, config_fields(m_over)).for_task(suite.sources[0])  # its budget
        train_budget = f"{row.iterations} iterations x {row.learner_steps_per_iteration:,} steps"
        for seed in range(seeds):
            if suite.source_model_suite is not None:
                model_file = source_stages / f"train-trairl-seed{seed}.source_model.safetensors"
                m_over = {**m_over, "source_model": str(model_file)}
                if m_over.get("trainer") == "zero-shot":
                    m_over["relabel"] = dict(suite.goal_features)
            train = Stage(
                f"train-{slug(method)}-seed{seed}",
                train_own,
                stage_train,
                (
                    train_work,
                    f"{train_prefix}train/{slug(method)}/seed{seed}",
                    suite,
                    preset,
                    m_over,
                    seed,
                ),
                needs=("demonstrations",),
                budget=train_budget + " per source",
            )
            stages.append(train)
            reward_file = train_own / f"{train.name}.reward.safetensors"
            for source in suite.sources if retrain_check else ():
                stages.append(
                    Stage(
                        retrain_stage_name(method, source, seed),
                        own,
                        stage_transfer,
                        (
                            work_dir,
                            f"{prefix}retrain/{slug(method)}/{short(source)}/seed{seed}",
                            source,
                            reward_file.read_bytes,
                            preset,
                            transfer_overrides(m_over, transfer_learner),
                            seed,
                        ),
                        needs=(train.name,),
                        budget=f"{config.for_task(source).transfer_steps:,} steps",
                    )
                )
            for target in suite.targets:
                for k in range(config.for_task(target).transfer_candidates):
                    stages.append(
                        Stage(
                            transfer_stage_name(method, target, seed, k),
                            own,
                            stage_transfer,
                            (
                                work_dir,
                                f"{prefix}transfer/{slug(method)}/{short(target)}/seed{seed}"
                                + _try(k),
                                target,
                                reward_file.read_bytes,
                                preset,
                                transfer_overrides(m_over, transfer_learner),
                                candidate_seed(seed, k),
                            ),
                            needs=(train.name,),
                            budget=transfer_budget,
                        )
                    )
    oracle_overrides = transfer_overrides(overrides, transfer_learner)
    for target in suite.targets:
        oracle_base, oracle_work, oracle_prefix = base, work_dir, ""
        if tag and changes_oracle(preset, config_fields(oracle_overrides), target):
            # This recipe's learner is not the untagged oracle's: its own oracle, beside it.
            oracle_base, oracle_prefix = own, prefix
        elif target in suite.oracle_suites:
            oracle_base, _, oracle_work = folders(suite.oracle_suites[target])
        for seed in range(seeds):
            for k in range(config.for_task(target).transfer_candidates):
                stages.append(
                    Stage(
                        transfer_stage_name("oracle", target, seed, k),
                        oracle_base,
                        stage_transfer,
                        (
                            oracle_work,
                            f"{oracle_prefix}oracle/{short(target)}/seed{seed}" + _try(k),
                            target,
                            None,
                            preset,
                            oracle_overrides,
                            candidate_seed(seed, k),
                        ),
                        budget=transfer_budget,
                    )
                )
    for source in suite.sources if retrain_check else ():
        oracle_base, oracle_prefix = base, ""
        if tag and changes_oracle(preset, config_fields(oracle_overrides), source):
            oracle_base, oracle_prefix = own, prefix
        for seed in range(seeds):
            stages.append(
                Stage(
                    retrain_stage_name("oracle", source, seed),
                    oracle_base,
                    stage_transfer,
                    (
                        work_dir,
                        f"{oracle_prefix}retrain/oracle/{short(source)}/seed{seed}",
                        source,
                        None,
                        preset,
                        oracle_overrides,
                        seed,
                    ),
                    budget=f"{config.for_task(source).transfer_steps:,} steps",
                )
            )
    for policy in ("random", "experts"):
        stages.append(
            Stage(f"evaluate-{policy}", base, stage_evaluate, (suite, policy, config.eval_episodes))
        )
    return suite, config, stages


def retrain_stage_name(method: str, source: str, seed: int) -> str:
    """The source re-training check's stage: a fresh learner on ``method``'s reward alone in
    its own source task ``source`` (``"oracle"``: on the source's true reward)."""
    return f"retrain-{stage_slug(method)}-{short(source).lower()}-seed{seed}"


#: Config fields that do not change what a reward learner trains: where its results go,
#: the transfer's budget and evaluation, and the per-domain table (already applied).
NOT_TRAINING_FIELDS = (
    "name",
    "transfer_steps",
    "transfer_candidates",
    "eval_episodes",
    "goal_bonus",
    "transfer_center_reward",
    "domain_values",
)
#: Config fields that only the VAE reads: a method without one (f-IRL on ground states,
#: the baselines) trains the same reward whatever they are.
VAE_FIELDS = (
    "latent_size",
    "encoder_hidden",
    "decoder_hidden",
    "shared_decoder",
    "kl_weight",
    "vae_weight",
    "use_vae_loss",
    "vae_steps",
)
#: The trainers of baselines that build TraIRL's VAE (the others build none).
VAE_TRAINERS = ("airl-abstraction", "sfm-abstraction")


#: Reward learners whose source learners start from their authors' log std instead of the
#: preset's (``gym_trairl.baselines.common.with_learner_log_std``).
OWN_LOG_STD_TRAINERS = ("airl-me", "i2l")


def check_trainings(stages: list[Stage]) -> None:
    """A committed training stage must have been trained with the recipe asked for now:
    its reward file's training config against this invocation's (fields a method does not
    use, such as the VAE's for f-IRL and the baselines, aside)."""
    from gym_trairl.rewards import RewardModel

    for stage in stages:
        if not (stage.name.startswith("train-") and stage.done()):
            continue
        reward = stage.folder / f"{stage.name}.reward.safetensors"
        if not reward.exists():
            continue
        _, _, suite, preset, m_over, _ = stage.args
        wanted = _config(preset, config_fields(m_over)).for_task(suite.sources[0]).to_dict()
        saved = RewardModel.load(reward).config.get("training", {}).get("config")
        if saved is None:
            continue
        known = {k: v for k, v in saved.items() if k in wanted}
        for k, v in known.items():  # a saved config may hold --set FIELD=true as "true"
            if isinstance(wanted[k], bool) and v in ("true", "false"):
                known[k] = v == "true"
        saved = json.loads(json.dumps(type(_config(preset, {})).from_dict(known).to_dict()))
        wanted = json.loads(json.dumps(wanted))
        ignore = set(NOT_TRAINING_FIELDS)
        if "trainer" in m_over:
            ignore |= {"use_encoder_wgan"}  # no WGAN critic to train an encoder with
        if m_over.get("trainer") in ("one-shot", "zero-shot"):
            ignore |= {"latent_size"}  # the source model's
        if m_over.get("trainer") in OWN_LOG_STD_TRAINERS:
            ignore |= {"learner_log_std_init"}  # the method's own (its trainer sets it)
        if m_over.get("trainer") not in (None, *VAE_TRAINERS) or wanted["abstraction"] == "none":
            ignore |= set(VAE_FIELDS)  # no VAE to build or train
        diff = sorted(k for k in wanted if k not in ignore and saved.get(k) != wanted[k])
        if diff:
            raise SystemExit(
                f"{stage.path} was trained with another recipe (differs in {diff}: "
                f"{ {k: saved.get(k) for k in diff} } vs { ({k: wanted[k] for k in diff}) }); "
                "rerun it under another --tag, or move that stage's files away"
            )


def learner_settings(config, target: str) -> dict:
    """``config``'s ``LEARNER_FIELDS`` in ``target``'s domain, as its stage file holds them."""
    values = config.for_task(target).to_dict()
    return json.loads(json.dumps({k: values[k] for k in LEARNER_FIELDS}))


def oracle_settings(settings: dict) -> dict:
    """The learner settings as far as the oracle, which learns from the true reward, sees
    them: ``learner_termination`` "offset" and "penalty" shift only a learned reward, so for
    the oracle they are the env's own terminations ("ignore" is not)."""
    out = dict(settings)
    # A stage file without these fields was trained with the env's terminations and with
    # each learner's default observation normalization (None).
    out.setdefault("learner_termination", "env")
    out.setdefault("learner_normalize_observations", None)
    if out["learner_termination"] in ("offset", "penalty"):
        out["learner_termination"] = "env"
    return out


def changes_oracle(preset: str, overrides: dict, target: str) -> bool:
    """Whether ``overrides`` change what the oracle of ``target`` learns with (its learner,
    budget or evaluation), so that the preset's own oracle stages do not serve them."""

    def settings(over: dict) -> dict:
        return oracle_settings(learner_settings(_config(preset, over), target))

    return settings(overrides) != settings({})


def check_oracles(stages: list[Stage], config) -> None:
    """A committed oracle stage must have been trained with the current learner settings."""
    for stage in stages:
        if stage.name.startswith(("transfer-oracle", "retrain-oracle")) and stage.done():
            target = stage.args[2]  # stage_transfer(work, run, target, ...)
            wanted = oracle_settings(learner_settings(config, target))
            saved = oracle_settings(stage.load()["result"].get("learner_settings") or {})
            if saved != wanted:
                raise SystemExit(
                    f"{stage.path} was trained with other learner settings ({saved}); this run "
                    f"uses {wanted}: remove that stage file to rerun the oracle"
                )


# -- the table ----------------------------------------------------------------------------


def _ratio(value: float, reference: float) -> float | None:
    """``value / reference``, or None where the reference return is not positive (a ratio to
    a zero or negative oracle return says nothing: -81 against -14 would read 5.9)."""
    return value / reference if reference > 0 else None


def _times(ratio: float | None) -> str:
    return "n/a" if ratio is None else f"{ratio:.2f}"


def expert_scaled(random_return: float, expert_return: float, value: float) -> float:
    """``value`` on a scale from random actions' return (0) to the expert's (1): comparable
    across tasks whose returns are negative or near zero (the assistive ones), unlike a
    plain ratio. The score by which a suite's reward is chosen on the sources."""
    return (value - random_return) / (expert_return - random_return)


#: Episodes of the shipped expert and of random actions per task on whose states every
#: row's reward is correlated with the true reward (:func:`reward_pearson`; fewer where the
#: preset evaluates fewer).
PEARSON_EPISODES = 5


@functools.cache
def task_states(env_id: str, episodes: int = PEARSON_EPISODES):
    """The states reached and true rewards of ``episodes`` episodes of ``env_id``'s shipped
    expert (where it has one) and as many of random actions, with which of the two."""
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.experts import load_expert, load_manifest

    policies = {"random": None}
    if env_id in load_manifest():
        policies["expert"] = load_expert(env_id)
    parts = [rollout_states(env_id, p, episodes, seed=20_000) for p in policies.values()]
    states = np.concatenate([p[0] for p in parts])
    rewards = np.concatenate([p[1] for p in parts])
    return states, rewards, "+".join(sorted(policies))


def reward_pearson(
    suite: Suite, seeds: int, methods, stages: list[Stage], episodes: int = PEARSON_EPISODES
) -> dict:
    """Per method, task (sources and targets) and seed: Pearson r of the training's reward
    file and the task's true reward on the shipped expert's and random actions' states.

    The states are the same for every row, so the figure compares rows, identity-output
    rewards included, and on a source it needs no target. ``None`` where a reward file does
    not read the task's observations (a cross-domain row)."""
    from gym_trairl.analysis.abstraction import reward_correlation
    from gym_trairl.rewards import RewardModel

    folders = {s.name: s.folder for s in stages}
    tasks = list(dict.fromkeys([*suite.sources, *suite.targets]))
    states = {t: task_states(t, episodes) for t in tasks}
    out: dict = {}
    for method in methods:
        per_task: dict = {t: [] for t in tasks}
        for seed in range(seeds):
            name = f"train-{stage_slug(method)}-seed{seed}"
            model = RewardModel.load(folders[name] / f"{name}.reward.safetensors")
            for task in tasks:
                s, r, _ = states[task]
                try:
                    per_task[task].append(reward_correlation(model, s, r)["r"])
                except ValueError:
                    per_task[task].append(None)
        out[method] = {t: {"states": states[t][2], "per_seed": v} for t, v in per_task.items()}
    return out


def retrain_results(suite: Suite, seeds: int, methods, stages: list[Stage]) -> dict:
    """The source re-training check (``--retrain-check``) of each method whose every seed
    and source has finished, with the source oracles', read from the stage folders: per
    source, the fresh learner's true return per seed, its oracle's, and their ratio."""
    folders = list(dict.fromkeys(s.folder for s in stages))

    def record(name: str) -> dict | None:
        for folder in folders:
            path = folder / f"{name}.json"
            if path.exists():
                return json.loads(path.read_text())["result"]
        return None

    out: dict = {}
    for method in methods:
        cells = {}
        for source in suite.sources:
            mine = [record(retrain_stage_name(method, source, k)) for k in range(seeds)]
            oracle = [record(retrain_stage_name("oracle", source, k)) for k in range(seeds)]
            if any(r is None for r in mine + oracle):
                break
            returns = [r["evaluation"]["mean"] for r in mine]
            references = [r["evaluation"]["mean"] for r in oracle]
            ratios = [_ratio(m, o) for m, o in zip(returns, references, strict=True)]
            cells[source] = {
                "per_seed": returns,
                "oracle_per_seed": references,
                "over_oracle_per_seed": ratios,
                "iqm_over_oracle": _interval(ratios),
            }
        else:
            out[method] = cells
    return out


def summarize(suite: Suite, config, seeds: int, methods, stages: list[Stage]) -> dict:
    by = {s.name: s.load() for s in stages}
    retrain = retrain_results(suite, seeds, methods, stages)
    episodes = min(PEARSON_EPISODES, config.eval_episodes)
    pearson = reward_pearson(suite, seeds, methods, stages, episodes)
    experts = by["evaluate-experts"]["result"]
    randoms = by["evaluate-random"]["result"]

    def normalized(env_id: str, value: float) -> float:
        return expert_scaled(randoms[env_id]["mean"], experts[env_id]["mean"], value)

    rows: dict[str, dict] = {}
    per_seed_sources: dict[str, list[float]] = {}
    irl_share: dict[str, float] = {}
    for method in methods:
        row: dict = {"sources": {}, "targets": {}}
        trains = [by[f"train-{stage_slug(method)}-seed{s}"]["result"] for s in range(seeds)]
        for env_id in suite.sources:
            means = [t["sources"][env_id]["mean"] for t in trains]
            row["sources"][env_id] = {"mean": float(np.mean(means)), "per_seed": means}
            row["sources"][env_id].update(
                _goal_fields([t["sources"][env_id].get("goal_share") for t in trains])
            )
        # How close each seed's source learners came to their experts: the selection score.
        per_seed_sources[method] = [
            float(np.mean([normalized(e, t["sources"][e]["mean"]) for e in suite.sources]))
            for t in trains
        ]
        row["source_score_per_seed"] = per_seed_sources[method]
        row["final_w1_per_seed"] = [t["final_w1"] for t in trains]
        row["pearson_expert_random"] = pearson[method]
        if method in retrain:
            row["retrain_check"] = retrain[method]
        irl_share[method] = float(
            sum(t["irl_time_s"] for t in trains) / max(sum(t["wall_time_s"] for t in trains), 1e-9)
        )
        for target in suite.targets:
            row["targets"][target] = _target_cell(
                [_chosen(by, method, target, s, config) for s in range(seeds)]
            )
        rows[method] = row
    oracle = {"targets": {}}
    for target in suite.targets:
        oracle["targets"][target] = _target_cell(
            [_chosen(by, "oracle", target, s, config) for s in range(seeds)]
        )
    rows["Oracle"] = oracle
    for label, key in (("Random", "evaluate-random"), ("Expert (shipped)", "evaluate-experts")):
        res = by[key]["result"]
        rows[label] = {
            "sources": {e: _evaluation_cell(res[e]) for e in suite.sources},
            "targets": {e: _evaluation_cell(res[e]) for e in suite.targets if e in res},
        }
    verdicts = {}
    for method in methods:
        for target in suite.targets:
            cell, ref = rows[method]["targets"][target], oracle["targets"][target]
            ratios = [_ratio(m, o) for m, o in zip(cell["per_seed"], ref["per_seed"], strict=True)]
            verdict = {
                "mean_over_oracle": _ratio(cell["mean"], ref["mean"]),
                "per_seed_over_oracle_seed": ratios,
                "min_seed_over_oracle_mean": _ratio(min(cell["per_seed"]), ref["mean"]),
                "max_flipped_share": max(cell["flipped_per_seed"], default=None),
            }
            if target in randoms and ref["mean"] > randoms[target]["mean"]:
                # 0 at random actions' return, 1 at the oracle's: defined where a plain ratio
                # is not (an oracle return at or below zero, as on the assistive tasks).
                low = randoms[target]["mean"]
                verdict["normalized_to_oracle"] = (cell["mean"] - low) / (ref["mean"] - low)
            if "goal_share" in cell and "goal_share" in ref:
                verdict["goal_share"] = cell["goal_share"]
                verdict["oracle_goal_share"] = ref["goal_share"]
                verdict["goal_share_over_oracle"] = (
                    cell["goal_share"] / ref["goal_share"] if ref["goal_share"] > 0 else None
                )
            verdict["per_seed_over_oracle_mean"] = [
                _ratio(m, ref["mean"]) for m in cell["per_seed"]
            ]
            verdict["iqm_over_oracle_mean"] = _interval(verdict["per_seed_over_oracle_mean"])
            if "pearson_per_seed" in cell:
                verdict["pearson_per_seed"] = cell["pearson_per_seed"]
            verdict["pearson_expert_random_per_seed"] = pearson[method][target]["per_seed"]
            verdicts[f"{method} -> {short(target)}"] = verdict
    selection = {
        method: {
            "criterion": "mean over sources of the source learner's true return, 0 at random "
            "actions' and 1 at the expert's",
            "scores": per_seed_sources[method],
            "chosen_seed": int(np.argmax(per_seed_sources[method])),
        }
        for method in methods
    }
    aggregate = {}
    for method in methods:
        by_target = {
            t: verdicts[f"{method} -> {short(t)}"]["per_seed_over_oracle_mean"]
            for t in suite.targets
        }
        if all(None not in v for v in by_target.values()):
            aggregate[method] = interval(by_target)
    timing = {"irl_share_of_training_wall_time": irl_share}
    return {
        "rows": rows,
        "verdicts": verdicts,
        "aggregate_over_targets": aggregate,
        "selection": selection,
        "timing": timing,
    }


def _interval(ratios: list[float | None]) -> dict | None:
    """The IQM and 95 % bootstrap CI over seeds of per-seed ratios to the oracle
    (:mod:`gym_trairl.analysis.uncertainty`), or None where a ratio is undefined."""
    return None if None in ratios else interval(ratios)


def _own_reward_return(record: dict, oracle: bool) -> dict:
    """A transfer record's ``own_reward_return`` (its policy's return on the reward it
    trained on). An oracle record written before it was recorded, whose policy is gone,
    stands in with its evaluation: the same deterministic policy on the same reward, over
    its 25 evaluation episodes instead of 5 selection episodes (``"from": "evaluation"``)."""
    if "own_reward_return" in record:
        return record["own_reward_return"]
    if not oracle:
        raise SystemExit(
            "a transfer stage on a learned reward has no own_reward_return to choose among "
            "candidates by: remove that stage file to rerun it (a finished run folder is "
            "reused and only the return is computed)"
        )
    evaluation = record["evaluation"]
    return {"episodes": evaluation["episodes"], "mean": evaluation["mean"], "from": "evaluation"}


def _chosen(by: dict, method: str, target: str, seed: int, config) -> dict:
    """The record of the candidate kept for ``method``'s transfer to ``target`` (seed
    ``seed``), with every candidate's figures under ``candidates`` when there are several."""
    count = config.for_task(target).transfer_candidates
    records = [by[transfer_stage_name(method, target, seed, k)]["result"] for k in range(count)]
    if count == 1:
        return records[0]
    records = [
        {**r, "own_reward_return": _own_reward_return(r, method == "oracle")} for r in records
    ]
    k = choose_candidate(records)
    candidates = [
        {
            "seed": r["seed"],
            "own_reward_return": r["own_reward_return"]["mean"],
            "true_return": r["evaluation"]["mean"],
            "flipped_share": r["evaluation"].get("flipped_share"),
        }
        for r in records
    ]
    return {**records[k], "chosen_candidate": k, "candidates": candidates}


def _goal_fields(shares: list) -> dict:
    """Per-seed goal shares as a cell's ``goal_share`` (their mean) and ``goal_per_seed``;
    nothing where a seed's task reports no goal."""
    if not shares or any(g is None for g in shares):
        return {}
    return {"goal_share": float(np.mean(shares)), "goal_per_seed": shares}


def _evaluation_cell(evaluation: dict) -> dict:
    out = {"mean": evaluation["mean"], "std": evaluation["std"]}
    if evaluation.get("goal_share") is not None:
        out["goal_share"] = evaluation["goal_share"]
    return out


def _target_cell(records: list[dict]) -> dict:
    returns = np.concatenate([r["evaluation"]["returns"] for r in records])
    flipped = [r["evaluation"].get("flipped_share") for r in records]
    out = {
        "mean": float(np.mean([r["evaluation"]["mean"] for r in records])),
        "std_episodes": float(np.std(returns)),
        "per_seed": [r["evaluation"]["mean"] for r in records],
        "flipped_per_seed": [f for f in flipped if f is not None],
    }
    out.update(_goal_fields([r["evaluation"].get("goal_share") for r in records]))
    if all("candidates" in r for r in records):
        out["chosen_candidate_per_seed"] = [r["chosen_candidate"] for r in records]
        out["candidates_per_seed"] = [r["candidates"] for r in records]
    if all("pearson" in r for r in records):
        # Pearson r of the learned and the true reward on the target (transferred policy's
        # and the target expert's states together, else the transferred policy's alone).
        out["pearson_per_seed"] = [
            r["pearson"].get("both", r["pearson"]["transferred"]) for r in records
        ]
    return out


def markdown(name: str, suite: Suite, args, config, overrides, summary, stages, meta) -> str:
    rows = summary["rows"]
    # (row key, env ID) per column: a cross-domain suite's source and target are one task.
    columns = [("sources", c) for c in suite.sources] + [("targets", c) for c in suite.targets]
    if suite.source_model_suite is not None:
        tags = {"sources": " (adapted learner)", "targets": " (fresh learner)"}
    else:
        tags = {"sources": "", "targets": " (target)"}
    command = f"python benchmarks/transfer.py {name} --preset {args.preset} --seeds {args.seeds}"
    if args.methods and tuple(args.methods) != tuple(suite.methods):
        command += " --methods " + " ".join(f"'{m}'" if " " in m else m for m in args.methods)
    command += "".join(f" --set {k}={v!r}" for k, v in overrides.items())
    command += f" --tag {args.tag}" if args.tag else ""
    if args.transfer_learner != "recipe":
        command += f" --transfer-learner {args.transfer_learner}"
    lines = [
        f"# Transfer: `{name}` ({suite.description}), preset `{args.preset}`, {args.seeds} seeds",
        "",
        f"`{command}`"
        + (" (a validation split: no test target is used)" if suite.role == "validation" else ""),
        "",
        "True return, mean of the per-seed means (each over "
        f"{config.eval_episodes} evaluation episodes). Sources: the reward learners' own RL "
        "learners; targets: a fresh learner trained on the learned reward alone "
        f"({config.for_task(suite.targets[0]).transfer_steps:,} steps, {config.learner} / "
        f"{config.learner_backend}).",
        "",
        *_header(columns, tags, ("target per seed", "torso flipped (share of steps), per seed")),
    ]
    for label, row in rows.items():
        cells = []
        for kind, c in columns:
            # The oracle has target cells only: a source that is also a target (the
            # single-source suites) has no oracle in its source column.
            cell = row.get(kind, {}).get(c)
            if cell is None:
                cells.append("")
            elif "std" in cell:
                cells.append(f"{cell['mean']:,.0f} ± {cell['std']:,.0f}")
            else:
                cells.append(f"{cell['mean']:,.0f}")
        per_seed, flips = [], []
        for t in suite.targets:
            cell = row.get("targets", {}).get(t, {})
            if "per_seed" in cell:
                name = _target_prefix(suite, t)
                per_seed.append(name + ", ".join(f"{x:,.0f}" for x in cell["per_seed"]))
                if cell.get("flipped_per_seed"):
                    flips.append(name + ", ".join(f"{x:.2f}" for x in cell["flipped_per_seed"]))
        lines.append(
            f"| {label} | " + " | ".join(cells) + f" | {'; '.join(per_seed)} | {'; '.join(flips)} |"
        )
    lines += _goal_table(suite, rows, columns, tags, config.eval_episodes)
    demos = next(s for s in stages if s.name == "demonstrations").load()["result"]
    lines += [
        "",
        "Demonstrations (the shipped experts' episodes as they are): "
        + "; ".join(
            f"{short(e)} {d['episodes']} episodes, {d['steps']:,} steps"
            + (
                f", {d['ended_early']} ended early, mean return {d['mean_return']:,.0f}"
                if "ended_early" in d
                else ""
            )
            for e, d in demos.items()
        )
        + ".",
    ]
    lines += [
        "",
        "Against the oracle (same learner, budget and seed on the true reward; a ratio is n/a "
        "where the oracle's return is not positive):",
        "",
    ]
    for key, v in summary["verdicts"].items():
        lines.append(
            f"- {key}: mean {_times(v['mean_over_oracle'])} x the oracle's mean; per seed "
            + ", ".join(_times(r) for r in v["per_seed_over_oracle_seed"])
            + f" x its oracle seed; worst seed {_times(v['min_seed_over_oracle_mean'])} x the "
            "oracle's mean"
            + (
                f"; {v['normalized_to_oracle']:.2f} on a scale from random actions (0) to the "
                "oracle (1)"
                if "normalized_to_oracle" in v
                else ""
            )
            + (
                f"; most flipped {v['max_flipped_share']:.2f}"
                if v["max_flipped_share"] is not None
                else ""
            )
            + (
                f"; goal rate {v['goal_share']:.2f} against the oracle's "
                f"{v['oracle_goal_share']:.2f}"
                + (
                    f" ({v['goal_share_over_oracle']:.2f} x)"
                    if v["goal_share_over_oracle"] is not None
                    else ""
                )
                if "goal_share" in v
                else ""
            )
            + (
                "; Pearson r of the learned and the true reward on the target, per seed "
                + ", ".join(f"{p['r']:.2f} (p {p['p']:.1g})" for p in v["pearson_per_seed"])
                if "pearson_per_seed" in v
                else ""
            )
        )
    lines += _interval_table(suite, summary)
    lines.append(
        f"Pearson r of each row's learned reward and the true reward, per seed, on the states "
        f"of {min(PEARSON_EPISODES, config.eval_episodes)} episodes of the task's shipped expert "
        "and as many of random actions (the same states for every row; random actions' alone "
        "where a task ships no expert):"
    )
    lines.append("")
    for method in summary["rows"]:
        per_task = summary["rows"][method].get("pearson_expert_random")
        if not per_task:
            continue
        lines.append(
            f"- {method}: "
            + "; ".join(
                f"{short(task)} "
                + ", ".join("n/a" if r is None else f"{r:.2f}" for r in cell["per_seed"])
                for task, cell in per_task.items()
            )
        )
    lines.append("")
    checked = {m: r["retrain_check"] for m, r in summary["rows"].items() if "retrain_check" in r}
    if checked:
        lines.append(
            "Source re-training check (`--retrain-check`): a fresh learner on the learned reward "
            "alone in each of its own sources (the transfer's learner and budget), x the same "
            "learner on that source's true reward, per seed; no target is touched. It tells "
            "whether a reward trains a learner where it was learned, not how well it "
            'transfers (docs/training_notes.md, "The source re-training check"):'
        )
        lines.append("")
        for method, cells in checked.items():
            lines.append(
                f"- {method}: "
                + "; ".join(
                    f"{short(source)} "
                    + ", ".join(
                        f"{m:,.0f} ({_times(q)})"
                        for m, q in zip(c["per_seed"], c["over_oracle_per_seed"], strict=True)
                    )
                    + (
                        f", IQM {describe(c['iqm_over_oracle'])}"
                        if c.get("iqm_over_oracle")
                        else ""
                    )
                    for source, c in cells.items()
                )
            )
        lines.append("")
    for label, row in rows.items():
        for target, cell in row.get("targets", {}).items():
            if "candidates_per_seed" not in cell:
                continue
            lines.append(
                f"- {label} -> {short(target)}: {len(cell['candidates_per_seed'][0])} "
                "candidates per seed, true return [its policy's mean return over "
                f"{CANDIDATE_SELECTION_EPISODES} episodes on the reward it trained on, which "
                "chose the one in bold]: "
                + "; ".join(
                    f"seed {s}: "
                    + " / ".join(
                        (
                            f"**{c['true_return']:,.0f}**"
                            if k == chosen
                            else f"{c['true_return']:,.0f}"
                        )
                        + f" [{c['own_reward_return']:,.1f}]"
                        for k, c in enumerate(cands)
                    )
                    for s, (cands, chosen) in enumerate(
                        zip(
                            cell["candidates_per_seed"],
                            cell["chosen_candidate_per_seed"],
                            strict=True,
                        )
                    )
                )
            )
    for method, sel in summary["selection"].items():
        lines.append(
            f"- {method}'s reward to ship, chosen on the sources alone ({sel['criterion']}): "
            f"seed {sel['chosen_seed']} (scores "
            + ", ".join(f"{x:.2f}" for x in sel["scores"])
            + ")"
        )
    irl = summary["timing"]["irl_share_of_training_wall_time"]
    for method in summary["selection"]:
        row = rows[method]
        w1 = row["final_w1_per_seed"]
        lines.append(
            f"- {method}: "
            + (
                "final critic W1 per seed (sources) "
                + "; ".join(" / ".join(f"{w:.2f}" for w in ws) for ws in w1)
                + "; "
                if all(w is not None for ws in w1 for w in ws)
                else ""
            )
            + f"reward-learner updates {100 * irl[method]:.1f}% of training wall time"
        )
    if suite.paper:
        lines += [
            "",
            "Paper (SAC, 1M+ steps): "
            + "; ".join(
                f"{k} " + ", ".join(f"{short(e)} {v:,.0f}" for e, v in cols.items())
                for k, cols in suite.paper.items()
            ),
        ]
    walls = ", ".join(f"{s.name} {s.load()['wall_clock_s'] / 60:.1f}" for s in stages)
    commits = sorted({s.load().get("git_commit") or "unknown" for s in stages})
    lines += [
        "",
        f"Stage wall-clock (min): {walls}.",
        "",
        "The stages ran at commit(s) " + ", ".join(commits) + " (each stage file names its own); "
        "this table was written by:",
        "",
        machine_line(meta),
        "",
    ]
    return "\n".join(lines)


def _interval_table(suite: Suite, summary: dict) -> list[str]:
    """Each method's ratio to the oracle's mean return: IQM [95 % CI] over seeds per target,
    and over every target (the bootstrap stratified by target)."""
    methods = list(summary["selection"])
    aggregate = summary["aggregate_over_targets"]
    if not methods:
        return []
    several = len(suite.targets) > 1
    head = [short(t) for t in suite.targets] + (["all targets"] if several else [])
    seeds = len(next(iter(summary["verdicts"].values()))["per_seed_over_oracle_mean"])
    lines = [
        "",
        f"Ratio to the oracle's mean return, IQM [95 % CI] over {seeds} seeds "
        "(rliable's interquartile mean and percentile bootstrap, stratified by target where "
        "targets are pooled; n/a where the oracle's return is not positive):",
        "",
        "| method | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(head),
    ]
    for method in methods:
        cells = []
        for t in suite.targets:
            cell = summary["verdicts"][f"{method} -> {short(t)}"]["iqm_over_oracle_mean"]
            cells.append("n/a" if cell is None else describe(cell))
        if several:
            cells.append(describe(aggregate[method]) if method in aggregate else "n/a")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _header(columns: list, tags: dict, extra: tuple[str, ...]) -> list[str]:
    """A table's two header lines: a column per task, then the ``extra`` text columns."""
    names = [f"{short(c)}{tags[kind]}" for kind, c in columns]
    return [
        "| | " + " | ".join([*names, *extra]) + " |",
        "|---|" + "---:|" * len(columns) + "---|" * len(extra),
    ]


def _goal_table(suite: Suite, rows: dict, columns: list, tags: dict, episodes: int) -> list[str]:
    """The goal rate table (share of evaluation episodes that reached the goal) of a suite
    whose tasks report ``info["goal_reached"]``; no lines for one whose tasks do not."""
    cells_of = {
        label: [row.get(kind, {}).get(c, {}).get("goal_share") for kind, c in columns]
        for label, row in rows.items()
    }
    if all(g is None for cells in cells_of.values() for g in cells):
        return []
    lines = [
        "",
        f"Goal rate: the share of the {episodes} evaluation episodes in which "
        '`info["goal_reached"]` held at some step (mean over seeds; per seed on the right).',
        "",
        *_header(columns, tags, ("target per seed",)),
    ]
    for label, cells in cells_of.items():
        text = ["" if g is None else f"{g:.2f}" for g in cells]
        per_seed = []
        for kind, c in columns:
            cell = rows[label].get(kind, {}).get(c, {})
            if kind == "targets" and "goal_per_seed" in cell:
                per_seed.append(
                    _target_prefix(suite, c) + ", ".join(f"{g:.2f}" for g in cell["goal_per_seed"])
                )
        lines.append(f"| {label} | " + " | ".join(text) + f" | {'; '.join(per_seed)} |")
    return lines


def _target_prefix(suite: Suite, target: str) -> str:
    """What names a target's per-seed figures in a table cell: nothing with one target."""
    return f"{short(target)}: " if len(suite.targets) > 1 else ""


def curves(
    suite: Suite, table_rows: dict, methods, seeds: int, stages: list[Stage], path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {s.name: s for s in stages}
    n = len(suite.sources) + len(suite.targets)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 3.8), squeeze=False)
    axes = axes[0]
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = dict(zip([*methods, "Oracle"], palette, strict=False))
    for method in methods:
        for seed in range(seeds):
            stage = by[f"train-{stage_slug(method)}-seed{seed}"]
            rows = list(
                csv.DictReader(io.StringIO((stage.folder / f"{stage.name}.log.csv").read_text()))
            )
            steps = [int(r["env_steps"]) / len(suite.sources) for r in rows]
            for i in range(len(suite.sources)):
                ys = [float(r.get(f"true_return/source{i}") or "nan") for r in rows]
                axes[i].plot(
                    steps, ys, color=colors[method], alpha=0.7, label=method if seed == 0 else None
                )
    records = {s.name: s.load() for s in stages if s.name.startswith("transfer-")}
    for j, target in enumerate(suite.targets):
        ax = axes[len(suite.sources) + j]
        for method in [*methods, "Oracle"]:
            for seed in range(seeds):
                # Every candidate's curve (the summary's choice); the ones not kept faint.
                cell = table_rows[method]["targets"][target]
                chosen = cell.get("chosen_candidate_per_seed", [0] * seeds)[seed]
                count = len(cell.get("candidates_per_seed", [[None]] * seeds)[seed])
                stage_method = "oracle" if method == "Oracle" else method
                for k in range(count):
                    name = transfer_stage_name(stage_method, target, seed, k)
                    episodes = records[name]["result"]["training_episodes"]
                    if episodes:
                        r = np.array([e[0] for e in episodes])
                        x = np.cumsum([e[1] for e in episodes])
                        ax.plot(
                            x,
                            r,
                            color=colors[method],
                            alpha=0.7 if k == chosen else 0.2,
                            label=method if seed == 0 and k == chosen else None,
                        )
    for ax, env_id in zip(axes, [*suite.sources, *suite.targets], strict=True):
        ax.set_title(
            ("target: " if env_id in suite.targets else "source: ") + short(env_id), fontsize=9
        )
        ax.set_xlabel("env steps (per task)")
        ax.set_ylabel("true return (training episodes)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    plt.close(fig)


def main(argv: list[str] | None = None, executor=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("suite", choices=sorted(SUITES))
    parser.add_argument("--preset", default=None, help="cpu (default), paper or smoke")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--methods",
        nargs="+",
        default=None,
        choices=sorted(METHODS) + sorted(METHOD_GROUPS),
        help="methods (rows), or groups of them: " + ", ".join(METHOD_GROUPS),
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--first-core",
        type=int,
        default=0,
        help="pin the workers to cores K, K+1, ... (two invocations side by side: give the "
        "second --first-core 1 and each --workers 1)",
    )
    parser.add_argument("--set", action="append", metavar="FIELD=VALUE", dest="overrides")
    parser.add_argument("--tag", default=None, help="names the result folder of a --set recipe")
    parser.add_argument(
        "--transfer-learner",
        choices=("recipe", "preset"),
        default="recipe",
        help="the learner of the transfers and the oracle: the recipe's (--set's learner "
        "fields hold for every learner) or the preset's (they hold for the source learners "
        "alone, and the preset's oracle stages serve)",
    )
    parser.add_argument("--work-dir", type=Path, default=Path("runs/benchmarks"))
    parser.add_argument("--results-dir", type=Path, default=RESULTS_DIR)
    parser.add_argument(
        "--shared-only",
        action="store_true",
        help="run only the stages no reward recipe changes (demonstrations, oracle, random, "
        "expert) and write no table: they can run while a recipe is still being chosen",
    )
    parser.add_argument(
        "--methods-only",
        action="store_true",
        help="run only the methods' stages (demonstrations, training, transfer) and write no "
        "table: the counterpart of --shared-only, for two invocations side by side",
    )
    parser.add_argument(
        "--train-only",
        action="store_true",
        help="run only the methods' trainings (and the demonstrations they read), write no "
        "table, and print the source learners' returns: a recipe judged on the sources "
        "before any transfer runs",
    )
    parser.add_argument(
        "--retrain-check",
        action="store_true",
        help="also re-train a fresh learner on each method's reward alone in each of its "
        "sources, against that source's oracle (no target is touched); every table then "
        "reports the stages that have finished",
    )
    parser.add_argument(
        "--table-only",
        action="store_true",
        help="run nothing: write the table from the stages already finished, with the rows "
        "whose every stage has finished (the others are named in the table and left out); "
        "the oracle, random and expert stages must have finished",
    )
    parser.add_argument(
        "--ship",
        action="store_true",
        help="copy the TraIRL reward chosen on the sources into the package "
        "(src/gym_trairl/data/rewards/<suite>.safetensors)",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar inside the stages (one line per stage start and end remains)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="run the stages as Ray tasks on this cluster ('auto' or HOST:PORT); "
        "--workers then caps how many run at once",
    )
    args = parser.parse_args(argv)
    suite = SUITES[args.suite]
    args.preset = args.preset or suite.preset or "cpu"
    overrides = parse_set(args.overrides)
    os.environ["TRAIRL_STAGE_PROGRESS"] = "0" if args.no_progress else "1"
    if overrides and not args.tag:
        parser.error("--set changes the recipe: name its result folder with --tag")
    requested = args.methods
    if args.methods:
        args.methods = list(dict.fromkeys(expand_methods(args.methods)))
    methods = () if args.shared_only else tuple(args.methods or suite.methods)
    suite, config, stages = plan(
        args.suite,
        args.preset,
        args.seeds,
        methods,
        overrides,
        args.tag,
        args.work_dir,
        args.results_dir,
        transfer_learner=args.transfer_learner,
        retrain_check=args.retrain_check,
    )
    transfer_config = _config(
        args.preset, config_fields(transfer_overrides(overrides, args.transfer_learner))
    )
    if args.shared_only and args.methods_only:
        parser.error("--shared-only and --methods-only exclude each other")
    if args.train_only and (args.shared_only or args.methods_only or args.table_only):
        parser.error("--train-only excludes --shared-only, --methods-only and --table-only")
    planned = stages
    if args.methods_only or args.train_only:
        if args.train_only:
            own = method_stage_names(stages, methods, ())
        else:
            own = method_stage_names(stages, methods, suite.targets, suite.sources)
        stages = [s for s in stages if s.name == "demonstrations" or s.name in own]
    if not any("demonstrations" in s.needs for s in stages):
        # Nothing here reads them (--shared-only): leave them to the invocation beside this one.
        stages = [s for s in stages if s.name != "demonstrations"]
    check_oracles(stages, transfer_config)
    check_trainings(stages)
    meta = machine()
    left_out: tuple[str, ...] = ()
    if args.table_only:
        if args.shared_only or args.methods_only:
            parser.error("--table-only writes a table; --shared-only and --methods-only write none")
        stages, methods, left_out = finished_rows(stages, methods, suite)
        if not methods:
            raise SystemExit(f"--table-only: no row has finished all its stages ({left_out})")
        args.methods = list(methods)
    else:
        if executor is None and args.ray_address:
            executor = RayExecutor(args.ray_address)
        run_stages(stages, args.workers, meta, executor, args.first_core)
    if args.train_only:
        report, text = source_report(suite, methods, args.seeds, planned)
        print(f"Source learners ({args.suite}, preset {args.preset}):\n\n{text}")
        return {"sources": report}
    if args.shared_only or args.methods_only:
        return {}
    summary = summarize(suite, transfer_config, args.seeds, methods, stages)
    same = [m for m in methods if m in SAME_AS_TRAIRL]  # rows read from TraIRL's stages
    name = table_name(args.suite, args.tag, requested, args.preset)
    data = {
        "suite": args.suite,
        "role": suite.role,
        "description": suite.description,
        "preset": args.preset,
        "overrides": overrides,
        "config": json.loads(json.dumps(config.to_dict())),
        "transfer_learner": args.transfer_learner,
        "seeds": list(range(args.seeds)),
        "sources": suite.sources,
        "targets": suite.targets,
        "methods": methods,
        **summary,
        "rows_not_finished": list(left_out),
        "rows_same_as_trairl": same,
        "stage_wall_clock_s": {s.name: s.load()["wall_clock_s"] for s in stages},
        "machine": meta,
    }
    if args.ship:
        if suite.role != "test" or "TraIRL" not in methods:
            parser.error("--ship needs a test suite with the TraIRL method")
        from gym_trairl.rewards import SHIPPED_REWARDS_DIR

        seed = summary["selection"]["TraIRL"]["chosen_seed"]
        stage = next(s for s in stages if s.name == f"train-trairl-seed{seed}")
        reward = (stage.folder / f"{stage.name}.reward.safetensors").read_bytes()
        write_bytes_atomic(SHIPPED_REWARDS_DIR / f"{args.suite}.safetensors", reward)
        data["shipped"] = {"seed": seed, "file": f"{args.suite}.safetensors"}
    out = args.results_dir
    write_json_atomic(out / f"{name}.json", data)
    text = markdown(args.suite, suite, args, transfer_config, overrides, summary, stages, meta)
    if same:
        text += (
            f"\nSame recipe as TraIRL under `{args.preset}`, so the same stages and figures: "
            f"{', '.join(same)}.\n"
        )
    if left_out:
        text += f"\nNot finished, left out of this table (`--table-only`): {', '.join(left_out)}.\n"
    write_bytes_atomic(out / f"{name}.md", text.encode())
    curves(suite, summary["rows"], methods, args.seeds, stages, out / f"{name}.png")
    write_index(out)  # benchmarks/results/README.md names the new page
    print(text)
    return data


if __name__ == "__main__":
    main()
