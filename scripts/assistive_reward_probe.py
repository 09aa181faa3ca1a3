"""What a reward learned on feeding rewards in scratch itch: where it sends the tool.

For each reward file, on states of the target task (its shipped expert's and random
actions', rolled out here for this analysis only; no training reads them): Pearson r of the
learned reward with the target's true reward, with minus the tool-to-target distance
(observation 21-23, the vector from the tool tip to the itch), and with minus the distance
of the tool tip (observation 14-16, in the robot's base frame) to where the source expert
holds it in the last 50 steps of its episodes (the mouth, for feeding), and the mean learned
reward per step of each policy. A reward that has learned "bring the tool to the target"
correlates with the first; one that has learned "bring the tool to where the source's
target was" with the second.

    python scripts/assistive_reward_probe.py REWARD.safetensors [...] \\
        [--source TraIRLFeeding-Static-v0] [--target TraIRLScratchItch-Static-v0] \\
        [--policy transferred=RUN/policy.safetensors]

``--policy NAME=FILE`` adds the states of another policy file (a transfer run's
``policy.safetensors``, say) beside the expert's and random actions': a transferred policy
whose learned reward per step lies far above the expert's has found states the reward
overrates, and the distances say where they are.

Writes ``benchmarks/results/analysis/assistive-reward-probe.{json,md}`` (``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

TOOL = slice(14, 17)  # tool-tip position, robot base frame
TO_TARGET = slice(21, 24)  # target minus tool tip
EPISODES = 3


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rewards", nargs="+", type=Path, help="reward files to probe")
    parser.add_argument(
        "--source",
        default="TraIRLFeeding-Static-v0",
        help="the source task whose expert's tool position is compared (default: %(default)s)",
    )
    parser.add_argument(
        "--target",
        default="TraIRLScratchItch-Static-v0",
        help="the task whose states are probed (default: %(default)s)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results/analysis/assistive-reward-probe"),
        help="path stem of the .json and .md written (default: %(default)s)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="also roll out this policy file (ExpertPolicy safetensors) in the target",
    )
    args = parser.parse_args(argv)
    extra = {}
    for item in args.policy:
        name, sep, file = item.partition("=")
        if not sep or not name or not Path(file).is_file():
            parser.error(f"--policy: expected NAME=FILE with an existing file, got {item!r}")
        extra[name] = Path(file)
    missing = [str(p) for p in args.rewards if not p.is_file()]
    if missing:
        parser.error(f"reward files expected, not found: {', '.join(missing)}")

    import gymnasium as gym
    from scipy.stats import pearsonr

    import gym_trairl  # noqa: F401  (registers the tasks)
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
    from gym_trairl.experts import ExpertPolicy, load_expert
    from gym_trairl.provenance import machine, machine_line
    from gym_trairl.rewards import RewardModel

    source_states, _ = rollout_states(args.source, load_expert(args.source), EPISODES, seed=5)
    steps = gym.spec(args.source).max_episode_steps
    ends = source_states.reshape(EPISODES, steps, -1)[:, -50:]
    source_tool = ends[..., TOOL].reshape(-1, 3).mean(0)
    space = gym.make(args.target).action_space
    space.seed(5)
    policies = {"expert": load_expert(args.target), "random": lambda obs: space.sample()}
    policies.update({name: ExpertPolicy.load(file) for name, file in extra.items()})
    rollouts = {
        name: rollout_states(args.target, policy, EPISODES, seed=5)
        for name, policy in policies.items()
    }
    rows = {}
    for path in args.rewards:
        model = RewardModel.load(path)
        row = {}
        for name, (states, true) in rollouts.items():
            learned = np.asarray(model(states), dtype=np.float64)
            to_target = -np.linalg.norm(states[:, TO_TARGET], axis=1)
            to_source = -np.linalg.norm(states[:, TOOL] - source_tool, axis=1)
            row[name] = {
                "r_true": float(pearsonr(learned, true)[0]),
                "r_toward_target": float(pearsonr(learned, to_target)[0]),
                "r_toward_source_target": float(pearsonr(learned, to_source)[0]),
                "mean_learned_reward": float(learned.mean()),
                "mean_distance_to_target": float(-to_target.mean()),
                "mean_distance_to_source_target": float(-to_source.mean()),
            }
        rows[str(path)] = row
    meta = machine()
    data = {
        "source": args.source,
        "target": args.target,
        "episodes": EPISODES,
        "source_tool_position": source_tool.tolist(),
        "rewards": rows,
        "machine": meta,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out.with_suffix(".json"), data)
    lines = [
        f"# Where a reward learned on the sources sends the tool in {args.target}",
        "",
        f"`python scripts/assistive_reward_probe.py {' '.join(str(p) for p in args.rewards)}"
        + "".join(
            f" --{name} {value}"
            for name, value, default in (
                ("source", args.source, "TraIRLFeeding-Static-v0"),
                ("target", args.target, "TraIRLScratchItch-Static-v0"),
                ("out", args.out, Path("benchmarks/results/analysis/assistive-reward-probe")),
            )
            if value != default
        )
        + "".join(f" --policy {item}" for item in args.policy)
        + "`",
        "",
        f"Pearson r of the learned reward over {EPISODES} episodes of the target's expert and "
        "of random actions (target states read for this analysis only): with the true "
        "reward, with minus the tool-to-itch distance, and with minus the distance of the "
        f"tool tip to where the {args.source} expert holds it at the end of its episodes.",
        "",
        "| reward | states | r (true reward) | r (toward the target) | r (toward the source's "
        "target) | mean learned reward | mean distance to the target (m) | to the source's "
        "target (m) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for path, row in rows.items():
        label = f"{Path(path).parent.parent.name}/{Path(path).name.split('.')[0]}"
        for name, v in row.items():
            lines.append(
                f"| `{label}` | {name} | {v['r_true']:.2f} | {v['r_toward_target']:.2f}"
                f" | {v['r_toward_source_target']:.2f} | {v['mean_learned_reward']:.2f}"
                f" | {v['mean_distance_to_target']:.3f}"
                f" | {v['mean_distance_to_source_target']:.3f} |"
            )
    lines += ["", machine_line(meta), ""]
    text = "\n".join(lines)
    write_bytes_atomic(args.out.with_suffix(".md"), text.encode())
    print(text)
    return data


if __name__ == "__main__":
    main()
