"""The package's demonstration, end to end on a short budget (a few minutes on 2 cores).

Run with ``make demo`` (or ``python -m gym_trairl.demo``). It

1. makes every registered task, rolls out a random policy and prints a table;
2. shows each shipped expert's recorded true return beside the random policy's;
3. trains a fresh PPO policy on the shipped HalfCheetah reward alone in
   ``TraIRLHalfCheetah-NoDisability-v0`` (Algorithm 2; in a second process, beside steps 1,
   2 and 4) and prints its true return beside a random policy's and the expert's, and how
   far it is from the expert;
4. collects a few demonstrations from the shipped HalfCheetah experts and runs a few TraIRL
   iterations on them (Algorithm 1), printing the critic's W1 estimate per source;
5. saves a plot of steps 3-4, and a GIF of the policy of step 3.

Everything it writes (datasets, runs, the reward file, ``demo.png``, ``transferred.gif``)
goes to ``demo_output/``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_trairl
from gym_trairl.evaluation import evaluate
from gym_trairl.irl.config import CPU
from gym_trairl.rewards import SHIPPED_REWARDS_DIR

TARGET = "TraIRLHalfCheetah-NoDisability-v0"
#: The transfer's budget: twice the ``cpu`` preset's, which the demo's second process trains
#: in about four minutes on one core of the 2-core dev machine (docs/guide.md, "The demo").
DEMO_TRANSFER_STEPS = 2 * CPU.transfer_steps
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
        "expert's 25-episode mean (manifest.json); '-': no expert ships for it. disabled: legs "
        "(HalfCheetah, Ant) or arm joints (assistive tasks, action index).\n"
    )
    return random_returns


def run_transfer(steps: int, work: Path) -> dict:
    """Algorithm 2 on the shipped reward: a fresh PPO learner (the ``cpu`` preset's) trains on
    the learned reward alone in :data:`TARGET`; its evaluation on the true reward. Runs in a
    process of its own, beside the rest of the demo."""
    import torch

    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    torch.set_num_threads(1)
    evaluation, record = transfer(
        TARGET,
        PRETRAINED_REWARD,
        get_config("cpu", transfer_steps=steps),
        work / "transfer",
        progress=False,
    )
    return {
        "mean": evaluation.mean,
        "std": evaluation.std,
        "text": str(evaluation),
        "wall_time_s": record["wall_time_s"],
    }


def report_transfer(result: dict, steps: int, work: Path, random_return: float):
    """Print the transferred policy's true return beside a random policy's and the expert's,
    and how far it is from the expert; record a clip of it."""
    from gym_trairl.experts import load_manifest

    expert = load_manifest().get(TARGET, {}).get("return_mean")
    print(
        f"[transfer] a fresh PPO policy, {steps:,} steps on the shipped learned reward alone "
        f"in {TARGET} ({result['wall_time_s'] / 60:.1f} min):"
    )
    print(f"  learned-reward policy: {result['text']}")
    print(f"  random policy:         {random_return:,.1f}")
    if expert:
        print(f"  shipped expert:        {expert:,.1f}")
        share = (result["mean"] - random_return) / (expert - random_return)
        print(
            f"  the learned-reward policy earns {result['mean'] / expert:.2f} x the expert's "
            f"true return ({share:.2f} of the way from random actions to the expert)"
        )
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
    print(
        f"[training] {iterations} TraIRL iterations (cpu preset) on 3 demonstrations "
        f"from each shipped source expert: {', '.join(sources)}"
    )
    os.environ["MINARI_DATASETS_PATH"] = str(work / "datasets")
    tasks = []
    for env_id in sources:
        dataset = collect_demonstrations(env_id, episodes=3, seed=0)
        tasks.append(SourceTask(env_id, np.concatenate(demonstration_states(dataset))))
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
    lines = Path(monitor_csv).read_text().splitlines()[2:]
    returns = [float(line.split(",")[0]) for line in lines]
    steps = np.cumsum([int(line.split(",")[1]) for line in lines])
    axes[0].plot(steps, returns)
    axes[0].set_title("transfer: true return while training on the learned reward", fontsize=9)
    axes[0].set_xlabel("env steps")
    its = [r["iteration"] for r in history]
    for key in [k for k in history[0] if k.startswith("w1/")]:
        axes[1].plot(its, [r[key] for r in history], label=key)
    axes[1].legend(fontsize=8)
    axes[1].set_title("training: critic's W1 estimate per source", fontsize=9)
    axes[1].set_xlabel("iteration")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"plot: {path}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=2, help="random-policy episodes per task")
    parser.add_argument(
        "--transfer-steps",
        type=int,
        default=DEMO_TRANSFER_STEPS,
        help=f"the transferred learner's env steps ({DEMO_TRANSFER_STEPS:,})",
    )
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--work-dir", type=Path, default=Path("demo_output"))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    work = args.work_dir
    if work.exists():
        shutil.rmtree(work)  # the demo always starts afresh
    work.mkdir(parents=True)
    # The transfer (the longest part) trains in a second process while this one goes on.
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        future = pool.submit(run_transfer, args.transfer_steps, work)
        print(
            f"[transfer] started in a second process: {args.transfer_steps:,} PPO steps on "
            "the shipped HalfCheetah reward\n"
        )
        random_returns = print_tasks(args.episodes)
        history = training_demo(args.iterations, work)
        print("[transfer] waiting for the second process ...")
        result = future.result()
    monitor = report_transfer(result, args.transfer_steps, work, random_returns[TARGET])
    plot(monitor, history, work / "demo.png")


if __name__ == "__main__":
    main()
