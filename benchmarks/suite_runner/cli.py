"""The suite runner's command line (``python benchmarks/transfer.py``)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from common import RESULTS_DIR, machine
from results_index import write_index

from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic

from .executors import RayExecutor, run_stages
from .methods import (
    METHOD_GROUPS,
    METHODS,
    SAME_AS_TRAIRL,
    config_fields,
    expand_methods,
    parse_set,
    preset_config,
    table_name,
    transfer_overrides,
)
from .plan import check_oracles, check_trainings, method_stage_names, plan, table_scope
from .report import curves, markdown
from .stages import stage_train
from .suites import SUITES
from .summary import source_report, summarize


def main(argv: list[str] | None = None, executor=None) -> dict:
    parser = argparse.ArgumentParser(
        description="The transfer benchmark: a suite's methods trained on its sources, moved "
        "to its targets, beside the oracle, random actions and the experts."
    )
    parser.add_argument("suite", choices=sorted(SUITES))
    parser.add_argument("--preset", default=None, help="cpu (default), paper or smoke")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--methods",
        nargs="+",
        default=None,
        choices=sorted(METHODS) + sorted(METHOD_GROUPS),
        help="methods (rows), or groups of them: " + ", ".join(METHOD_GROUPS),
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--first-core",
        type=int,
        default=0,
        help="pin the workers to cores K, K+1, ... (two invocations side by side: give the "
        "second --first-core 1 and each --workers 1)",
    )
    parser.add_argument(
        "--learner-workers",
        type=int,
        default=None,
        help="worker processes for a training stage's source learners, one core each, "
        "counted against --workers (default: --workers, capped at the suite's sources); the "
        "same seed gives the same reward file with any number",
    )
    parser.add_argument("--set", action="append", metavar="FIELD=VALUE", dest="overrides")
    parser.add_argument("--tag", default=None, help="names the result folder of a --set recipe")
    parser.add_argument(
        "--transfer-learner",
        choices=("recipe", "preset"),
        default="recipe",
        help="the learner of the transfers and the oracle: the recipe's (--set's learner "
        "fields hold for every learner) or the preset's (they hold for the source learners "
        "alone, and the preset's oracle stages serve)",
    )
    parser.add_argument("--work-dir", type=Path, default=Path("runs/benchmarks"))
    parser.add_argument("--results-dir", type=Path, default=RESULTS_DIR)
    parser.add_argument(
        "--shared-only",
        action="store_true",
        help="run only the stages no reward recipe changes (demonstrations, oracle, random, "
        "expert) and write no table: they can run while a recipe is still being chosen",
    )
    parser.add_argument(
        "--methods-only",
        action="store_true",
        help="run only the methods' stages (demonstrations, training, transfer) and write no "
        "table: the counterpart of --shared-only, for two invocations side by side",
    )
    parser.add_argument(
        "--train-only",
        action="store_true",
        help="run only the methods' trainings (and the demonstrations they read), write no "
        "table, and print the source learners' returns: a recipe judged on the sources "
        "before any transfer runs",
    )
    parser.add_argument(
        "--retrain-check",
        action="store_true",
        help="also re-train a fresh learner on each method's reward alone in each of its "
        "sources, against that source's oracle (no target is touched); every table then "
        "reports the stages that have finished",
    )
    parser.add_argument(
        "--table-only",
        action="store_true",
        help="run nothing: write the table from the stages already finished (every table "
        "holds each row's finished seeds; the demonstrations, random and expert stages and the "
        "oracle's first seed must have finished)",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar inside the stages (one line per stage start and end remains)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="run the stages as Ray tasks on this cluster ('auto' or HOST:PORT); "
        "--workers then caps how many run at once",
    )
    args = parser.parse_args(argv)
    suite = SUITES[args.suite]
    args.preset = args.preset or suite.preset or "cpu"
    overrides = parse_set(args.overrides)
    os.environ["TRAIRL_STAGE_PROGRESS"] = "0" if args.no_progress else "1"
    if overrides and not args.tag:
        parser.error("--set changes the recipe: name its result folder with --tag")
    if args.methods:
        args.methods = list(dict.fromkeys(expand_methods(args.methods)))
    methods = () if args.shared_only else tuple(args.methods or suite.methods)
    suite, config, stages = plan(
        args.suite,
        args.preset,
        args.seeds,
        methods,
        overrides,
        args.tag,
        args.work_dir,
        args.results_dir,
        transfer_learner=args.transfer_learner,
        retrain_check=args.retrain_check,
    )
    transfer_config = preset_config(
        args.preset, config_fields(transfer_overrides(overrides, args.transfer_learner))
    )
    if args.shared_only and args.methods_only:
        parser.error("--shared-only and --methods-only exclude each other")
    if args.train_only and (args.shared_only or args.methods_only or args.table_only):
        parser.error("--train-only excludes --shared-only, --methods-only and --table-only")
    planned = stages
    if args.methods_only or args.train_only:
        if args.train_only:
            own = method_stage_names(stages, methods, ())
        else:
            own = method_stage_names(stages, methods, suite.targets, suite.sources)
        stages = [s for s in stages if s.name == "demonstrations" or s.name in own]
    if not any("demonstrations" in s.needs for s in stages):
        # Nothing here reads them (--shared-only): leave them to the invocation beside this one.
        stages = [s for s in stages if s.name != "demonstrations"]
    if args.learner_workers is not None and args.learner_workers < 1:
        parser.error(f"--learner-workers must be >= 1, found {args.learner_workers}")
    learner_workers = min(args.learner_workers or args.workers, len(suite.sources), args.workers)
    for stage in stages:
        if stage.fn is stage_train:
            stage.cores = learner_workers
    check_oracles(stages, transfer_config)
    check_trainings(stages)
    meta = machine()
    if args.table_only and (args.shared_only or args.methods_only):
        parser.error("--table-only writes a table; --shared-only and --methods-only write none")
    if not args.table_only:
        if executor is None and args.ray_address:
            executor = RayExecutor(args.ray_address)
        run_stages(stages, args.workers, meta, executor, args.first_core)
    if args.train_only:
        report, text = source_report(suite, methods, args.seeds, planned)
        print(f"Source learners ({args.suite}, preset {args.preset}):\n\n{text}")
        return {"sources": report}
    if args.shared_only or args.methods_only:
        return {}
    # The table: every finished row and seed of the suite and tag, not only this invocation's.
    suite, config, stages, methods, seeds, left_out = table_scope(
        args.suite,
        args.preset,
        methods,
        args.seeds,
        overrides,
        args.tag,
        args.work_dir,
        args.results_dir,
        transfer_learner=args.transfer_learner,
    )
    if not methods:
        raise SystemExit(f"no table: no row has finished all the stages of a seed ({left_out})")
    return write_table(
        args, suite, config, transfer_config, overrides, stages, methods, seeds, left_out, meta
    )


def write_table(
    args, suite, config, transfer_config, overrides, stages, methods, seeds, left_out, meta
) -> dict:
    """Write the table's JSON, Markdown and figure, and update the results index."""
    summary = summarize(suite, transfer_config, seeds, methods, stages)
    same = [m for m in methods if m in SAME_AS_TRAIRL]  # rows read from TraIRL's stages
    name = table_name(args.suite, args.tag, args.preset)
    args.seeds, args.methods = max(seeds.values()), list(methods)
    data = {
        "suite": args.suite,
        "role": suite.role,
        "description": suite.description,
        "preset": args.preset,
        "overrides": overrides,
        "config": json.loads(json.dumps(config.to_dict())),
        "transfer_learner": args.transfer_learner,
        "seeds": list(range(args.seeds)),
        "seeds_per_row": seeds,
        "sources": suite.sources,
        "targets": suite.targets,
        "methods": methods,
        **summary,
        "rows_not_finished": list(left_out),
        "rows_same_as_trairl": same,
        "stage_wall_clock_s": {s.name: s.load()["wall_clock_s"] for s in stages},
        "machine": meta,
    }
    if suite.role == "test" and "TraIRL" in methods:
        seed = summary["selection"]["TraIRL"]["chosen_seed"]
        stage = next(s for s in stages if s.name == f"train-trairl-seed{seed}")
        reward = stage.folder / f"{stage.name}.reward.safetensors"
        shown = _relative(reward)
        data["reward_to_ship"] = {
            "seed": seed,
            "file": shown,
            "command": f"trairl reward ship {shown} --name {args.suite}",
        }
    out = args.results_dir
    write_json_atomic(out / f"{name}.json", data)
    text = markdown(args.suite, suite, args, transfer_config, overrides, summary, stages, meta)
    if same:
        text += (
            f"\nSame recipe as TraIRL under `{args.preset}`, so the same stages and figures: "
            f"{', '.join(same)}.\n"
        )
    if "reward_to_ship" in data:
        command = data["reward_to_ship"]["command"]
        text += f"\nTo ship TraIRL's reward chosen on the sources: `{command}`.\n"
    if left_out:
        text += f"\nNo finished seed yet, not in this table: {', '.join(left_out)}.\n"
    write_bytes_atomic(out / f"{name}.md", text.encode())
    curves(suite, summary["rows"], methods, seeds, stages, out / f"{name}.png")
    write_index(out)  # benchmarks/results/README.md names the new page
    print(text)
    return data


def _relative(path: Path) -> str:
    """``path`` relative to the working directory where it lies below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


if __name__ == "__main__":
    main()
