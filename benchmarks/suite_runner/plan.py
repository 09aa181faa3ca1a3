"""Planning: the stages one invocation needs, in order, and the checks that refuse a
stage whose recorded settings differ from the run's."""

from __future__ import annotations

import json
import re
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
from .suites import SUITES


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


#: A stage's seed in its name (``train-trairl-seed2``, ``transfer-...-seed0-try1``).
SEED_IN_NAME = re.compile(r"-seed(\d+)(?:-try\d+)?$")


def _seed_of(name: str) -> int:
    """The seed in a stage's name (:data:`SEED_IN_NAME`)."""
    return int(SEED_IN_NAME.search(name).group(1))


def table_scope(
    suite_name: str,
    preset: str,
    methods,
    seeds: int,
    overrides: dict,
    tag,
    work,
    results,
    *,
    transfer_learner: str = "recipe",
):
    """What a table holds: every row of the suite and tag with finished stages, each with all
    its finished seeds, whatever one invocation asked for, so that a table never loses seeds.

    The rows are ``methods`` and every other row of :data:`METHODS` whose training has
    finished in the folders this suite reads. A row holds the seeds 0, 1, ... whose every
    stage (its training and each transfer) has finished, up to the oracle's. A seed beyond
    ``seeds`` counts once it has finished.

    Returns:
        ``(suite, config, stages, rows, seeds_per_row, left_out)``: the finished stages the
        table reads, its rows, ``{row: seed count}`` and the asked-for rows without one
        finished seed.

    Raises:
        SystemExit: when a stage no row owns (demonstrations, random, expert, the oracle's
            first seed) has not finished: no row can be read against it.
    """
    suite, config, first = plan(
        suite_name,
        preset,
        1,
        methods,
        overrides,
        tag,
        work,
        results,
        transfer_learner=transfer_learner,
    )
    names = {p.stem for f in {s.folder for s in first} for p in f.glob("*.json")}
    found = [
        m
        for m in METHODS
        if m not in methods
        and f"train-{slug(m)}-seed0" in names
        and not same_recipe_as_trairl(m, preset, config_fields(overrides))
        and _plans(suite_name, preset, m, overrides, tag, work, results, transfer_learner)
    ]
    rows = tuple(methods) + tuple(found)
    most = max([seeds, *(int(m.group(1)) + 1 for n in names if (m := SEED_IN_NAME.search(n)))])
    suite, config, stages = plan(
        suite_name,
        preset,
        most,
        rows,
        overrides,
        tag,
        work,
        results,
        transfer_learner=transfer_learner,
    )
    finished = {s.name for s in stages if s.path.exists()}

    def leading_seeds(owned: set[str]) -> int:
        by_seed: dict[int, set[str]] = {}
        for name in owned:
            by_seed.setdefault(_seed_of(name), set()).add(name)
        n = 0
        while n in by_seed and by_seed[n] <= finished:
            n += 1
        return n

    oracle = {s.name for s in stages if s.name.startswith("transfer-oracle-")}
    oracle_seeds = leading_seeds(oracle)
    owned = {m: method_stage_names(stages, (m,), suite.targets) for m in rows}
    everyone = set().union(oracle, *owned.values())
    unfinished = [s.name for s in stages if s.name not in everyone | finished]
    if oracle_seeds == 0:
        unfinished += sorted(oracle - finished)[:1]
    if unfinished:
        raise SystemExit(f"no table: shared stages not finished: {unfinished}")
    seeds_per_row = {m: min(leading_seeds(owned[m]), oracle_seeds) for m in rows}
    kept = tuple(m for m in rows if seeds_per_row[m] > 0)
    left_out = tuple(m for m in methods if m not in kept)
    seeds_per_row = {m: seeds_per_row[m] for m in kept}
    keep = set(finished) - everyone
    keep |= {n for n in oracle if _seed_of(n) < oracle_seeds}
    for m in kept:
        keep |= {n for n in owned[m] if _seed_of(n) < seeds_per_row[m]}
    return suite, config, [s for s in stages if s.name in keep], kept, seeds_per_row, left_out


def _plans(suite_name, preset, method, overrides, tag, work, results, transfer_learner) -> bool:
    """Whether ``method`` is a row this suite can hold (a cross-domain trainer is not one of
    a suite within one domain)."""
    try:
        plan(
            suite_name,
            preset,
            1,
            (method,),
            overrides,
            tag,
            work,
            results,
            transfer_learner=transfer_learner,
        )
    except (SystemExit, ValueError):
        return False
    return True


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
        own_options = SUITES[suite.train_suite or suite_name].method_options.get(method, {})
        m_over = {**METHODS[method], **own_options, **overrides}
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
    "transfer_keep_best_every",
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
    out.setdefault("transfer_keep_best_every", 0)  # a record without it kept the final policy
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
