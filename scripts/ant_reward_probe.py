"""Why a learner stands still on an Ant reward: the learned reward of standing, flailing and
walking, and its slope along the forward velocity.

For each reward file, on states of the source tasks (their shipped experts' episodes, random
actions' and zero actions', i.e. an ant standing still; a task named with ``--task`` and no
shipped expert gives random and standing states only): the learned reward per step (median
and 5-95 % range), the same for the true reward, and the learned reward's slope along the
forward velocity (observation 13, ``x_velocity``): the mean over the expert's states of
``R(s + v e_13) - R(s)`` per unit of ``v`` for ``v`` in -1..+1, beside the true reward's
(``forward_reward_weight`` 1); and where the learned reward rises from a standing ant: on
the standing states (after ``SETTLE_STEPS``), the central difference of R along each
observation dimension, in units of that dimension's std over the expert's states (the
random actions' for a task without a shipped expert), the steepest dimension and the
forward velocity's slope. A reward that makes PPO walk the way the true reward does
pays for walking over standing about as much, relative to how much it pays for standing over
flailing.

    python scripts/ant_reward_probe.py REWARD.safetensors [...] \\
        [--task TraIRLAnt-Legs12Disabled-v0 ...] [--out benchmarks/results/analysis/NAME]

Writes ``benchmarks/results/analysis/ant-reward-probe.{json,md}`` (``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

X_VELOCITY = 13  # qvel[0] in the 27-dim observation (qpos without x, y, then qvel)
EPISODES = 2
STILL_STEPS = 300
SLOPE_STEPS = (-1.0, -0.5, 0.5, 1.0)
SETTLE_STEPS = 100  # zero actions: the first steps, while the ant settles, are not standing
GRADIENT_EPS = 0.1  # of a dimension's std, for the central differences at standing


def _spread(x: np.ndarray) -> dict:
    lo, mid, hi = np.percentile(x, [5, 50, 95])
    return {"median": float(mid), "p5": float(lo), "p95": float(hi)}


def _standing_gradient(model, sets: dict, task: str, names_of) -> dict:
    """Central differences of the learned reward at the standing states, per dimension."""
    states = sets["standing"][0][SETTLE_STEPS:]
    scale_from = "expert" if "expert" in sets else "random"
    std = sets[scale_from][0].std(axis=0) + 1e-8
    per_std = np.empty(states.shape[1])
    for d in range(states.shape[1]):
        step = np.zeros(states.shape[1])
        step[d] = GRADIENT_EPS * std[d]
        up, down = np.asarray(model(states + step)), np.asarray(model(states - step))
        per_std[d] = float(np.mean(up - down) / (2 * GRADIENT_EPS))
    names = names_of(task, states.shape[1])
    k = int(np.argmax(np.abs(per_std)))
    return {
        "per_std": dict(zip(names, per_std.tolist(), strict=True)),
        "std_from": scale_from,
        "steepest": names[k],
        "steepest_per_std": float(per_std[k]),
        "velocity_per_unit": float(per_std[X_VELOCITY] / std[X_VELOCITY]),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rewards", nargs="+", type=Path, help="reward files")
    parser.add_argument(
        "--task",
        nargs="+",
        default=None,
        help="Ant tasks whose states are probed (default: each reward's sources)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the rollouts (0)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results/analysis/ant-reward-probe"),
        help="output path without suffix (.json and .md are written)",
    )
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.rewards if not p.is_file()]
    if missing:
        parser.error(f"reward files expected, not found: {', '.join(missing)}")

    import gymnasium as gym

    import gym_trairl  # noqa: F401  (registers the tasks)
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.analysis.commands import observation_names
    from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
    from gym_trairl.experts import load_expert, load_manifest
    from gym_trairl.provenance import machine, machine_line
    from gym_trairl.rewards import RewardModel

    models = {str(p): RewardModel.load(p) for p in args.rewards}
    tasks = args.task or sorted({t for m in models.values() for t in m.source_env_ids})
    not_ant = [t for t in tasks if not t.startswith("TraIRLAnt-")]
    if not_ant:
        parser.error(f"Ant tasks expected (observation 13 is x_velocity), found {not_ant}")
    shipped = load_manifest()
    rollouts: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for task in tasks:
        env = gym.make(task)
        zeros = np.zeros(env.action_space.shape)
        env.close()
        rollouts[task] = {
            "random": rollout_states(task, None, EPISODES, args.seed),
            # zero actions: the ant settles and stands
            "standing": rollout_states(
                task, lambda obs, a=zeros: a, 1, args.seed, max_steps=STILL_STEPS
            ),
        }
        if task in shipped:
            rollouts[task]["expert"] = rollout_states(task, load_expert(task), EPISODES, args.seed)
    rows = {}
    for path, model in models.items():
        row = {}
        for task, sets in rollouts.items():
            entry = {}
            for name, (states, true) in sets.items():
                learned = np.asarray(model(states), dtype=np.float64)
                entry[name] = {"learned": _spread(learned), "true": _spread(true)}
            if "expert" in sets:
                states = sets["expert"][0]
                base = np.asarray(model(states), dtype=np.float64)
                slopes = []
                for v in SLOPE_STEPS:
                    moved = states.copy()
                    moved[:, X_VELOCITY] += v
                    slopes.append(float(np.mean(np.asarray(model(moved)) - base) / v))
                entry["velocity_slope"] = float(np.mean(slopes))
            entry["standing_gradient"] = _standing_gradient(model, sets, task, observation_names)
            row[task] = entry
        rows[path] = row
    meta = machine()
    data = {"tasks": tasks, "episodes": EPISODES, "rewards": rows, "machine": meta}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out.with_suffix(".json"), data)
    cmd = " ".join(str(p) for p in args.rewards)
    lines = [
        "# What an Ant reward pays for standing, flailing and walking",
        "",
        f"`python scripts/ant_reward_probe.py {cmd}"
        + (f" --task {' '.join(args.task)}" if args.task else "")
        + "`",
        "",
        f"Per step, median [5-95 %] over {EPISODES} episodes of each task's shipped expert and "
        f"of random actions, and {STILL_STEPS} steps of zero actions (standing). Velocity "
        "slope: the learned reward's mean change per unit of forward velocity (observation "
        "13) on the expert's states; the true reward's is 1.",
        "",
        "| reward | task | states | learned reward | true reward |",
        "|---|---|---|---|---|",
    ]
    for path, row in rows.items():
        label = f"{Path(path).parent.parent.name}/{Path(path).name.split('.')[0]}"
        for task, entry in row.items():
            for name in ("expert", "standing", "random"):
                if name not in entry:
                    continue
                v = entry[name]
                cells = [
                    f"{v[k]['median']:.2f} [{v[k]['p5']:.2f}, {v[k]['p95']:.2f}]"
                    for k in ("learned", "true")
                ]
                lines.append(f"| `{label}` | {task} | {name} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        "| reward | task | velocity slope on the expert's states (per m/s) | at standing: "
        "velocity slope (per m/s) | at standing: steepest dimension (per std) |",
        "|---|---|---:|---:|---|",
    ]
    for path, row in rows.items():
        label = f"{Path(path).parent.parent.name}/{Path(path).name.split('.')[0]}"
        for task, entry in row.items():
            expert = f"{entry['velocity_slope']:.3f}" if "velocity_slope" in entry else ""
            g = entry["standing_gradient"]
            lines.append(
                f"| `{label}` | {task} | {expert} | {g['velocity_per_unit']:.3f} | "
                f"{g['steepest']} {g['steepest_per_std']:+.3f} |"
            )
    lines += ["", machine_line(meta), ""]
    text = "\n".join(lines)
    write_bytes_atomic(args.out.with_suffix(".md"), text.encode())
    print(text)
    return data


if __name__ == "__main__":
    main()
