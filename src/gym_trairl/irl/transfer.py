"""Algorithm 2 of the paper: train a fresh policy in a target task on a learned reward only.

The target's true reward never reaches the learner: the env is wrapped so that the learner
sees R_theta(mu_phi(s')) alone (the same relabelling :class:`Learner` as in training), and
the true reward is used only afterwards, to evaluate the policy over 25 episodes. A
``config.goal_bonus`` c > 0 shapes the learned reward as R + c * 1[goal reached] (the
paper's assistive targets). With
``reward=None`` the same learner trains on the true reward instead: the oracle of the
benchmark, with the same algorithm and step budget.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from gym_trairl.atomic_files import write_json_atomic
from gym_trairl.evaluation import Evaluation, evaluate
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.learners import Learner
from gym_trairl.irl.tasks import EnvLike, make_env, task_name
from gym_trairl.rewards import RewardModel, as_reward_model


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
        return Evaluation.from_dict(record["evaluation"]), record

    iterations = -(-config.transfer_steps // config.learner_steps_per_iteration)
    learner_config = config.replace(iterations=iterations)
    # The goal shaping of the target (config.goal_bonus; the assistive domain sets it)
    # shapes a learned reward only: the oracle trains on the true reward as it is.
    goal_bonus = config.goal_bonus if model is not None else 0.0
    learner = Learner(
        target, learner_config, seed, model, run_dir / "learner", goal_bonus=goal_bonus
    )
    ckpt = run_dir / "checkpoint"
    state = {"iteration": 0, "wall_time": 0.0}
    if resume and (ckpt / "state.json").exists():
        state = json.loads((ckpt / "state.json").read_text())
        learner.load(ckpt / "learner")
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
        if state["iteration"] % checkpoint_every == 0 or state["iteration"] == iterations:
            tmp = run_dir / "checkpoint.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            learner.save(tmp / "learner")
            write_json_atomic(tmp / "state.json", state)
            shutil.rmtree(ckpt, ignore_errors=True)
            os.replace(tmp, ckpt)
    bar.close()
    learner.export_policy(
        {"trained_on": "true reward" if model is None else "learned reward"}
    ).save(run_dir / "policy.safetensors")
    eval_env = make_env(target)
    try:
        evaluation = evaluate(eval_env, learner.act, episodes=config.eval_episodes, seed=seed)
    finally:
        eval_env.close()
    record = {
        "target": target_id,
        "reward": "true reward (oracle)" if model is None else model.source_env_ids,
        "learner": config.learner,
        "learner_backend": config.learner_backend,
        "goal_bonus": goal_bonus,
        "env_steps": learner.env_steps,
        "seed": seed,
        "wall_time_s": round(state["wall_time"], 1),
        "evaluation": evaluation.to_dict(),
    }
    learner.close()
    write_json_atomic(result_path, record)
    return evaluation, record
