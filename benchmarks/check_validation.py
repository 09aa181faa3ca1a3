"""Does ``trairl check`` rank finished transfers by how well they went?

For every finished transfer stage of the suite runner under ``benchmarks/results/`` (a
learned reward's transfer, whose training stage's reward file is committed beside it, and
whose target has finished oracle stages), run the check of that reward in that target and
set its ``w1_ratio`` (and ``reward_gap_ratio``) against the measured target ratio (the
transfer's mean true return over the mean of the target's oracle seeds). Writes
``benchmarks/results/analysis/check.{json,md}`` with Spearman's rho of each against the
ratio, over all transfers and per suite.

The check itself reads no target return; the returns here are only the validation's
yardstick. Each task's exploration rollouts are made once and shared by every reward.

A reward transferred by two learners of different seeds (the runner's candidates of a
``--set transfer_candidates=2`` recipe) measures the yardstick itself: how well two
learners on one reward rank each other bounds how well any score of the reward alone can
rank single transfers, and their mean ratio is a less noisy yardstick for the check. Those
pairs are read from the stages, without rollouts (``--rescore`` includes them too).

The check is seeded, so a transfer already in ``check.json`` keeps its figures when its
reward file has the same SHA-256 and the code the check runs (``CHECK_CODE``, and the shipped
experts it rolled out for a reward file without an expert sample) is unchanged in git
between the commit that measured the row and now; only new or changed transfers are
checked again (``--fresh`` checks every one). Each row names the commit that measured it.

    python benchmarks/check_validation.py [--suites halfcheetah ...] [--limit N] [--fresh]
    python benchmarks/check_validation.py --rescore   # the summary again from check.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, machine_line, one_core  # noqa: E402

from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic  # noqa: E402

#: What the check's figures depend on besides the reward file: a row measured at a commit
#: where any of these differs from the working tree is checked again.
CHECK_CODE = (
    "src/gym_trairl/analysis/check.py",
    "src/gym_trairl/analysis/abstraction.py",
    "src/gym_trairl/rewards",
    "src/gym_trairl/envs",
)
#: A reward file without an expert sample is checked against rollouts of its sources'
#: shipped experts: such a row also depends on those experts' files (and on no other).
EXPERTS_DIR = "src/gym_trairl/data/experts"
CHECK_FIGURES = (
    "w1_ratio",
    "w1_ratio_critic",
    "reward_gap_ratio",
    "verdict",
    "threshold",
    "expert_sample",
)
STAGE = re.compile(r"transfer-(?P<method>.+)-(?P<target>[a-z]+-[a-z0-9]+)-seed(?P<seed>\d+)\.json")
RETEST = re.compile(
    r"transfer-(?P<method>.+)-(?P<target>[a-z]+-[a-z0-9]+)-seed(?P<seed>\d+)-try1\.json"
)


def _suite_of(folder: Path, preset: str) -> tuple[str, str | None]:
    """``halfcheetah-val-weakened-cpu-shdec`` -> (``halfcheetah-val-weakened``, ``shdec``)."""
    name = folder.name
    marker = f"-{preset}"
    head, _, tag = name.partition(marker)
    return head, (tag[1:] or None)


def _stage_folders(results: Path, preset: str, suites=None):
    """Each stage folder of the runner's suites under ``results``, as ``(folder, suite
    name, tag, suite, the name of the suite that trained its rewards)``."""
    runner = _runner()
    for folder in sorted(results.glob(f"*-{preset}*/stages")):
        suite_name, tag = _suite_of(folder.parent, preset)
        if suite_name not in runner.SUITES or (suites and suite_name not in suites):
            continue
        suite = runner.SUITES[suite_name]
        yield folder, suite_name, tag, suite, suite.train_suite or suite_name


def finished_transfers(results: Path, preset: str, suites=None) -> list[dict]:
    """Every learned-reward transfer with its reward file and the target's oracle mean."""
    out = []
    for folder, suite_name, tag, suite, train_name in _stage_folders(results, preset, suites):
        for path in sorted(folder.glob("transfer-*.json")):
            m = STAGE.fullmatch(path.name)
            if m is None or m["method"] == "oracle":
                continue
            record = json.loads(path.read_text())["result"]
            target = record["target"]
            reward = _reward_file(results, train_name, preset, tag, m["method"], m["seed"])
            oracle = _suite_oracle(results, suite, suite_name, preset, folder, target)
            if reward is None or oracle is None:
                continue
            out.append(
                {
                    "suite": suite_name,
                    "role": suite.role,
                    "tag": tag,
                    "method": m["method"],
                    "seed": int(m["seed"]),
                    "target": target,
                    "reward_file": str(reward.relative_to(results.parent.parent)),
                    "return": record["evaluation"]["mean"],
                    "oracle_mean": oracle,
                    "ratio": record["evaluation"]["mean"] / oracle,
                    "stages": str(folder.relative_to(results)),
                }
            )
    # A recipe that changes only the transfer (transfer_candidates) has, as its candidate 0,
    # a transfer that another folder holds too (the same reward and learner seed, the same
    # return to the last bit, e.g. under another tag of the same recipe): counted once.
    unique: dict[tuple, dict] = {}
    with_candidates = {
        str(f.relative_to(results))
        for f in results.glob(f"*-{preset}*/stages")
        if any(f.glob("*-try1.json"))
    }

    def first(row):  # a one-candidate recipe's row first, then the untagged one
        return (row["stages"] in with_candidates, row["tag"] is not None)

    for row in sorted(out, key=first):
        unique.setdefault((row["target"], row["method"], row["seed"], row["return"]), row)
    keep = {id(r) for r in unique.values()}
    return [{k: v for k, v in r.items() if k != "stages"} for r in out if id(r) in keep]


def _reward_file(
    results: Path, train_name: str, preset: str, tag, method: str, seed
) -> Path | None:
    """The reward file a transfer trained on: its recipe's own training stage, or the
    untagged one when the recipe changes only the transfer (``NOT_TRAINING_FIELDS``)."""
    name = f"train-{method}-seed{seed}.reward.safetensors"
    folders = [f"{train_name}-{preset}-{tag}"] if tag else []
    for folder in (*folders, f"{train_name}-{preset}"):
        if (results / folder / "stages" / name).exists():
            return results / folder / "stages" / name
    return None


def _suite_oracle(results: Path, suite, suite_name: str, preset: str, folder: Path, target: str):
    """The oracle mean a suite's table uses for ``target``: the recipe's own oracle when its
    folder has one (a recipe that changes the oracle's learner), else the suite's, or that
    of the suite it takes the target's oracle from (``oracle_suites``)."""
    own = _oracle_mean(folder, target)
    if own is not None:
        return own
    other = suite.oracle_suites.get(target, suite_name)
    return _oracle_mean(results / f"{other}-{preset}" / "stages", target)


def _oracle_mean(stages: Path, target: str) -> float | None:
    """The mean return of the target's oracle seeds in ``stages`` (candidate 0 of each, as
    the runner's tables use), or None when there are none."""
    slug = _runner().short(target).lower()
    oracles = [
        json.loads(p.read_text())["result"]["evaluation"]["mean"]
        for p in sorted(stages.glob(f"transfer-oracle-{slug}-seed*.json"))
        if re.fullmatch(rf"transfer-oracle-{re.escape(slug)}-seed\d+\.json", p.name)
    ]
    return float(np.mean(oracles)) if oracles else None


def retest_pairs(results: Path, preset: str, suites=None) -> list[dict]:
    """Every reward transferred by two learners of different seeds (the runner's
    candidates 0 and 1 of a ``transfer_candidates=2`` recipe, stages ``...-seedN`` and
    ``...-seedN-try1``), the oracle's own reward among them: the yardstick's noise.

    Each pair has both learners' ratio to the target's oracle mean and the SHA-256 of the
    reward file both trained on (None for the oracle's true reward)."""
    out = []
    for folder, suite_name, tag, suite, train_name in _stage_folders(results, preset, suites):
        for path in sorted(folder.glob("transfer-*-try1.json")):
            m = RETEST.fullmatch(path.name)
            first = path.with_name(path.name.replace("-try1.json", ".json"))
            if m is None or not first.exists():
                continue
            records = [json.loads(p.read_text())["result"] for p in (first, path)]
            target = records[0]["target"]
            oracle = _suite_oracle(results, suite, suite_name, preset, folder, target)
            if oracle is None:
                continue
            reward_sha = None
            if m["method"] != "oracle":
                reward = _reward_file(results, train_name, preset, tag, m["method"], m["seed"])
                if reward is None:
                    continue
                reward_sha = sha256(reward)
            out.append(
                {
                    "suite": suite_name,
                    "role": suite.role,
                    "tag": tag,
                    "method": m["method"],
                    "seed": int(m["seed"]),
                    "target": target,
                    "reward_sha256": reward_sha,
                    "learner_seeds": [r.get("seed") for r in records],
                    "returns": [r["evaluation"]["mean"] for r in records],
                    "ratios": [r["evaluation"]["mean"] / oracle for r in records],
                }
            )
    return out


def summarize_retest(pairs: list[dict], rows: list[dict]) -> dict:
    """How far two learners on one reward agree, and the check's rho against their mean.

    The rank agreement of the two learners' ratios bounds how well any score of the reward
    alone can rank single transfers; against the mean of both learners the yardstick is
    less noisy."""
    learned = [p for p in pairs if p["method"] != "oracle"]
    oracle = [p for p in pairs if p["method"] == "oracle"]

    def agreement(subset):
        if not subset:
            return None
        a = np.array([p["ratios"] for p in subset])
        return {
            "pairs": len(subset),
            "spearman_between_learners": spearman(a[:, 0], a[:, 1]),
            "mean_abs_difference": float(np.mean(np.abs(a[:, 0] - a[:, 1]))),
            "std_across_rewards": float(np.std(a.mean(axis=1))) if len(a) > 1 else None,
        }

    # A pair's learner 0 is a checked transfer: the same target, method, seed and return
    # (to the last bit; a tagged copy of the reward file may differ in its bytes).
    checked = {
        (r["target"], r["method"], r["seed"], r["return"]): r for r in rows if "verdict" in r
    }
    keys = [(p["target"], p["method"], p["seed"], p["returns"][0]) for p in learned]
    matched = [(p, checked[k]) for p, k in zip(learned, keys, strict=True) if k in checked]
    against_mean = {}
    for name, field, sign in (
        ("w1_ratio (exact)", "w1_ratio", -1.0),
        ("reward_gap_ratio", "reward_gap_ratio", 1.0),
    ):
        use = [(p, r) for p, r in matched if r[field] is not None]
        against_mean[name] = {
            "mean of both learners": spearman(
                [sign * r[field] for _, r in use], [float(np.mean(p["ratios"])) for p, _ in use]
            ),
            "learner 0 alone": spearman(
                [sign * r[field] for _, r in use], [p["ratios"][0] for p, _ in use]
            ),
        }
    return {
        "learned_rewards": agreement(learned),
        "oracle": agreement(oracle),
        "check_against_both_learners": against_mean,
        "pairs": pairs,
    }


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def code_unchanged_since(commit: str, repo: Path, paths: tuple = CHECK_CODE) -> bool:
    """Whether ``paths`` (by default ``CHECK_CODE``) are the same at ``commit`` as in the
    working tree."""
    if not commit or commit.endswith("+uncommitted changes"):
        return False
    done = subprocess.run(
        ["git", "diff", "--quiet", commit, "--", *paths], cwd=repo, capture_output=True
    )
    return done.returncode == 0


def expert_files(row: dict, repo: Path) -> tuple[str, ...]:
    """The shipped expert files a row's check rolled out: its reward's sources' when the
    reward file held no expert sample, else none."""
    if row.get("expert_sample") == "the reward file's expert sample":
        return ()
    from gym_trairl.rewards import RewardModel

    sources = RewardModel.load(repo / row["reward_file"]).source_env_ids
    return tuple(f"{EXPERTS_DIR}/{env_id}.safetensors" for env_id in sources)


def reusable_rows(previous: list[dict], repo: Path) -> dict[tuple, dict]:
    """The rows of an earlier ``check.json`` whose figures still hold, by (reward file,
    target, reward SHA-256): the reward file, the check's code and the expert files it
    rolled out are unchanged."""
    unchanged: dict[tuple, bool] = {}
    out = {}
    for r in previous:
        commit = r.get("measured_at", "")
        if "reward_sha256" not in r or not (repo / r["reward_file"]).exists():
            continue
        key = (commit, CHECK_CODE + expert_files(r, repo))
        if key not in unchanged:
            unchanged[key] = code_unchanged_since(commit, repo, key[1])
        if unchanged[key]:
            out[(r["reward_file"], r["target"], r["reward_sha256"])] = r
    return out


def spearman(x, y) -> dict:
    from scipy.stats import spearmanr

    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:  # rho is not defined
        return {"rho": None, "p": None, "n": len(x)}
    rho, p = spearmanr(x, y)
    return {"rho": float(rho), "p": float(p), "n": len(x)}


def main(argv=None) -> dict:
    from gym_trairl.analysis.check import check_transfer, exploration_states, shipped_expert_states

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--suites", nargs="+", default=None, help="suite names (default: all)")
    parser.add_argument("--limit", type=int, default=None, help="check at most N transfers")
    parser.add_argument("--results-dir", type=Path, default=RESULTS_DIR)
    parser.add_argument("--core", type=int, default=None, help="pin to this core")
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="check every transfer, also those whose figures check.json already holds",
    )
    parser.add_argument(
        "--rescore",
        action="store_true",
        help="only recompute the summary and the Markdown from check.json's rows",
    )
    args = parser.parse_args(argv)
    if args.rescore:
        return rescore(args)
    one_core(args.core)
    rows = finished_transfers(args.results_dir, args.preset, args.suites)[: args.limit]
    if not rows:
        raise SystemExit("no finished transfer with a committed reward file was found")
    repo = args.results_dir.parent.parent
    previous_file = args.results_dir / "analysis" / "check.json"
    previous = {}
    if previous_file.exists() and not args.fresh:
        previous = reusable_rows(json.loads(previous_file.read_text())["transfers"], repo)
    commit = machine()["git_commit"]
    explore_cache: dict = {}
    expert_cache: dict = {}

    def explore(env_id: str):
        if env_id not in explore_cache:
            explore_cache[env_id] = exploration_states(env_id)
        return explore_cache[env_id]

    started = time.monotonic()
    for row in rows:
        row["reward_sha256"] = sha256(repo / row["reward_file"])
        old = previous.get((row["reward_file"], row["target"], row["reward_sha256"]))
        if old is not None:
            row.update({k: old[k] for k in CHECK_FIGURES}, measured_at=old["measured_at"])
    todo = [row for row in rows if "verdict" not in row]
    print(
        f"{len(rows) - len(todo)} of {len(rows)} transfers keep their figures from {previous_file}"
    )
    for i, row in enumerate(todo):
        from gym_trairl.rewards import RewardModel

        model = RewardModel.load(repo / row["reward_file"])
        experts = {}
        if model.expert_sample is None:
            for env_id in model.source_env_ids:
                if env_id not in expert_cache:
                    expert_cache[env_id] = shipped_expert_states(env_id)
                experts[env_id] = expert_cache[env_id]
        result = check_transfer(model, row["target"], expert_states=experts, explore=explore)
        row.update(
            w1_ratio=result["w1_ratio_exact"],
            w1_ratio_critic=result["w1_ratio_critic"],
            reward_gap_ratio=result["reward_gap_ratio"],
            verdict=result["verdict"],
            threshold=result["threshold"],
            expert_sample=result["expert_sample"]["from"],
            measured_at=commit,
        )
        print(
            f"[{i + 1}/{len(todo)}] {row['suite']} {row['tag'] or ''} {row['method']} "
            f"seed{row['seed']}: ratio {row['ratio']:.2f}, w1_ratio {row['w1_ratio']:.2f}, "
            f"gap {_fmt(row['reward_gap_ratio'])}",
            flush=True,
        )
        if i + 1 < len(todo):
            # What is checked so far, so that an interrupted run loses at most one check
            # and the next run goes on from here.
            done = [r for r in rows if "verdict" in r]
            write(done, args, time.monotonic() - started, unchecked=len(rows) - len(done))
    return write(rows, args, time.monotonic() - started, echo=True)


def summarize(rows: list[dict]) -> dict:
    """Spearman's rho of each score against the ratio: all, per role, per suite; verdicts."""
    # Each score's row field and sign: a likelier transfer has a smaller w1_ratio, so rho
    # is taken of -w1_ratio against the ratio.
    scores = {
        "w1_ratio (exact)": ("w1_ratio", -1.0),
        "w1_ratio (critic)": ("w1_ratio_critic", -1.0),
        "reward_gap_ratio": ("reward_gap_ratio", 1.0),
    }

    def rhos(subset):
        out = {}
        for name, (field, sign) in scores.items():
            # A reward that rates the experts and the sources' exploration alike has no
            # reward gap (None): it is left out of that score's rho.
            pairs = [(sign * r[field], r["ratio"]) for r in subset if r[field] is not None]
            out[name] = spearman([a for a, _ in pairs], [b for _, b in pairs])
        return out

    groups = {"all transfers": rows}
    for role in ("validation", "test"):
        groups[f"{role} suites"] = [r for r in rows if r.get("role") == role]
    for suite in sorted({r["suite"] for r in rows}):
        groups[suite] = [r for r in rows if r["suite"] == suite]
    likely = [r["ratio"] for r in rows if r["verdict"] == "likely"]
    unlikely = [r["ratio"] for r in rows if r["verdict"] == "unlikely"]
    return {
        "spearman": {name: rhos(subset) for name, subset in groups.items() if subset},
        "verdicts": {
            "likely": {"n": len(likely), "mean_ratio": float(np.mean(likely)) if likely else None},
            "unlikely": {
                "n": len(unlikely),
                "mean_ratio": float(np.mean(unlikely)) if unlikely else None,
            },
        },
    }


def write(
    rows: list[dict],
    args,
    wall_clock: float,
    meta: dict | None = None,
    unchecked: int = 0,
    echo: bool = False,
) -> dict:
    """``check.{json,md}`` of ``rows``; ``unchecked`` finished transfers not yet among them."""
    meta = meta or machine()
    command = "python benchmarks/check_validation.py" + (
        f" --suites {' '.join(args.suites)}" if args.suites else ""
    )
    data = {
        "command": command,
        "transfers": rows,
        **summarize(rows),
        "retest": summarize_retest(retest_pairs(args.results_dir, args.preset, args.suites), rows),
        "wall_clock_s": wall_clock,
        "unchecked": unchecked,
        "machine": meta,
    }
    out = args.results_dir / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "check.json", data)
    write_bytes_atomic(out / "check.md", markdown(data, meta).encode())
    if echo:
        print(markdown(data, meta))
    return data


def rescore(args) -> dict:
    """The summary and the Markdown again from ``check.json``'s rows (no rollouts): the
    check's figures and the machine are those of the run that measured them."""
    data = json.loads((args.results_dir / "analysis" / "check.json").read_text())
    rows = data["transfers"]
    transfer_roles = {name: suite.role for name, suite in _runner().SUITES.items()}
    for r in rows:
        r.setdefault("role", transfer_roles.get(r["suite"]))
    return write(
        rows, args, data["wall_clock_s"], data["machine"], data.get("unchecked", 0), echo=True
    )


def _runner():
    import suite_runner as runner

    return runner


def markdown(data: dict, meta: dict) -> str:
    def rho(s):
        return "n/a" if s["rho"] is None else f"{s['rho']:+.2f} (p {s['p']:.3f}, n {s['n']})"

    names = list(next(iter(data["spearman"].values())))
    lines = [
        "# `trairl check` against the measured transfers",
        "",
        f"`{data['command']}`",
        "",
        "Each row: a finished transfer of the suite runner (a learned reward trained on the "
        "suite's sources, a fresh learner on it in the target); `ratio` is its mean true "
        "return over the mean of the target's oracle seeds; the check's figures are computed "
        "from the reward file and exploration rollouts alone (10 episodes x 200 steps of "
        "random and of correlated random actions per task; W1 in the abstract space on 1,000 "
        "rows per set). A smaller `w1_ratio` should mean a likelier transfer, so rho is "
        "taken of minus `w1_ratio`; a larger `reward_gap_ratio` (the reward tells the "
        "target's exploration from the source experts as well as the sources' own) should "
        "too. The verdict's criterion (`w1_ratio <= 1.5`) was fixed before this validation "
        "ran.",
        "",
        *(
            [
                f"**Unfinished**: {data['unchecked']} finished transfers are not checked yet "
                f"(`{data['command']}` goes on with them).",
                "",
            ]
            if data.get("unchecked")
            else []
        ),
        "Spearman's rho against the ratio:",
        "",
        "| transfers | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for group, scores in data["spearman"].items():
        lines.append(f"| {group} | " + " | ".join(rho(s) for s in scores.values()) + " |")
    v = data["verdicts"]
    fmt = lambda x: "n/a" if x is None else f"{x:.2f}"  # noqa: E731
    lines += [
        "",
        f"Verdicts (threshold {data['transfers'][0]['threshold']}): likely {v['likely']['n']} "
        f"(mean ratio {fmt(v['likely']['mean_ratio'])}), unlikely {v['unlikely']['n']} "
        f"(mean ratio {fmt(v['unlikely']['mean_ratio'])}).",
    ]
    lines += retest_markdown(data["retest"], rho)
    lines += [
        "",
        "## Every checked transfer",
        "",
        "| suite | tag | method | seed | target | ratio | w1_ratio exact | w1_ratio critic | "
        "reward_gap_ratio | verdict | checked at |",
        "|---|---|---|---:|---|---:|---:|---:|---:|---|---|",
    ]
    for r in data["transfers"]:
        lines.append(
            f"| {r['suite']} | {r['tag'] or ''} | {r['method']} | {r['seed']} | "
            f"{r['target'].removeprefix('TraIRL').removesuffix('-v0')} | {r['ratio']:.2f} | "
            f"{r['w1_ratio']:.2f} | {r['w1_ratio_critic']:.2f} | "
            f"{fmt(r['reward_gap_ratio'])} | {r['verdict']} | {r.get('measured_at', '')} |"
        )
    lines += [
        "",
        "`checked at`: the commit whose code computed the row's check figures (a row is "
        "checked again when its reward file or the check's code has changed since).",
        "",
        f"Wall clock of the checks this run made {data['wall_clock_s'] / 60:.1f} min. "
        f"{machine_line(meta)}",
        "",
    ]
    return "\n".join(lines)


def retest_markdown(retest: dict, rho) -> list[str]:
    """The section on two learners per reward (empty when no reward has two)."""
    if not retest["pairs"]:
        return []
    lines = [
        "",
        "## The yardstick's own noise: two learners on one reward",
        "",
        "Rewards transferred by two learners of different seeds (the runner's candidates 0 "
        "and 1 of a `--set transfer_candidates=2` recipe, tag `best2`; candidate 0 is the "
        "suite's own transfer stage). A check computed from the reward alone cannot rank "
        "single transfers better than two learners on the same reward rank each other.",
        "",
        "| reward | pairs | rho between the two learners' ratios | mean abs. difference "
        "of the ratios | std of the reward's mean ratio across rewards |",
        "|---|---:|---|---:|---:|",
    ]
    for name, key in (("learned rewards", "learned_rewards"), ("the oracle's", "oracle")):
        a = retest[key]
        if a is None:
            continue
        spread = "n/a" if a["std_across_rewards"] is None else f"{a['std_across_rewards']:.2f}"
        lines.append(
            f"| {name} | {a['pairs']} | {rho(a['spearman_between_learners'])} | "
            f"{a['mean_abs_difference']:.2f} | {spread} |"
        )
    lines += [
        "",
        "The check's scores on the same learned rewards, against the mean ratio of both "
        "learners and against learner 0's alone:",
        "",
        "| score | mean of both learners | learner 0 alone |",
        "|---|---|---|",
    ]
    for name, s in retest["check_against_both_learners"].items():
        lines.append(
            f"| {name} | {rho(s['mean of both learners'])} | {rho(s['learner 0 alone'])} |"
        )
    lines += [
        "",
        "| suite | method | seed | target | learner seeds | ratios |",
        "|---|---|---:|---|---|---|",
    ]
    for p in retest["pairs"]:
        lines.append(
            f"| {p['suite']} | {p['method']} | {p['seed']} | "
            f"{p['target'].removeprefix('TraIRL').removesuffix('-v0')} | "
            f"{', '.join(str(s) for s in p['learner_seeds'])} | "
            f"{', '.join(f'{r:.2f}' for r in p['ratios'])} |"
        )
    return lines


if __name__ == "__main__":
    main()
