"""The suites: each transfer table's source tasks, target tasks and rows, as data."""

from __future__ import annotations

from dataclasses import dataclass, field

from gym_trairl.experts import PAPER_EXPERT_RETURNS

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
        method_options: ``{method: {field: value}}``: a method's fields in this suite, on
            top of :data:`METHODS` (the test suites' I2L without its updates scaled to the
            authors' 5M-step runs: a 4-iteration training would make 611x the table's).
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
    method_options: dict = field(default_factory=dict)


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
        method_options={"I2L": {"i2l_authors_iterations": None}},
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
