"""Every shipped expert against its quality bar and against a random policy.

For each task in ``gym_trairl.ENV_IDS`` that the paper needs an expert for (the HalfCheetah
and Ant sources and targets) or that belongs to the assistive family, this evaluates the
shipped expert (if any) and a uniform random policy, each over 25 seeded episodes with the
env's true reward, and checks the bar: 80% of the paper's expert return (locomotion), or
``goal_reached`` in at least 80% of the episodes (assistive). It re-evaluates rather than
copying the manifest, so a changed env shows up here; the manifest's training record
(algorithm, preset, steps, wall clock) is printed beside it.

    python benchmarks/expert_quality.py [--episodes 25] [--domain all|HalfCheetah|Ant|Assistive]

Writes benchmarks/results/expert_quality.json and .md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, machine_line, write_results  # noqa: E402

from gym_trairl.evaluation import evaluate  # noqa: E402
from gym_trairl.experts import (  # noqa: E402
    GOAL_BAR,
    PAPER_EXPERT_RETURNS,
    QUALITY_BAR,
    SHIPPED_EXPERT_IDS,
    load_expert,
    load_manifest,
    meets_quality_bar,
)
from gym_trairl.experts.presets import domain_of  # noqa: E402


def task_ids(domain: str) -> list[str]:
    return [i for i in SHIPPED_EXPERT_IDS if domain in ("all", domain_of(i))]


def row(env_id: str, episodes: int, manifest: dict) -> dict:
    random = evaluate(env_id, None, episodes=episodes, seed=0).to_dict()
    out = {"env_id": env_id, "random": random, "paper_return": PAPER_EXPERT_RETURNS.get(env_id)}
    if env_id in manifest:
        expert = evaluate(env_id, load_expert(env_id), episodes=episodes, seed=0).to_dict()
        out["expert"], out["training"] = expert, manifest[env_id]
        out["meets_bar"] = meets_quality_bar(expert, out["paper_return"])
    else:
        out["expert"], out["training"], out["meets_bar"] = None, None, None
    return out


def _fmt(e: dict | None) -> str:
    if e is None:
        return "not shipped"
    text = f"{e['mean']:,.1f} ± {e['std']:,.1f}"
    return text + (f", goal {e['goal_share']:.0%}" if e.get("goal_share") is not None else "")


def markdown(rows: list[dict], episodes: int, m: dict) -> str:
    lines = [
        "# Shipped experts: quality bar and random baseline",
        "",
        f"`python benchmarks/expert_quality.py --episodes {episodes}`: each policy over "
        f"{episodes} seeded episodes (seed 0), the env's true reward. Bar: "
        f"{QUALITY_BAR:.0%} of the paper's expert return, or the goal reached in at least "
        f"{GOAL_BAR:.0%} of the episodes (assistive tasks).",
        "",
        "| task | expert | random | bar | meets | trained |",
        "|---|---:|---:|---:|---|---|",
    ]
    for r in rows:
        if r["paper_return"] is not None:
            bar = f"{QUALITY_BAR * r['paper_return']:,.0f}"
        else:
            bar = f"goal {GOAL_BAR:.0%}"
        meets = {True: "yes", False: "**no**", None: "—"}[r["meets_bar"]]
        t = r["training"]
        trained = "" if t is None else f"{t['algorithm']} `{t['preset']}`, {t['env_steps']:,} steps"
        if t is not None and t.get("hyperparameter_overrides"):
            # A deviation from the preset, named where the result is shown.
            trained += " with " + ", ".join(
                f"`{k}={v}`" for k, v in sorted(t["hyperparameter_overrides"].items())
            )
        if t is not None and t.get("selected_on_validation"):
            v = t["selected_on_validation"]
            trained += (
                f" (best of {v['checkpoints_compared']} checkpoints of a "
                f"{v['run_env_steps']:,}-step run on {v['episodes']} validation episodes)"
            )
        if t is not None and t.get("wall_clock_s"):
            trained += f", {t['wall_clock_s'] / 60:.0f} min"
        lines.append(
            f"| `{r['env_id']}` | {_fmt(r['expert'])} | {_fmt(r['random'])} | {bar} | {meets} "
            f"| {trained} |"
        )
    shipped = [r for r in rows if r["expert"] is not None]
    met = sum(bool(r["meets_bar"]) for r in shipped)
    lines += [
        "",
        f"{len(shipped)} of {len(rows)} tasks have a shipped expert; {met} of those meet "
        "their bar.",
        "Training wall clock is the manifest's (2-core dev machine, usually sharing its cores "
        "with a second training).",
        "",
        machine_line(m),
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=25)
    parser.add_argument(
        "--domain", default="all", choices=["all", "HalfCheetah", "Ant", "Assistive"]
    )
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    manifest = load_manifest()
    rows = []
    ids = task_ids(args.domain)
    for i, env_id in enumerate(ids, 1):
        rows.append(row(env_id, args.episodes, manifest))
        print(f"[{i}/{len(ids)}] {env_id}: expert {_fmt(rows[-1]['expert'])}", flush=True)
    m = machine()
    data = {"episodes": args.episodes, "rows": rows, "machine": m}
    json_path, md_path = write_results("expert_quality", data, markdown(rows, args.episodes, m))
    print(f"wrote {json_path} and {md_path}")


if __name__ == "__main__":
    main()
