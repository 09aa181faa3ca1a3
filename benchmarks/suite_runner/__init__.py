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

The package: :mod:`.suites` (the tables, as data), :mod:`.methods` (the rows and the
``--set`` fields each stage reads), :mod:`.stages` (what a stage does), :mod:`.plan` (the
stages an invocation needs, and the checks of recorded settings), :mod:`.executors` (worker
processes, Ray, claim files), :mod:`.summary` (a table's figures) and :mod:`.report` (its
Markdown and figure); :mod:`.cli` is the command line.
"""

from .cli import main
from .executors import CLAIM_POLL_S, RayExecutor, Stage, run_stages
from .methods import (
    DEMONSTRATION_FIELDS,
    LEARNER_FIELDS,
    METHOD_GROUPS,
    METHODS,
    SAME_AS_TRAIRL,
    SOURCE_LEARNER_FIELDS,
    config_fields,
    expand_methods,
    parse_set,
    same_recipe_as_trairl,
    short,
    slug,
    stage_slug,
    table_name,
    transfer_overrides,
)
from .plan import (
    changes_oracle,
    check_oracles,
    check_trainings,
    method_stage_names,
    oracle_settings,
    plan,
    retrain_stage_name,
    table_scope,
    transfer_stage_name,
)
from .suites import SUITES, Suite
from .summary import expert_scaled, retrain_results, reward_pearson, source_report, summarize

__all__ = [
    "CLAIM_POLL_S",
    "DEMONSTRATION_FIELDS",
    "LEARNER_FIELDS",
    "METHODS",
    "METHOD_GROUPS",
    "SAME_AS_TRAIRL",
    "SOURCE_LEARNER_FIELDS",
    "SUITES",
    "RayExecutor",
    "Stage",
    "Suite",
    "changes_oracle",
    "check_oracles",
    "check_trainings",
    "config_fields",
    "expand_methods",
    "expert_scaled",
    "main",
    "method_stage_names",
    "oracle_settings",
    "parse_set",
    "plan",
    "retrain_results",
    "retrain_stage_name",
    "reward_pearson",
    "run_stages",
    "same_recipe_as_trairl",
    "short",
    "slug",
    "source_report",
    "stage_slug",
    "summarize",
    "table_name",
    "table_scope",
    "transfer_overrides",
    "transfer_stage_name",
]
