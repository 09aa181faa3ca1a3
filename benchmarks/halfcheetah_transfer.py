"""The HalfCheetah transfer benchmark (paper, Table 1a): TraIRL vs ground-state f-IRL.

Sources TraIRLHalfCheetah-RearDisabled-v0 and -FrontDisabled-v0, target -NoDisability-v0.
Rows: TraIRL, f-IRL (ground), the oracle (the same learner and step budget on the target's
true reward), a random policy, and the shipped experts. Columns: each source (the IRL
learners' true returns) and the target (the transferred policy's true return).

    python benchmarks/halfcheetah_transfer.py --preset cpu --seeds 3 [--work-dir DIR]

Every stage (demonstrations, each method's training, each transfer, each evaluation) saves
its result under the work dir, and a rerun skips finished stages and resumes unfinished
ones, so the benchmark can be continued across sittings. Writes
benchmarks/results/halfcheetah_transfer.{json,md} and a learning-curve PNG.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import time
from fnmatch import fnmatch
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, machine_line, write_results  # noqa: E402

import gym_trairl  # noqa: E402, F401
from gym_trairl.evaluation import evaluate  # noqa: E402
from gym_trairl.safetensors_io import write_json_atomic  # noqa: E402

SOURCES = ("TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0")
TARGET = "TraIRLHalfCheetah-NoDisability-v0"
METHODS = {"TraIRL": {}, "f-IRL (ground)": {"abstraction": "none"}}
PAPER = {
    "TraIRL": (4404.07, 4359.35, 5835.11),
    "f-IRL (ground)": (3252.72, 3523.01, 3582.10),
    "Expert": (5052.25, 5499.07, 6420.38),
}
#: The shipped pretrained reward, written from the best TraIRL run.
SHIPPED_REWARD = Path(gym_trairl.__file__).parent / "data" / "rewards" / "halfcheetah.safetensors"


class Stages:
    """Results of finished stages, one JSON file each, and their wall-clock."""

    def __init__(self, work: Path, only: list[str] | None = None):
        self.dir = work / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.only = only
        self.pending: list[str] = []

    def run(self, name: str, fn, needs=()):
        """The stage's saved result; else run it (unless ``--only`` excludes it, or a stage
        it ``needs`` is pending: then it is pending too and ``None`` is returned)."""
        path = self.dir / f"{name}.json"
        if path.exists():
            return json.loads(path.read_text())["result"]
        excluded = self.only is not None and not any(fnmatch(name, p) for p in self.only)
        if excluded or any(n is None for n in needs):
            self.pending.append(name)
            return None
        print(f"[stage] {name} ...", flush=True)
        started = time.monotonic()
        result = fn()
        elapsed = time.monotonic() - started
        write_json_atomic(path, {"result": result, "wall_clock_s": round(elapsed, 1)})
        print(f"[stage] {name} done in {elapsed:.0f} s", flush=True)
        return result

    def wall_clock(self) -> dict[str, float]:
        return {
            p.stem: json.loads(p.read_text())["wall_clock_s"]
            for p in sorted(self.dir.glob("*.json"))
        }


def expert_for(env_id: str, experts_dir: Path | None):
    """The shipped expert, or ``experts_dir/<ENV_ID>.safetensors`` when given."""
    from gym_trairl.experts import load_expert

    return load_expert(experts_dir / f"{env_id}.safetensors" if experts_dir else env_id)


def collect_demos(work: Path, experts_dir: Path | None) -> dict:
    from gym_trairl.experts.demonstrations import collect_demonstrations, dataset_id_for

    os.environ["MINARI_DATASETS_PATH"] = str(work / "datasets")
    out = {}
    for env_id in SOURCES:
        dataset = collect_demonstrations(
            env_id, episodes=50, seed=0, expert=expert_for(env_id, experts_dir), overwrite=True
        )
        out[env_id] = {"dataset_id": dataset_id_for(env_id), "steps": dataset.total_steps}
    return out


def train_method(work: Path, preset: str, method: str, seed: int) -> dict:
    from gym_trairl.irl import SourceTask, TraIRLTrainer, get_config

    os.environ["MINARI_DATASETS_PATH"] = str(work / "datasets")
    run = work / "runs" / slug(method) / f"seed{seed}"
    config = get_config(preset, **METHODS[method])
    sources = [SourceTask.from_demonstrations(env_id) for env_id in SOURCES]
    resume = (run / "checkpoint" / "latest.json").exists()
    trainer = TraIRLTrainer(sources, config, run, seed=seed, resume=resume)
    trainer.train(progress=True)
    evaluation = json.loads((run / "source_evaluation.json").read_text())
    return {
        "run_dir": str(run),
        "sources": {
            k: {"mean": v["mean"], "std": v["std"], "returns": v["returns"]}
            for k, v in evaluation.items()
        },
        "irl_time_s": trainer.irl_time,
        "wall_time_s": trainer.wall_time,
    }


def transfer_stage(work: Path, preset: str, name: str, reward, seed: int) -> dict:
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    run = work / "transfer" / slug(name) / f"seed{seed}"
    resume = (run / "checkpoint").exists()
    evaluation, record = transfer(TARGET, reward, get_config(preset), run, seed=seed, resume=resume)
    return record


def slug(name: str) -> str:
    return name.lower().replace(" ", "").replace("(", "-").replace(")", "")


def fmt(mean: float, std: float) -> str:
    return f"{mean:,.0f} ± {std:,.0f}"


def pooled(values: list[list[float]]) -> tuple[float, float]:
    flat = np.concatenate([np.asarray(v, dtype=float) for v in values])
    return float(flat.mean()), float(flat.std())


def learning_curves(work: Path, results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    colors = {"TraIRL": "tab:blue", "f-IRL (ground)": "tab:orange", "Oracle": "tab:green"}
    for method in METHODS:
        for seed_result in results["training"][method]:
            with open(Path(seed_result["run_dir"]) / "log.csv") as handle:
                rows = list(csv.DictReader(handle))
            steps = [int(r["env_steps"]) / len(SOURCES) for r in rows]
            for i, ax in enumerate(axes[:2]):
                ys = [float(r[f"true_return/source{i}"] or "nan") for r in rows]
                ax.plot(
                    steps,
                    ys,
                    color=colors[method],
                    alpha=0.7,
                    label=method if seed_result is results["training"][method][0] else None,
                )
    for name, runs in results["transfer"].items():
        for k, record in enumerate(runs):
            monitor = (
                work / "transfer" / slug(name) / f"seed{record['seed']}" / "learner" / "monitor.csv"
            )
            if not monitor.exists():
                continue
            lines = monitor.read_text().splitlines()[2:]
            returns = np.array([float(line.split(",")[0]) for line in lines])
            lengths = np.cumsum([int(line.split(",")[1]) for line in lines])
            axes[2].plot(
                lengths, returns, color=colors[name], alpha=0.7, label=name if k == 0 else None
            )
    titles = [f"source: {SOURCES[0]}", f"source: {SOURCES[1]}", f"target: {TARGET}"]
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps (per task)")
        ax.set_ylabel("true return (training episodes)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="cpu", choices=["cpu", "paper", "smoke"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--work-dir", default=None, help="default runs/benchmarks/halfcheetah-<preset>"
    )
    parser.add_argument("--no-ship", action="store_true", help="do not ship the best reward")
    parser.add_argument(
        "--experts-dir",
        type=Path,
        default=None,
        help="experts as <ENV_ID>.safetensors (default: the shipped ones)",
    )
    parser.add_argument(
        "--only",
        action="append",
        metavar="PATTERN",
        help="run only the stages matching this glob (repeatable), e.g. 'train-*-seed0' or "
        "'transfer-oracle-*'; two processes with different --only share the 2 cores. The "
        "table is written once every stage is finished (a final run without --only).",
    )
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    work = Path(args.work_dir or f"runs/benchmarks/halfcheetah-{args.preset}")
    stages = Stages(work, args.only)
    seeds = list(range(args.seeds))

    demos = stages.run("demonstrations", lambda: collect_demos(work, args.experts_dir))
    results: dict = {"training": {}, "transfer": {}}
    for method in METHODS:
        results["training"][method] = [
            stages.run(
                f"train-{slug(method)}-seed{s}",
                lambda s=s, m=method: train_method(work, args.preset, m, s),
                needs=(demos,),
            )
            for s in seeds
        ]
    for method in METHODS:
        results["transfer"][method] = [
            stages.run(
                f"transfer-{slug(method)}-seed{r_seed}",
                lambda r=run, s=r_seed, m=method: transfer_stage(
                    work, args.preset, m, Path(r["run_dir"]) / "reward.safetensors", s
                ),
                needs=(run,),
            )
            for r_seed, run in zip(seeds, results["training"][method], strict=True)
        ]
    results["transfer"]["Oracle"] = [
        stages.run(
            f"transfer-oracle-seed{s}",
            lambda s=s: transfer_stage(work, args.preset, "Oracle", None, s),
        )
        for s in seeds
    ]
    random_policy = stages.run(
        "evaluate-random",
        lambda: {e: evaluate(e, None).to_dict() for e in (*SOURCES, TARGET)},
    )

    def experts() -> dict:
        return {
            e: evaluate(e, expert_for(e, args.experts_dir)).to_dict() for e in (*SOURCES, TARGET)
        }

    expert = stages.run("evaluate-experts", experts)
    if stages.pending:
        print(f"[benchmark] not written yet; stages pending: {', '.join(stages.pending)}")
        return

    # -- the table ------------------------------------------------------------------------
    table: dict[str, dict] = {}
    for method in METHODS:
        row = {}
        for env_id in SOURCES:
            row[env_id] = pooled(
                [r["sources"][env_id]["returns"] for r in results["training"][method]]
            )
        row[TARGET] = pooled([r["evaluation"]["returns"] for r in results["transfer"][method]])
        row["target_per_seed"] = [r["evaluation"]["mean"] for r in results["transfer"][method]]
        table[method] = row
    oracle = results["transfer"]["Oracle"]
    table["Oracle"] = {
        TARGET: pooled([r["evaluation"]["returns"] for r in oracle]),
        "target_per_seed": [r["evaluation"]["mean"] for r in oracle],
    }
    table["Random"] = {e: (v["mean"], v["std"]) for e, v in random_policy.items()}
    table["Expert (shipped)"] = {e: (v["mean"], v["std"]) for e, v in expert.items()}

    oracle_mean = table["Oracle"][TARGET][0]
    traIRL_seeds = table["TraIRL"]["target_per_seed"]
    bar = {
        "mean_at_least_0.7_oracle": table["TraIRL"][TARGET][0] >= 0.7 * oracle_mean,
        "no_seed_below_0.5_oracle": min(traIRL_seeds) >= 0.5 * oracle_mean,
        "mean_above_f-IRL": table["TraIRL"][TARGET][0] > table["f-IRL (ground)"][TARGET][0],
    }
    irl = sum(r["irl_time_s"] for m in METHODS for r in results["training"][m])
    wall = sum(r["wall_time_s"] for m in METHODS for r in results["training"][m])
    share_outside = irl / wall if wall else float("nan")

    # Ship the best TraIRL run's reward as the package's pretrained HalfCheetah reward.
    best = int(np.argmax(traIRL_seeds))
    best_reward = Path(results["training"]["TraIRL"][best]["run_dir"]) / "reward.safetensors"
    if not args.no_ship and args.preset != "smoke" and args.experts_dir is None:
        SHIPPED_REWARD.parent.mkdir(parents=True, exist_ok=True)
        tmp = SHIPPED_REWARD.with_suffix(".tmp")
        shutil.copyfile(best_reward, tmp)
        os.replace(tmp, SHIPPED_REWARD)

    png = RESULTS_DIR / f"halfcheetah_transfer_{args.preset}.png"
    learning_curves(work, results, png)
    data = {
        "preset": args.preset,
        "seeds": seeds,
        "sources": SOURCES,
        "target": TARGET,
        "table": {
            k: {e: list(v) if isinstance(v, tuple) else v for e, v in row.items()}
            for k, row in table.items()
        },
        "bar": bar,
        "irl_share_of_training_wall_time": share_outside,
        "stage_wall_clock_s": stages.wall_clock(),
        "best_traIRL_seed": best,
        "paper": PAPER,
        "machine": machine(),
        "runs": results,
    }
    columns = [*SOURCES, TARGET]
    lines = [
        f"# HalfCheetah transfer (paper Table 1a), preset `{args.preset}`, {args.seeds} seeds",
        "",
        f"`python benchmarks/halfcheetah_transfer.py --preset {args.preset} --seeds {args.seeds}"
        + (f" --work-dir {args.work_dir}`" if args.work_dir else "`"),
        "",
        "Mean ± std of the true return over seeds × evaluation episodes (25 per seed in the cpu "
        "and paper presets). Sources: the IRL "
        "learners' policies; target: a fresh policy trained on the learned reward only.",
        "",
        "| | "
        + " | ".join(c.removeprefix("TraIRLHalfCheetah-") for c in columns)
        + " | target per seed |",
        "|---|" + "---:|" * (len(columns) + 1),
    ]
    for name, row in table.items():
        cells = [fmt(*row[c]) if c in row else "" for c in columns]
        per_seed = ", ".join(f"{x:,.0f}" for x in row.get("target_per_seed", []))
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {per_seed} |")
    lines += [
        "",
        f"Bar (TraIRL vs the oracle's {oracle_mean:,.0f}): "
        + ", ".join(f"{k}: {'yes' if v else '**no**'}" for k, v in bar.items()),
        "",
        f"Share of training wall time outside the RL learners (encoder, critic, reward "
        f"updates): {100 * share_outside:.1f}% (target ≤ 15%).",
        "",
        "Paper (SAC, 1M+ steps): TraIRL "
        + ", ".join(f"{x:,.0f}" for x in PAPER["TraIRL"])
        + "; f-IRL "
        + ", ".join(f"{x:,.0f}" for x in PAPER["f-IRL (ground)"])
        + "; expert "
        + ", ".join(f"{x:,.0f}" for x in PAPER["Expert"])
        + ".",
        "",
        f"Learning curves: `{png.name}`. Stage wall-clock (s): "
        + ", ".join(f"{k} {v:.0f}" for k, v in stages.wall_clock().items()),
        "",
        "Training wall time of each run, the trainer's own (s; a run trained outside this "
        "script and adopted into its work dir shows only its re-evaluation as stage "
        "wall-clock): "
        + ", ".join(
            f"{m} seed {s} {r['wall_time_s']:.0f}"
            for m in METHODS
            for s, r in zip(seeds, results["training"][m], strict=True)
        ),
        "",
        machine_line(data["machine"]),
        "",
    ]
    write_results(
        f"halfcheetah_transfer_{args.preset}" if args.preset != "cpu" else "halfcheetah_transfer",
        data,
        "\n".join(lines),
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
