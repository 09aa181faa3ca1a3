"""Algorithm 2 of the paper: train a fresh policy in a target task on a learned reward only.

The target's true reward never reaches the learner: the env is wrapped so that the learner
sees R_theta(mu_phi(s')) alone (the same relabelling :class:`Learner` as in training), and
the true reward is used only afterwards, to evaluate the policy over 25 episodes. A
``config.goal_bonus`` c > 0 shapes the learned reward as R + c * 1[goal reached] (the
paper's assistive targets). With
``reward=None`` the same learner trains on the true reward instead: the oracle of the
benchmark, with the same algorithm and step budget.

With ``config.transfer_candidates`` K > 1, K fresh learners train (each the full budget, its
own seed) and the one whose trained policy scores highest on the reward it trained on is
kept (:func:`choose_candidate`): a learner that settled in a poor local optimum (a
cheetah running on its back) is set aside by the learned reward itself, without reading the
target's true return. The oracle gets the same K and rule on its own reward.

With ``config.transfer_keep_best_every`` N > 0, every N iterations (and at the end) the
learner's deterministic policy is rated the same way, on its own reward over
``CANDIDATE_SELECTION_EPISODES`` episodes, and the best-rated policy is the transfer's
result, as the experts keep their best checkpoint (on the true reward, their own): a policy
that was walking and has since begun to fall is not the one evaluated.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from gym_trairl.atomic_files import write_json_atomic
from gym_trairl.evaluation import Evaluation, evaluate
from gym_trairl.irl.config import (
    CANDIDATE_SEED_STRIDE,
    CANDIDATE_SELECTION_EPISODES,
    CANDIDATE_SELECTION_SEED_OFFSET,
    TraIRLConfig,
)
from gym_trairl.irl.tasks import EnvLike, make_env, task_name
from gym_trairl.learners.learner import (
    IgnoreTermination,
    Learner,
    alive_offset,
    needs_offset_states,
    random_action_states,
    termination_penalty,
)
from gym_trairl.rewards import RewardModel, as_reward_model


def candidate_seed(seed: int, k: int) -> int:
    """The seed of candidate ``k`` of a transfer with ``seed`` (candidate 0: ``seed``)."""
    return seed + k * CANDIDATE_SEED_STRIDE


def choose_candidate(records: list[dict]) -> int:
    """The index of the candidate to keep: the highest ``own_reward_return["mean"]`` (its
    trained policy's mean return on the reward it trained on, :func:`own_reward_return`);
    the first on a tie.

    Raises:
        ValueError: for no records, or a record without ``own_reward_return``.
    """
    if not records:
        raise ValueError("choose_candidate needs at least one transfer record, found none")
    scores = []
    for i, record in enumerate(records):
        score = (record.get("own_reward_return") or {}).get("mean")
        if score is None:
            raise ValueError(
                f"transfer record {i} has no own_reward_return (its policy's return on the "
                "reward it trained on) to choose by"
            )
        scores.append(float(score))
    return int(max(range(len(scores)), key=lambda i: (scores[i], -i)))


def transfer(
    target: EnvLike,
    reward: RewardModel | str | os.PathLike | None,
    config: TraIRLConfig,
    run_dir: str | os.PathLike,
    seed: int = 0,
    resume: bool = False,
    checkpoint_every: int = 20,
    progress: bool = True,
) -> tuple[Evaluation, dict]:
    """Train a fresh learner in ``target`` on ``reward``; evaluate it on the true reward
    (``config.eval_episodes`` episodes, 25 in the paper and cpu presets).

    With ``config.transfer_candidates`` K > 1, K learners train one after the other (seeds
    :func:`candidate_seed`, run folders ``run_dir/candidate{k}``) and the one
    :func:`choose_candidate` keeps is the result: its policy is copied to
    ``run_dir/policy.safetensors`` and its record, with every candidate's, to
    ``run_dir/result.json``.

    Args:
        target: the target task, a registered env ID or a callable returning a new env (no
            demonstration of it is used, or can be).
        reward: a reward file or :class:`RewardModel`; ``None`` for the oracle (true reward).
        config: the learner settings (``learner``, ``learner_kwargs``, ``transfer_steps``).
        run_dir: where checkpoints, the learner's logs and ``result.json`` are written.
        seed: seed of the learner and env.
        resume: continue a checkpointed run in ``run_dir``.
        checkpoint_every: learner iterations between checkpoints.
        progress: show a progress bar.

    Returns:
        ``(evaluation, record)``; the record (steps, wall-clock, evaluation) is also written
        to ``run_dir/result.json``, and the trained policy to ``run_dir/policy.safetensors``
        (deterministic, numpy: ``gym_trairl.experts.policy.ExpertPolicy.load``).
    """
    config_k = config.for_task(task_name(target))
    if config_k.learner_demo_reset > 0 or config_k.learner_bc_steps > 0:
        raise ValueError(
            f"learner_demo_reset={config_k.learner_demo_reset} and learner_bc_steps="
            f"{config_k.learner_bc_steps} use a source's expert demonstrations; a transfer's "
            "target has none: set both to 0"
        )
    if config_k.transfer_candidates == 1:
        return _transfer_one(
            target, reward, config, run_dir, seed, resume, checkpoint_every, progress
        )
    run_dir = Path(run_dir)
    result_path = run_dir / "result.json"
    if result_path.exists() and not resume:
        raise FileExistsError(f"{run_dir} already holds a finished transfer; use resume=True")
    if result_path.exists():
        record = json.loads(result_path.read_text())
        return Evaluation.from_dict(record["evaluation"]), record
    one = config.replace(
        transfer_candidates=1,
        domain_values={
            d: {k: v for k, v in values.items() if k != "transfer_candidates"}
            for d, values in config.domain_values.items()
        },
    )
    records = []
    for k in range(config_k.transfer_candidates):
        folder = run_dir / f"candidate{k}"
        _, record = _transfer_one(
            target,
            reward,
            one,
            folder,
            candidate_seed(seed, k),
            resume or (folder / "checkpoint").exists(),
            checkpoint_every,
            progress,
        )
        records.append(record)
    chosen = choose_candidate(records)
    shutil.copyfile(
        run_dir / f"candidate{chosen}" / "policy.safetensors", run_dir / "policy.tmp.safetensors"
    )
    os.replace(run_dir / "policy.tmp.safetensors", run_dir / "policy.safetensors")
    record = {
        **records[chosen],
        "seed": seed,
        "chosen_candidate": chosen,
        "candidates": [
            {
                "seed": r["seed"],
                "own_reward_return": r["own_reward_return"],
                "evaluation_mean": r["evaluation"]["mean"],
            }
            for r in records
        ],
    }
    write_json_atomic(result_path, record)
    return Evaluation.from_dict(record["evaluation"]), record


def _transfer_one(
    target: EnvLike,
    reward: RewardModel | str | os.PathLike | None,
    config: TraIRLConfig,
    run_dir: str | os.PathLike,
    seed: int,
    resume: bool,
    checkpoint_every: int,
    progress: bool,
) -> tuple[Evaluation, dict]:
    """One learner of :func:`transfer` (``config.transfer_candidates`` is not read)."""
    from tqdm.auto import tqdm

    run_dir = Path(run_dir)
    result_path = run_dir / "result.json"
    if result_path.exists() and not resume:
        raise FileExistsError(f"{run_dir} already holds a finished transfer; use resume=True")
    model = None if reward is None else as_reward_model(reward)
    target_id = task_name(target)
    config = config.for_task(target_id)  # the target domain's values (config.domain_values)
    env = make_env(target)
    if model is not None:
        model.check_observation_space(env.observation_space, f"target task {target_id}'s")
    env.close()
    if result_path.exists():
        record = json.loads(result_path.read_text())
        if "own_reward_return" not in record and (run_dir / "policy.safetensors").exists():
            # A transfer finished before its policy's own-reward return was recorded.
            record["own_reward_return"] = own_reward_return(
                target, model, config, run_dir / "policy.safetensors", seed
            )
            write_json_atomic(result_path, record)
        return Evaluation.from_dict(record["evaluation"]), record

    iterations = -(-config.transfer_steps // config.learner_steps_per_iteration)
    learner_config = config.replace(iterations=iterations)
    # The goal shaping of the target (config.goal_bonus; the assistive domain sets it)
    # shapes a learned reward only: the oracle trains on the true reward as it is.
    goal_bonus = config.goal_bonus if model is not None else 0.0
    learner = Learner(
        target,
        learner_config,
        seed,
        model,
        run_dir / "learner",
        goal_bonus=goal_bonus,
        center_reward=config.transfer_center_reward and model is not None,
    )
    ckpt = run_dir / "checkpoint"
    state = {"iteration": 0, "wall_time": 0.0}
    keeper = _BestPolicy(target, model, config, seed)
    if resume and (ckpt / "state.json").exists():
        state = json.loads((ckpt / "state.json").read_text())
        learner.load(ckpt / "learner")
        keeper.load(ckpt, state)
    bar = tqdm(
        total=iterations,
        initial=state["iteration"],
        desc=f"transfer {target_id}",
        unit="it",
        disable=not progress,
    )
    while state["iteration"] < iterations:
        started = time.monotonic()
        learner.collect()
        learner.update()
        state["iteration"] += 1
        state["wall_time"] += time.monotonic() - started
        returns = learner.recent_true_returns()[-5:]
        if returns:
            bar.set_postfix(true_return=f"{sum(returns) / len(returns):.0f}")
        bar.update(1)
        every = config.transfer_keep_best_every
        if every and (state["iteration"] % every == 0 or state["iteration"] == iterations):
            keeper.rate(learner, state["iteration"])
        if state["iteration"] % checkpoint_every == 0 or state["iteration"] == iterations:
            tmp = run_dir / "checkpoint.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            learner.save(tmp / "learner")
            keeper.save(tmp, state)
            write_json_atomic(tmp / "state.json", state)
            shutil.rmtree(ckpt, ignore_errors=True)
            os.replace(tmp, ckpt)
    bar.close()
    trained_on = {"trained_on": "true reward" if model is None else "learned reward"}
    policy = keeper.policy if keeper.policy is not None else learner.export_policy(trained_on)
    policy.metadata.update(trained_on)
    policy.save(run_dir / "policy.safetensors")
    act = learner.act if keeper.policy is None else keeper.policy
    eval_env = make_env(target)
    try:
        evaluation = evaluate(eval_env, act, episodes=config.eval_episodes, seed=seed)
    finally:
        eval_env.close()
    record = {
        "target": target_id,
        "reward": "true reward (oracle)" if model is None else model.source_env_ids,
        "learner": config.learner,
        "learner_backend": config.learner_backend,
        "goal_bonus": goal_bonus,
        "center_reward": learner.center_reward,
        "alive_offset": learner.alive_offset,
        "termination_penalty": learner.termination_penalty,
        "env_steps": learner.env_steps,
        "seed": seed,
        "wall_time_s": round(state["wall_time"], 1),
        "learner_returns": _last_returns(learner),
        "own_reward_return": own_reward_return(
            target, model, config, run_dir / "policy.safetensors", seed
        ),
        "evaluation": evaluation.to_dict(),
    }
    if config.transfer_keep_best_every:
        record["kept_policy"] = {"iteration": keeper.iteration, "rated": keeper.ratings}
    learner.close()
    write_json_atomic(result_path, record)
    return evaluation, record


class _BestPolicy:
    """The best-rated policy of a transfer so far (``transfer_keep_best_every``): each
    :meth:`rate` scores the learner's deterministic policy by :func:`own_reward_return` and
    keeps it if it beats every earlier one (the later one on a tie). Saved with, and
    restored from, the transfer's checkpoint."""

    FILE = "kept_policy.safetensors"

    def __init__(self, target, model, config: TraIRLConfig, seed: int):
        self.target, self.model, self.config, self.seed = target, model, config, seed
        self.policy = None
        self.iteration: int | None = None
        self.ratings: list[dict] = []

    def rate(self, learner: Learner, iteration: int) -> None:
        policy = learner.export_policy()
        score = own_reward_return(self.target, self.model, self.config, policy, self.seed)
        self.ratings.append({"iteration": iteration, "own_reward_mean": score["mean"]})
        if self.policy is None or score["mean"] >= max(
            r["own_reward_mean"] for r in self.ratings[:-1]
        ):
            self.policy, self.iteration = policy, iteration

    def save(self, folder: Path, state: dict) -> None:
        state["kept_policy"] = {"iteration": self.iteration, "rated": self.ratings}
        if self.policy is not None:
            self.policy.save(folder / self.FILE)

    def load(self, folder: Path, state: dict) -> None:
        from gym_trairl.experts import load_expert

        kept = state.get("kept_policy") or {}
        self.iteration, self.ratings = kept.get("iteration"), list(kept.get("rated", []))
        if (folder / self.FILE).exists():
            self.policy = load_expert(folder / self.FILE)


def own_reward_return(
    target: EnvLike,
    reward: RewardModel | None,
    config: TraIRLConfig,
    policy_path,
    seed: int,
    episodes: int = CANDIDATE_SELECTION_EPISODES,
) -> dict:
    """The return of a trained transfer policy on the reward its learner trained on: what
    :func:`choose_candidate` ranks candidates by. The target's true reward is not read
    unless ``reward`` is ``None`` (the oracle, whose own reward it is).

    Per step, as the learner saw it (:class:`Learner`): ``reward_scale`` times the learned
    reward of the state reached (plus the offset, or less the penalty on termination, of
    ``learner_termination``), plus ``goal_bonus`` where the target reports
    ``goal_reached``; in the env the learner trained in (without terminations for
    ``learner_termination="ignore"``). The policy is the deterministic one of
    ``policy_path`` (a policy file, or an ExpertPolicy); episode ``i`` resets with seed
    ``CANDIDATE_SELECTION_SEED_OFFSET + seed + i``.

    Returns:
        ``{"episodes", "mean", "returns"}``.
    """
    from gym_trairl.experts import load_expert

    config = config.for_task(task_name(target))
    policy = (
        load_expert(policy_path) if isinstance(policy_path, (str, os.PathLike)) else policy_path
    )
    env = make_env(target)
    if config.learner_termination == "ignore":
        env = IgnoreTermination(env)
    states = random_action_states(target) if needs_offset_states(config, reward) else None
    offset = alive_offset(reward, config, states)
    penalty = termination_penalty(reward, config, states)
    goal_bonus = config.goal_bonus if reward is not None else 0.0
    returns = []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=CANDIDATE_SELECTION_SEED_OFFSET + seed + i)
            total, done = 0.0, False
            while not done:
                obs, env_reward, terminated, truncated, info = env.step(policy(obs))
                if reward is None:
                    total += float(env_reward)
                else:
                    total += config.reward_scale * (float(reward.score_one(obs)) + offset)
                    if terminated:
                        total -= config.reward_scale * penalty
                    if goal_bonus and info.get("goal_reached"):
                        total += goal_bonus
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return {"episodes": episodes, "mean": float(np.mean(returns)), "returns": returns}


def _last_returns(learner: Learner) -> dict:
    """The learner's last training episodes' returns on its own reward (a diagnostic: the
    stochastic training policy's, mostly below its deterministic policy's)."""
    returns = learner.recent_learner_returns()[-CANDIDATE_SELECTION_EPISODES:]
    return {
        "episodes": len(returns),
        "mean": float(np.mean(returns)) if returns else None,
        "returns": [round(r, 3) for r in returns],
    }
