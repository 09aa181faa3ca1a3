"""The figures of a table, from finished stage records: per-seed returns, ratios to the
oracle with their IQM and confidence interval, Pearson r, the source re-training check and
the reward chosen on the sources."""

from __future__ import annotations

import functools
import json

import numpy as np

from gym_trairl.analysis.uncertainty import interval
from gym_trairl.irl.transfer import choose_candidate

from .executors import Stage
from .methods import short, stage_slug
from .plan import retrain_stage_name, transfer_stage_name
from .suites import Suite


def seed_count(seeds: int | dict[str, int], method: str) -> int:
    """How many seeds (0, 1, ...) of ``method``'s row a table holds: ``seeds`` itself, or
    its entry where rows hold different counts (``"oracle"``: the most of any row)."""
    if isinstance(seeds, int):
        return seeds
    return max(seeds.values(), default=0) if method == "oracle" else seeds[method]


def source_report(
    suite: Suite, methods, seeds: int | dict, stages: list[Stage]
) -> tuple[dict, str]:
    """For ``--train-only``: each finished training's source learners, as data and Markdown.

    Per method and seed: each source's mean true return (and goal rate where the task
    reports one) and, where the random and expert evaluations have finished, the return
    scaled to 0 at random actions' and 1 at the expert's, with their mean over the sources
    (the score by which a suite's reward is chosen); the training's final critic W1.
    Nothing here reads a target.
    """
    by = {s.name: s.load() for s in stages if s.path.exists()}
    refs = {k: by[k]["result"] for k in ("evaluate-random", "evaluate-experts") if k in by}

    def scaled(env_id: str, value: float) -> float | None:
        if len(refs) < 2 or env_id not in refs["evaluate-random"]:
            return None
        low = refs["evaluate-random"][env_id]["mean"]
        high = refs["evaluate-experts"][env_id]["mean"]
        return expert_scaled(low, high, value) if high != low else None

    data: dict = {}
    lines = [
        "| method | seed | "
        + " | ".join(short(e) for e in suite.sources)
        + " | score (random 0, expert 1) | final W1 |",
        "|---|---:|" + "---:|" * len(suite.sources) + "---:|---|",
    ]
    for method in methods:
        data[method] = {}
        for seed in range(seed_count(seeds, method)):
            record = by.get(f"train-{stage_slug(method)}-seed{seed}")
            if record is None:
                continue
            result = record["result"]
            cells, scores, row = [], [], {"sources": {}, "final_w1": result.get("final_w1")}
            for env_id in suite.sources:
                ev = result["sources"][env_id]
                entry = {"mean": ev["mean"], "goal_share": ev.get("goal_share")}
                entry["scaled"] = scaled(env_id, ev["mean"])
                row["sources"][env_id] = entry
                goal = "" if ev.get("goal_share") is None else f" (goal {ev['goal_share']:.2f})"
                cells.append(f"{ev['mean']:,.1f}{goal}")
                scores.append(entry["scaled"])
            score = None if None in scores else float(np.mean(scores))
            row["score"] = score
            data[method][seed] = row
            w1 = row["final_w1"]
            w1_text = (
                ", ".join("-" if v is None else f"{v:.2f}" for v in w1)
                if isinstance(w1, list)
                else str(w1)
            )
            score_text = "" if score is None else f"{score:.2f}"
            lines.append(
                f"| {method} | {seed} | " + " | ".join(cells) + f" | {score_text} | {w1_text} |"
            )
    return data, "\n".join(lines) + "\n"


# -- the table ----------------------------------------------------------------------------


def _ratio(value: float, reference: float) -> float | None:
    """``value / reference``, or None where the reference return is not positive (a ratio to
    a zero or negative oracle return says nothing: -81 against -14 would read 5.9)."""
    return value / reference if reference > 0 else None


def format_ratio(ratio: float | None) -> str:
    return "n/a" if ratio is None else f"{ratio:.2f}"


def expert_scaled(random_return: float, expert_return: float, value: float) -> float:
    """``value`` on a scale from random actions' return (0) to the expert's (1): comparable
    across tasks whose returns are negative or near zero (the assistive ones), unlike a
    plain ratio. The score by which a suite's reward is chosen on the sources."""
    return (value - random_return) / (expert_return - random_return)


#: Episodes of the shipped expert and of random actions per task on whose states every
#: row's reward is correlated with the true reward (:func:`reward_pearson`; fewer where the
#: preset evaluates fewer).
PEARSON_EPISODES = 5


@functools.cache
def task_states(env_id: str, episodes: int = PEARSON_EPISODES):
    """The states reached and true rewards of ``episodes`` episodes of ``env_id``'s shipped
    expert (where it has one) and as many of random actions, with which of the two."""
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.experts import load_expert, load_manifest

    policies = {"random": None}
    if env_id in load_manifest():
        policies["expert"] = load_expert(env_id)
    parts = [rollout_states(env_id, p, episodes, seed=20_000) for p in policies.values()]
    states = np.concatenate([p[0] for p in parts])
    rewards = np.concatenate([p[1] for p in parts])
    return states, rewards, "+".join(sorted(policies))


def reward_pearson(
    suite: Suite,
    seeds: int | dict,
    methods,
    stages: list[Stage],
    episodes: int = PEARSON_EPISODES,
) -> dict:
    """Per method, task (sources and targets) and seed: Pearson r of the training's reward
    file and the task's true reward on the shipped expert's and random actions' states.

    The states are the same for every row, so the figure compares rows, identity-output
    rewards included, and on a source it needs no target. ``None`` where a reward file does
    not read the task's observations (a cross-domain row)."""
    from gym_trairl.analysis.abstraction import reward_correlation
    from gym_trairl.rewards import RewardModel

    folders = {s.name: s.folder for s in stages}
    tasks = list(dict.fromkeys([*suite.sources, *suite.targets]))
    states = {t: task_states(t, episodes) for t in tasks}
    out: dict = {}
    for method in methods:
        per_task: dict = {t: [] for t in tasks}
        for seed in range(seed_count(seeds, method)):
            name = f"train-{stage_slug(method)}-seed{seed}"
            model = RewardModel.load(folders[name] / f"{name}.reward.safetensors")
            for task in tasks:
                s, r, _ = states[task]
                try:
                    value = reward_correlation(model, s, r)["r"]
                except ValueError:  # the file does not read this task's observations
                    value = None
                # A reward constant on these states has no correlation (None, not NaN).
                per_task[task].append(value if value is not None and np.isfinite(value) else None)
        out[method] = {t: {"states": states[t][2], "per_seed": v} for t, v in per_task.items()}
    return out


def retrain_results(suite: Suite, seeds: int | dict, methods, stages: list[Stage]) -> dict:
    """The source re-training check (``--retrain-check``) of each method, read from the
    stage folders: the seeds 0, 1, ... whose check (and its oracle's) has finished in every
    source, per source the fresh learner's true return per seed, its oracle's, their
    ratio and its IQM and CI. A row whose seed 0 has not finished has none."""
    folders = list(dict.fromkeys(s.folder for s in stages))
    # A row's check is in the folder of the row's transfers (the tag's, where the
    # invocation has one): another folder's stage of that name checked another recipe's
    # reward. The oracle's check may be shared with the untagged folder.
    own = {
        method: [
            s.folder
            for s in stages
            if s.name.startswith(
                (f"retrain-{stage_slug(method)}-", f"transfer-{stage_slug(method)}-")
            )
        ]
        for method in methods
    }

    @functools.cache
    def record(name: str, method: str = "oracle") -> dict | None:
        for folder in folders if method == "oracle" else own[method][:1]:
            path = folder / f"{name}.json"
            if path.exists():
                return json.loads(path.read_text())["result"]
        return None

    out: dict = {}
    for method in methods:
        # The seeds 0, 1, ... whose check has finished in every source (up to the row's).
        n = 0
        while n < seed_count(seeds, method) and all(
            record(retrain_stage_name(m, source, n), m) is not None
            for source in suite.sources
            for m in (method, "oracle")
        ):
            n += 1
        if n == 0:
            continue
        cells = {}
        for source in suite.sources:
            returns = [
                record(retrain_stage_name(method, source, k), method)["evaluation"]["mean"]
                for k in range(n)
            ]
            references = [
                record(retrain_stage_name("oracle", source, k))["evaluation"]["mean"]
                for k in range(n)
            ]
            ratios = [_ratio(m, o) for m, o in zip(returns, references, strict=True)]
            cells[source] = {
                "per_seed": returns,
                "oracle_per_seed": references,
                "over_oracle_per_seed": ratios,
                "iqm_over_oracle": _interval(ratios),
            }
        out[method] = cells
    return out


def summarize(suite: Suite, config, seeds: int | dict, methods, stages: list[Stage]) -> dict:
    by = {s.name: s.load() for s in stages}
    retrain = retrain_results(suite, seeds, methods, stages)
    episodes = min(PEARSON_EPISODES, config.eval_episodes)
    pearson = reward_pearson(suite, seeds, methods, stages, episodes)
    experts = by["evaluate-experts"]["result"]
    randoms = by["evaluate-random"]["result"]

    def normalized(env_id: str, value: float) -> float:
        return expert_scaled(randoms[env_id]["mean"], experts[env_id]["mean"], value)

    rows: dict[str, dict] = {}
    per_seed_sources: dict[str, list[float]] = {}
    irl_share: dict[str, float] = {}
    for method in methods:
        row: dict = {"sources": {}, "targets": {}}
        n = seed_count(seeds, method)
        trains = [by[f"train-{stage_slug(method)}-seed{s}"]["result"] for s in range(n)]
        for env_id in suite.sources:
            means = [t["sources"][env_id]["mean"] for t in trains]
            row["sources"][env_id] = {"mean": float(np.mean(means)), "per_seed": means}
            row["sources"][env_id].update(
                _goal_fields([t["sources"][env_id].get("goal_share") for t in trains])
            )
        # How close each seed's source learners came to their experts: the selection score.
        per_seed_sources[method] = [
            float(np.mean([normalized(e, t["sources"][e]["mean"]) for e in suite.sources]))
            for t in trains
        ]
        row["source_score_per_seed"] = per_seed_sources[method]
        row["final_w1_per_seed"] = [t["final_w1"] for t in trains]
        row["pearson_expert_random"] = pearson[method]
        if method in retrain:
            row["retrain_check"] = retrain[method]
        irl_share[method] = float(
            sum(t["irl_time_s"] for t in trains) / max(sum(t["wall_time_s"] for t in trains), 1e-9)
        )
        for target in suite.targets:
            row["targets"][target] = _target_cell(
                [_chosen(by, method, target, s, config) for s in range(n)]
            )
        rows[method] = row
    oracle = {"targets": {}}
    for target in suite.targets:
        oracle["targets"][target] = _target_cell(
            [_chosen(by, "oracle", target, s, config) for s in range(seed_count(seeds, "oracle"))]
        )
    rows["Oracle"] = oracle
    for label, key in (("Random", "evaluate-random"), ("Expert (shipped)", "evaluate-experts")):
        res = by[key]["result"]
        rows[label] = {
            "sources": {e: _evaluation_cell(res[e]) for e in suite.sources},
            "targets": {e: _evaluation_cell(res[e]) for e in suite.targets if e in res},
        }
    verdicts = {}
    for method in methods:
        for target in suite.targets:
            cell, ref = rows[method]["targets"][target], oracle["targets"][target]
            # The oracle's seeds beyond this row's are in its mean, not in the pairs.
            paired = ref["per_seed"][: len(cell["per_seed"])]
            ratios = [_ratio(m, o) for m, o in zip(cell["per_seed"], paired, strict=True)]
            verdict = {
                "mean_over_oracle": _ratio(cell["mean"], ref["mean"]),
                "per_seed_over_oracle_seed": ratios,
                "min_seed_over_oracle_mean": _ratio(min(cell["per_seed"]), ref["mean"]),
                "max_flipped_share": max(cell["flipped_per_seed"], default=None),
            }
            if target in randoms and ref["mean"] > randoms[target]["mean"]:
                # 0 at random actions' return, 1 at the oracle's: defined where a plain ratio
                # is not (an oracle return at or below zero, as on the assistive tasks).
                low = randoms[target]["mean"]
                verdict["normalized_to_oracle"] = (cell["mean"] - low) / (ref["mean"] - low)
            if "goal_share" in cell and "goal_share" in ref:
                verdict["goal_share"] = cell["goal_share"]
                verdict["oracle_goal_share"] = ref["goal_share"]
                verdict["goal_share_over_oracle"] = (
                    cell["goal_share"] / ref["goal_share"] if ref["goal_share"] > 0 else None
                )
            verdict["per_seed_over_oracle_mean"] = [
                _ratio(m, ref["mean"]) for m in cell["per_seed"]
            ]
            verdict["iqm_over_oracle_mean"] = _interval(verdict["per_seed_over_oracle_mean"])
            if "pearson_per_seed" in cell:
                verdict["pearson_per_seed"] = cell["pearson_per_seed"]
            verdict["pearson_expert_random_per_seed"] = pearson[method][target]["per_seed"]
            verdicts[f"{method} -> {short(target)}"] = verdict
    selection = {
        method: {
            "criterion": "mean over sources of the source learner's true return, 0 at random "
            "actions' and 1 at the expert's",
            "scores": per_seed_sources[method],
            "chosen_seed": int(np.argmax(per_seed_sources[method])),
        }
        for method in methods
    }
    aggregate = {}
    for method in methods:
        by_target = {
            t: verdicts[f"{method} -> {short(t)}"]["per_seed_over_oracle_mean"]
            for t in suite.targets
        }
        if all(None not in v for v in by_target.values()):
            aggregate[method] = interval(by_target)
    timing = {"irl_share_of_training_wall_time": irl_share}
    return {
        "rows": rows,
        "verdicts": verdicts,
        "aggregate_over_targets": aggregate,
        "selection": selection,
        "timing": timing,
    }


def _interval(ratios: list[float | None]) -> dict | None:
    """The IQM and 95 % bootstrap CI over seeds of per-seed ratios to the oracle
    (:mod:`gym_trairl.analysis.uncertainty`), or None where a ratio is undefined."""
    return None if None in ratios else interval(ratios)


def _own_reward_return(record: dict, oracle: bool) -> dict:
    """A transfer record's ``own_reward_return`` (its policy's return on the reward it
    trained on). An oracle record written before it was recorded, whose policy is gone,
    stands in with its evaluation: the same deterministic policy on the same reward, over
    its 25 evaluation episodes instead of 5 selection episodes (``"from": "evaluation"``)."""
    if "own_reward_return" in record:
        return record["own_reward_return"]
    if not oracle:
        raise SystemExit(
            "a transfer stage on a learned reward has no own_reward_return to choose among "
            "candidates by: remove that stage file to rerun it (a finished run folder is "
            "reused and only the return is computed)"
        )
    evaluation = record["evaluation"]
    return {"episodes": evaluation["episodes"], "mean": evaluation["mean"], "from": "evaluation"}


def _chosen(by: dict, method: str, target: str, seed: int, config) -> dict:
    """The record of the candidate kept for ``method``'s transfer to ``target`` (seed
    ``seed``), with every candidate's figures under ``candidates`` when there are several."""
    count = config.for_task(target).transfer_candidates
    records = [by[transfer_stage_name(method, target, seed, k)]["result"] for k in range(count)]
    if count == 1:
        return records[0]
    records = [
        {**r, "own_reward_return": _own_reward_return(r, method == "oracle")} for r in records
    ]
    k = choose_candidate(records)
    candidates = [
        {
            "seed": r["seed"],
            "own_reward_return": r["own_reward_return"]["mean"],
            "true_return": r["evaluation"]["mean"],
            "flipped_share": r["evaluation"].get("flipped_share"),
        }
        for r in records
    ]
    return {**records[k], "chosen_candidate": k, "candidates": candidates}


def _goal_fields(shares: list) -> dict:
    """Per-seed goal shares as a cell's ``goal_share`` (their mean) and ``goal_per_seed``;
    nothing where a seed's task reports no goal."""
    if not shares or any(g is None for g in shares):
        return {}
    return {"goal_share": float(np.mean(shares)), "goal_per_seed": shares}


def _evaluation_cell(evaluation: dict) -> dict:
    out = {"mean": evaluation["mean"], "std": evaluation["std"]}
    if evaluation.get("goal_share") is not None:
        out["goal_share"] = evaluation["goal_share"]
    return out


def _target_cell(records: list[dict]) -> dict:
    returns = np.concatenate([r["evaluation"]["returns"] for r in records])
    flipped = [r["evaluation"].get("flipped_share") for r in records]
    out = {
        "mean": float(np.mean([r["evaluation"]["mean"] for r in records])),
        "std_episodes": float(np.std(returns)),
        "per_seed": [r["evaluation"]["mean"] for r in records],
        "flipped_per_seed": [f for f in flipped if f is not None],
    }
    out.update(_goal_fields([r["evaluation"].get("goal_share") for r in records]))
    if all("candidates" in r for r in records):
        out["chosen_candidate_per_seed"] = [r["chosen_candidate"] for r in records]
        out["candidates_per_seed"] = [r["candidates"] for r in records]
    if all("pearson" in r for r in records):
        # Pearson r of the learned and the true reward on the target (transferred policy's
        # and the target expert's states together, else the transferred policy's alone).
        out["pearson_per_seed"] = [
            r["pearson"].get("both", r["pearson"]["transferred"]) for r in records
        ]
    return out
