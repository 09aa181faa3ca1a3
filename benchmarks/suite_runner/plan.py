"""Planning: the stages one invocation needs, in order, and the checks that refuse a
stage whose recorded settings differ from the run's."""

from __future__ import annotations

import json
from pathlib import Path

from gym_trairl.irl.transfer import candidate_seed

from .executors import Stage
from .methods import (
    METHODS,
    SAME_AS_TRAIRL,
    config_fields,
    learner_settings,
    preset_config,
    same_recipe_as_trairl,
    short,
    slug,
    stage_slug,
    transfer_overrides,
)
from .stages import (
    demonstrations_present,
    stage_demonstrations,
    stage_evaluate,
    stage_train,
    stage_transfer,
)
from .suites import SUITES, Suite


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
    config = preset_config(preset, config_fields(overrides))  # raises early on an unknown field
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
        row = preset_config(preset, config_fields(m_over)).for_task(suite.sources[0])  # its budget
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
        wanted = preset_config(preset, config_fields(m_over)).for_task(suite.sources[0]).to_dict()
        saved = RewardModel.load(reward).config.get("training", {}).get("config")
        if saved is None:
            continue
        known = {k: v for k, v in saved.items() if k in wanted}
        for k, v in known.items():  # a saved config may hold --set FIELD=true as "true"
            if isinstance(wanted[k], bool) and v in ("true", "false"):
                known[k] = v == "true"
        saved = json.loads(json.dumps(type(preset_config(preset, {})).from_dict(known).to_dict()))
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
        return oracle_settings(learner_settings(preset_config(preset, over), target))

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
