"""Which learner for a domain: each candidate learner trains on the true reward of a
validation target (the oracle of a transfer, with no learned reward) and the returns and
wall times are recorded side by side.

    python benchmarks/learner_choice.py [--target TraIRLAnt-Legs01Disabled-v0]
        [--candidates NAME ...] [--seeds 1] [--first-seed 0] [--core K] [--work-dir DIR]

A learner is chosen here, on a task that is no test target of any table (a test target
is refused), before any learned reward is involved: a learner that cannot reach the
experts on the true reward will not do so on a learned one. Each candidate's run
checkpoints under the work dir (default ``runs/benchmarks/learner_choice``) and its result
is committed as soon as it exists (``benchmarks/results/learner_choice/<target>/``), so a
rerun skips it. Two invocations side by side (``--core 0`` and ``--core 1``, each with its
own candidates) share the summary, ``benchmarks/results/learner_choice.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, machine_line, one_core, write_results  # noqa: E402

from gym_trairl.atomic_files import write_json_atomic  # noqa: E402
from gym_trairl.irl.config import ANT_CPU_PPO, CPU_PPO  # noqa: E402

#: rl-baselines3-zoo's tuned Ant-v3 PPO entry (commented out in its ``ppo.yml``, tuned for
#: 1e7 steps), with SB3's default policy (64x64 Tanh, orthogonal initialization, log std 0).
RL_ZOO_ANT_TUNED_PPO = {
    "batch_size": 32,
    "gamma": 0.98,
    "learning_rate": 1.90609e-05,
    "ent_coef": 4.9646e-07,
    "clip_range": 0.1,
    "n_epochs": 10,
    "gae_lambda": 0.8,
    "max_grad_norm": 0.6,
    "vf_coef": 0.677239,
}
#: SB3's PPO defaults, which rl-baselines3-zoo's active Ant-v3 entry uses (with
#: observation normalization, as every learner here has).
SB3_DEFAULT_PPO = {
    "batch_size": 64,
    "gamma": 0.99,
    "learning_rate": 3e-4,
    "ent_coef": 0.0,
    "clip_range": 0.2,
    "n_epochs": 10,
    "gae_lambda": 0.95,
    "max_grad_norm": 0.5,
    "vf_coef": 0.5,
}
SB3_DEFAULT_POLICY = {
    "learner_net_arch": (64, 64),
    "learner_activation": "tanh",
    "learner_ortho_init": True,
    "learner_log_std_init": 0.0,
}

#: The budget of a candidate that names none of its own: 1M steps, the final policy
#: evaluated, whatever the preset's Ant budget is, so that a candidate stays what its
#: committed record measured.
ONE_MILLION = {"transfer_steps": 1_000_000, "transfer_keep_best_every": 0}

#: Candidate learners: (what it is, ``cpu`` preset fields it overrides).
CANDIDATES: dict[str, tuple[str, dict]] = {
    "ppo-cpu": (
        "the cpu preset's PPO: rl-zoo's HalfCheetah values",
        {"learner_kwargs": CPU_PPO},
    ),
    "ppo-sb3-defaults": (
        "SB3's PPO defaults (rl-zoo's Ant-v3 entry): n_steps 2048, lr 3e-4, 64x64 Tanh",
        {
            "learner_kwargs": SB3_DEFAULT_PPO,
            "learner_rollout_steps": 2048,
            **SB3_DEFAULT_POLICY,
        },
    ),
    "ppo-zoo-ant-tuned": (
        "rl-zoo's tuned Ant-v3 PPO (n_steps 512), SB3's default policy",
        {"learner_kwargs": RL_ZOO_ANT_TUNED_PPO, **SB3_DEFAULT_POLICY},
    ),
    "ppo-cpu-lr1e-4-std-1": (
        "the cpu PPO with a 5x learning rate (1e-4) and log std -1",
        {"learner_kwargs": {**CPU_PPO, "learning_rate": 1e-4}, "learner_log_std_init": -1.0},
    ),
    "ppo-cpu-gamma0.99": (
        "the cpu PPO with gamma 0.99 (a fall 100 steps ahead still counts)",
        {"learner_kwargs": {**CPU_PPO, "gamma": 0.99}},
    ),
}
#: Iterations between the ratings of a keep-best candidate (``transfer_keep_best_every``:
#: 25 iterations of 2,048 steps, about 51k steps; each rating costs 5 episodes).
KEEP_BEST_EVERY = 25
CANDIDATES["ppo-ant-cpu-best"] = (
    f"the cpu preset's Ant PPO (gamma 0.99), keeping its best policy rated every "
    f"{KEEP_BEST_EVERY} iterations on its own (the true) reward",
    {"learner_kwargs": ANT_CPU_PPO, "transfer_keep_best_every": KEEP_BEST_EVERY},
)
CANDIDATES["ppo-ant-cpu-2M-best"] = (
    f"the cpu preset's Ant PPO (gamma 0.99) with twice the budget, 2M steps, keeping its "
    f"best policy rated every {KEEP_BEST_EVERY} iterations",
    {
        "learner_kwargs": ANT_CPU_PPO,
        "transfer_keep_best_every": KEEP_BEST_EVERY,
        "transfer_steps": 2_000_000,
    },
)
#: The budget of the SAC candidates: the SAC experts of legs 1,3 and 0,2 reached 3,402 and
#: 3,366 in 350k steps (docs/locomotion_experts.md); SAC runs at ~93 env steps/s on Ant.
SAC_STEPS = 300_000
CANDIDATES["sac-cpu-sac"] = (
    f"the experts' cpu-sac SAC (SB3 defaults, 256x256, 10k warm-up steps) with the loop's "
    f"action noise 0.2, {SAC_STEPS // 1000}k steps",
    {
        "learner": "SAC",
        "learner_kwargs": {"learning_starts": 10_000},
        "transfer_steps": SAC_STEPS,
    },
)
CANDIDATES = {
    name: (what, {**ONE_MILLION, **overrides}) for name, (what, overrides) in CANDIDATES.items()
}
DEFAULT_TARGET = "TraIRLAnt-Legs01Disabled-v0"


def tested_targets() -> set[str]:
    """Every test target of the transfer benchmark's tables."""
    from suite_runner import SUITES

    return {t for suite in SUITES.values() if suite.role == "test" for t in suite.targets}


def result_path(target: str, name: str, seed: int) -> Path:
    return RESULTS_DIR / "learner_choice" / target / f"{name}-seed{seed}.json"


def run_candidate(target: str, name: str, seed: int, work: Path) -> dict:
    """Train candidate ``name`` on ``target``'s true reward; its committed record."""
    from gym_trairl.irl.config import get_config
    from gym_trairl.irl.transfer import transfer

    path = result_path(target, name, seed)
    if path.exists():
        return json.loads(path.read_text())
    _, overrides = CANDIDATES[name]
    config = get_config("cpu", **overrides)
    run_dir = work / target / f"{name}-seed{seed}"
    resume = (run_dir / "checkpoint").exists() or (run_dir / "result.json").exists()
    start = time.perf_counter()
    _, record = transfer(target, None, config, run_dir, seed=seed, resume=resume)
    out = {
        "candidate": name,
        "target": target,
        "seed": seed,
        "overrides": json.loads(json.dumps(overrides)),
        "env_steps": record["env_steps"],
        "wall_time_s": record["wall_time_s"],
        "this_invocation_s": round(time.perf_counter() - start, 1),
        "evaluation": record["evaluation"],
        # A keep-best candidate's ratings (iteration, return on its own reward) and the
        # iteration of the policy it kept.
        **({"kept_policy": record["kept_policy"]} if "kept_policy" in record else {}),
        "machine": machine(),
    }
    write_json_atomic(path, out)
    return out


def summarize() -> None:
    """The table of every committed candidate record."""
    records = [
        json.loads(p.read_text()) for p in sorted(RESULTS_DIR.glob("learner_choice/*/*.json"))
    ]
    if not records:
        return
    rows = {}
    for r in records:
        rows.setdefault((r["target"], r["candidate"]), []).append(r)
    lines = [
        "# Learners on a validation target's true reward",
        "",
        "`python benchmarks/learner_choice.py`: each candidate learner trains on the true "
        "reward of a target that no table tests (the oracle of a transfer), with the `cpu` "
        "preset's budget; true return over 25 evaluation episodes.",
        "",
        "| target | candidate | what it is | seeds | return, per seed | mean | wall time (min) "
        "| commit |",
        "|---|---|---|---:|---|---:|---:|---|",
    ]
    summary = []
    for (target, name), rs in sorted(rows.items()):
        rs = sorted(rs, key=lambda r: r["seed"])
        means = [r["evaluation"]["mean"] for r in rs]
        minutes = np.mean([r["wall_time_s"] for r in rs]) / 60
        commits = sorted({r["machine"]["git_commit"] for r in rs})
        summary.append(
            {
                "target": target,
                "candidate": name,
                "per_seed": means,
                "mean": float(np.mean(means)),
                "wall_time_min": float(minutes),
                "commits": commits,
            }
        )
        lines.append(
            f"| {target.removeprefix('TraIRL')} | `{name}` | {CANDIDATES.get(name, ('',))[0]} | "
            f"{len(rs)} | {', '.join(f'{m:,.0f}' for m in means)} | {np.mean(means):,.0f} | "
            f"{minutes:.1f} | {', '.join(commits)} |"
        )
    lines += [
        "",
        "Each record names its machine; the last one's: " + machine_line(records[-1]["machine"]),
    ]
    write_results("learner_choice", {"rows": summary}, "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--target", default=DEFAULT_TARGET)
    parser.add_argument("--candidates", nargs="+", choices=sorted(CANDIDATES), default=None)
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0 .. N-1")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="start at this seed (another invocation runs the ones before it)",
    )
    parser.add_argument("--core", type=int, default=None, help="pin to this core")
    parser.add_argument("--work-dir", default="runs/benchmarks/learner_choice")
    args = parser.parse_args(argv)
    if args.target in tested_targets():
        parser.error(
            f"{args.target} is a test target of a transfer table; choose a learner on a "
            f"validation target such as {DEFAULT_TARGET}"
        )
    if args.seeds < 1:
        parser.error(f"--seeds should be at least 1, got {args.seeds}")
    if not 0 <= args.first_seed < args.seeds:
        parser.error(f"--first-seed should be in [0, --seeds), got {args.first_seed}")
    one_core(args.core)
    for name in args.candidates or list(CANDIDATES):
        for seed in range(args.first_seed, args.seeds):
            r = run_candidate(args.target, name, seed, Path(args.work_dir))
            print(
                f"{name} seed {seed}: {r['evaluation']['mean']:,.0f} "
                f"in {r['wall_time_s'] / 60:.1f} min"
            )
            summarize()


if __name__ == "__main__":
    main()
