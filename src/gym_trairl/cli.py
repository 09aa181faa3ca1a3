"""The ``trairl`` command line: experts and demonstrations, TraIRL training, and transfer.

trairl expert train|eval|collect|ship|plot|table ...
trairl train SOURCE_ID [SOURCE_ID ...] [--method trairl|f-irl|airl-me|airl-abstraction|
             sfm-abstraction|rime|i2l] --preset cpu --run-dir DIR [--resume] [--workers N]
             [--ray-address ADDR]
trairl transfer TARGET_ID (--reward FILE | --oracle) --preset cpu --run-dir DIR [--set F=V]
                [--resume]
trairl one-shot TARGET_ID --source-model FILE --preset cpu --run-dir DIR [--cycle-weight 1]
trairl source-model RUN_DIR --out FILE
trairl render ENV_ID (--expert | --policy FILE_OR_RUN_DIR | --random) --out FILE.gif|.mp4
trairl analyze sensitivity|w1|pearson|tsne REWARD ...
trairl analyze ladder|ant-reward|assistive-reward|flip REWARD [REWARD ...] | episode-ends ENV_ID
trairl check REWARD --target ENV_ID
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys


def _expert_train(args) -> int:
    from gym_trairl.experts import ship_expert
    from gym_trairl.experts.presets import parse_overrides
    from gym_trairl.experts.train import default_run_dir, train_expert

    overrides = parse_overrides(args.hyperparams) if args.hyperparams else None
    # The same default as train_expert's, computed here so that --ship knows the folder.
    run_dir = args.run_dir or default_run_dir(args.env_id, args.preset, args.seed, overrides)
    _, evaluation, state = train_expert(
        args.env_id,
        preset=args.preset,
        seed=args.seed,
        total_timesteps=args.timesteps,
        run_dir=run_dir,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        progress=not args.no_progress,
        hyperparameters=overrides,
        validation_episodes=args.validation_episodes,
    )
    chosen = ""
    if state.validation_episodes:
        chosen = f" (the checkpoint at {state.selected_env_steps:,} steps, best on validation)"
    print(
        f"{args.env_id}: {state.timesteps_done} steps, {state.wall_clock_s:.0f} s, "
        f"true return {evaluation}{chosen}"
    )
    if args.ship:
        print("shipped:", ship_expert(run_dir, allow_below_bar=args.force))
    return 0


def _expert_eval(args) -> int:
    from gym_trairl.evaluation import evaluate
    from gym_trairl.experts import load_expert_or_checkpoint

    policy = load_expert_or_checkpoint(args.env_id, args.expert)
    if "checkpoint_of" in policy.metadata:  # a run folder: its latest checkpoint
        print(f"checkpoint at {int(policy.metadata['env_steps']):,} steps")
    print(f"{args.env_id}: true return {evaluate(args.env_id, policy, args.episodes, args.seed)}")
    return 0


def _expert_ship(args) -> int:
    from gym_trairl.experts import ship_expert

    print(ship_expert(args.run_dir, allow_below_bar=args.force, reevaluate=args.reevaluate))
    return 0


def _expert_plot(args) -> int:
    from gym_trairl.experts.curves import plot_training_curves

    print("plot:", plot_training_curves(args.run_dirs, args.out, smooth=args.smooth))
    return 0


def _expert_table(args) -> int:
    from gym_trairl.experts.table import expert_table

    print("\n".join(expert_table(args.domain)))
    return 0


def _expert_collect(args) -> int:
    from gym_trairl.experts.demonstrations import collect_demonstrations

    dataset = collect_demonstrations(
        args.env_id,
        episodes=args.episodes,
        seed=args.seed,
        expert=args.expert,
        dataset_id=args.dataset_id,
        overwrite=args.overwrite,
    )
    print(
        f"{dataset.spec.dataset_id}: {dataset.total_episodes} episodes, "
        f"{dataset.total_steps} steps, stored at {dataset.spec.data_path}"
    )
    return 0


def _config_from(args):
    from gym_trairl.irl.config import get_config

    overrides = {}
    if getattr(args, "abstraction", None):
        overrides["abstraction"] = args.abstraction
    if getattr(args, "no_vae_loss", False):
        overrides["use_vae_loss"] = False
    if getattr(args, "no_encoder_wgan", False):
        overrides["use_encoder_wgan"] = False
    if getattr(args, "iterations", None):
        overrides["iterations"] = args.iterations
    if getattr(args, "steps", None):
        overrides["transfer_steps"] = args.steps
    if getattr(args, "candidates", None):
        overrides["transfer_candidates"] = args.candidates
    if getattr(args, "learner_backend", None):
        overrides["learner_backend"] = args.learner_backend
    if getattr(args, "overrides", None):
        from gym_trairl.irl.config import parse_config_overrides

        overrides.update(parse_config_overrides(args.overrides))
    return get_config(args.preset, **overrides)


def _train(args) -> int:
    from gym_trairl.baselines import trainer_for

    demos = args.demos or [None] * len(args.sources)
    if len(demos) != len(args.sources):
        raise ValueError(
            f"--demos needs one dataset ID per source ({len(args.sources)}), got {len(demos)}"
        )
    trainer = trainer_for(
        args.method,
        args.sources,
        _config_from(args),
        args.run_dir,
        seed=args.seed,
        resume=args.resume,
        dataset_ids=demos,
        workers=None if args.workers == 0 else args.workers,
        ray_address=args.ray_address,
    )
    try:
        model = trainer.train(progress=not args.no_progress, stop_after=args.stop_after)
    finally:
        trainer.close()
    if trainer.iteration >= trainer.config.iterations:
        print(f"reward file: {trainer.run_dir / 'reward.safetensors'} ({model})")
    else:
        print(f"stopped after iteration {trainer.iteration}; continue with --resume")
    return 0


def _one_shot(args) -> int:
    from gym_trairl.experts.demonstrations import demonstration_states, load_demonstrations
    from gym_trairl.irl import SourceTask
    from gym_trairl.irl.cross_domain import OneShotTrainer

    dataset = load_demonstrations(args.demos or args.target)
    first = demonstration_states(dataset)[0]  # one expert trajectory: the first episode
    trainer = OneShotTrainer(
        SourceTask(args.target, first),
        args.source_model,
        _config_from(args),
        args.run_dir,
        seed=args.seed,
        resume=args.resume,
        cycle_weight=args.cycle_weight,
        wgan_weight=args.wgan_weight,
    )
    model = trainer.train(progress=not args.no_progress)
    evaluation = json.loads((trainer.run_dir / "source_evaluation.json").read_text())
    print(f"reward file: {trainer.run_dir / 'reward.safetensors'} ({model})")
    print(f"{args.target}: the adapted learner's true return {evaluation[args.target]}")
    return 0


def _source_model(args) -> int:
    from gym_trairl.irl.source_model import SourceModel

    model = SourceModel.from_checkpoint(args.run_dir)
    model.save(args.out)
    print(
        f"source model: {args.out} ({model.observation_size} -> {model.latent_size}, "
        f"{len(model.decoders)} decoder(s), sources {', '.join(model.sources)})"
    )
    return 0


def _transfer(args) -> int:
    from gym_trairl.irl.transfer import transfer

    evaluation, record = transfer(
        args.target,
        None if args.oracle else args.reward,
        _config_from(args),
        args.run_dir,
        seed=args.seed,
        resume=args.resume,
        progress=not args.no_progress,
    )
    for k, c in enumerate(record.get("candidates", [])):
        kept = " (kept)" if k == record["chosen_candidate"] else ""
        print(
            f"candidate {k} (seed {c['seed']}): return on its own reward "
            f"{c['own_reward_return']['mean']:,.1f}, true return {c['evaluation_mean']:,.1f}{kept}"
        )
    trained_on = "the true reward (oracle)" if args.oracle else "the learned reward"
    print(f"{args.target}: {record['env_steps']} steps on {trained_on}; true return {evaluation}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from gym_trairl import __version__

    parser = argparse.ArgumentParser(
        prog="trairl",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,  # the usage lines as written
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    expert = sub.add_parser("expert", help="train, evaluate and roll out expert policies")
    esub = expert.add_subparsers(dest="expert_command", required=True)

    train = esub.add_parser("train", help="train an expert with Stable-Baselines3")
    train.add_argument("env_id", help="the task, e.g. TraIRLHalfCheetah-RearDisabled-v0")
    train.add_argument(
        "--preset",
        default="cpu",
        choices=["paper", "cpu", "cpu-sac"],
        help="SB3 settings: the paper's SAC, rl-zoo's PPO (cpu, default) or a smaller SAC",
    )
    train.add_argument("--seed", type=int, default=0, help="seed of the learner and envs (0)")
    train.add_argument("--timesteps", type=int, default=None, help="override the preset's budget")
    train.add_argument(
        "--run-dir", default=None, help="default: runs/experts/ENV_ID/PRESET-seedSEED"
    )
    train.add_argument("--resume", action="store_true", help="continue the run's checkpoint")
    train.add_argument(
        "--checkpoint-every", type=int, default=25_000, help="env steps between checkpoints"
    )
    train.add_argument(
        "--ship", action="store_true", help="copy the result into the package if it meets its bar"
    )
    train.add_argument("--force", action="store_true", help="with --ship: also below the bar")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--hyperparams",
        nargs="+",
        metavar="KEY=VALUE",
        default=None,
        help="replace some of the preset's SB3 arguments (e.g. learning_rate=1e-4) or fields "
        "(n_envs, normalize_observations, net_arch, activation; backend=sbx trains a SAC "
        "preset with SBX, about twice as fast); recorded in the run, the expert file and the "
        "manifest",
    )
    train.add_argument(
        "--validation-episodes",
        type=int,
        default=None,
        metavar="N",
        help="score every checkpoint on N validation episodes (seeds disjoint from the "
        "evaluation's) and export the best instead of the last; fixed when a run starts "
        "(default: none for a new run, the run's own when resuming)",
    )
    train.set_defaults(func=_expert_train)

    ev = esub.add_parser("eval", help="mean ± std of an expert's true return")
    ev.add_argument("env_id", help="the task")
    ev.add_argument(
        "--expert",
        default=None,
        help="expert file, or a run folder for its latest checkpoint (default: the shipped one)",
    )
    ev.add_argument("--episodes", type=int, default=25, help="evaluation episodes (25)")
    ev.add_argument("--seed", type=int, default=0, help="reset seed of the first episode (0)")
    ev.set_defaults(func=_expert_eval)

    ship = esub.add_parser("ship", help="copy a finished run's expert into the package")
    ship.add_argument("run_dir", help="a finished `trairl expert train` run folder")
    ship.add_argument("--force", action="store_true", help="ship even below the quality bar")
    ship.add_argument(
        "--reevaluate",
        action="store_true",
        help="evaluate the expert again on the current env first (25 episodes, the run's seed)",
    )
    ship.set_defaults(func=_expert_ship)

    plot = esub.add_parser("plot", help="plot runs' training curves against the quality bar")
    plot.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    plot.add_argument("--out", default="expert_curves.png", help="PNG to write")
    plot.add_argument(
        "--smooth", type=int, default=1, help="average over this many log rows (default 1)"
    )
    plot.set_defaults(func=_expert_plot)

    table = esub.add_parser("table", help="the shipped experts' table (Markdown)")
    table.add_argument("--domain", choices=["HalfCheetah", "Ant", "Assistive"], default=None)
    table.set_defaults(func=_expert_table)

    collect = esub.add_parser("collect", help="roll out an expert into a Minari dataset")
    collect.add_argument("env_id", help="the task")
    collect.add_argument("--episodes", type=int, default=50, help="episodes to record (50)")
    collect.add_argument("--seed", type=int, default=0, help="reset seed of the first episode (0)")
    collect.add_argument("--expert", default=None, help="expert file (default: the shipped one)")
    collect.add_argument(
        "--dataset-id", default=None, help="the Minari dataset ID (default: the task's own)"
    )
    collect.add_argument(
        "--overwrite", action="store_true", help="replace a dataset of that ID that exists"
    )
    collect.set_defaults(func=_expert_collect)

    from gym_trairl.baselines import REWARD_LEARNERS
    from gym_trairl.irl.config import PRESETS

    presets = list(PRESETS)
    backend_help = "the RL learners' implementation: sb3 (torch) or sbx (JAX, gym_trairl[jax])"
    set_help = (
        "change a field of the preset (repeatable), e.g. --set learner=SAC --set "
        "learner_kwargs=\"{'learning_starts': 10000}\"; it holds in every domain"
    )
    train = sub.add_parser("train", help="learn a transferable reward (Algorithm 1)")
    train.add_argument("sources", nargs="+", help="source task IDs")
    train.add_argument(
        "--method",
        # one-shot and zero-shot transfer: see `trairl one-shot`
        choices=[m for m in REWARD_LEARNERS if m not in ("one-shot", "zero-shot")],
        default="trairl",
        help="the reward learner: TraIRL (default), ground-state f-IRL, or a baseline "
        "(AIRL-ME, AIRL or SFM with the TraIRL abstraction, RIME, I2L); all train the preset's RL "
        "learners",
    )
    train.add_argument(
        "--demos",
        nargs="+",
        default=None,
        help="Minari dataset IDs, one per source (default: each source's)",
    )
    train.add_argument(
        "--preset", default="cpu", choices=presets, help="hyperparameters (default: cpu)"
    )
    train.add_argument(
        "--run-dir", required=True, help="checkpoints, log.csv and reward.safetensors go here"
    )
    train.add_argument("--seed", type=int, default=0, help="seed of networks and learners (0)")
    train.add_argument("--resume", action="store_true", help="continue the run's checkpoint")
    train.add_argument(
        "--workers",
        type=int,
        default=0,
        help="processes for the source learners, one core each (default 0: the usable "
        "cores, capped at the number of sources; 1: all in this process); the same seed "
        "gives the same reward file with any number",
    )
    train.add_argument(
        "--ray-address",
        default=None,
        help="run the learners as --workers Ray actors: 'local', 'auto' or HOST:PORT of a "
        "cluster (pip install 'gym_trairl[distributed]')",
    )
    train.add_argument(
        "--iterations", type=int, default=None, help="override the preset's iterations"
    )
    train.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop (resumable) after this many iterations in total",
    )
    train.add_argument(
        "--abstraction",
        choices=["vae", "none"],
        default=None,
        help="'none': ground-state f-IRL with the W1 critic",
    )
    train.add_argument("--no-vae-loss", action="store_true", help="ablation: drop L_VAE")
    train.add_argument(
        "--no-encoder-wgan", action="store_true", help="ablation: no L_WGAN on the encoder"
    )
    train.add_argument("--learner-backend", choices=["sb3", "sbx"], default=None, help=backend_help)
    train.add_argument(
        "--set", action="append", metavar="FIELD=VALUE", dest="overrides", help=set_help
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)

    tr = sub.add_parser("transfer", help="train a fresh policy on a learned reward (Algorithm 2)")
    tr.add_argument("target", help="target task ID")
    what = tr.add_mutually_exclusive_group(required=True)
    what.add_argument("--reward", help="reward file (.safetensors)")
    what.add_argument(
        "--oracle",
        action="store_true",
        help="train on the target's true reward instead: the oracle of a transfer table",
    )
    tr.add_argument("--preset", default="cpu", choices=presets, help="hyperparameters (cpu)")
    tr.add_argument("--run-dir", required=True, help="checkpoints and the policy go here")
    tr.add_argument("--seed", type=int, default=0, help="seed of the learner (0)")
    tr.add_argument("--steps", type=int, default=None, help="override transfer_steps")
    tr.add_argument(
        "--candidates",
        type=int,
        default=None,
        help="override transfer_candidates: train K learners, keep the one whose policy "
        "scores highest on the learned reward",
    )
    tr.add_argument("--resume", action="store_true", help="continue the run's checkpoint")
    tr.add_argument("--learner-backend", choices=["sb3", "sbx"], default=None, help=backend_help)
    tr.add_argument(
        "--set", action="append", metavar="FIELD=VALUE", dest="overrides", help=set_help
    )
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(func=_transfer)

    os_ = sub.add_parser(
        "one-shot",
        help="adapt a source domain's reward to a target domain from one expert trajectory",
        description="One-shot cross-domain transfer (gym_trairl.irl.cross_domain): a new "
        "encoder for the target's observations, trained with L_VAE, the source critic's L_WGAN "
        "and the cycle loss, while a target learner trains on the source reward through it.",
    )
    os_.add_argument("target", help="target task ID")
    os_.add_argument(
        "--source-model", required=True, help="source_model.safetensors of a TraIRL run"
    )
    os_.add_argument(
        "--demos", default=None, help="the target's dataset ID (default: the target's own)"
    )
    os_.add_argument("--preset", default="cpu", choices=presets, help="hyperparameters (cpu)")
    os_.add_argument("--run-dir", required=True, help="checkpoints, log and reward go here")
    os_.add_argument("--seed", type=int, default=0, help="seed of networks and learner (0)")
    os_.add_argument("--iterations", type=int, default=None, help="override the preset's")
    os_.add_argument("--cycle-weight", type=float, default=1.0, help="lambda_Cycle (0: none)")
    os_.add_argument("--wgan-weight", type=float, default=1.0, help="lambda_WGAN")
    os_.add_argument("--resume", action="store_true", help="continue the run's checkpoint")
    os_.add_argument("--no-progress", action="store_true", help="no progress bar")
    os_.set_defaults(func=_one_shot)

    sm = sub.add_parser(
        "source-model",
        help="write a TraIRL run's source model (for one-shot transfer) from its checkpoint",
    )
    sm.add_argument("run_dir", help="a TraIRL training run folder (with checkpoint/)")
    sm.add_argument("--out", required=True, help="output file (.safetensors)")
    sm.set_defaults(func=_source_model)

    rd = sub.add_parser("render", help="record episodes of a policy as a GIF or MP4")
    rd.add_argument("env_id", help="task ID")
    who = rd.add_mutually_exclusive_group(required=True)
    who.add_argument("--expert", action="store_true", help="the task's shipped expert")
    who.add_argument("--policy", help="a policy file, or a transfer run folder")
    who.add_argument("--random", action="store_true", help="uniformly random actions")
    rd.add_argument("--out", required=True, help="output file, .gif or .mp4")
    rd.add_argument("--episodes", type=int, default=1, help="episodes to record (1)")
    rd.add_argument("--steps", type=int, default=None, help="steps per episode at most")
    rd.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    rd.add_argument("--fps", type=int, default=None, help="default: the env's render_fps / --every")
    rd.add_argument("--every", type=int, default=1, help="keep every N-th frame")
    rd.add_argument("--width", type=int, default=480, help="frame width in pixels")
    rd.add_argument("--height", type=int, default=320, help="frame height in pixels")
    rd.set_defaults(func=_render)

    ck = sub.add_parser(
        "check",
        help="will a reward transfer to a target? (minutes; exit status 1 when unlikely)",
        description="Roll out random and correlated-random actions in the target and the "
        "sources, and compare their abstract states with the source experts' (W1, exact and "
        "critic) and the reward on them; see gym_trairl.analysis.check.",
    )
    ck.add_argument("reward", help="reward file (.safetensors)")
    ck.add_argument("--target", required=True, help="target task ID")
    ck.add_argument("--episodes", type=int, default=10, help="episodes per behaviour and task")
    ck.add_argument("--horizon", type=int, default=200, help="steps per episode")
    ck.add_argument("--sample", type=int, default=1000, help="rows per set for the exact W1")
    ck.add_argument("--critic-steps", type=int, default=1000, help="W1 critic steps")
    ck.add_argument("--threshold", type=float, default=None, help="bound on w1_ratio (1.5)")
    ck.add_argument("--seed", type=int, default=0, help="seed of rollouts and critic")
    ck.add_argument("--json", default=None, help="also write the result here")
    ck.set_defaults(func=_check)

    rw = sub.add_parser("reward", help="reward files: ship one into the package")
    rsub = rw.add_subparsers(dest="reward_command", required=True)
    rship = rsub.add_parser(
        "ship",
        help="copy a reward file into the package as a shipped reward",
        description="Copy a reward file (a training's, e.g. the one a benchmark table chose on "
        "its sources) into the package, where shipped_reward(NAME) finds it.",
    )
    rship.add_argument("reward", help="reward file (.safetensors)")
    rship.add_argument("--name", required=True, help="the shipped reward's name (halfcheetah)")
    rship.set_defaults(func=_reward_ship)

    from gym_trairl.analysis.commands import add_parser as add_analyze

    add_analyze(sub)
    return parser


def _reward_ship(args) -> int:
    from gym_trairl.rewards import ship_reward

    print(f"shipped: {args.reward} -> {ship_reward(args.reward, args.name)}")
    return 0


def _check(args) -> int:
    import torch

    from gym_trairl.analysis.check import DEFAULT_THRESHOLD, check_transfer, report
    from gym_trairl.atomic_files import write_json_atomic

    torch.set_num_threads(1)
    result = check_transfer(
        args.reward,
        args.target,
        episodes=args.episodes,
        horizon=args.horizon,
        sample_size=args.sample,
        critic_steps=args.critic_steps,
        threshold=DEFAULT_THRESHOLD if args.threshold is None else args.threshold,
        seed=args.seed,
    )
    result["command"] = args.command_line
    print(report(result))
    if args.json:
        write_json_atomic(args.json, result)
    return 0 if result["verdict"] == "likely" else 1


def _render(args) -> int:
    from gym_trairl.render import load_policy, record

    spec = "expert" if args.expert else args.policy
    policy, label = load_policy(spec, args.env_id)
    result = record(
        args.env_id,
        policy,
        args.out,
        episodes=args.episodes,
        max_steps=args.steps,
        seed=args.seed,
        fps=args.fps,
        width=args.width,
        height=args.height,
        every=args.every,
    )
    returns = ", ".join(f"{r:,.1f}" for r in result["returns"])
    print(
        f"{args.env_id}, {label} policy: {result['frames']} frames -> {args.out} (return {returns})"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    # Offscreen rendering without a display, unless the user chose a GL backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.command_line = "trairl " + shlex.join(argv)  # recorded by commands that write results
    if args.command in ("train", "transfer"):
        import torch

        # Small networks: one thread each lets runs share the cores without contention.
        torch.set_num_threads(1)
    try:
        status = args.func(args)
        return status if isinstance(status, int) else 0
    except (ValueError, FileNotFoundError, FileExistsError, ImportError) as exc:
        print(f"trairl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
