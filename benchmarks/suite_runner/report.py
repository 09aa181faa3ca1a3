"""A table's Markdown and its learning-curve figure."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np
from common import machine_line

from gym_trairl.analysis.uncertainty import describe
from gym_trairl.irl.config import (
    CANDIDATE_SELECTION_EPISODES,
)

from .executors import Stage
from .methods import short, stage_slug
from .plan import transfer_stage_name
from .suites import Suite
from .summary import PEARSON_EPISODES, format_ratio, seed_count


def markdown(name: str, suite: Suite, args, config, overrides, summary, stages, meta) -> str:
    rows = summary["rows"]
    # (row key, env ID) per column: a cross-domain suite's source and target are one task.
    columns = [("sources", c) for c in suite.sources] + [("targets", c) for c in suite.targets]
    if suite.source_model_suite is not None:
        tags = {"sources": " (adapted learner)", "targets": " (fresh learner)"}
    else:
        tags = {"sources": "", "targets": " (target)"}
    command = f"python benchmarks/transfer.py {name} --preset {args.preset} --seeds {args.seeds}"
    if args.methods and tuple(args.methods) != tuple(suite.methods):
        command += " --methods " + " ".join(f"'{m}'" if " " in m else m for m in args.methods)
    command += "".join(f" --set {k}={v!r}" for k, v in overrides.items())
    command += f" --tag {args.tag}" if args.tag else ""
    if args.transfer_learner != "recipe":
        command += f" --transfer-learner {args.transfer_learner}"
    lines = [
        f"# Transfer: `{name}` ({suite.description}), preset `{args.preset}`, "
        + _seeds_line(summary),
        "",
        f"`{command}`"
        + (" (a validation split: no test target is used)" if suite.role == "validation" else ""),
        "",
        "True return, mean of the per-seed means (each over "
        f"{config.eval_episodes} evaluation episodes). Sources: the reward learners' own RL "
        "learners; targets: a fresh learner trained on the learned reward alone "
        f"({config.for_task(suite.targets[0]).transfer_steps:,} steps, {config.learner} / "
        f"{config.learner_backend}).",
        "",
        *_header(columns, tags, ("target per seed", "torso flipped (share of steps), per seed")),
    ]
    for label, row in rows.items():
        cells = []
        for kind, c in columns:
            # The oracle has target cells only: a source that is also a target (the
            # single-source suites) has no oracle in its source column.
            cell = row.get(kind, {}).get(c)
            if cell is None:
                cells.append("")
            elif "std" in cell:
                cells.append(f"{cell['mean']:,.0f} ± {cell['std']:,.0f}")
            else:
                cells.append(f"{cell['mean']:,.0f}")
        per_seed, flips = [], []
        for t in suite.targets:
            cell = row.get("targets", {}).get(t, {})
            if "per_seed" in cell:
                name = _target_prefix(suite, t)
                per_seed.append(name + ", ".join(f"{x:,.0f}" for x in cell["per_seed"]))
                if cell.get("flipped_per_seed"):
                    flips.append(name + ", ".join(f"{x:.2f}" for x in cell["flipped_per_seed"]))
        lines.append(
            f"| {label} | " + " | ".join(cells) + f" | {'; '.join(per_seed)} | {'; '.join(flips)} |"
        )
    lines += _goal_table(suite, rows, columns, tags, config.eval_episodes)
    demos = next(s for s in stages if s.name == "demonstrations").load()["result"]
    lines += [
        "",
        "Demonstrations (the shipped experts' episodes as they are): "
        + "; ".join(
            f"{short(e)} {d['episodes']} episodes, {d['steps']:,} steps"
            + (
                f", {d['ended_early']} ended early, mean return {d['mean_return']:,.0f}"
                if "ended_early" in d
                else ""
            )
            for e, d in demos.items()
        )
        + ".",
    ]
    lines += [
        "",
        "Against the oracle (same learner, budget and seed on the true reward; a ratio is n/a "
        "where the oracle's return is not positive):",
        "",
    ]
    for key, v in summary["verdicts"].items():
        lines.append(
            f"- {key}: mean {format_ratio(v['mean_over_oracle'])} x the oracle's mean; per seed "
            + ", ".join(format_ratio(r) for r in v["per_seed_over_oracle_seed"])
            + " x its oracle seed; worst seed "
            + f"{format_ratio(v['min_seed_over_oracle_mean'])} x the oracle's mean"
            + (
                f"; {v['normalized_to_oracle']:.2f} on a scale from random actions (0) to the "
                "oracle (1)"
                if "normalized_to_oracle" in v
                else ""
            )
            + (
                f"; most flipped {v['max_flipped_share']:.2f}"
                if v["max_flipped_share"] is not None
                else ""
            )
            + (
                f"; goal rate {v['goal_share']:.2f} against the oracle's "
                f"{v['oracle_goal_share']:.2f}"
                + (
                    f" ({v['goal_share_over_oracle']:.2f} x)"
                    if v["goal_share_over_oracle"] is not None
                    else ""
                )
                if "goal_share" in v
                else ""
            )
            + (
                "; Pearson r of the learned and the true reward on the target, per seed "
                + ", ".join(f"{p['r']:.2f} (p {p['p']:.1g})" for p in v["pearson_per_seed"])
                if "pearson_per_seed" in v
                else ""
            )
        )
    lines += _interval_table(suite, summary)
    lines.append(
        f"Pearson r of each row's learned reward and the true reward, per seed, on the states "
        f"of {min(PEARSON_EPISODES, config.eval_episodes)} episodes of the task's shipped expert "
        "and as many of random actions (the same states for every row; random actions' alone "
        "where a task ships no expert):"
    )
    lines.append("")
    for method in summary["rows"]:
        per_task = summary["rows"][method].get("pearson_expert_random")
        if not per_task:
            continue
        lines.append(
            f"- {method}: "
            + "; ".join(
                f"{short(task)} "
                + ", ".join("n/a" if r is None else f"{r:.2f}" for r in cell["per_seed"])
                for task, cell in per_task.items()
            )
        )
    lines.append("")
    checked = {m: r["retrain_check"] for m, r in summary["rows"].items() if "retrain_check" in r}
    if checked:
        lines.append(
            "Source re-training check (`--retrain-check`): a fresh learner on the learned reward "
            "alone in each of its own sources (the transfer's learner and budget), x the same "
            "learner on that source's true reward, per seed; no target is touched. It tells "
            "whether a reward trains a learner where it was learned, not how well it "
            'transfers (docs/training_notes.md, "The source re-training check"):'
        )
        lines.append("")
        for method, cells in checked.items():
            lines.append(
                f"- {method}: "
                + "; ".join(
                    f"{short(source)} "
                    + ", ".join(
                        f"{m:,.0f} ({format_ratio(q)})"
                        for m, q in zip(c["per_seed"], c["over_oracle_per_seed"], strict=True)
                    )
                    + (
                        f", IQM {describe(c['iqm_over_oracle'])}"
                        if c.get("iqm_over_oracle")
                        else ""
                    )
                    for source, c in cells.items()
                )
            )
        lines.append("")
    for label, row in rows.items():
        for target, cell in row.get("targets", {}).items():
            if "candidates_per_seed" not in cell:
                continue
            lines.append(
                f"- {label} -> {short(target)}: {len(cell['candidates_per_seed'][0])} "
                "candidates per seed, true return [its policy's mean return over "
                f"{CANDIDATE_SELECTION_EPISODES} episodes on the reward it trained on, which "
                "chose the one in bold]: "
                + "; ".join(
                    f"seed {s}: "
                    + " / ".join(
                        (
                            f"**{c['true_return']:,.0f}**"
                            if k == chosen
                            else f"{c['true_return']:,.0f}"
                        )
                        + f" [{c['own_reward_return']:,.1f}]"
                        for k, c in enumerate(cands)
                    )
                    for s, (cands, chosen) in enumerate(
                        zip(
                            cell["candidates_per_seed"],
                            cell["chosen_candidate_per_seed"],
                            strict=True,
                        )
                    )
                )
            )
    for method, sel in summary["selection"].items():
        lines.append(
            f"- {method}'s reward to ship, chosen on the sources alone ({sel['criterion']}): "
            f"seed {sel['chosen_seed']} (scores "
            + ", ".join(f"{x:.2f}" for x in sel["scores"])
            + ")"
        )
    irl = summary["timing"]["irl_share_of_training_wall_time"]
    for method in summary["selection"]:
        row = rows[method]
        w1 = row["final_w1_per_seed"]
        lines.append(
            f"- {method}: "
            + (
                "final critic W1 per seed (sources) "
                + "; ".join(" / ".join(f"{w:.2f}" for w in ws) for ws in w1)
                + "; "
                if all(w is not None for ws in w1 for w in ws)
                else ""
            )
            + f"reward-learner updates {100 * irl[method]:.1f}% of training wall time"
        )
    if suite.paper:
        lines += [
            "",
            "Paper (SAC, 1M+ steps): "
            + "; ".join(
                f"{k} " + ", ".join(f"{short(e)} {v:,.0f}" for e, v in cols.items())
                for k, cols in suite.paper.items()
            ),
        ]
    walls = ", ".join(f"{s.name} {s.load()['wall_clock_s'] / 60:.1f}" for s in stages)
    commits = sorted({s.load().get("git_commit") or "unknown" for s in stages})
    lines += [
        "",
        f"Stage wall-clock (min): {walls}.",
        "",
        "The stages ran at commit(s) " + ", ".join(commits) + " (each stage file names its own); "
        "this table was written by:",
        "",
        machine_line(meta),
        "",
    ]
    return "\n".join(lines)


def _seeds_line(summary: dict) -> str:
    """``"3 seeds"``, or ``"up to 5 seeds (TraIRL 5, RIME 3)"`` where rows hold different
    counts (a table holds every finished seed of each row)."""
    per_row = {m: len(sel["scores"]) for m, sel in summary["selection"].items()}
    counts = set(per_row.values())
    if len(counts) <= 1:
        return f"{next(iter(counts), 0)} seeds"
    return f"up to {max(counts)} seeds (" + ", ".join(f"{m} {n}" for m, n in per_row.items()) + ")"


def _interval_table(suite: Suite, summary: dict) -> list[str]:
    """Each method's ratio to the oracle's mean return: IQM [95 % CI] over seeds per target,
    and over every target (the bootstrap stratified by target)."""
    methods = list(summary["selection"])
    aggregate = summary["aggregate_over_targets"]
    if not methods:
        return []
    several = len(suite.targets) > 1
    head = [short(t) for t in suite.targets] + (["all targets"] if several else [])
    lines = [
        "",
        "Ratio to the oracle's mean return, IQM [95 % CI] over each row's seeds "
        "(rliable's interquartile mean and percentile bootstrap, stratified by target where "
        "targets are pooled; n/a where the oracle's return is not positive):",
        "",
        "| method | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(head),
    ]
    for method in methods:
        cells = []
        for t in suite.targets:
            cell = summary["verdicts"][f"{method} -> {short(t)}"]["iqm_over_oracle_mean"]
            cells.append("n/a" if cell is None else describe(cell))
        if several:
            cells.append(describe(aggregate[method]) if method in aggregate else "n/a")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _header(columns: list, tags: dict, extra: tuple[str, ...]) -> list[str]:
    """A table's two header lines: a column per task, then the ``extra`` text columns."""
    names = [f"{short(c)}{tags[kind]}" for kind, c in columns]
    return [
        "| | " + " | ".join([*names, *extra]) + " |",
        "|---|" + "---:|" * len(columns) + "---|" * len(extra),
    ]


def _goal_table(suite: Suite, rows: dict, columns: list, tags: dict, episodes: int) -> list[str]:
    """The goal rate table (share of evaluation episodes that reached the goal) of a suite
    whose tasks report ``info["goal_reached"]``; no lines for one whose tasks do not."""
    cells_of = {
        label: [row.get(kind, {}).get(c, {}).get("goal_share") for kind, c in columns]
        for label, row in rows.items()
    }
    if all(g is None for cells in cells_of.values() for g in cells):
        return []
    lines = [
        "",
        f"Goal rate: the share of the {episodes} evaluation episodes in which "
        '`info["goal_reached"]` held at some step (mean over seeds; per seed on the right).',
        "",
        *_header(columns, tags, ("target per seed",)),
    ]
    for label, cells in cells_of.items():
        text = ["" if g is None else f"{g:.2f}" for g in cells]
        per_seed = []
        for kind, c in columns:
            cell = rows[label].get(kind, {}).get(c, {})
            if kind == "targets" and "goal_per_seed" in cell:
                per_seed.append(
                    _target_prefix(suite, c) + ", ".join(f"{g:.2f}" for g in cell["goal_per_seed"])
                )
        lines.append(f"| {label} | " + " | ".join(text) + f" | {'; '.join(per_seed)} |")
    return lines


def _target_prefix(suite: Suite, target: str) -> str:
    """What names a target's per-seed figures in a table cell: nothing with one target."""
    return f"{short(target)}: " if len(suite.targets) > 1 else ""


def curves(
    suite: Suite, table_rows: dict, methods, seeds: int | dict, stages: list[Stage], path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {s.name: s for s in stages}
    n = len(suite.sources) + len(suite.targets)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 3.8), squeeze=False)
    axes = axes[0]
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = {m: palette[i % len(palette)] for i, m in enumerate([*methods, "Oracle"])}
    for method in methods:
        for seed in range(seed_count(seeds, method)):
            stage = by[f"train-{stage_slug(method)}-seed{seed}"]
            rows = list(
                csv.DictReader(io.StringIO((stage.folder / f"{stage.name}.log.csv").read_text()))
            )
            steps = [int(r["env_steps"]) / len(suite.sources) for r in rows]
            for i in range(len(suite.sources)):
                ys = [float(r.get(f"true_return/source{i}") or "nan") for r in rows]
                axes[i].plot(
                    steps, ys, color=colors[method], alpha=0.7, label=method if seed == 0 else None
                )
    records = {s.name: s.load() for s in stages if s.name.startswith("transfer-")}
    for j, target in enumerate(suite.targets):
        ax = axes[len(suite.sources) + j]
        for method in [*methods, "Oracle"]:
            stage_method = "oracle" if method == "Oracle" else method
            n = seed_count(seeds, stage_method)
            for seed in range(n):
                # Every candidate's curve (the summary's choice); the ones not kept faint.
                cell = table_rows[method]["targets"][target]
                chosen = cell.get("chosen_candidate_per_seed", [0] * n)[seed]
                count = len(cell.get("candidates_per_seed", [[None]] * n)[seed])
                for k in range(count):
                    name = transfer_stage_name(stage_method, target, seed, k)
                    episodes = records[name]["result"]["training_episodes"]
                    if episodes:
                        r = np.array([e[0] for e in episodes])
                        x = np.cumsum([e[1] for e in episodes])
                        ax.plot(
                            x,
                            r,
                            color=colors[method],
                            alpha=0.7 if k == chosen else 0.2,
                            label=method if seed == 0 and k == chosen else None,
                        )
    for ax, env_id in zip(axes, [*suite.sources, *suite.targets], strict=True):
        ax.set_title(
            ("target: " if env_id in suite.targets else "source: ") + short(env_id), fontsize=9
        )
        ax.set_xlabel("env steps (per task)")
        ax.set_ylabel("true return (training episodes)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    plt.close(fig)
