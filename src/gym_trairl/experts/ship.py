"""Shipping a trained expert into the package: the quality bar, the copy, the manifest entry."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from gym_trairl.atomic_files import write_json_atomic
from gym_trairl.experts import (
    GOAL_BAR,
    PAPER_EXPERT_RETURNS,
    QUALITY_BAR,
    _data_dir,
)
from gym_trairl.experts.policy import ExpertPolicy


def meets_quality_bar(evaluation: dict, paper: float | None) -> bool | None:
    """The quality bar: 80% of the paper's return (locomotion), or the goal reached in at
    least 80% of the evaluation episodes (assistive tasks, which report a goal)."""
    if "goal_share" in evaluation:
        return evaluation["goal_share"] >= GOAL_BAR
    return None if paper is None else evaluation["mean"] >= QUALITY_BAR * paper


def ship_expert(
    run_dir: str | os.PathLike,
    data_dir: str | os.PathLike | None = None,
    *,
    allow_below_bar: bool = False,
    reevaluate: bool = False,
) -> dict:
    """Copy a finished run's expert into the package and record it in the manifest.

    Args:
        run_dir: a finished ``trairl expert train`` run (``state.json``,
            ``evaluation.json``, ``expert.safetensors``).
        data_dir: where to ship (default: the package's ``data/experts``).
        allow_below_bar: ship an expert that misses its quality bar (80% of the paper's
            return, or the goal in 80% of the episodes); without it such an expert is
            refused with a :class:`ValueError`, before anything is copied.
        reevaluate: evaluate the run's expert again on the env as it is now (same seed, 25
            episodes) and rewrite ``evaluation.json`` first: for an env whose start
            distribution changed after the run. The manifest entry says so.

    Returns:
        The manifest entry.
    """
    run_dir = Path(run_dir)
    for name in ("state.json", "evaluation.json", "expert.safetensors"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(
                f"{run_dir} is not a finished expert run: expected {name} in it "
                "(written by `trairl expert train`)"
            )
    state = json.loads((run_dir / "state.json").read_text())
    env_id = state["env_id"]
    policy = ExpertPolicy.load(run_dir / "expert.safetensors")
    exported_steps = policy.metadata.get("env_steps")
    selected = state.get("validation_episodes", 0) > 0
    # The checkpoint the run exported: its best on validation, or its last.
    expected_steps = state["selected_env_steps"] if selected else state["timesteps_done"]
    stopped_early = not state.get("completed", True)
    if stopped_early or (exported_steps is not None and int(exported_steps) != expected_steps):
        found = (
            ""
            if exported_steps is None
            else f"the expert file is from {int(exported_steps):,} steps, "
        )
        raise ValueError(
            f"{run_dir}: {found}the run's checkpoint is at {state['timesteps_done']:,} of "
            f"{state['total_timesteps']:,} (a resumed run stopped before its end); finish it "
            "with `trairl expert train ... --resume` before shipping"
        )
    if reevaluate:
        from gym_trairl.evaluation import evaluate

        write_json_atomic(
            run_dir / "evaluation.json", evaluate(env_id, policy, seed=state["seed"]).to_dict()
        )
    evaluation = json.loads((run_dir / "evaluation.json").read_text())
    paper = PAPER_EXPERT_RETURNS.get(env_id)
    meets = meets_quality_bar(evaluation, paper)
    if meets is False and not allow_below_bar:
        if "goal_share" in evaluation:
            found = f"goal reached in {evaluation['goal_share']:.0%} of the episodes"
            expected = f"at least {GOAL_BAR:.0%}"
        else:
            found = f"mean return {evaluation['mean']:.1f}"
            expected = f"at least {QUALITY_BAR:.0%} of the paper's {paper:,.0f}"
        raise ValueError(
            f"{env_id}: the expert in {run_dir} misses its quality bar ({found}, expected "
            f"{expected}); not shipped. Train it longer (--resume --timesteps N), or pass "
            "--force (allow_below_bar=True) to ship it anyway"
        )
    target_dir = Path(data_dir) if data_dir is not None else _data_dir()
    target_dir.mkdir(parents=True, exist_ok=True)
    tmp = target_dir / f".{env_id}.safetensors.tmp"
    shutil.copyfile(run_dir / "expert.safetensors", tmp)
    os.replace(tmp, target_dir / f"{env_id}.safetensors")
    from gym_trairl.experts.presets import get_preset

    preset = get_preset(state["preset"])
    entry = {
        "algorithm": preset.algorithm,
        "preset": state["preset"],
        "env_steps": expected_steps,
        "seed": state["seed"],
        "wall_clock_s": round(state["wall_clock_s"], 1),
        "return_mean": round(evaluation["mean"], 2),
        "return_std": round(evaluation["std"], 2),
        "eval_episodes": evaluation["episodes"],
        "paper_return": paper,
        "share_of_paper": None if paper is None else round(evaluation["mean"] / paper, 3),
        "meets_quality_bar": meets,
        "machine": "2-core CPU (project dev machine)",
    }
    if "goal_share" in evaluation:
        entry["goal_share"] = round(evaluation["goal_share"], 3)
    if state.get("hyperparameter_overrides"):
        entry["hyperparameter_overrides"] = state["hyperparameter_overrides"]
    if selected:
        best = next(v for v in state["validation"] if v["env_steps"] == expected_steps)
        entry["selected_on_validation"] = {
            "episodes": state["validation_episodes"],
            "validation_return": round(best["mean"], 2),
            "checkpoints_compared": len(state["validation"]),
            "run_env_steps": state["timesteps_done"],
        }
    if reevaluate:
        entry["evaluation"] = "re-evaluated on the current env after training"
    manifest_path = target_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    manifest[env_id] = entry
    write_json_atomic(manifest_path, dict(sorted(manifest.items())))
    return entry
