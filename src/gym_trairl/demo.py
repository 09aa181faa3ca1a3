"""The package's demonstration, end to end on a short budget (a few minutes on 2 cores).

Run with ``make demo`` (or ``python -m gym_trairl.demo``). It

1. makes every registered task, rolls out a random policy and prints a table;
2. shows each shipped expert's recorded true return beside the random policy's;
3. if the pretrained HalfCheetah reward is shipped, trains a fresh PPO policy on it alone in
   ``TraIRLHalfCheetah-NoDisability-v0`` (Algorithm 2) and prints its true return beside a
   random policy's and the expert's;
4. collects a few demonstrations from the shipped HalfCheetah experts and runs a few TraIRL
   iterations on them (Algorithm 1), printing the critic's W1 estimate per source;
5. saves a plot of steps 3-4, and a GIF of the policy of step 3.

Everything it writes (datasets, runs, the reward file, ``demo.png``, ``transferred.gif``)
goes to ``demo_output/``.

Parts whose inputs are not shipped yet are skipped with a message saying what is missing.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_trairl
from gym_trairl.evaluation import evaluate
from gym_trairl.rewards import SHIPPED_REWARDS_DIR

TARGET = "TraIRLHalfCheetah-NoDisability-v0"
PRETRAINED_REWARD = SHIPPED_REWARDS_DIR / "halfcheetah.safetensors"


def task_table(episodes: int = 2, seed: int = 0) -> list[dict]:
    """One row per registered ID: observation size, what is disabled, random-policy return.

    ``disabled`` holds the disabled legs (locomotion) or arm joints (assistive tasks)."""
    rows = []
    for env_id in gym_trairl.ENV_IDS:
        env = gym.make(env_id)
        result = evaluate(env, None, episodes=episodes, seed=seed)
        rows.append(
            {
                "env_id": env_id,
                "obs_dim": env.observation_space.shape[0],
                "disabled": getattr(
                    env.unwrapped, "disabled_legs", getattr(env.unwrapped, "disabled_joints", ())
                ),
                "random_return": result.mean,
            }
        )
        env.close()
    return rows


def print_tasks(episodes: int) -> dict[str, float]:
    from gym_trairl.experts import load_manifest

    manifest = load_manifest()
    print(f"gym_trairl {gym_trairl.__version__}: {len(gym_trairl.ENV_IDS)} registered tasks\n")
    header = f"{'ID':40s} {'obs':>4s} {'disabled':>10s} {'random':>9s} {'expert':>9s}"
    print(header)
    print("-" * len(header))
    random_returns = {}
    for row in task_table(episodes):
        expert = manifest.get(row["env_id"], {}).get("return_mean")
        expert_text = f"{expert:9,.0f}" if expert is not None else f"{'-':>9s}"
        disabled = ", ".join(map(str, row["disabled"])) or "none"
        print(
            f"{row['env_id']:40s} {row['obs_dim']:4d} {disabled:>10s} "
            f"{row['random_return']:9,.0f} {expert_text}"
        )
        random_returns[row["env_id"]] = row["random_return"]
    print(
        f"\nrandom: mean true return of {episodes} seeded episodes; expert: the shipped "
        "expert's 25-episode mean (manifest.json); '-': not shipped yet. disabled: legs "
        "(HalfCheetah, Ant) or arm joints (assistive tasks, action index).\n"
    )
    return random_returns


def transfer_demo(steps: int, work: Path, random_return: float):
    if not PRETRAINED_REWARD.exists():
        print(
            "[transfer] skipped: the pretrained HalfCheetah reward is not shipped yet "
            "(trairl reward ship, with the file a benchmark table chose, writes it).\n"
        )
        return None
    from gym_trairl.experts import load_manifest
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    print(f"[transfer] PPO, {steps:,} steps on the shipped learned reward in {TARGET} ...")
    evaluation, record = transfer(
        TARGET, PRETRAINED_REWARD, get_config("cpu", transfer_steps=steps), work / "transfer"
    )
    expert = load_manifest().get(TARGET, {}).get("return_mean")
    print(f"  learned-reward policy: {evaluation}")
    print(f"  random policy:         {random_return:,.1f}")
    print(f"  shipped expert:        {expert:,.1f}" if expert else "  shipped expert: -")
    try:
        from gym_trairl.render import load_policy, record

        policy, _ = load_policy(work / "transfer", TARGET)
        clip = record(
            TARGET, policy, work / "transferred.gif", max_steps=200, every=4, width=320, height=200
        )
        print(f"  a clip of the learned-reward policy: {clip['file']}")
    except Exception as error:  # rendering needs an offscreen GL (MUJOCO_GL=egl)
        print(f"  no clip ({type(error).__name__}: {error}); set MUJOCO_GL=egl to render")
    print()
    return work / "transfer" / "learner" / "monitor.csv"


def training_demo(iterations: int, work: Path):
    from gym_trairl.experts import load_manifest
    from gym_trairl.experts.demonstrations import collect_demonstrations, demonstration_states
    from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config

    sources = [e for e in load_manifest() if e.startswith("TraIRLHalfCheetah-") and e != TARGET]
    if not sources:
        print("[training] skipped: no HalfCheetah source-task expert is shipped yet.\n")
        return None
    print(
        f"[training] {iterations} TraIRL iterations (cpu preset) on 3 demonstrations "
        f"from each shipped source expert: {', '.join(sources)}"
    )
    os.environ["MINARI_DATASETS_PATH"] = str(work / "datasets")
    tasks = []
    for env_id in sources:
        dataset = collect_demonstrations(env_id, episodes=3, seed=0)
        tasks.append(
            SourceTask(env_id, __import__("numpy").concatenate(demonstration_states(dataset)))
        )
    config = get_config("cpu", iterations=iterations)
    trainer = TraIRLTrainer(tasks, config, work / "traIRL", seed=0)
    trainer.train(progress=True)
    for row in trainer.history:
        w1 = "  ".join(f"{row[f'w1/source{i}']:.3f}" for i in range(len(sources)))
        print(f"  iteration {row['iteration']:2d}: W1 per source {w1}")
    print(f"  reward file: {work / 'traIRL' / 'reward.safetensors'}\n")
    return trainer.history


def plot(monitor_csv, history, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if monitor_csv is not None and Path(monitor_csv).exists():
        lines = Path(monitor_csv).read_text().splitlines()[2:]
        returns = [float(line.split(",")[0]) for line in lines]
        steps = np.cumsum([int(line.split(",")[1]) for line in lines])
        axes[0].plot(steps, returns)
    else:
        axes[0].text(
            0.5,
            0.5,
            "not run: no pretrained reward shipped",
            ha="center",
            transform=axes[0].transAxes,
        )
    axes[0].set_title("transfer: true return while training on the learned reward", fontsize=9)
    axes[0].set_xlabel("env steps")
    if history:
        its = [r["iteration"] for r in history]
        for key in [k for k in history[0] if k.startswith("w1/")]:
            axes[1].plot(its, [r[key] for r in history], label=key)
        axes[1].legend(fontsize=8)
    else:
        axes[1].text(
            0.5, 0.5, "not run: no source expert shipped", ha="center", transform=axes[1].transAxes
        )
    axes[1].set_title("training: critic's W1 estimate per source", fontsize=9)
    axes[1].set_xlabel("iteration")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"plot: {path}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=2, help="random-policy episodes per task")
    parser.add_argument("--transfer-steps", type=int, default=100_000)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--work-dir", type=Path, default=Path("demo_output"))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    random_returns = print_tasks(args.episodes)
    work = args.work_dir
    if work.exists():
        shutil.rmtree(work)  # the demo always starts afresh
    work.mkdir(parents=True)
    monitor = transfer_demo(args.transfer_steps, work, random_returns[TARGET])
    history = training_demo(args.iterations, work)
    plot(monitor, history, work / "demo.png")


if __name__ == "__main__":
    main()
