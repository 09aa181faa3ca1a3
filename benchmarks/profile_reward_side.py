"""Where a TraIRL training's reward side spends its time: the VAE, critic and reward
updates of one ``cpu`` iteration on HalfCheetah, per torch thread count.

The learner buffers hold random states (the updates cost the same whatever the states);
each case runs in a fresh process alone on the machine, after a warm-up iteration. Per
case: the first iteration (``warmup_steps`` of VAE and critic updates), the mean of the
later iterations by update, the operators that took the most time in one later iteration
(torch's profiler), and torch's and numpy's tanh on a batch of the decoder's width.

    python benchmarks/profile_reward_side.py [--threads 1 2] [--iterations 10]
        [--set FIELD=VALUE ...] [--name NAME]

``--set`` profiles a recipe other than ``cpu`` (its update steps, batch or warm-up), as
``trairl train --set`` takes them. Writes ``benchmarks/results/<NAME>.{json,md}``
(``reward_side_profile`` by default).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, machine_line, write_results  # noqa: E402

SOURCES = ("TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0")


def profile(threads: int, iterations: int, overrides: dict | None = None) -> dict:
    import numpy as np
    import torch
    from torch.profiler import profile as torch_profile

    from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config

    torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    config = get_config("cpu", learner_backend="sb3", **(overrides or {}))  # learners not timed
    sources = [SourceTask(e, rng.normal(size=(50_000, 17))) for e in SOURCES]
    trainer = TraIRLTrainer(sources, config, tempfile.mkdtemp())
    steps = config.learner_steps_per_iteration

    def iteration() -> dict[str, float]:
        latest = [trainer._tensor(rng.normal(size=(steps, 17))) for _ in SOURCES]
        for buffer, states in zip(trainer.learner_states, latest, strict=True):
            buffer.append(states)
        buffers = [torch.cat(list(b)) for b in trainer.learner_states]
        first = trainer.iteration == 0
        vae = max(config.vae_steps, config.warmup_steps) if first else config.vae_steps
        critic = max(config.critic_steps, config.warmup_steps) if first else config.critic_steps
        times = {}
        for name, update in (
            ("vae", lambda: trainer._update_vae(buffers, vae)),
            ("critic", lambda: trainer._update_critic(buffers, critic)),
            ("reward", lambda: trainer._update_reward(latest)),
            ("diagnostics", lambda: trainer._diagnostics(latest)),
            ("export", lambda: trainer.export(expert_sample=False)),
        ):
            started = time.perf_counter()
            update()
            times[name] = time.perf_counter() - started
        trainer.iteration += 1
        return times

    x = torch.randn(2048, 64)
    tanh_us = {}
    for name, fn in (("torch", torch.tanh), ("numpy", lambda t: np.tanh(t.numpy()))):
        fn(x)
        started = time.perf_counter()
        for _ in range(200):
            fn(x)
        tanh_us[name] = round((time.perf_counter() - started) / 200 * 1e6, 1)

    first = iteration()
    later = [iteration() for _ in range(iterations)]
    with torch_profile() as prof:
        iteration()
    ops = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    return {
        "threads": threads,
        "tanh_2048x64_us": tanh_us,
        "first_iteration_s": {k: round(v, 3) for k, v in first.items()},
        "later_iteration_ms": {
            k: round(1000 * float(np.mean([t[k] for t in later])), 1) for k in later[0]
        },
        "top_operators": [
            {"name": e.key, "self_ms": round(e.self_cpu_time_total / 1000, 2), "calls": e.count}
            for e in ops[:8]
        ],
        "config": {
            "batch_size": config.batch_size,
            "vae_steps": config.vae_steps,
            "critic_steps": config.critic_steps,
            "reward_steps": config.reward_steps,
            "warmup_steps": config.warmup_steps,
            "iterations": config.for_task(SOURCES[0]).iterations,
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--iterations", type=int, default=10, help="later iterations timed")
    parser.add_argument(
        "--set", action="append", metavar="FIELD=VALUE", help="a cpu config field to change"
    )
    parser.add_argument("--name", default="reward_side_profile", help="the result files' name")
    args = parser.parse_args()
    from gym_trairl.irl.config import parse_config_overrides

    try:
        overrides = parse_config_overrides(args.set)
    except ValueError as err:
        parser.error(f"--set: {err}")
    rows = []
    for threads in args.threads:
        with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as one:
            rows.append(one.submit(profile, threads, args.iterations, overrides).result())
    data = {"cases": rows, "overrides": overrides, "machine": machine()}
    cfg = rows[0]["config"]
    lines = [
        "# The reward side of a `cpu` HalfCheetah training",
        "",
        f"`python benchmarks/profile_reward_side.py --threads {' '.join(map(str, args.threads))}"
        f" --iterations {args.iterations}"
        + "".join(f" --set {item}" for item in args.set or ())
        + f"`: two sources, batch {cfg['batch_size']}, "
        f"{cfg['vae_steps']} VAE, {cfg['critic_steps']} critic and {cfg['reward_steps']} reward "
        f"steps per iteration, {cfg['warmup_steps']} VAE and critic steps in the first; "
        f"{cfg['iterations']} iterations a training.",
        "",
        "| torch threads | first iteration (s) | later iteration (ms): VAE | critic | reward | "
        "diagnostics | export | total | a training's reward side (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        later = r["later_iteration_ms"]
        total = sum(later.values())
        first = sum(r["first_iteration_s"].values())
        whole = first + (cfg["iterations"] - 1) * total / 1000
        lines.append(
            f"| {r['threads']} | {first:.1f} | {later['vae']:.0f} | {later['critic']:.0f} | "
            f"{later['reward']:.0f} | {later['diagnostics']:.0f} | {later['export']:.1f} | "
            f"{total:.0f} | {whole:.0f} |"
        )
    lines += [
        "",
        "tanh of a 2048 x 64 float32 batch (us): "
        + ", ".join(
            f"{r['threads']} thread(s): torch {r['tanh_2048x64_us']['torch']:.0f}, numpy "
            f"{r['tanh_2048x64_us']['numpy']:.0f}"
            for r in rows
        )
        + " (the reward side's networks compute it with numpy, `gym_trairl.irl.networks.Tanh`).",
    ]
    for r in rows:
        lines += [
            "",
            f"Operators of one later iteration, {r['threads']} thread(s): "
            + ", ".join(
                f"`{o['name']}` {o['self_ms']:.0f} ms ({o['calls']} calls)"
                for o in r["top_operators"]
            ),
        ]
    lines += ["", machine_line(data["machine"]), ""]
    write_results(args.name, data, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
