"""Learner speed: env steps/s of each learner backend, and the return a transfer reaches.

Two parts, in one run on one machine:

1. **Throughput.** For HalfCheetah and Ant, env steps per second of the TraIRL learner
   (``gym_trairl.learners.learner.Learner``, the collect / update loop of Algorithms 1 and 2)
   for PPO with the ``cpu`` preset, SAC with the expert preset ``cpu-sac``'s settings
   (256x256, SB3's defaults) and SAC with the ``paper`` preset (400x300, batch 1024), each
   with the ``sb3`` (torch) and the ``sbx`` (JAX) backend. HalfCheetah learns from the
   shipped HalfCheetah reward (relabelled, as in transfer), Ant from its true reward. Each
   case runs alone in a fresh process, after warm-up iterations (JAX compiles then).
2. **Return at equal budget.** The ``cpu`` transfer stage (``transfer()``, 350k PPO steps
   in ``TraIRLHalfCheetah-NoDisability-v0`` on the shipped HalfCheetah reward, 25
   evaluation episodes of the true reward) for each backend and seed, ``--workers``
   processes at a time. The bar: the faster backend's stage takes at most half the wall
   time of ``sb3``'s, at a mean true return no lower than ``sb3``'s minus one standard
   deviation of its per-seed means.

    python benchmarks/learner_speed.py [--seeds 3] [--workers 2] [--work-dir DIR]

3. **Trainings with their learners in worker processes** (``--trainings``, a part of its
   own): a HalfCheetah and an Ant ``cpu`` training (TraIRL, seed 0, the test suites'
   sources and 50 demonstrations each), each with its learners in the training's process
   and in 2 worker processes, one after another, alone on the machine. The bars: the
   2-worker training takes at most 0.6 of the sequential one's wall time, with the same
   reward file; the reward side (``irl_time_s``) takes at most 10 % of the sequential
   HalfCheetah training's wall time. Writes ``benchmarks/results/learner_workers.{json,md}``;
   a rerun resumes unfinished trainings and reuses finished ones of the preset's present
   reward-side updates (``COST_FIELDS``; each row names its commit).

    python benchmarks/learner_speed.py --trainings [--work-dir DIR]

Every process runs on a core of its own with one torch thread (two runs share two cores). The
transfers checkpoint under the work dir (default ``runs/benchmarks/learner_speed``) and a
rerun resumes them. Writes ``benchmarks/results/learner_speed.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import CoreQueue, machine, machine_line, one_core, write_results  # noqa: E402

from gym_trairl.atomic_files import write_json_atomic  # noqa: E402

TARGET = "TraIRLHalfCheetah-NoDisability-v0"
BACKENDS = ("sb3", "sbx")
#: Throughput cases: (label, TraIRL preset, overrides, env steps per iteration).
SETTINGS = {
    "PPO cpu": ("cpu", {}, 2048),
    "SAC cpu-sac": (
        "cpu",
        {"learner": "SAC", "learner_net_arch": (256, 256), "learner_kwargs": {}},
        256,
    ),
    "SAC paper": ("paper", {}, 256),
}
DOMAINS = {"HalfCheetah": TARGET, "Ant": "TraIRLAnt-NoDisability-v0"}


def shipped_reward() -> Path:
    import gym_trairl

    return Path(gym_trairl.__file__).parent / "data" / "rewards" / "halfcheetah.safetensors"


def throughput(domain: str, setting: str, backend: str, iterations: int) -> dict:
    """Env steps/s of ``iterations`` collect + update rounds, after two warm-up rounds."""
    one_core(0)
    from gym_trairl.irl import get_config
    from gym_trairl.learners.learner import Learner
    from gym_trairl.rewards import as_reward_model

    preset, overrides, steps = SETTINGS[setting]
    config = get_config(preset, **overrides)
    kwargs = dict(config.learner_kwargs)
    if config.learner == "SAC":
        kwargs["learning_starts"] = steps  # gradient steps from the second round on
    config = config.replace(
        learner_backend=backend,
        learner_steps_per_iteration=steps,
        learner_kwargs=kwargs,
        iterations=iterations + 2,
    )
    env_id = DOMAINS[domain]
    reward = as_reward_model(shipped_reward()) if domain == "HalfCheetah" else None
    learner = Learner(env_id, config, seed=0, reward_fn=reward)
    for _ in range(2):
        learner.collect()
        learner.update()
    started = time.perf_counter()
    for _ in range(iterations):
        learner.collect()
        learner.update()
    elapsed = time.perf_counter() - started
    learner.close()
    return {
        "domain": domain,
        "setting": setting,
        "backend": backend,
        "env_steps": iterations * steps,
        "seconds": round(elapsed, 2),
        "steps_per_s": round(iterations * steps / elapsed, 1),
    }


def transfer_run(work: str, backend: str, seed: int) -> dict:
    """The ``cpu`` transfer stage with one backend and seed (resumes a checkpointed run)."""
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    run = Path(work) / backend / f"seed{seed}"
    config = get_config("cpu", learner_backend=backend)
    resume = (run / "checkpoint").exists() or (run / "result.json").exists()
    evaluation, record = transfer(
        TARGET, shipped_reward(), config, run, seed=seed, resume=resume, progress=False
    )
    return {"backend": backend, "seed": seed, **record}


#: The trainings of part 3: the test suites whose sources they train on.
TRAINING_SUITES = {"HalfCheetah": "halfcheetah", "Ant": "ant"}
#: Learner placements of part 3: worker processes (1: in the training's process).
TRAINING_WORKERS = (1, 2)


#: The fields that set a training's cost besides its learner: a finished training whose
#: values differ from the preset's now (``reward_updates``) is run again.
COST_FIELDS = (
    "iterations",
    "batch_size",
    "vae_steps",
    "critic_steps",
    "reward_steps",
    "warmup_steps",
)


def reward_updates(domain: str) -> dict:
    """The ``cpu`` preset's :data:`COST_FIELDS` in ``domain``'s sources."""
    from suite_runner.suites import SUITES

    from gym_trairl.irl import get_config

    config = get_config("cpu").for_task(SUITES[TRAINING_SUITES[domain]].sources[0])
    return {k: getattr(config, k) for k in COST_FIELDS}


def training_run(work: str, domain: str, workers: int) -> dict:
    """One ``cpu`` TraIRL training of ``domain`` (seed 0) with its learners in ``workers``
    processes; resumes a checkpointed run. Runs in a fresh process that may use every core,
    with torch's default threads (one per core) for the reward side; the learners run on
    one thread each, in the process or in their workers."""
    import hashlib

    os.environ["MINARI_DATASETS_PATH"] = str(Path(work) / "datasets")
    from suite_runner.suites import SUITES

    from gym_trairl.baselines import trainer_for
    from gym_trairl.experts.demonstrations import collect_demonstrations, dataset_id_for
    from gym_trairl.irl import get_config

    suite = SUITES[TRAINING_SUITES[domain]]
    for env_id in suite.sources:
        if not (Path(work) / "datasets" / dataset_id_for(env_id)).is_dir():
            collect_demonstrations(env_id, episodes=suite.demonstrations, seed=0, overwrite=True)
    run = Path(work) / "trainings" / domain / f"workers{workers}"
    resume = (run / "checkpoint" / "latest.json").exists()
    started = time.monotonic()
    trainer = trainer_for(
        "trairl", suite.sources, get_config("cpu"), run, seed=0, resume=resume, workers=workers
    )
    try:
        trainer.train(progress=False)
    finally:
        trainer.close()
    reward = (run / "reward.safetensors").read_bytes()
    from safetensors.numpy import load

    tensors = load(reward)
    digest = hashlib.sha256()
    for key in sorted(tensors):
        digest.update(key.encode() + tensors[key].tobytes())
    return {
        "domain": domain,
        "workers": workers,
        "sources": list(suite.sources),
        "iterations": trainer.iteration,
        "wall_time_s": round(trainer.wall_time, 1),
        "irl_time_s": round(trainer.irl_time, 1),
        "learner_time_s": round(trainer.learner_time, 1),
        "irl_share": round(trainer.irl_time / trainer.wall_time, 4),
        "checkpoint_time_s": round(trainer.checkpoint_time, 1),
        "process_s": round(time.monotonic() - started, 1),
        "resumed": resume,
        "reward_tensors_sha256": digest.hexdigest(),
        "reward_updates": reward_updates(domain),
        "commit": machine()["git_commit"],
    }


def trainings(args) -> None:
    """Part 3: each training in a fresh process, one at a time; finished ones are kept."""
    cache = Path(args.work_dir) / "trainings.json"
    done = json.loads(cache.read_text()) if cache.exists() else []
    context = get_context("spawn")
    for domain in TRAINING_SUITES:
        current = reward_updates(domain)
        for workers in TRAINING_WORKERS:
            row = next((r for r in done if (r["domain"], r["workers"]) == (domain, workers)), None)
            if row is not None:
                if row.get("reward_updates") == current:
                    continue
                # Another recipe's training: measured again, from scratch.
                done.remove(row)
                shutil.rmtree(
                    Path(args.work_dir) / "trainings" / domain / f"workers{workers}",
                    ignore_errors=True,
                )
            with ProcessPoolExecutor(max_workers=1, mp_context=context) as one:
                row = one.submit(training_run, args.work_dir, domain, workers).result()
            done.append(row)
            cache.parent.mkdir(parents=True, exist_ok=True)
            write_json_atomic(cache, done)
            print(
                f"[training] {domain} {workers} worker(s): {row['wall_time_s']:,.0f} s, "
                f"reward side {row['irl_share']:.1%}",
                flush=True,
            )
    write_trainings(done)


def write_trainings(rows: list[dict]) -> None:
    by = {(r["domain"], r["workers"]): r for r in rows}
    data = {"trainings": rows, "machine": machine(), "bar": {}}
    lines = [
        "# Trainings with their learners in worker processes",
        "",
        "`python benchmarks/learner_speed.py --trainings`: TraIRL, preset `cpu`, seed 0, each "
        "training alone on the machine, its learners in the training's process (1) or in 2 "
        "worker processes pinned to a core each; the reward side (encoder, critic and reward "
        "updates) in the training's process, a torch thread per core.",
        "",
        "| domain | learner workers | wall time (s) | reward side (s) | reward side share | "
        "learners (s) | wall / sequential | same reward file | VAE / critic steps, warm-up | "
        "checkpoints (s) | commit |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|---:|---|",
    ]
    for domain in TRAINING_SUITES:
        base = by.get((domain, 1))
        for workers in TRAINING_WORKERS:
            r = by.get((domain, workers))
            if r is None:
                continue
            ratio = r["wall_time_s"] / base["wall_time_s"] if base else None
            same = base is not None and r["reward_tensors_sha256"] == base["reward_tensors_sha256"]
            u = r.get("reward_updates", {})
            updates = "{} / {}, {}".format(
                *(u.get(k, "") for k in ("vae_steps", "critic_steps", "warmup_steps"))
            )
            lines.append(
                f"| {domain} | {workers} | {r['wall_time_s']:,.0f} | {r['irl_time_s']:,.1f} | "
                f"{r['irl_share']:.1%} | {r['learner_time_s']:,.0f} | "
                + (f"{ratio:.2f}" if ratio is not None else "")
                + f" | {'yes' if same else 'no'} | {updates} | {r.get('checkpoint_time_s', '')} | "
                f"{r.get('commit', '')} |"
            )
            if workers > 1 and base is not None:
                data["bar"][f"{domain}_wall_at_most_0.6"] = ratio <= 0.6
                data["bar"][f"{domain}_same_reward_file"] = same
        if base is not None and domain == "HalfCheetah":
            data["bar"]["HalfCheetah_reward_side_at_most_10_percent"] = base["irl_share"] <= 0.10
    lines += [
        "",
        "Bar: " + ", ".join(f"{k}: {'yes' if v else '**no**'}" for k, v in data["bar"].items()),
        "",
        "Wall time is the sum of the iterations' (`IRLLoop.wall_time`), without building the "
        "learners (starting the workers took a few seconds more, `process_s` in the JSON). "
        "Same reward file: the tensors of `reward.safetensors` are equal bit for bit. "
        "Checkpoints: the time spent writing the checkpoint after every iteration, outside "
        "the wall time (`IRLLoop.checkpoint_time`; not recorded in older rows).",
        "",
        machine_line(data["machine"]),
        "",
    ]
    write_results("learner_workers", data, "\n".join(lines))
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work-dir", default="runs/benchmarks/learner_speed")
    parser.add_argument(
        "--ppo-iterations", type=int, default=8, help="timed PPO rounds (2,048 steps each)"
    )
    parser.add_argument(
        "--sac-iterations", type=int, default=3, help="timed SAC rounds (256 steps each)"
    )
    parser.add_argument("--skip-returns", action="store_true", help="throughput only")
    parser.add_argument(
        "--trainings",
        action="store_true",
        help="part 3 alone: trainings with their learners in 1 and 2 worker processes",
    )
    args = parser.parse_args()
    if args.trainings:
        trainings(args)
        return
    context = get_context("spawn")

    # Each case's result is kept in the work dir: a rerun measures only what is missing.
    cache = Path(args.work_dir) / "throughput.json"
    done = json.loads(cache.read_text()) if cache.exists() else []
    rows = []
    for domain in DOMAINS:
        for setting in SETTINGS:
            for backend in BACKENDS:
                key = (domain, setting, backend)
                row = next(
                    (r for r in done if (r["domain"], r["setting"], r["backend"]) == key), None
                )
                if row is None:
                    n = args.ppo_iterations if setting.startswith("PPO") else args.sac_iterations
                    # A fresh process per case: no JIT cache or thread pool carries over.
                    with ProcessPoolExecutor(max_workers=1, mp_context=context) as one:
                        row = one.submit(throughput, domain, setting, backend, n).result()
                    done.append(row)
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    write_json_atomic(cache, done)
                rows.append(row)
                print(
                    f"[throughput] {domain:12s} {setting:12s} {backend}: "
                    f"{row['steps_per_s']:,.0f} env steps/s",
                    flush=True,
                )

    runs = []
    if not args.skip_returns:
        jobs = [(b, s) for s in range(args.seeds) for b in BACKENDS]
        cores = CoreQueue(context, args.workers)
        with ProcessPoolExecutor(
            args.workers, mp_context=context, initializer=CoreQueue.take, initargs=(cores.queue,)
        ) as pool:
            futures = {pool.submit(transfer_run, args.work_dir, b, s): (b, s) for b, s in jobs}
            print(f"[transfer] {len(jobs)} stages, {args.workers} at a time", flush=True)
            for future in futures:
                record = future.result()
                runs.append(record)
                print(
                    f"[transfer] {record['backend']} seed {record['seed']}: "
                    f"{record['evaluation']['mean']:,.0f} in {record['wall_time_s']:,.0f} s",
                    flush=True,
                )
    write(args, rows, runs)


def write(args, rows: list[dict], runs: list[dict]) -> None:
    data = {"throughput": rows, "transfer": runs, "machine": machine()}
    lines = [
        "# Learner speed",
        "",
        f"`python benchmarks/learner_speed.py --seeds {args.seeds} --workers {args.workers}`",
        "",
        "## Throughput (env steps/s, one process alone on the machine, one thread)",
        "",
        "| domain | setting | sb3 | sbx | sbx / sb3 |",
        "|---|---|---:|---:|---:|",
    ]
    by = {(r["domain"], r["setting"], r["backend"]): r["steps_per_s"] for r in rows}
    for domain in DOMAINS:
        for setting in SETTINGS:
            a, b = by.get((domain, setting, "sb3")), by.get((domain, setting, "sbx"))
            if a is None or b is None:
                continue
            lines.append(f"| {domain} | {setting} | {a:,.0f} | {b:,.0f} | {b / a:.2f} |")
    lines += [
        "",
        "HalfCheetah learns from the shipped reward (relabelled), Ant from its true reward. "
        "PPO: 2,048 steps per round; SAC: 256 steps and 256 gradient steps per round. Both "
        "backends' PPO collect rollouts with the learner's numpy policy snapshot and lean "
        "vectorized envs; SB3's own `collect_rollouts` (torch forward per step) ran at "
        "547-599 steps/s in the profile of docs/learner_speed.md.",
    ]
    if runs:
        summary = {}
        for backend in BACKENDS:
            mine = sorted((r for r in runs if r["backend"] == backend), key=lambda r: r["seed"])
            means = [r["evaluation"]["mean"] for r in mine]
            walls = [r["wall_time_s"] for r in mine]
            summary[backend] = {
                "per_seed_return": means,
                "mean_return": float(np.mean(means)),
                "std_of_seed_means": float(np.std(means)),
                "per_seed_wall_s": walls,
                "mean_wall_s": float(np.mean(walls)),
            }
        base, fast = summary["sb3"], summary["sbx"]
        bar = {
            "wall_at_most_half_of_sb3": fast["mean_wall_s"] <= 0.5 * base["mean_wall_s"],
            "return_at_least_sb3_minus_one_std": fast["mean_return"]
            >= base["mean_return"] - base["std_of_seed_means"],
        }
        data["transfer_summary"], data["bar"] = summary, bar
        lines += [
            "",
            f"## The `cpu` transfer stage ({runs[0]['env_steps']:,} PPO steps in `{TARGET}` "
            f"on the shipped HalfCheetah reward, {args.workers} at a time)",
            "",
            "| backend | true return, mean of seeds | per seed (25 episodes each) | "
            "wall time per stage (s) |",
            "|---|---:|---|---|",
        ]
        for backend, s in summary.items():
            lines.append(
                f"| {backend} | {s['mean_return']:,.0f} ± {s['std_of_seed_means']:,.0f} | "
                + ", ".join(f"{x:,.0f}" for x in s["per_seed_return"])
                + " | "
                + ", ".join(f"{x:,.0f}" for x in s["per_seed_wall_s"])
                + " |"
            )
        lines += [
            "",
            f"Wall time sbx / sb3: {fast['mean_wall_s'] / base['mean_wall_s']:.2f}. Bar: "
            + ", ".join(f"{k}: {'yes' if v else '**no**'}" for k, v in bar.items()),
            "",
            "± is the standard deviation of the per-seed means.",
        ]
    lines += ["", machine_line(data["machine"]), ""]
    write_results("learner_speed", data, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
