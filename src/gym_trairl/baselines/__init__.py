"""The paper's baselines as reward learners beside TraIRL (``benchmarks/transfer.py``
methods): each trains from the same source tasks and demonstrations, with the same RL
learners, checkpoints and resumes the same way, and writes a state-only reward file that
:class:`~gym_trairl.wrappers.AbstractRewardWrapper` applies unchanged.

* :class:`~gym_trairl.baselines.airl_me.AIRLMETrainer`: AIRL with multiple experts.
* :class:`~gym_trairl.baselines.airl_abstraction.AIRLAbstractionTrainer`: the same AIRL
  discriminators on TraIRL's abstract state (the paper's "AIRL with abstraction").
* :class:`~gym_trairl.baselines.sfm.SFMTrainer`: successor feature matching with TraIRL's
  abstract state as its feature function (the paper's "SFM with abstraction").
* :class:`~gym_trairl.baselines.rime.RIMETrainer`: RIME's robust minimum over per-expert
  state-only discriminators.
* :class:`~gym_trairl.baselines.i2l.I2LTrainer`: I2L's Wasserstein critic, priority buffer
  and AIRL-style discriminator, with a state-only reward.

Where a task ends episodes early (Ant's torso height), every learner of every method shifts
its reward so that a step alive is never worth less than ending
(``learner_termination="offset"``, the ``cpu`` preset's for Ant): TraIRL's tanh reward by its
bound, +1; the identity-output rewards of AIRL-ME, I2L and SFM, which have no bound, by
minus their minimum on random actions' states
(:func:`gym_trairl.learners.learner.termination_shift`).
"""

from dataclasses import replace

from gym_trairl.baselines.airl_abstraction import AIRLAbstractionTrainer
from gym_trairl.baselines.airl_me import AIRL_ME, AIRLMEConfig, AIRLMESource, AIRLMETrainer
from gym_trairl.baselines.i2l import I2L, I2LConfig, I2LTrainer, PriorityBuffer
from gym_trairl.baselines.rime import RIME, RIMEConfig, RIMETrainer
from gym_trairl.baselines.sfm import SFM, SFMConfig, SFMTrainer

#: Reward learners by name: ``trainer_for(name, ...)`` builds one from local demonstrations.
#: ``"trairl"`` is Algorithm 1; ``"f-irl"`` the same trainer without the abstraction.
REWARD_LEARNERS = (
    "trairl",
    "one-shot",
    "zero-shot",
    "f-irl",
    "airl-me",
    "airl-abstraction",
    "sfm-abstraction",
    "rime",
    "i2l",
)


def _optional_int(value) -> int | None:
    return None if value is None else int(value)


_NO_AIRL = "has no AIRL-ME discriminator"
#: ``trainer_for`` options of one baseline's own settings: ``{option: (reward learner,
#: its config's field, type, what the option sets, what another learner lacks)}``.
OWN_OPTIONS = {
    "airl_discriminator_steps": (
        "airl-me",
        "discriminator_steps",
        int,
        "sets AIRL-ME's discriminator updates per iteration",
        _NO_AIRL,
    ),
    "airl_gradient_penalty": (
        "airl-me",
        "gradient_penalty",
        float,
        "weighs AIRL-ME's discriminator gradient penalty",
        _NO_AIRL,
    ),
    "airl_penalty_at": (
        "airl-me",
        "gradient_penalty_at",
        str,
        "places AIRL-ME's discriminator gradient penalty",
        _NO_AIRL,
    ),
    "i2l_authors_iterations": (
        "i2l",
        "authors_iterations",
        _optional_int,
        "scales I2L's critic and discriminator updates",
        "has neither",
    ),
}


def trainer_for(
    name: str,
    env_ids,
    config,
    run_dir,
    seed: int = 0,
    resume: bool = False,
    dataset_ids=None,
    workers: int | None = 1,
    ray_address: str | None = None,
    **options,
):
    """The trainer of reward learner ``name`` on the local demonstrations of ``env_ids``.

    Every learner shares the preset's RL learners and budget (``config``); ``"f-irl"``
    replaces ``config.abstraction`` by ``"none"``. ``dataset_ids`` (one per source, default
    each source's own) names the Minari datasets. ``"one-shot"`` is cross-domain transfer
    (:class:`~gym_trairl.irl.cross_domain.OneShotTrainer`): ``env_ids`` is the one target
    task, its demonstrations' first episode the one expert trajectory, and ``options``
    give ``source_model`` (a file) and optionally ``cycle_weight`` and ``wgan_weight``;
    ``"zero-shot"`` the same without a demonstration, ``relabel`` its goal criterion.
    ``"airl-me"`` and ``"i2l"`` take ``baseline_log_std_init``: the initial log std of
    their own learners, instead of their default (:class:`AIRLMEConfig`, :class:`I2LConfig`);
    ``"airl-me"`` also ``airl_discriminator_steps`` (its discriminator updates per
    iteration), ``airl_gradient_penalty`` and ``airl_penalty_at``
    (``AIRLMEConfig.gradient_penalty`` and ``gradient_penalty_at``); ``"i2l"`` also
    ``i2l_authors_iterations`` (:attr:`I2LConfig.authors_iterations`; ``None``: the table's
    update counts, unscaled): :data:`OWN_OPTIONS`. ``workers`` and ``ray_address`` place
    the learners (:class:`~gym_trairl.irl.loop.IRLLoop`).

    Raises:
        ValueError: an unknown name, or not one dataset ID per source.
    """
    from gym_trairl.irl import SourceTask, TraIRLTrainer

    if name not in REWARD_LEARNERS:
        raise ValueError(f"unknown reward learner {name!r}; expected one of {REWARD_LEARNERS}")
    env_ids = list(env_ids)
    datasets = list(dataset_ids) if dataset_ids is not None else [None] * len(env_ids)
    if len(datasets) != len(env_ids):
        raise ValueError(
            f"one dataset ID per source ({len(env_ids)}) expected, got {len(datasets)}"
        )
    pairs = list(zip(env_ids, datasets, strict=True))
    loop = {"seed": seed, "resume": resume, "workers": workers, "ray_address": ray_address}
    if name == "zero-shot":
        from gym_trairl.irl.cross_domain import OneShotTrainer, zero_shot_task

        if len(env_ids) != 1 or not {"source_model", "relabel"} <= set(options):
            raise ValueError(
                "zero-shot transfer takes one target task, a source_model file and a relabel "
                f"goal criterion, found {env_ids} and options {sorted(options)}"
            )
        target = zero_shot_task(env_ids[0], options["relabel"], seed=seed)
        return OneShotTrainer(
            target,
            options.pop("source_model"),
            config,
            run_dir,
            **loop,
            **options,
        )
    if name == "one-shot":
        from gym_trairl.experts.demonstrations import demonstration_states, load_demonstrations
        from gym_trairl.irl.cross_domain import OneShotTrainer

        if len(pairs) != 1 or "source_model" not in options:
            raise ValueError(
                "one-shot transfer takes one target task and a source_model file, found "
                f"{env_ids} and options {sorted(options)}"
            )
        ((env_id, dataset),) = pairs
        first = demonstration_states(load_demonstrations(dataset or env_id))[0]
        return OneShotTrainer(
            SourceTask(env_id, first),
            options.pop("source_model"),
            config,
            run_dir,
            **loop,
            **options,
        )
    own = {}
    for option, (learner, field, kind, what, lacks) in OWN_OPTIONS.items():
        if option in options:
            if name != learner:
                raise ValueError(f"{option} {what}; reward learner {name!r} {lacks}")
            own[field] = kind(options.pop(option))
    if "baseline_log_std_init" in options:
        if name not in ("airl-me", "i2l"):
            raise ValueError(
                "baseline_log_std_init sets the initial log std of AIRL-ME's and I2L's own "
                f"learners; reward learner {name!r} has none (set learner_log_std_init)"
            )
        own["learner_log_std_init"] = float(options.pop("baseline_log_std_init"))
        if name == "i2l":
            own["ant_learner_log_std_init"] = own["learner_log_std_init"]
    if options:
        raise ValueError(f"reward learner {name!r} takes no options, found {sorted(options)}")
    if name in ("airl-me", "airl-abstraction", "sfm-abstraction"):
        sources = [AIRLMESource.from_demonstrations(e, d) for e, d in pairs]
        if name == "airl-me":
            airl = replace(AIRL_ME, **own)
            return AIRLMETrainer(sources, config, run_dir, airl=airl, **loop)
        cls = {"airl-abstraction": AIRLAbstractionTrainer, "sfm-abstraction": SFMTrainer}[name]
        return cls(sources, config, run_dir, **loop)
    sources = [SourceTask.from_demonstrations(e, d) for e, d in pairs]
    if name == "rime":
        return RIMETrainer(sources, config, run_dir, **loop)
    if name == "i2l":
        return I2LTrainer(sources, config, run_dir, i2l=replace(I2L, **own), **loop)
    if name == "f-irl":
        config = config.replace(abstraction="none")
    return TraIRLTrainer(sources, config, run_dir, **loop)


__all__ = [
    "REWARD_LEARNERS",
    "trainer_for",
    "AIRL_ME",
    "I2L",
    "RIME",
    "AIRLMEConfig",
    "AIRLMESource",
    "AIRLMETrainer",
    "AIRLAbstractionTrainer",
    "I2LConfig",
    "I2LTrainer",
    "PriorityBuffer",
    "RIMEConfig",
    "RIMETrainer",
    "SFM",
    "SFMConfig",
    "SFMTrainer",
]
