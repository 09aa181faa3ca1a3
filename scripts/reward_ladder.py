"""Does a learned reward lead a fresh learner from random actions to the expert, or pay only
at the expert? Its value along a ladder of behaviours between the two.

A rung is the task's shipped expert with a share ``eps`` of its steps replaced by uniform
random actions (``eps`` 1: random actions, 0: the expert). On each rung's states, for each
reward file: the learned reward per step (mean and std) beside the true reward, and the
learned reward's *progress* on the rung, ``(R(rung) - R(random)) / (R(expert) - R(random))``
(0 at random actions, 1 at the expert), beside the true reward's. A reward a fresh learner
can climb rises on the middle rungs about as the true reward does; one that is flat there
and jumps at the expert pays only for states the learner cannot reach by chance, whatever
its Pearson r over random and expert states together.

    python scripts/reward_ladder.py REWARD.safetensors [...] --task ENV_ID \\
        [--out benchmarks/results/analysis/NAME]

Writes ``NAME.{json,md,png}`` (default ``benchmarks/results/analysis/reward-ladder``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

RUNGS = (1.0, 0.75, 0.5, 0.25, 0.1, 0.0)
EPISODES = 2


def mixed_policy(expert, action_space, eps: float, seed: int):
    """The expert, with a uniform random action at a share ``eps`` of the steps."""
    rng = np.random.default_rng(seed)
    low, high = action_space.low, action_space.high

    def act(obs):
        if rng.random() < eps:
            return rng.uniform(low, high).astype(action_space.dtype)
        return expert(obs)

    return act


def progress(values: dict[float, float]) -> dict[float, float | None]:
    """Each rung's value on a scale from random actions (0) to the expert (1)."""
    gap = values[0.0] - values[1.0]
    if abs(gap) < 1e-12:
        return {e: None for e in values}
    return {e: float((v - values[1.0]) / gap) for e, v in values.items()}


def label(path: str) -> str:
    p = Path(path)
    return f"{p.parent.parent.name}/{p.name.split('.')[0]}"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rewards", nargs="+", type=Path, help="reward files")
    parser.add_argument("--task", required=True, help="a task with a shipped expert")
    parser.add_argument("--episodes", type=int, default=EPISODES, help="per rung (2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the rollouts (0)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results/analysis/reward-ladder"),
        help="output path without suffix (.json, .md and .png are written)",
    )
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.rewards if not p.is_file()]
    if missing:
        parser.error(f"reward files expected, not found: {', '.join(missing)}")
    if args.episodes < 1:
        parser.error(f"--episodes should be >= 1, found {args.episodes}")

    import gymnasium as gym

    import gym_trairl  # noqa: F401  (registers the tasks)
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
    from gym_trairl.experts import load_expert, load_manifest
    from gym_trairl.provenance import machine, machine_line
    from gym_trairl.rewards import RewardModel

    if args.task not in load_manifest():
        parser.error(f"a task with a shipped expert expected, found {args.task!r}")
    models = {str(p): RewardModel.load(p) for p in args.rewards}
    env = gym.make(args.task)
    for model in models.values():
        model.check_observation_space(env.observation_space, where=args.task)
    expert = load_expert(args.task)
    rungs = {}
    for k, eps in enumerate(RUNGS):
        policy = mixed_policy(expert, env.action_space, eps, args.seed + 1000 * k)
        rungs[eps] = rollout_states(args.task, policy, args.episodes, args.seed)
    env.close()
    true_mean = {e: float(r.mean()) for e, (_, r) in rungs.items()}
    rows = {}
    for path, model in models.items():
        learned = {e: np.asarray(model(s), dtype=np.float64) for e, (s, _) in rungs.items()}
        means = {e: float(v.mean()) for e, v in learned.items()}
        rows[path] = {
            "mean": means,
            "std": {e: float(v.std()) for e, v in learned.items()},
            "progress": progress(means),
        }
    data = {
        "task": args.task,
        "episodes": args.episodes,
        "rungs": list(RUNGS),
        "true": {"mean": true_mean, "progress": progress(true_mean)},
        "rewards": rows,
        "machine": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out.with_suffix(".json"), data)

    def cell(p):
        return "" if p is None else f"{p:.2f}"

    cmd = " ".join(str(p) for p in args.rewards)
    head = " | ".join(f"eps {e:g}" for e in RUNGS)
    lines = [
        f"# What a learned reward pays between random actions and the expert: {args.task}",
        "",
        f"`python scripts/reward_ladder.py {cmd} --task {args.task}`",
        "",
        f"Rungs: the shipped expert with a share eps of its steps replaced by uniform random "
        f"actions ({args.episodes} episodes each). Progress: a rung's mean reward per step on "
        "a scale from random actions (0) to the expert (1).",
        "",
        f"| reward | {head} |",
        "|---|" + "---:|" * len(RUNGS),
        "| true reward, per step | " + " | ".join(f"{true_mean[e]:.2f}" for e in RUNGS) + " |",
        "| true reward, progress | "
        + " | ".join(cell(data["true"]["progress"][e]) for e in RUNGS)
        + " |",
    ]
    for path, row in rows.items():
        lines.append(
            f"| `{label(path)}`, progress | "
            + " | ".join(cell(row["progress"][e]) for e in RUNGS)
            + " |"
        )
    lines += [
        "",
        "Learned reward per step, mean (std over the rung's steps):",
        "",
        f"| reward | {head} |",
        "|---|" + "---:|" * len(RUNGS),
    ]
    for path, row in rows.items():
        cells = [f"{row['mean'][e]:.3f} ({row['std'][e]:.3f})" for e in RUNGS]
        lines.append(f"| `{label(path)}` | " + " | ".join(cells) + " |")
    lines += ["", machine_line(data["machine"]), ""]
    text = "\n".join(lines)
    write_bytes_atomic(args.out.with_suffix(".md"), text.encode())
    _plot(data, args.out.with_suffix(".png"))
    print(text)
    return data


def _plot(data: dict, path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gym_trairl.atomic_files import write_bytes_atomic

    rungs = data["rungs"]
    x = [data["true"]["progress"][e] for e in rungs]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot([0, 1], [0, 1], color="grey", lw=1, ls="--", label="as the true reward")
    for path_, row in data["rewards"].items():
        y = [row["progress"][e] for e in rungs]
        if None in y or None in x:
            continue
        ax.plot(x, y, marker="o", lw=1.2, label=label(path_))
    ax.set_xlabel("true reward's progress (0 random actions, 1 expert)")
    ax.set_ylabel("learned reward's progress")
    ax.set_title(f"Random-to-expert ladder, {data['task']}", fontsize=10)
    ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())


if __name__ == "__main__":
    main()
