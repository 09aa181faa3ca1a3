"""Training curves of expert runs: read from a run's CSV logs, and plotted against the bar.

``trairl expert plot RUN_DIR [RUN_DIR ...] --out curves.png`` draws, per task, each run's
training return (SB3's running mean of the stochastic policy's episode return, the
``rollout/ep_rew_mean`` column of ``logs/segment<n>/progress.csv``) against env steps, with
the paper's expert return and the 80% quality bar for the locomotion tasks, and the run's
evaluated return (deterministic policy, 25 episodes) as a point where the run has one, and
each checkpoint's validation score as a cross for a run trained with ``--validation-episodes``.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from gym_trairl.experts import PAPER_EXPERT_RETURNS, QUALITY_BAR
from gym_trairl.experts.presets import overrides_slug

_STEPS = "time/total_timesteps"
_RETURN = "rollout/ep_rew_mean"


def _segment_number(path: Path) -> int:
    match = re.fullmatch(r"segment(\d+)", path.parent.name)
    return int(match.group(1)) if match else -1


def training_curve(run_dir: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(env_steps, training_return)`` of a run, over all its segments in order.

    Segments are read in numeric order (``segment10`` after ``segment9``); a resumed run's
    rows continue its step count. Rows without a return yet (before the first finished
    episode) are skipped.

    Raises:
        FileNotFoundError: when ``run_dir`` has no ``logs/segment*/progress.csv``.
        ValueError: when the logs hold no row with a training return.
    """
    import csv

    run_dir = Path(run_dir)
    files = sorted((run_dir / "logs").glob("segment*/progress.csv"), key=_segment_number)
    if not files:
        raise FileNotFoundError(
            f"{run_dir} holds no training log: expected logs/segment<n>/progress.csv "
            "(written by `trairl expert train`)"
        )
    steps, returns = [], []
    for path in files:
        with open(path, newline="") as handle:
            for row in csv.DictReader(handle):
                if row.get(_RETURN) and row.get(_STEPS):
                    steps.append(int(float(row[_STEPS])))
                    returns.append(float(row[_RETURN]))
    if not steps:
        raise ValueError(f"{run_dir}: its logs hold no training return yet ({_RETURN})")
    return np.asarray(steps), np.asarray(returns)


def _run_state(run_dir: Path) -> dict | None:
    """A run's state.json, or None if it has none."""
    state_path = run_dir / "state.json"
    return json.loads(state_path.read_text()) if state_path.exists() else None


def _run_label(run_dir: Path, state: dict | None) -> tuple[str, str]:
    """``(env_id, label)`` of a run, from its state (the folder name if it has none)."""
    if state is None:
        return run_dir.parent.name, run_dir.name
    slug = overrides_slug(state.get("hyperparameter_overrides"))
    return state["env_id"], f"{state['preset']}{slug} seed {state['seed']}"


def _evaluated(run_dir: Path) -> tuple[int, dict] | None:
    """``(env_steps, evaluation)`` of a run's exported expert, or None if it has none.

    The steps are the export's own (a run resumed past its export has trained on since)."""
    from gym_trairl.experts.policy import ExpertPolicy

    evaluation, expert = run_dir / "evaluation.json", run_dir / "expert.safetensors"
    if not (evaluation.exists() and expert.exists()):
        return None
    steps = int(ExpertPolicy.load(expert).metadata["env_steps"])
    return steps, json.loads(evaluation.read_text())


def plot_training_curves(
    run_dirs: list[str | os.PathLike], path: str | os.PathLike, smooth: int = 1
) -> Path:
    """Plot the training curves of ``run_dirs`` into ``path`` (PNG), one panel per task.

    ``smooth`` > 1 averages each curve over that many consecutive log rows. The file is
    written to a temporary name and renamed, so it is never half-written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not run_dirs:
        raise ValueError("expected at least one run folder, got none")
    if smooth < 1:
        raise ValueError(f"smooth: expected an int >= 1, got {smooth}")
    by_task: dict[str, list[tuple[str, Path, list[dict], np.ndarray, np.ndarray]]] = {}
    for run in map(Path, run_dirs):
        steps, returns = training_curve(run)
        if smooth > 1 and len(returns) >= smooth:
            kernel = np.ones(smooth) / smooth
            returns = np.convolve(returns, kernel, mode="valid")
            steps = steps[smooth - 1 :]
        state = _run_state(run)
        env_id, label = _run_label(run, state)
        # Per-checkpoint validation scores of a run trained with --validation-episodes.
        validation = (state or {}).get("validation", [])
        by_task.setdefault(env_id, []).append((label, run, validation, steps, returns))

    n = len(by_task)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 3.8 * rows), squeeze=False)
    for ax, (env_id, runs) in zip(axes.flat, by_task.items(), strict=False):
        for label, run, validation, steps, returns in runs:
            (line,) = ax.plot(steps, returns, label=label, linewidth=1.2)
            if validation:
                ax.plot(
                    [v["env_steps"] for v in validation],
                    [v["mean"] for v in validation],
                    "x",
                    color=line.get_color(),
                    markersize=4,
                    alpha=0.7,
                )
            evaluated = _evaluated(run)
            if evaluated is not None:
                at, result = evaluated
                ax.errorbar(
                    [at],
                    [result["mean"]],
                    yerr=[result["std"]],
                    fmt="o",
                    color=line.get_color(),
                    capsize=3,
                )
        paper = PAPER_EXPERT_RETURNS.get(env_id)
        if paper is not None:
            ax.axhline(paper, color="gray", linestyle=":", linewidth=1, label="paper's expert")
            ax.axhline(
                QUALITY_BAR * paper,
                color="black",
                linestyle="--",
                linewidth=1,
                label=f"bar ({QUALITY_BAR:.0%})",
            )
        ax.set_title(env_id, fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("training return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(
        "expert training curves (points: evaluated, 25 episodes, mean ± std; "
        "crosses: validation scores of checkpoints)",
        fontsize=9,
    )
    fig.tight_layout()

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix or '.png'}")
    try:
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path
