"""Per-step overhead of AbstractRewardWrapper on TraIRLHalfCheetah-NoDisability-v0.

The wrapper wraps the very env it is compared with, and raw and wrapped steps are timed in
interleaved rounds in one process (so drift in the machine's load, and the cache, hit both
alike), for a single env and for a 16-env gymnasium vector env, with paper-sized nets
(encoder [32, 32, 32], latent 10, reward [16, 16]), for each reward backend (the compiled
kernel and numpy). The median over paired rounds of wrapped / raw time is reported, with a
95% bootstrap interval. Targets: at most +10% per single-env step, +2% per 16-env vector
step.

    python benchmarks/wrapper_overhead.py [--rounds 201] [--steps 2000]

Writes benchmarks/results/wrapper_overhead.json and .md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, machine_line, write_results  # noqa: E402

import gym_trairl  # noqa: E402, F401
from gym_trairl.wrappers import AbstractRewardWrapper, VectorAbstractRewardWrapper  # noqa: E402

ENV_ID = "TraIRLHalfCheetah-NoDisability-v0"
TARGETS = {"single": 0.10, "vector16": 0.02}
#: Episodes never end inside a timing round (the reset would be timed too).
LONG = 10**9


def paper_sized_reward():
    import torch

    from gym_trairl.irl.abstraction import Encoder
    from gym_trairl.irl.networks import RewardNet, to_reward_model

    torch.manual_seed(0)
    return to_reward_model(Encoder(17, 10), RewardNet(10), np.zeros(17), np.ones(17), [ENV_ID])


def _time_steps(env, actions: np.ndarray) -> float:
    """Seconds per step over ``actions`` (episodes never end within them)."""
    step = env.step
    start = time.perf_counter()
    for a in actions:
        step(a)
    return (time.perf_counter() - start) / len(actions)


def measure(make_raw, wrap, action_shape, rounds: int, steps: int) -> dict:
    """Paired rounds: each times the same actions raw and wrapped, in alternating order.

    The overhead is the median over rounds of wrapped / raw time, with a 95% bootstrap
    interval of that median: on this VM a single round's ratio scatters by several percent
    (other tenants, frequency), far more than the 2% to be resolved.
    """
    raw = make_raw()
    wrapped = wrap(raw)
    rng = np.random.default_rng(0)
    raw_times, wrapped_times = [], []
    wrapped.reset(seed=0)
    for r in range(rounds + 1):
        actions = rng.uniform(-1, 1, size=(steps, *action_shape)).astype(np.float32)
        if r % 2:  # alternate which goes first, so order effects cancel
            t_wrapped = _time_steps(wrapped, actions)
            t_raw = _time_steps(raw, actions)
        else:
            t_raw = _time_steps(raw, actions)
            t_wrapped = _time_steps(wrapped, actions)
        if r > 0:  # round 0 warms caches up
            raw_times.append(t_raw)
            wrapped_times.append(t_wrapped)
    raw_us, wrapped_us = np.median(raw_times) * 1e6, np.median(wrapped_times) * 1e6
    ratios = np.asarray(wrapped_times) / np.asarray(raw_times)
    boot = np.random.default_rng(1).choice(ratios, size=(2000, len(ratios)))
    low, high = np.percentile(np.median(boot, axis=1), [2.5, 97.5]) - 1.0
    return {
        "raw_us_per_step": float(raw_us),
        "wrapped_us_per_step": float(wrapped_us),
        "overhead_us_per_step": float(wrapped_us - raw_us),
        "overhead_fraction": float(np.median(ratios) - 1.0),
        "overhead_fraction_95ci": [float(low), float(high)],
        "rounds": rounds,
        "steps_per_round": steps,
    }


def torch_forward_us(model_parts, repeats: int = 3000) -> float:
    """For reference: one torch forward of the same nets on one observation."""
    import torch

    encoder, reward = model_parts
    x = torch.zeros(1, 17)
    with torch.no_grad():
        for _ in range(100):
            reward(encoder(x)[0])
        start = time.perf_counter()
        for _ in range(repeats):
            reward(encoder(x)[0])
    return (time.perf_counter() - start) / repeats * 1e6


def forward_us(reward, obs: np.ndarray, repeats: int) -> float:
    for _ in range(200):
        reward(obs)
    start = time.perf_counter()
    for _ in range(repeats):
        reward(obs)
    return (time.perf_counter() - start) / repeats * 1e6


def backend_results(backend: str, rounds: int, steps: int) -> dict:
    """Forward and wrapper timings with the reward evaluated by ``backend`` (c or numpy)."""
    os.environ["GYM_TRAIRL_REWARD_BACKEND"] = backend
    reward = paper_sized_reward()
    if reward.backend != backend:
        raise RuntimeError(f"backend {backend!r} requested, {reward.backend!r} in use")
    out = {
        "forward_us_single": forward_us(reward, np.zeros(17), 20_000),
        "forward_us_batch16": forward_us(reward, np.zeros((16, 17)), 5_000),
        "single": measure(
            lambda: gym.make(ENV_ID, max_episode_steps=LONG),
            lambda env: AbstractRewardWrapper(env, reward),
            (6,),
            rounds,
            steps,
        ),
        "vector16": measure(
            lambda: gym.make_vec(
                ENV_ID, num_envs=16, vectorization_mode="sync", max_episode_steps=LONG
            ),
            lambda env: VectorAbstractRewardWrapper(env, reward),
            (16, 6),
            rounds,
            max(steps // 16, 50),
        ),
    }
    for key, target in TARGETS.items():
        out[key]["target_fraction"] = target
        out[key]["meets_target"] = out[key]["overhead_fraction"] <= target
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=201)
    parser.add_argument("--steps", type=int, default=2000, help="single-env steps per round")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from gym_trairl.irl.abstraction import Encoder
    from gym_trairl.irl.networks import RewardNet
    from gym_trairl.rewards.model import _reward_kernel

    torch.manual_seed(0)
    torch_us = torch_forward_us((Encoder(17, 10), RewardNet(10)))
    backends = (["c"] if _reward_kernel is not None else []) + ["numpy"]
    results = {
        "env_id": ENV_ID,
        "nets": "encoder GLU + [32, 32, 32] -> 10, reward [16, 16] -> 1 (tanh)",
        "torch_forward_us_single": torch_us,
        "default_backend": backends[0],
        "backends": {b: backend_results(b, args.rounds, args.steps) for b in backends},
        "targets": TARGETS,
        "machine": machine(),
    }

    rows = []
    for b in backends:
        for key, label in (("single", "single env"), ("vector16", "16-env vector env (sync)")):
            r = results["backends"][b][key]
            rows.append(
                f"| {b} | {label} | {r['raw_us_per_step']:.1f} | {r['wrapped_us_per_step']:.1f} | "
                f"{100 * r['overhead_fraction']:+.1f}% | "
                f"{100 * r['overhead_fraction_95ci'][0]:+.1f}% … "
                f"{100 * r['overhead_fraction_95ci'][1]:+.1f}% | "
                f"≤ {100 * r['target_fraction']:.0f}% | "
                f"{'yes' if r['meets_target'] else '**no**'} |"
            )
    forwards = ", ".join(
        f"{b} {results['backends'][b]['forward_us_single']:.1f} µs single / "
        f"{results['backends'][b]['forward_us_batch16']:.1f} µs for a batch of 16"
        for b in backends
    )
    md = "\n".join(
        [
            "# AbstractRewardWrapper overhead",
            "",
            f"`python benchmarks/wrapper_overhead.py --rounds {args.rounds} --steps {args.steps}`"
            f" on `{ENV_ID}`, paper-sized nets: the median over paired rounds (raw and wrapped "
            "on the same actions, in alternating order) of wrapped / raw time, with a 95% "
            "bootstrap interval of that median; a vector-env round is `steps / 16` steps. The "
            f"default "
            f"backend is `{backends[0]}` (`RewardModel.backend`; `numpy` is the fallback when "
            "the C kernel is not built, or with `GYM_TRAIRL_REWARD_BACKEND=numpy`).",
            "",
            "| backend | env | raw µs/step | wrapped µs/step | overhead | 95% interval | target "
            "| met |",
            "|---------|-----|------------:|----------------:|---------:|-------------:|-------:"
            "|:---:|",
            *rows,
            "",
            f"One reward forward pass: {forwards}; torch (for reference) {torch_us:.1f} µs single.",
            "",
            machine_line(results["machine"]),
            "",
        ]
    )
    write_results("wrapper_overhead", results, md)
    print(md)


if __name__ == "__main__":
    main()
